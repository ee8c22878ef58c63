//! The TOML scenario file format: its raw serde types (unknown keys are errors) and the
//! conversion into a validated [`Scenario`], with line numbers for every robot field.
//!
//! ```toml
//! name = "10x10-hard-4"
//! [map]
//! rows = ["..........", "...."]      # or: file = "maps/x.map" (relative to this file)
//! [[robots]]
//! id = 1
//! start = [0, 0]                     # [x, y] = [column, row]
//! goal = [9, 9]
//! start_time = 0                     # optional
//! [planner]                          # optional, see PlannerSection
//! [run]                              # optional, see run::RunSection
//! [[faults]]                         # optional, see run::FaultSection
//! [tasks]                            # optional, lifelong errands, see tasks::TasksSection
//! ```

use super::{
    Annealer, MapSource, MapfSolver, PenaltyPreset, PlannerSection, RobotSpec, Scenario, movingai, run,
    tasks, validate,
};
use crate::error::{InputError, Location, display, line_of_offset, read_text};
use crate::grid::{Grid, Pos};
use crate::mapfile;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    map: Spanned<MapTable>,
    #[serde(default)]
    robots: Vec<RobotEntry>,
    #[serde(default)]
    planner: PlannerTable,
    #[serde(default)]
    run: run::RunSection,
    #[serde(default)]
    faults: Vec<run::FaultSection>,
    tasks: Option<Spanned<tasks::TasksTable>>,
}

/// `[map]`: exactly one of `file` and `rows`; `scen` + `agents` take the robots from a
/// MovingAI `.scen` file instead of `[[robots]]`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapTable {
    file: Option<Spanned<String>>,
    rows: Option<Vec<Spanned<String>>>,
    scen: Option<Spanned<String>>,
    agents: Option<Spanned<usize>>,
}

/// `[planner]` as written, every value with its span; see [`PlannerSection`].
#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlannerTable {
    solver: Option<Spanned<MapfSolver>>,
    window: Option<Spanned<usize>>,
    commit: Option<Spanned<usize>>,
    slack: Option<Spanned<usize>>,
    reads: Option<Spanned<usize>>,
    sweeps: Option<Spanned<usize>>,
    seed: Option<Spanned<u64>>,
    penalties: Option<Spanned<PenaltyPreset>>,
    annealer: Option<Spanned<Annealer>>,
    time_limit_ms: Option<Spanned<u64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotEntry {
    id: Spanned<u32>,
    start: Spanned<[u32; 2]>,
    goal: Spanned<[u32; 2]>,
    #[serde(default)]
    start_time: u64,
}

/// Load and validate a scenario file.
pub fn load(path: &Path) -> Result<Scenario, InputError> {
    let text = read_text(path)?;
    parse(&text, path)
}

/// Parse and validate scenario text read from `path`.
pub fn parse(text: &str, path: &Path) -> Result<Scenario, InputError> {
    let file = display(path);
    let raw: ScenarioFile = toml::from_str(text).map_err(|e| toml_error(&file, text, &e))?;
    let at = |span: std::ops::Range<usize>, field: String| {
        Location::line(file.clone(), line_of_offset(text, span.start)).with_field(field)
    };
    let map_at = at(raw.map.span(), "map".into());
    let table = raw.map.into_inner();
    let folder = path.parent().unwrap_or(Path::new(""));
    let (grid, map) = load_map_section(&table, text, &file, folder, &map_at)?;
    let name = raw.name.unwrap_or_else(|| {
        path.file_stem().map_or_else(|| "scenario".to_string(), |s| s.to_string_lossy().into_owned())
    });
    let robots = match (&table.scen, &table.agents) {
        (Some(scen), agents) => {
            if !raw.robots.is_empty() {
                let message =
                    "give the robots either as [[robots]] or as [map] scen + agents, not both".into();
                return Err(InputError::MapSection { at: at(scen.span(), "map.scen".into()), message });
            }
            let Some(agents) = agents else {
                let message = "`scen` needs `agents = N` (how many rows to take)".into();
                return Err(InputError::MapSection { at: at(scen.span(), "map.scen".into()), message });
            };
            movingai::robots_from_scen(&grid, &folder.join(scen.get_ref()), *agents.get_ref())?
        }
        (None, Some(agents)) => {
            let message = "`agents` only makes sense together with `scen`".into();
            return Err(InputError::MapSection { at: at(agents.span(), "map.agents".into()), message });
        }
        (None, None) => {
            let robots: Vec<RobotSpec> = raw.robots.iter().map(robot_spec).collect();
            let locate = |i: usize, field: &str| {
                let entry = &raw.robots[i];
                let span = match field {
                    "id" => entry.id.span(),
                    "start" => entry.start.span(),
                    _ => entry.goal.span(),
                };
                at(span, format!("robots[{i}].{field}"))
            };
            validate::robots(&grid, &robots, &Location::file(file.clone()).with_field("robots"), &locate)?;
            robots
        }
    };
    let tasks = raw.tasks.map(|t| tasks::section(t, folder, &at)).transpose()?;
    Ok(Scenario {
        name,
        grid,
        map,
        robots,
        planner: planner_section(raw.planner, &|span, key| at(span, format!("planner.{key}"))),
        run: raw.run,
        faults: raw.faults,
        tasks,
        source: path.to_path_buf(),
    })
}

