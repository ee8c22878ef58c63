//! Multi-robot solutions, their lacam3/pibt2 text format, and the lacam3 metrics.
//!
//! A [`Solution`] holds one path per robot, `paths[r][t]`, all padded to the same length by
//! staying at the last cell. The text format is the one lacam3 and pibt2 write, so plans can be
//! replayed in their visualisers and compared with them:
//!
//! ```text
//! agents=2
//! map_file=random-32-32-10.map
//! solver=pp
//! solved=1
//! soc=12
//! soc_lb=12
//! makespan=7
//! makespan_lb=7
//! sum_of_loss=12
//! comp_time=3
//! starts=(0,0),(5,1),
//! goals=(7,0),(0,1),
//! solution=
//! 0:(0,0),(5,1),
//! 1:(1,0),(4,1),
//! ```
//!
//! Metrics follow lacam3: a robot's cost is the time after which it stays at its goal for good
//! (the whole length if it never settles there); `sum_of_loss` counts the steps in which a robot
//! is not resting at its goal; the lower bounds are BFS distances.

use crate::distance::DistanceTable;
use crate::error::{InputError, Location, display, read_text};
use crate::grid::{Grid, Pos};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The lacam3 metrics of a plan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Metrics {
    /// Sum over robots of the time after which the robot stays at its goal for good.
    pub soc: u64,
    /// Number of timesteps minus one (the last time any robot may still move).
    pub makespan: u64,
    /// Sum over robots of the steps not spent resting at the goal.
    pub sum_of_loss: u64,
    /// Sum of BFS distances start -> goal.
    pub soc_lb: u64,
    /// Largest BFS distance start -> goal.
    pub makespan_lb: u64,
}

/// A plan for every robot of an instance, with the header fields of the text format.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    /// The map's file name (the format stores the name, not a path).
    pub map_file: String,
    pub solver: String,
    pub solved: bool,
    /// Planning time in milliseconds.
    pub comp_time_ms: f64,
    pub seed: Option<u64>,
    pub starts: Vec<Pos>,
    pub goals: Vec<Pos>,
    /// `paths[r][t]`: robot r's cell at time t; all the same length after [`Solution::pad`].
    pub paths: Vec<Vec<Pos>>,
}

impl Solution {
    /// A solved solution from paths (padded here).
    pub fn new(
        map_file: &str,
        solver: &str,
        starts: Vec<Pos>,
        goals: Vec<Pos>,
        paths: Vec<Vec<Pos>>,
    ) -> Self {
        let mut s = Solution {
            map_file: map_file.to_string(),
            solver: solver.to_string(),
            solved: true,
            comp_time_ms: 0.0,
            seed: None,
            starts,
            goals,
            paths,
        };
        s.pad();
        s
    }

    /// Pad every path to the longest one by staying at its last cell.
    pub fn pad(&mut self) {
        pad_paths(&mut self.paths);
    }

