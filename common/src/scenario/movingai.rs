//! MovingAI `.scen` files: `version 1`, then tab-separated rows
//! `bucket map width height start_x start_y goal_x goal_y optimal_length`.
//!
//! A scenario takes the first N *usable* rows: rows whose start or goal is blocked, or repeats
//! the start or goal of a row already taken, are skipped with a warning (the benchmark files
//! have none, but hand-made ones might). A malformed row, or one naming a map of another size,
//! is an error with its line.

use super::{MapSource, PlannerSection, RobotSpec, Scenario, run, validate};
use crate::error::{InputError, Location, display, read_text};
use crate::grid::{Grid, Pos};
use crate::mapfile;
use std::collections::HashSet;
use std::path::Path;

/// One parsed `.scen` row with its 1-based line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScenRow {
    pub line: usize,
    pub width: u32,
    pub height: u32,
    pub start: Pos,
    pub goal: Pos,
}

/// Parse every row of a `.scen` text; `file` names it in messages.
pub fn parse_scen(text: &str, file: &str) -> Result<Vec<ScenRow>, InputError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    match lines.next() {
        Some((_, first)) if first.split_whitespace().next() == Some("version") => {}
        Some((line, first)) => {
            let message = format!("expected `version 1` on the first line, found {first:?}");
            return Err(InputError::Scen { at: Location::line(file, line), message });
        }
        None => {
            return Err(InputError::Scen { at: Location::file(file), message: "the file is empty".into() });
        }
    }
    lines
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(line, l)| parse_row(l, Location::line(file, line)))
        .collect()
}

fn parse_row(text: &str, at: Location) -> Result<ScenRow, InputError> {
    let fields: Vec<&str> = text.split('\t').collect();
    let fields: Vec<&str> = if fields.len() == 9 { fields } else { text.split_whitespace().collect() };
    if fields.len() != 9 {
        let message = format!(
            "expected 9 tab-separated fields (bucket map width height start_x start_y goal_x goal_y length), found {}",
            fields.len()
        );
        return Err(InputError::Scen { at, message });
    }
    let number = |i: usize, name: &str| {
        fields[i].trim().parse::<u32>().map_err(|_| InputError::Scen {
            at: at.clone(),
            message: format!(
                "field {} ({name}) must be a non-negative integer, found {:?}",
                i + 1,
                fields[i]
            ),
        })
    };
    let row = ScenRow {
        line: at.line.unwrap_or(0),
        width: number(2, "width")?,
        height: number(3, "height")?,
        start: Pos::new(number(4, "start_x")?, number(5, "start_y")?),
        goal: Pos::new(number(6, "goal_x")?, number(7, "goal_y")?),
    };
    Ok(row)
}

/// The first `n` usable rows of a `.scen` file as robots with ids 0 to n-1, validated.
pub fn robots_from_scen(grid: &Grid, scen_path: &Path, n: usize) -> Result<Vec<RobotSpec>, InputError> {
    let file = display(scen_path);
    let rows = parse_scen(&read_text(scen_path)?, &file)?;
    robots_from_rows(grid, &rows, n, &file)
}

/// The first `n` usable of these `.scen` rows (read from `file`) as robots with ids 0 to n-1,
/// validated.
pub fn robots_from_rows(
    grid: &Grid,
    rows: &[ScenRow],
    n: usize,
    file: &str,
) -> Result<Vec<RobotSpec>, InputError> {
    if n == 0 {
        return Err(InputError::NoRobots { at: Location::file(file) });
    }
    // `n` comes from the scenario file: size by the rows there are, never by the request.
    let mut taken: Vec<&ScenRow> = Vec::with_capacity(n.min(rows.len()));
    let (mut starts, mut goals) = (HashSet::new(), HashSet::new());
    for row in rows {
        if taken.len() == n {
            break;
        }
        if (row.width, row.height) != (grid.width(), grid.height()) {
            return Err(InputError::ScenMapSize {
                at: Location::line(file, row.line),
                found_width: row.width,
                found_height: row.height,
                map_width: grid.width(),
                map_height: grid.height(),
            });
        }
        let usable = grid.is_free(row.start) && grid.is_free(row.goal);
        if !usable || starts.contains(&row.start) || goals.contains(&row.goal) {
            tracing::warn!("{file}:{}: skipping a row with a blocked or repeated start or goal", row.line);
            continue;
        }
        starts.insert(row.start);
        goals.insert(row.goal);
        taken.push(row);
    }
    if taken.len() < n {
        return Err(InputError::TooFewAgents {
            at: Location::file(file),
            requested: n,
            available: taken.len(),
        });
    }
    let robots: Vec<RobotSpec> = taken
        .iter()
        .enumerate()
        .map(|(i, row)| RobotSpec { id: i as u32, start: row.start, goal: row.goal, start_time: 0 })
        .collect();
    let locate = |i: usize, field: &str| Location::line(file, taken[i].line).with_field(field.to_string());
    validate::robots(grid, &robots, &Location::file(file), &locate)?;
    Ok(robots)
}

/// A scenario from a `.map` and the first `n` usable rows of a `.scen`.
pub fn scenario(map_path: &Path, scen_path: &Path, n: usize) -> Result<Scenario, InputError> {
    let grid = mapfile::load_map(map_path)?;
    let robots = robots_from_scen(&grid, scen_path, n)?;
    let stem = |p: &Path| p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    Ok(Scenario {
        name: format!("{}-{n}", stem(scen_path)),
        grid,
        map: MapSource::File(map_path.to_path_buf()),
        robots,
        planner: PlannerSection::default(),
        run: run::RunSection::default(),
        faults: Vec::new(),
        tasks: None,
        source: scen_path.to_path_buf(),
    })
}
