//! Which robots one agent process runs: the `--robots` list and the per-robot output paths
//! (`--stats-out`, `--trajectory-out` templates with `{id}`).

use std::path::{Path, PathBuf};

/// The most robots one process accepts: a typo like `0..4000000000` is an error, not an
/// allocation of gigabytes.
pub const MAX_ROBOTS: usize = 65_536;

/// The placeholder a per-robot output path template holds.
pub const ID_PLACEHOLDER: &str = "{id}";

/// Robot ids in the order given, each once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RobotList(pub Vec<u32>);

/// Parses `A..B` (B excluded), `A..=B`, single ids, or a comma list of those (`0,3,7`,
/// `0..4,9`). Empty ranges, reversed ranges, repeated ids and more than [`MAX_ROBOTS`] ids
/// are errors.
pub fn parse(text: &str) -> Result<RobotList, String> {
    let mut ids = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for part in text.split(',') {
        let part = part.trim();
        if part.is_empty() {
            return Err(format!("`{text}`: empty entry (expected ids or ranges like 0..4, 0..=3, 0,3,7)"));
        }
        let (from, to) = range(part)?;
        if to.saturating_sub(from) as usize > MAX_ROBOTS || ids.len() + (to - from) as usize > MAX_ROBOTS {
            return Err(format!("`{text}`: more than {MAX_ROBOTS} robots in one process"));
        }
        for id in from..to {
            if !seen.insert(id) {
                return Err(format!("`{text}`: robot {id} is listed twice"));
            }
            ids.push(id as u32);
        }
    }
    Ok(RobotList(ids))
}

/// One entry as the half-open range `[from, to)` (in u64, so `..=u32::MAX` fits).
fn range(part: &str) -> Result<(u64, u64), String> {
    let id = |s: &str| {
        s.trim()
            .parse::<u32>()
            .map(u64::from)
            .map_err(|_| format!("`{part}`: `{}` is not a robot id", s.trim()))
    };
    let (from, to) = if let Some((a, b)) = part.split_once("..=") {
        (id(a)?, id(b)? + 1)
    } else if let Some((a, b)) = part.split_once("..") {
        (id(a)?, id(b)?)
    } else {
        let one = id(part)?;
        (one, one + 1)
    };
    if to <= from {
        return Err(format!("`{part}`: the range is empty (A..B excludes B; write A..=B to include it)"));
    }
    Ok((from, to))
}

/// Robot `id`'s file for an output flag `flag` given `template`: every `{id}` replaced by the
/// id. A template without `{id}` is an error when the process runs several robots (they would
/// all write one file), and used as it is for one robot.
pub fn output_path(flag: &str, template: &Path, id: u32, several: bool) -> Result<PathBuf, String> {
    let text = template.to_string_lossy();
    if !text.contains(ID_PLACEHOLDER) {
        if several {
            return Err(format!(
                "{flag} {}: with several robots the path must contain `{ID_PLACEHOLDER}` (one file per robot)",
                template.display()
            ));
        }
        return Ok(template.to_path_buf());
    }
    Ok(PathBuf::from(text.replace(ID_PLACEHOLDER, &id.to_string())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(text: &str) -> Vec<u32> {
        parse(text).map(|l| l.0).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn ranges_and_lists() {
        assert_eq!(ids("0..4"), vec![0, 1, 2, 3]);
        assert_eq!(ids("2..=4"), vec![2, 3, 4]);
        assert_eq!(ids("0,3,7"), vec![0, 3, 7]);
        assert_eq!(ids(" 9 , 0..2 "), vec![9, 0, 1]);
        assert_eq!(ids("5"), vec![5]);
        assert_eq!(ids("4294967295..=4294967295"), vec![u32::MAX]);
        assert_eq!(ids("0..500").len(), 500);
    }

    #[test]
    fn bad_lists_are_named() {
        for (text, says) in [
            ("", "empty entry"),
            ("0,,3", "empty entry"),
            ("3..3", "range is empty"),
            ("5..2", "range is empty"),
            ("0..3,2", "robot 2 is listed twice"),
            ("a..3", "`a` is not a robot id"),
            ("0..x", "`x` is not a robot id"),
            ("-1", "not a robot id"),
            ("0..4000000000", "more than"),
        ] {
            let err = parse(text).expect_err(text);
            assert!(err.contains(says), "{text}: {err}");
        }
    }

    #[test]
    fn output_templates() {
        let t = Path::new("out/agent-{id}.json");
        assert_eq!(output_path("--stats-out", t, 7, true).unwrap(), PathBuf::from("out/agent-7.json"));
        assert_eq!(output_path("--stats-out", t, 7, false).unwrap(), PathBuf::from("out/agent-7.json"));
        let plain = Path::new("stats.json");
        assert_eq!(output_path("--stats-out", plain, 7, false).unwrap(), PathBuf::from("stats.json"));
        let err = output_path("--stats-out", plain, 7, true).unwrap_err();
        assert!(err.contains("--stats-out stats.json") && err.contains("{id}"), "{err}");
    }
}
