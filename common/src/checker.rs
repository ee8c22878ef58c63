//! The solution checker: reports every violation of a multi-robot plan.
//!
//! [`check`] validates a whole plan against its instance (start cells, goals reached and held,
//! map bounds, obstacles, single steps, vertex and swap conflicts) and computes the lacam3
//! metrics. [`check_window`] validates a planning window (no start/goal conditions), optionally
//! against static obstacles such as stopped robots. Paths of different lengths are read as if
//! padded by staying at their last cell. Following a robot into the cell it leaves in the same
//! step is allowed.
//!
//! Conflicts are found with a per-cell occupancy array stamped by time, so a check is
//! O(robots x timesteps) with no hashing and no pairwise comparisons: it runs on every window.

use crate::grid::{Grid, Pos};
use crate::solution::{Metrics, at_time, metrics};
use serde::{Deserialize, Serialize};

/// What is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViolationKind {
    /// The number of paths differs from the number of robots, or a path is empty.
    AgentCount,
    /// The path does not begin at the robot's start.
    WrongStart,
    /// The robot does not end (and so stay) at its goal.
    GoalNotReached,
    /// A cell outside the map.
    OutOfMap,
    /// A blocked cell (or a static obstacle of a window check).
    Obstacle,
    /// A move longer than one cell.
    Jump,
    /// Two or more robots on one cell at one time.
    Vertex,
    /// Two robots exchange cells in one step.
    Swap,
}

/// One violation. `robots` are indices into the path list; `time` is the timestep (for a jump
/// or swap, the time the step arrives); `cells` the cells involved.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Violation {
    pub kind: ViolationKind,
    pub robots: Vec<usize>,
    pub time: Option<usize>,
    pub cells: Vec<Pos>,
    pub message: String,
}

/// How many violations of each kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ViolationCounts {
    pub agent_count: usize,
    pub wrong_start: usize,
    pub goal_not_reached: usize,
    pub out_of_map: usize,
    pub obstacle: usize,
    pub jump: usize,
    pub vertex: usize,
    pub swap: usize,
}

impl ViolationCounts {
    /// Vertex plus swap conflicts: what the CLI reports as `conflicts`.
    pub fn conflicts(&self) -> usize {
        self.vertex + self.swap
    }

    fn add(&mut self, kind: ViolationKind) {
        let slot = match kind {
            ViolationKind::AgentCount => &mut self.agent_count,
            ViolationKind::WrongStart => &mut self.wrong_start,
            ViolationKind::GoalNotReached => &mut self.goal_not_reached,
            ViolationKind::OutOfMap => &mut self.out_of_map,
            ViolationKind::Obstacle => &mut self.obstacle,
            ViolationKind::Jump => &mut self.jump,
            ViolationKind::Vertex => &mut self.vertex,
            ViolationKind::Swap => &mut self.swap,
        };
        *slot += 1;
    }
}

/// The checker's verdict.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CheckReport {
    /// True when there is no violation at all.
    pub feasible: bool,
    pub agents: usize,
    pub timesteps: usize,
    pub counts: ViolationCounts,
    pub violations: Vec<Violation>,
    /// lacam3 metrics (present for [`check`], absent for window checks).
    pub metrics: Option<Metrics>,
}

impl CheckReport {
    /// Vertex plus swap conflicts.
    pub fn conflicts(&self) -> usize {
        self.counts.conflicts()
    }

    /// The first few violation messages, one per line (for logs and errors).
    pub fn summary(&self, limit: usize) -> String {
        let mut lines: Vec<String> = self.violations.iter().take(limit).map(|v| v.message.clone()).collect();
        if self.violations.len() > limit {
            lines.push(format!("... and {} more", self.violations.len() - limit));
        }
        lines.join("\n")
    }
}