/// The `[planner]` values, and the line each was set on.
fn planner_section(
    table: PlannerTable,
    at: &dyn Fn(std::ops::Range<usize>, &'static str) -> Location,
) -> PlannerSection {
    let mut lines = std::collections::BTreeMap::new();
    macro_rules! keys {
        ($($key:ident),+) => {{
            $(let $key = table.$key.map(|value| {
                lines.insert(stringify!($key), at(value.span(), stringify!($key)));
                value.into_inner()
            });)+
            PlannerSection { $($key,)+ lines }
        }};
    }
    keys!(solver, window, commit, slack, reads, sweeps, seed, penalties, annealer, time_limit_ms)
}

fn robot_spec(entry: &RobotEntry) -> RobotSpec {
    let [sx, sy] = *entry.start.get_ref();
    let [gx, gy] = *entry.goal.get_ref();
    RobotSpec {
        id: *entry.id.get_ref(),
        start: Pos::new(sx, sy),
        goal: Pos::new(gx, gy),
        start_time: entry.start_time,
    }
}

fn load_map_section(
    table: &MapTable,
    text: &str,
    file: &str,
    folder: &Path,
    map_at: &Location,
) -> Result<(Grid, MapSource), InputError> {
    match (&table.file, &table.rows) {
        (Some(map_file), None) => {
            let path: PathBuf = folder.join(map_file.get_ref());
            Ok((mapfile::load_map(&path)?, MapSource::File(path)))
        }
        (None, Some(rows)) => {
            let strings: Vec<&str> = rows.iter().map(|r| r.get_ref().as_str()).collect();
            let locate = |y: usize| match rows.get(y) {
                Some(row) => Location::line(file, line_of_offset(text, row.span().start))
                    .with_field(format!("map.rows[{y}]")),
                None => map_at.clone().with_field("map.rows"),
            };
            Ok((mapfile::grid_from_rows(&strings, None, locate)?, MapSource::Inline))
        }
        (Some(_), Some(_)) => Err(InputError::MapSection {
            at: map_at.clone(),
            message: "[map] has both `file` and `rows`; keep one".into(),
        }),
        (None, None) => Err(InputError::MapSection {
            at: map_at.clone(),
            message: "[map] needs `file = \"path.map\"` or `rows = [\"...\", ...]`".into(),
        }),
    }
}

/// A TOML syntax or schema error, with its line and column and the parser's own message.
fn toml_error(file: &str, text: &str, err: &toml::de::Error) -> InputError {
    let mut at = Location::file(file);
    if let Some(span) = err.span() {
        let line = line_of_offset(text, span.start);
        let line_start = text[..span.start.min(text.len())].rfind('\n').map_or(0, |i| i + 1);
        at = Location::line(file, line).with_column(span.start.saturating_sub(line_start) + 1);
    }
    InputError::Toml { at, message: err.message().trim().to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_planner(planner: &str) -> Result<Scenario, InputError> {
        let text = format!(
            "[map]\nrows = [\"...\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [2, 0]\n[planner]\n{planner}\n"
        );
        parse(&text, Path::new("s.toml"))
    }

    #[test]
    fn bad_choices_name_the_file_line_and_the_accepted_values() {
        for (line, expected) in [
            ("annealer = \"annealing\"", "`sa`, `exact`"),
            ("penalties = \"strong\"", "`qfleet` or `paper`"),
            ("solver = \"lp\"", "`pp`, `cbs`"),
        ] {
            let err = parse_planner(line).unwrap_err().to_string();
            assert!(err.starts_with("s.toml:8:"), "{err}");
            assert!(err.contains(expected), "{err}");
        }
        let err = parse(
            "[map]\nrows = [\"..\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [1, 0]\n[run]\nplanner = \"quantum\"\n",
            Path::new("r.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("r.toml:8:") && err.contains("`classical`"), "{err}");
    }

    #[test]
    fn planner_keys_remember_their_lines() {
        let s = parse_planner("window = 4\nannealer = \"qaoa\"").unwrap();
        assert_eq!(s.planner.annealer, Some(Annealer::Qaoa));
        assert_eq!(s.planner.location("window").to_string(), "s.toml:8 (planner.window)");
        assert_eq!(s.planner.location("annealer").line, Some(9));
    }

    #[test]
    fn a_bad_fleet_name_is_a_line_located_error() {
        let err = parse(
            "[map]\nrows = [\"..\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [1, 0]\n[run]\nfleet = \"a/*\"\n",
            Path::new("f.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("f.toml:8:") && err.contains("may not contain"), "{err}");
    }
}