    /// Number of timesteps (the longest path's length).
    pub fn timesteps(&self) -> usize {
        self.paths.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// The lacam3 metrics, with lower bounds from BFS on `grid`.
    pub fn metrics(&self, grid: &Grid) -> Metrics {
        metrics(grid, &self.starts, &self.goals, &self.paths)
    }

    /// The solution in the lacam3/pibt2 text format (metrics computed on `grid`).
    pub fn to_text(&self, grid: &Grid) -> String {
        let m = self.metrics(grid);
        let mut out = String::new();
        out.push_str(&format!("agents={}\n", self.starts.len()));
        out.push_str(&format!("map_file={}\n", self.map_file));
        out.push_str(&format!("solver={}\n", self.solver));
        out.push_str(&format!("solved={}\n", u8::from(self.solved)));
        out.push_str(&format!("soc={}\nsoc_lb={}\n", m.soc, m.soc_lb));
        out.push_str(&format!("makespan={}\nmakespan_lb={}\n", m.makespan, m.makespan_lb));
        out.push_str(&format!("sum_of_loss={}\nsum_of_loss_lb={}\n", m.sum_of_loss, m.soc_lb));
        out.push_str(&format!("comp_time={}\n", self.comp_time_ms));
        if let Some(seed) = self.seed {
            out.push_str(&format!("seed={seed}\n"));
        }
        out.push_str(&format!("starts={}\n", cells(&self.starts)));
        out.push_str(&format!("goals={}\n", cells(&self.goals)));
        out.push_str("solution=\n");
        for t in 0..self.timesteps() {
            let row: Vec<Pos> = self.paths.iter().map(|p| at_time(p, t)).collect();
            out.push_str(&format!("{t}:{}\n", cells(&row)));
        }
        out
    }

    /// Write the text format to `path`.
    pub fn write(&self, path: &Path, grid: &Grid) -> Result<(), InputError> {
        std::fs::write(path, self.to_text(grid))
            .map_err(|source| InputError::Io { at: Location::file(display(path)), source })
    }

    /// Read a solution file.
    pub fn load(path: &Path) -> Result<Solution, InputError> {
        let text = read_text(path)?;
        Solution::parse(&text, &display(path))
    }

    /// Parse the text format; `file` names it in messages. Keys other than the ones this type
    /// holds (metrics, `sum_of_loss_lb`, lacam3 extras) are accepted and recomputed or ignored.
    pub fn parse(text: &str, file: &str) -> Result<Solution, InputError> {
        let mut parser = Parser { file, agents: None, solution: empty() };
        let mut in_solution = false;
        for (i, raw) in text.lines().enumerate() {
            let (line, content) = (i + 1, raw.trim());
            if content.is_empty() {
                continue;
            }
            if in_solution {
                parser.timestep(line, content)?;
            } else if content == "solution=" {
                in_solution = true;
            } else {
                parser.header(line, content)?;
            }
        }
        parser.finish()
    }
}

/// Pad paths to the longest one by repeating each last cell.
pub fn pad_paths(paths: &mut [Vec<Pos>]) {
    let len = paths.iter().map(Vec::len).max().unwrap_or(0);
    for path in paths.iter_mut() {
        if let Some(&last) = path.last() {
            path.resize(len, last);
        }
    }
}

/// Cell of a path at time `t`, staying at the last cell after its end. The path must not be
/// empty.
pub fn at_time(path: &[Pos], t: usize) -> Pos {
    path[t.min(path.len() - 1)]
}

/// The lacam3 metrics of `paths` (padded virtually) for these starts and goals.
pub fn metrics(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> Metrics {
    let timesteps = paths.iter().map(Vec::len).max().unwrap_or(0);
    let makespan = timesteps.saturating_sub(1) as u64;
    let mut m = Metrics { makespan, ..Metrics::default() };
    for (r, path) in paths.iter().enumerate() {
        let Some(&goal) = goals.get(r) else { continue };
        if path.is_empty() {
            continue;
        }
        m.soc += path_cost(path, goal, timesteps);
        m.sum_of_loss += path_loss(path, goal, timesteps);
    }
    for (start, goal) in starts.iter().zip(goals) {
        let d = lower_bound(grid, *start, *goal);
        m.soc_lb += d;
        m.makespan_lb = m.makespan_lb.max(d);
    }
    m
}

/// Time after which the robot stays at `goal` for good; the full makespan if it never does.
fn path_cost(path: &[Pos], goal: Pos, timesteps: usize) -> u64 {
    if at_time(path, timesteps - 1) != goal {
        return timesteps.saturating_sub(1) as u64;
    }
    let settled = path.iter().rposition(|&p| p != goal).map_or(0, |i| i + 1);
    settled as u64
}

/// Steps t-1 -> t in which the robot is not resting at `goal` (lacam3's sum of loss).
fn path_loss(path: &[Pos], goal: Pos, timesteps: usize) -> u64 {
    (1..timesteps).filter(|&t| at_time(path, t - 1) != goal || at_time(path, t) != goal).count() as u64
}

fn lower_bound(grid: &Grid, start: Pos, goal: Pos) -> u64 {
    if !grid.is_free(start) || !grid.is_free(goal) {
        return 0;
    }
    let table = DistanceTable::from_target(grid, grid.index(goal));
    table.distance(grid.index(start)).map_or(0, u64::from)
}

fn cells(cells: &[Pos]) -> String {
    cells.iter().map(|p| format!("({},{}),", p.x, p.y)).collect()
}

fn empty() -> Solution {
    Solution {
        map_file: String::new(),
        solver: String::new(),
        solved: false,
        comp_time_ms: 0.0,
        seed: None,
        starts: Vec::new(),
        goals: Vec::new(),
        paths: Vec::new(),
    }
}

fn located(file: &str, line: usize, message: String) -> InputError {
    InputError::Solution { at: Location::line(file, line), message }
}

struct Parser<'a> {
    file: &'a str,
    agents: Option<usize>,
    solution: Solution,
}

impl Parser<'_> {
    fn err(&self, line: usize, message: String) -> InputError {
        located(self.file, line, message)
    }

