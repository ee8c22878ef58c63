//! Which robots one agent process runs: the `--robots` list, the cells `--resume-at` restarts
//! them from, and the per-robot output paths (`--stats-out`, `--trajectory-out` templates with
//! `{id}`).

use qfleet_common::grid::Pos;
use std::collections::BTreeMap;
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

/// One `--resume-at` value: `X,Y` (the process's only robot) or `ID:X,Y`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resume {
    pub robot: Option<u32>,
    pub cell: Pos,
}

/// Parses `X,Y` or `ID:X,Y`.
pub fn parse_resume(text: &str) -> Result<Resume, String> {
    let (robot, cell) = match text.split_once(':') {
        Some((id, cell)) => {
            let id = id.trim().parse::<u32>().map_err(|_| format!("`{text}`: `{id}` is not a robot id"))?;
            (Some(id), cell)
        }
        None => (None, text),
    };
    let (x, y) = cell.split_once(',').ok_or_else(|| format!("`{text}` is not a cell `x,y` or `id:x,y`"))?;
    let x = x.trim().parse::<u32>().map_err(|e| format!("`{text}`: bad x: {e}"))?;
    let y = y.trim().parse::<u32>().map_err(|e| format!("`{text}`: bad y: {e}"))?;
    Ok(Resume { robot, cell: Pos::new(x, y) })
}

/// The resume cell of each robot of `ids` that has one. A bare `X,Y` needs exactly one robot;
/// `ID:X,Y` must name one of `ids`, once.
pub fn resume_cells(resume: &[Resume], ids: &[u32]) -> Result<BTreeMap<u32, Pos>, String> {
    let mut cells = BTreeMap::new();
    for r in resume {
        let id = match (r.robot, ids) {
            (Some(id), _) if ids.contains(&id) => id,
            (Some(id), _) => {
                return Err(format!("--resume-at {id}:{}: robot {id} is not run by this process", r.cell));
            }
            (None, [only]) => *only,
            (None, _) => {
                return Err(format!("--resume-at {}: with several robots write ID:X,Y", r.cell));
            }
        };
        if cells.insert(id, r.cell).is_some() {
            return Err(format!("--resume-at: robot {id} is given twice"));
        }
    }
    Ok(cells)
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
    fn resume_cells_name_their_robot() {
        let r = |t: &str| parse_resume(t).unwrap();
        assert_eq!(r("3,4"), Resume { robot: None, cell: Pos::new(3, 4) });
        assert_eq!(r("7:3,4"), Resume { robot: Some(7), cell: Pos::new(3, 4) });
        assert!(
            parse_resume("x:3,4").is_err() && parse_resume("3").is_err() && parse_resume("1:3,y").is_err()
        );
        let cells = resume_cells(&[r("3,4")], &[9]).unwrap();
        assert_eq!(cells.get(&9), Some(&Pos::new(3, 4)));
        let cells = resume_cells(&[r("1:3,4"), r("2:5,6")], &[1, 2, 3]).unwrap();
        assert_eq!((cells.len(), cells.get(&2)), (2, Some(&Pos::new(5, 6))));
        assert!(resume_cells(&[r("3,4")], &[1, 2]).unwrap_err().contains("ID:X,Y"));
        assert!(resume_cells(&[r("5:3,4")], &[1, 2]).unwrap_err().contains("robot 5 is not run"));
        assert!(resume_cells(&[r("1:3,4"), r("1:3,5")], &[1, 2]).unwrap_err().contains("twice"));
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