/// Check a whole plan: `paths[r]` for the robot with `starts[r]`, `goals[r]`.
pub fn check(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> CheckReport {
    let mut report = check_feasibility(grid, starts, goals, paths);
    report.metrics = Some(metrics(grid, starts, goals, paths));
    report
}

/// [`check`] without the metrics, for a planner that only needs to know its plan may leave:
/// the metrics' lower bounds are a breadth-first search of the map per robot (450 of a
/// 10 000-cell map in the warehouse), which a window's deadline has no time for.
pub fn check_feasibility(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> CheckReport {
    let mut found = Found::default();
    if paths.len() != starts.len() || goals.len() != starts.len() {
        let message = format!("{} paths for {} starts and {} goals", paths.len(), starts.len(), goals.len());
        found.push(ViolationKind::AgentCount, vec![], None, vec![], message);
    }
    for (r, path) in paths.iter().enumerate() {
        endpoint_violations(r, path, starts.get(r), goals.get(r), &mut found);
    }
    motion_and_conflicts(grid, paths, &[], &mut found);
    found.into_report(paths)
}

/// Moves of `paths` into a cell another robot stood on at the tick before, as `(tick, robot,
/// robot it follows)`, paths staying on their last cells: what the fleet's rules forbid
/// beyond the standard ones (a fleet's robot may be late, so none follows another closely).
/// A plan with none is carried out by the fleet tick for tick.
pub fn following(paths: &[Vec<Pos>]) -> Vec<(usize, usize, usize)> {
    let len = paths.iter().map(Vec::len).max().unwrap_or(0);
    let at = |p: &Vec<Pos>, t: usize| p.get(t.min(p.len().saturating_sub(1))).copied();
    let mut found = Vec::new();
    let mut before: std::collections::HashMap<Pos, usize> = std::collections::HashMap::new();
    for t in 1..len {
        before.clear();
        for (r, p) in paths.iter().enumerate() {
            if let Some(c) = at(p, t - 1) {
                before.insert(c, r);
            }
        }
        for (r, p) in paths.iter().enumerate() {
            let (Some(from), Some(to)) = (at(p, t - 1), at(p, t)) else { continue };
            if from != to
                && let Some(&s) = before.get(&to)
                && s != r
            {
                found.push((t, r, s));
            }
        }
    }
    found
}

/// Check a planning window: motion, map and conflicts only.
pub fn check_window(grid: &Grid, paths: &[Vec<Pos>]) -> CheckReport {
    check_window_with_static(grid, paths, &[])
}

/// Check a planning window that must also keep off `static_obstacles` (e.g. stopped robots).
pub fn check_window_with_static(grid: &Grid, paths: &[Vec<Pos>], static_obstacles: &[Pos]) -> CheckReport {
    let mut found = Found::default();
    for (r, path) in paths.iter().enumerate() {
        if path.is_empty() {
            found.push(ViolationKind::AgentCount, vec![r], None, vec![], format!("robot {r}: empty path"));
        }
    }
    motion_and_conflicts(grid, paths, static_obstacles, &mut found);
    found.into_report(paths)
}

/// Violations collected so far.
#[derive(Default)]
struct Found {
    violations: Vec<Violation>,
    counts: ViolationCounts,
}

impl Found {
    fn push(
        &mut self,
        kind: ViolationKind,
        robots: Vec<usize>,
        time: Option<usize>,
        cells: Vec<Pos>,
        message: String,
    ) {
        self.counts.add(kind);
        self.violations.push(Violation { kind, robots, time, cells, message });
    }

    fn into_report(self, paths: &[Vec<Pos>]) -> CheckReport {
        CheckReport {
            feasible: self.violations.is_empty(),
            agents: paths.len(),
            timesteps: paths.iter().map(Vec::len).max().unwrap_or(0),
            counts: self.counts,
            violations: self.violations,
            metrics: None,
        }
    }
}

fn endpoint_violations(r: usize, path: &[Pos], start: Option<&Pos>, goal: Option<&Pos>, found: &mut Found) {
    let (Some(&first), Some(&last)) = (path.first(), path.last()) else {
        found.push(ViolationKind::AgentCount, vec![r], None, vec![], format!("robot {r}: empty path"));
        return;
    };
    if let Some(&start) = start
        && first != start
    {
        let message = format!("robot {r}: path begins at {first}, but its start is {start}");
        found.push(ViolationKind::WrongStart, vec![r], Some(0), vec![first, start], message);
    }
    if let Some(&goal) = goal
        && last != goal
    {
        let t = path.len() - 1;
        let message = format!("robot {r}: path ends at {last} at time {t}, but its goal is {goal}");
        found.push(ViolationKind::GoalNotReached, vec![r], Some(t), vec![last, goal], message);
    }
}

/// Marker in the occupancy lists: no robot.
const NOBODY: u32 = u32::MAX;

/// Which robots stand on each cell at one timestep: per cell the first robot, per robot the
/// next one on the same cell (a linked list, so crowded cells lose nobody).
struct Occupancy {
    head: Vec<u32>,
    next: Vec<u32>,
}

impl Occupancy {
    fn new(cells: usize, robots: usize) -> Self {
        Occupancy { head: vec![NOBODY; cells], next: vec![NOBODY; robots] }
    }

    /// Put robot `r` on cell `c`; true when the cell already held exactly one robot.
    fn insert(&mut self, c: usize, r: usize) -> bool {
        let first = self.head[c];
        let was_single = first != NOBODY && self.next[first as usize] == NOBODY;
        self.next[r] = first;
        self.head[c] = r as u32;
        was_single
    }

    fn robots_on(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        let first = Some(self.head[c]).filter(|&r| r != NOBODY);
        std::iter::successors(first, |&r| Some(self.next[r as usize]).filter(|&n| n != NOBODY))
            .map(|r| r as usize)
    }

    fn clear(&mut self, c: usize) {
        self.head[c] = NOBODY;
    }
}

/// Map, obstacle and jump violations per robot, and vertex and swap conflicts between robots.
fn motion_and_conflicts(grid: &Grid, paths: &[Vec<Pos>], static_obstacles: &[Pos], found: &mut Found) {
    let mut blocked_static = vec![false; grid.cell_count()];
    for &p in static_obstacles.iter().filter(|p| grid.in_bounds(**p)) {
        blocked_static[grid.index(p)] = true;
    }
    let live: Vec<usize> = (0..paths.len()).filter(|&r| !paths[r].is_empty()).collect();
    let timesteps = paths.iter().map(Vec::len).max().unwrap_or(0);
    let mut prev = Occupancy::new(grid.cell_count(), paths.len());
    let mut cur = Occupancy::new(grid.cell_count(), paths.len());
    for t in 0..timesteps {
        for &r in &live {
            cell_violations(grid, &blocked_static, paths, r, t, found);
        }
        occupy(grid, paths, &live, t, &mut cur, found);
        if t > 0 {
            swaps(grid, paths, &live, t, &prev, found);
            for &r in &live {
                let p = at_time(&paths[r], t - 1);
                if grid.in_bounds(p) {
                    prev.clear(grid.index(p));
                }
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
}

/// Out-of-map, obstacle and jump checks for robot `r` at time `t` (only where its own path
/// has a cell at `t`: padding repeats a cell that was already checked).
fn cell_violations(
    grid: &Grid,
    blocked_static: &[bool],
    paths: &[Vec<Pos>],
    r: usize,
    t: usize,
    found: &mut Found,
) {
    let path = &paths[r];
    if t >= path.len() {
        return;
    }
    let p = path[t];
    if !grid.in_bounds(p) {
        let message =
            format!("robot {r}: {p} at time {t} is outside the {}x{} map", grid.width(), grid.height());
        found.push(ViolationKind::OutOfMap, vec![r], Some(t), vec![p], message);
    } else if !grid.is_free(p) {
        let message = format!("robot {r}: {p} at time {t} is an obstacle");
        found.push(ViolationKind::Obstacle, vec![r], Some(t), vec![p], message);
    } else if blocked_static[grid.index(p)] {
        let message = format!("robot {r}: {p} at time {t} is held by a static obstacle (a stopped robot)");
        found.push(ViolationKind::Obstacle, vec![r], Some(t), vec![p], message);
    }
    if t > 0 && !path[t - 1].is_step_to(p) {
        let from = path[t - 1];
        let message = format!("robot {r}: jumps from {from} to {p} between times {} and {t}", t - 1);
        found.push(ViolationKind::Jump, vec![r], Some(t), vec![from, p], message);
    }
}

/// Mark every robot's cell at time `t`; report each cell taken by two or more robots once.
fn occupy(grid: &Grid, paths: &[Vec<Pos>], live: &[usize], t: usize, cur: &mut Occupancy, found: &mut Found) {
    let mut crowded: Vec<Pos> = Vec::new();
    for &r in live {
        let p = at_time(&paths[r], t);
        if grid.in_bounds(p) && cur.insert(grid.index(p), r) {
            crowded.push(p);
        }
    }
    for p in crowded {
        let mut robots: Vec<usize> = cur.robots_on(grid.index(p)).collect();
        robots.sort_unstable();
        let names: Vec<String> = robots.iter().map(usize::to_string).collect();
        let message = format!("robots {} are all on {p} at time {t}", names.join(", "));
        found.push(ViolationKind::Vertex, robots, Some(t), vec![p], message);
    }
}

/// Report robots that exchange cells between `t-1` and `t`. `prev` holds time `t-1`.
fn swaps(grid: &Grid, paths: &[Vec<Pos>], live: &[usize], t: usize, prev: &Occupancy, found: &mut Found) {
    for &r in live {
        let (from, to) = (at_time(&paths[r], t - 1), at_time(&paths[r], t));
        if from == to || !grid.in_bounds(to) {
            continue;
        }
        // Each pair once: the lower index reports it.
        for o in prev.robots_on(grid.index(to)).filter(|&o| o > r) {
            if at_time(&paths[o], t) == from {
                let message =
                    format!("robots {r} and {o} swap {from} and {to} between times {} and {t}", t - 1);
                found.push(ViolationKind::Swap, vec![r, o], Some(t), vec![from, to], message);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: u32, y: u32) -> Pos {
        Pos::new(x, y)
    }

    #[test]
    fn following_is_allowed_and_swaps_are_not() {
        let g = Grid::open(4, 1);
        let follow = vec![vec![p(1, 0), p(2, 0), p(3, 0)], vec![p(0, 0), p(1, 0), p(2, 0)]];
        assert!(check_window(&g, &follow).feasible);
        let swap = vec![vec![p(1, 0), p(2, 0)], vec![p(2, 0), p(1, 0)]];
        let report = check_window(&g, &swap);
        assert_eq!(report.counts.swap, 1, "{report:?}");
        assert_eq!(report.counts.vertex, 0);
    }

    #[test]
    fn padding_keeps_a_finished_robot_in_the_way() {
        let g = Grid::open(3, 1);
        let paths = vec![vec![p(1, 0)], vec![p(0, 0), p(0, 0), p(1, 0)]];
        let report = check_window(&g, &paths);
        assert_eq!(report.counts.vertex, 1);
        assert_eq!(report.violations[0].time, Some(2));
    }

    #[test]
    fn the_feasibility_check_finds_what_the_full_check_finds_without_the_metrics() {
        let g = Grid::open(4, 1);
        let (starts, goals) = (vec![p(0, 0), p(3, 0)], vec![p(1, 0), p(2, 0)]);
        let good = vec![vec![p(0, 0), p(1, 0)], vec![p(3, 0), p(2, 0)]];
        let swap = vec![vec![p(0, 0), p(1, 0), p(2, 0), p(1, 0)], vec![p(3, 0), p(2, 0), p(1, 0), p(2, 0)]];
        let late_goal = vec![vec![p(0, 0), p(0, 0)], vec![p(3, 0), p(2, 0)]];
        for paths in [good, swap, late_goal] {
            let (full, light) =
                (check(&g, &starts, &goals, &paths), check_feasibility(&g, &starts, &goals, &paths));
            assert_eq!((full.feasible, &full.counts), (light.feasible, &light.counts));
            assert!(full.metrics.is_some() && light.metrics.is_none());
        }
        assert!(
            !check_feasibility(&g, &starts, &goals, &[vec![p(0, 0), p(0, 0)], vec![p(3, 0), p(2, 0)]])
                .feasible
        );
    }
}