    fn header(&mut self, line: usize, content: &str) -> Result<(), InputError> {
        let Some((key, value)) = content.split_once('=') else {
            return Err(self.err(line, format!("expected `key=value` or `solution=`, found {content:?}")));
        };
        let file = self.file;
        let s = &mut self.solution;
        match key {
            "agents" => {
                let n = value
                    .parse()
                    .map_err(|_| located(file, line, format!("agents={value:?} is not a count")))?;
                self.agents = Some(n);
            }
            "map_file" => s.map_file = value.to_string(),
            "solver" => s.solver = value.to_string(),
            "solved" => s.solved = value != "0" && value != "false",
            "comp_time" => s.comp_time_ms = value.parse().unwrap_or(0.0),
            "seed" => s.seed = value.parse().ok(),
            "starts" => {
                s.starts = parse_cells(value).map_err(|m| located(file, line, format!("starts: {m}")))?
            }
            "goals" => {
                s.goals = parse_cells(value).map_err(|m| located(file, line, format!("goals: {m}")))?
            }
            _ => {}
        }
        Ok(())
    }

    fn timestep(&mut self, line: usize, content: &str) -> Result<(), InputError> {
        let Some((t, rest)) = content.split_once(':') else {
            return Err(self.err(line, format!("expected `t:(x,y),(x,y),...`, found {content:?}")));
        };
        let expected = self.solution.paths.first().map_or(0, Vec::len);
        match t.trim().parse::<usize>() {
            Ok(t) if t == expected => {}
            _ => return Err(self.err(line, format!("expected timestep {expected}, found {t:?}"))),
        }
        let row = parse_cells(rest).map_err(|m| self.err(line, m))?;
        let agents = self.agents.unwrap_or(row.len());
        if row.len() != agents {
            return Err(self.err(line, format!("timestep has {} cells, but agents={agents}", row.len())));
        }
        if self.solution.paths.is_empty() {
            self.solution.paths = vec![Vec::new(); agents];
        }
        for (path, cell) in self.solution.paths.iter_mut().zip(row) {
            path.push(cell);
        }
        Ok(())
    }

    fn finish(mut self) -> Result<Solution, InputError> {
        let agents = self.agents.ok_or_else(|| self.err(1, "missing `agents=N`".into()))?;
        for (what, n) in [("starts", self.solution.starts.len()), ("goals", self.solution.goals.len())] {
            if n != agents {
                return Err(InputError::Solution {
                    at: Location::file(self.file),
                    message: format!("{what} lists {n} cells, but agents={agents}"),
                });
            }
        }
        if self.solution.paths.is_empty() {
            self.solution.paths = vec![Vec::new(); agents];
        }
        Ok(self.solution)
    }
}

/// Parse `(x,y),(x,y),...` (trailing comma optional).
fn parse_cells(text: &str) -> Result<Vec<Pos>, String> {
    let mut out = Vec::new();
    let mut rest = text.trim();
    while !rest.is_empty() {
        let open = rest.strip_prefix('(').ok_or_else(|| format!("expected `(x,y)` at {rest:?}"))?;
        let (inner, after) = open.split_once(')').ok_or_else(|| format!("unclosed `(` in {rest:?}"))?;
        let (x, y) = inner.split_once(',').ok_or_else(|| format!("expected `x,y` inside ({inner})"))?;
        let coord =
            |s: &str| s.trim().parse::<u32>().map_err(|_| format!("bad coordinate {s:?} in ({inner})"));
        out.push(Pos::new(coord(x)?, coord(y)?));
        rest = after.trim_start().strip_prefix(',').unwrap_or(after).trim_start();
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_parse_with_and_without_trailing_comma() {
        assert_eq!(parse_cells("(1,2),(3,4),").unwrap(), vec![Pos::new(1, 2), Pos::new(3, 4)]);
        assert_eq!(parse_cells("(1,2),(3,4)").unwrap(), vec![Pos::new(1, 2), Pos::new(3, 4)]);
        assert!(parse_cells("(1,2),(3").is_err());
        assert!(parse_cells("(1,-2)").is_err());
    }

    #[test]
    fn cost_counts_until_settled_at_goal() {
        let g = Pos::new(2, 0);
        let path = vec![Pos::new(0, 0), Pos::new(1, 0), g, Pos::new(1, 0), g, g];
        assert_eq!(path_cost(&path, g, 6), 4);
        assert_eq!(path_loss(&path, g, 6), 4);
        let waits_at_goal = vec![g, g, Pos::new(1, 0), g];
        assert_eq!(path_cost(&waits_at_goal, g, 4), 3);
        assert_eq!(path_loss(&waits_at_goal, g, 4), 2);
    }
}
