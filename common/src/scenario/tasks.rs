//! `[tasks]`: where the errands of a lifelong run come from.
//!
//! ```toml
//! [tasks]
//! file = "x.scen"   # the goal columns of a MovingAI .scen, in order (relative to this file)
//! seed = 7          # or: a seeded stream of uniformly random free cells
//! ```
//!
//! Both keys are optional, not both at once; an empty `[tasks]` is the random stream seeded by
//! the run's `--seed`. The errands themselves are read by `lifelong::tasks`.

use crate::error::Location;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Where the errands come from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskSource {
    /// Uniformly random free cells; `None`: seeded by the run's seed.
    Random { seed: Option<u64> },
    /// The goal columns of a MovingAI `.scen` file, in file order.
    Scen(PathBuf),
}

/// A `[tasks]` section: the source and where it was written (for messages).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TasksSection {
    pub source: TaskSource,
    pub at: Location,
}

/// `[tasks]` as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TasksTable {
    file: Option<Spanned<String>>,
    seed: Option<Spanned<u64>>,
}

/// The section from its table; `folder` resolves `file`, `at(span, field)` locates a key.
pub(super) fn section(
    table: Spanned<TasksTable>,
    folder: &Path,
    at: &dyn Fn(std::ops::Range<usize>, String) -> Location,
) -> Result<TasksSection, crate::error::InputError> {
    let whole = at(table.span(), "tasks".into());
    let table = table.into_inner();
    let source = match (table.file, table.seed) {
        (Some(file), Some(seed)) => {
            return Err(crate::error::InputError::Setting {
                at: at(seed.span(), "tasks.seed".into()),
                message: format!(
                    "[tasks] has both `file` ({}) and `seed`: the errands come from one of them, keep one",
                    file.get_ref()
                ),
            });
        }
        (Some(file), None) => {
            if file.get_ref().trim().is_empty() {
                return Err(crate::error::InputError::Setting {
                    at: at(file.span(), "tasks.file".into()),
                    message: "`file` is empty; name a MovingAI .scen file".into(),
                });
            }
            TaskSource::Scen(folder.join(file.get_ref()))
        }
        (None, seed) => TaskSource::Random { seed: seed.map(Spanned::into_inner) },
    };
    Ok(TasksSection { source, at: whole })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn parse(tasks: &str) -> Result<Scenario, crate::error::InputError> {
        let text = format!(
            "[map]\nrows = [\"...\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [2, 0]\n[tasks]\n{tasks}\n"
        );
        Scenario::parse(&text, Path::new("dir/s.toml"))
    }

    #[test]
    fn tasks_name_a_file_beside_the_scenario_or_a_seed() {
        let s = parse("file = \"errands.scen\"").unwrap_or_else(|e| panic!("{e}"));
        let source = s.tasks.map(|t| t.source);
        assert_eq!(source, Some(TaskSource::Scen(PathBuf::from("dir/errands.scen"))));
        let s = parse("seed = 9").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.tasks.map(|t| t.source), Some(TaskSource::Random { seed: Some(9) }));
        let s = parse("").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.tasks.map(|t| t.source), Some(TaskSource::Random { seed: None }));
        let none = Scenario::parse(
            "[map]\nrows = [\"..\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [1, 0]\n",
            Path::new("s.toml"),
        );
        assert!(none.is_ok_and(|s| s.tasks.is_none()));
    }

    #[test]
    fn bad_tasks_name_the_file_line_and_field() {
        for (tasks, line, says) in [
            ("file = \"a.scen\"\nseed = 3", 9, "keep one"),
            ("file = \" \"", 8, "is empty"),
            ("seed = -1", 8, ""),
            ("count = 3", 8, "unknown field"),
        ] {
            let err = match parse(tasks) {
                Ok(_) => panic!("{tasks:?} accepted"),
                Err(e) => e.to_string(),
            };
            assert!(err.starts_with(&format!("dir/s.toml:{line}")), "{tasks:?}: {err}");
            assert!(err.contains(says), "{err}");
        }
    }
}
