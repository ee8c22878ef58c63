//! Conflict-based search (CBS): plans optimal in sum of costs, for small instances.
//!
//! The high level searches a binary tree of constraint sets, best first on sum of costs (ties:
//! fewer conflicting pairs, then the older node). Each node holds one path per robot, optimal
//! under that robot's constraints; its first conflict (earliest tick) is split into two
//! children, each forbidding one of the two robots the conflicting vertex `(cell, t)` or move
//! `(from -> to, t)`. The low level is [`crate::classical::astar`]'s goal search, with the
//! constraints as hard reservations (a vertex constraint on the goal after arrival forces a
//! later final arrival) and the other robots' paths as soft ones, so among optimal paths it picks
//! the one with the fewest conflicts. Costs are lacam3's: the tick after which a robot stays at
//! its goal for good. A child that costs the same as its parent but has fewer conflicts is
//! taken as the parent's new paths instead of splitting (the bypass of Boyarski et al.): its
//! path obeys the parent's constraints too, so optimality is kept. Node and time limits make it
//! give up cleanly, saying why.

use crate::classical::astar::{SearchLimits, SoftCost, goal_search_input, search};
use crate::classical::reservation::ReservationTable;
use crate::classical::{Time, pad_paths};
use crate::distance::DistanceCache;
use crate::grid::{CellId, Grid, Pos};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// When CBS gives up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CbsLimits {
    /// High-level nodes to expand at most.
    pub max_nodes: usize,
    /// Wall-clock budget (`None`: unbounded). Runs that hit it are not deterministic in where
    /// they stop, only in that they report it.
    pub time_limit: Option<Duration>,
    /// Bounds on each low-level search.
    pub search: SearchLimits,
}

impl Default for CbsLimits {
    fn default() -> Self {
        CbsLimits {
            max_nodes: 100_000,
            time_limit: Some(Duration::from_secs(60)),
            search: SearchLimits::default(),
        }
    }
}

/// Which limit stopped the search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GiveUpReason {
    NodeLimit,
    TimeLimit,
}

impl std::fmt::Display for GiveUpReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            GiveUpReason::NodeLimit => "node limit reached",
            GiveUpReason::TimeLimit => "time limit reached",
        })
    }
}

/// An optimal plan found by CBS.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CbsSolution {
    /// `paths[r][t]`, padded to one length by staying on the goal.
    pub paths: Vec<Vec<Pos>>,
    /// Sum of costs (optimal).
    pub soc: u64,
    pub makespan: u64,
    /// Sum of costs of the root node (each robot alone, constraints-free).
    pub root_soc: u64,
    /// High-level nodes expanded and generated.
    pub nodes_expanded: usize,
    pub nodes_generated: usize,
}

/// What CBS found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CbsResult {
    Solved(CbsSolution),
    /// A limit was hit before an optimal plan was proven; `nodes` were expanded.
    GaveUp {
        reason: GiveUpReason,
        nodes: usize,
    },
    /// No plan exists: `robot` cannot reach its goal even alone (or `None` when the constraint
    /// tree ran out).
    Infeasible {
        robot: Option<usize>,
        nodes: usize,
    },
}

impl CbsResult {
    /// The solution, when there is one.
    pub fn solution(&self) -> Option<&CbsSolution> {
        match self {
            CbsResult::Solved(s) => Some(s),
            _ => None,
        }
    }
}

/// One CBS constraint on one robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Constraint {
    /// Not on `cell` at tick `t`.
    Vertex { robot: usize, cell: CellId, t: Time },
    /// Not moving `from -> to` between `t` and `t + 1`.
    Move { robot: usize, from: CellId, to: CellId, t: Time },
}

impl Constraint {
    fn robot(&self) -> usize {
        match *self {
            Constraint::Vertex { robot, .. } | Constraint::Move { robot, .. } => robot,
        }
    }
}

/// A conflict between robots `a` and `b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Conflict {
    Vertex {
        a: usize,
        b: usize,
        cell: CellId,
        t: Time,
    },
    /// `a` moves `from -> to` while `b` moves `to -> from`, between `t` and `t + 1`.
    Swap {
        a: usize,
        b: usize,
        from: CellId,
        to: CellId,
        t: Time,
    },
}

impl Conflict {
    /// The two constraints that each resolve this conflict.
    fn split(self) -> [Constraint; 2] {
        match self {
            Conflict::Vertex { a, b, cell, t } => {
                [Constraint::Vertex { robot: a, cell, t }, Constraint::Vertex { robot: b, cell, t }]
            }
            Conflict::Swap { a, b, from, to, t } => [
                Constraint::Move { robot: a, from, to, t },
                Constraint::Move { robot: b, from: to, to: from, t },
            ],
        }
    }
}

type Path = Arc<Vec<CellId>>;

/// A node of the constraint tree.
struct Node {
    parent: Option<usize>,
    constraint: Option<Constraint>,
    paths: Vec<Path>,
    soc: u64,
    conflicts: usize,
    first_conflict: Option<Conflict>,
}

/// Find a plan optimal in sum of costs for robots `starts[r] -> goals[r]`, or report why not.
pub fn cbs(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    limits: &CbsLimits,
) -> CbsResult {
    cbs_with_start_times(grid, distances, starts, goals, &[], limits)
}

/// [`cbs`] for robots that start moving late: robot `r` stands on its start until tick
/// `start_times[r]` (missing entries are 0). Paths begin at tick 0 with those waits, and costs
/// count from tick 0, as the checker reads padded plans.
pub fn cbs_with_start_times(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    start_times: &[Time],
    limits: &CbsLimits,
) -> CbsResult {
    let n = starts.len().min(goals.len());
    let start_times: Vec<Time> = (0..n).map(|r| start_times.get(r).copied().unwrap_or(0)).collect();
    let mut search = Cbs::new(grid, distances, &starts[..n], &goals[..n], limits);
    search.start_times = start_times;
    search.run()
}

struct Cbs<'a> {
    grid: &'a Grid,
    distances: &'a DistanceCache,
    starts: &'a [Pos],
    goals: &'a [Pos],
    /// Tick each robot starts moving at (it stands on its start before).
    start_times: Vec<Time>,
    limits: &'a CbsLimits,
    nodes: Vec<Node>,
    open: BinaryHeap<Reverse<(u64, usize, usize)>>,
    scanner: ConflictScanner,
}

impl<'a> Cbs<'a> {
    fn new(
        grid: &'a Grid,
        distances: &'a DistanceCache,
        starts: &'a [Pos],
        goals: &'a [Pos],
        limits: &'a CbsLimits,
    ) -> Self {
        Cbs {
            grid,
            distances,
            starts,
            goals,
            start_times: vec![0; starts.len()],
            limits,
            nodes: Vec::new(),
            open: BinaryHeap::new(),
            scanner: ConflictScanner::new(grid.cell_count()),
        }
    }

    fn run(&mut self) -> CbsResult {
        let started = Instant::now();
        let root = match self.root() {
            Ok(root) => root,
            Err(robot) => return CbsResult::Infeasible { robot: Some(robot), nodes: 0 },
        };
        let root_soc = root.soc;
        self.insert(root);
        let mut expanded = 0;
        while let Some(Reverse((_, _, id))) = self.open.pop() {
            let Some(conflict) = self.nodes[id].first_conflict else {
                return CbsResult::Solved(self.solution(id, root_soc, expanded));
            };
            if expanded >= self.limits.max_nodes {
                return CbsResult::GaveUp { reason: GiveUpReason::NodeLimit, nodes: expanded };
            }
            if self.limits.time_limit.is_some_and(|limit| started.elapsed() >= limit) {
                return CbsResult::GaveUp { reason: GiveUpReason::TimeLimit, nodes: expanded };
            }
            expanded += 1;
            let mut children: Vec<Node> =
                conflict.split().into_iter().filter_map(|c| self.child(id, c)).collect();
            if let Some(bypass) = children.iter().position(|c| self.is_bypass(id, c)) {
                self.adopt(id, children.swap_remove(bypass));
                continue;
            }
            for child in children {
                self.insert(child);
            }
        }
        CbsResult::Infeasible { robot: None, nodes: expanded }
    }

    fn root(&mut self) -> Result<Node, usize> {
        let mut paths: Vec<Path> = Vec::with_capacity(self.starts.len());
        for r in 0..self.starts.len() {
            let path = self.low_level(r, &[], &paths).ok_or(r)?;
            paths.push(Arc::new(path));
        }
        Ok(self.node(None, None, paths))
    }

    fn child(&mut self, parent: usize, constraint: Constraint) -> Option<Node> {
        let robot = constraint.robot();
        let mut constraints = vec![constraint];
        constraints.extend(self.constraints_of(parent, robot));
        let mut paths = self.nodes[parent].paths.clone();
        let path = self.low_level(robot, &constraints, &paths)?;
        paths[robot] = Arc::new(path);
        Some(self.node(Some(parent), Some(constraint), paths))
    }

    fn node(&mut self, parent: Option<usize>, constraint: Option<Constraint>, paths: Vec<Path>) -> Node {
        let soc = paths.iter().zip(self.goals).map(|(p, &g)| cost(p, self.grid.index(g))).sum();
        let (first_conflict, conflicts) = self.scanner.scan(&paths);
        Node { parent, constraint, paths, soc, conflicts, first_conflict }
    }

    /// A child as cheap as its parent but with fewer conflicts: its new path also obeys the
    /// parent's constraints at the same cost, so the parent can take it instead of splitting.
    fn is_bypass(&self, parent: usize, child: &Node) -> bool {
        let p = &self.nodes[parent];
        child.soc == p.soc && child.conflicts < p.conflicts
    }

    /// Bypass: the parent keeps its constraints, takes the child's paths and is queued again.
    fn adopt(&mut self, parent: usize, child: Node) {
        let node = &mut self.nodes[parent];
        node.paths = child.paths;
        node.conflicts = child.conflicts;
        node.first_conflict = child.first_conflict;
        self.open.push(Reverse((node.soc, node.conflicts, parent)));
    }

    fn insert(&mut self, node: Node) {
        let id = self.nodes.len();
        self.open.push(Reverse((node.soc, node.conflicts, id)));
        self.nodes.push(node);
    }

    /// Every constraint on `robot` from `id` up to the root.
    fn constraints_of(&self, mut id: usize, robot: usize) -> Vec<Constraint> {
        let mut found = Vec::new();
        loop {
            let node = &self.nodes[id];
            if let Some(c) = node.constraint.filter(|c| c.robot() == robot) {
                found.push(c);
            }
            match node.parent {
                Some(p) => id = p,
                None => return found,
            }
        }
    }

    /// The best path for `robot` under `constraints`, fewest conflicts with `others` among them.
    /// A robot that has not started yet cannot obey a constraint before its start tick: such a
    /// child is dropped (`None`), and the conflict is resolved by the other branch.
    fn low_level(&self, robot: usize, constraints: &[Constraint], others: &[Path]) -> Option<Vec<CellId>> {
        let grid = self.grid;
        let t0 = self.start_times[robot];
        let mut hard = ReservationTable::new(grid);
        for c in constraints {
            match *c {
                Constraint::Vertex { t, .. } if t < t0 => return None,
                Constraint::Vertex { cell, t, .. } => hard.reserve_vertex_id(t, cell),
                Constraint::Move { from, to, t, .. } => hard.forbid_move_id(t, from, to),
            }
        }
        let soft = PathOccupancy::new(grid.cell_count(), others, robot);
        let dist = self.distances.to_goal(grid, self.goals[robot]);
        let (start, goal) = (self.starts[robot], self.goals[robot]);
        let input = goal_search_input(grid, &dist, start, goal, t0, &hard, Some(&soft), &self.limits.search)?;
        let moving = search(&input).path?;
        let mut path = vec![grid.index(start); t0 as usize];
        path.extend(moving);
        Some(path)
    }

    fn solution(&self, id: usize, root_soc: u64, expanded: usize) -> CbsSolution {
        let node = &self.nodes[id];
        let mut paths: Vec<Vec<Pos>> =
            node.paths.iter().map(|p| p.iter().map(|&c| self.grid.pos(c)).collect()).collect();
        let makespan =
            node.paths.iter().zip(self.goals).map(|(p, &g)| cost(p, self.grid.index(g))).max().unwrap_or(0);
        pad_paths(&mut paths);
        CbsSolution {
            paths,
            soc: node.soc,
            makespan,
            root_soc,
            nodes_expanded: expanded,
            nodes_generated: self.nodes.len(),
        }
    }
}

/// lacam3 cost of a path of cell ids.
fn cost(path: &[CellId], goal: CellId) -> u64 {
    path.iter().rposition(|&c| c != goal).map_or(0, |i| i as u64 + 1)
}

/// The other robots' paths as a dense (tick, cell) -> robot table: CBS's conflict-avoidance
/// table. Robots stay on their last cell after their path ends, so the last layer holds for
/// every later tick. Dense layers make building it per low-level search cheap (no hashing).
struct PathOccupancy {
    cells: usize,
    /// `layers[t * cells + c]`: one robot (index + 1) on `c` at `t`, 0 when none.
    layers: Vec<u32>,
    horizon: usize,
}

impl PathOccupancy {
    fn new(cells: usize, paths: &[Path], skip: usize) -> Self {
        let horizon = paths.iter().map(|p| p.len()).max().unwrap_or(1).max(1);
        let mut layers = vec![0u32; horizon * cells];
        for (r, path) in paths.iter().enumerate().filter(|(r, _)| *r != skip) {
            for t in 0..horizon {
                layers[t * cells + path[t.min(path.len() - 1)]] = r as u32 + 1;
            }
        }
        PathOccupancy { cells, layers, horizon }
    }

    fn at(&self, t: Time, c: CellId) -> u32 {
        let t = (t as usize).min(self.horizon - 1);
        self.layers[t * self.cells + c]
    }
}

impl SoftCost for PathOccupancy {
    fn hits(&self, t: Time, from: CellId, to: CellId) -> u32 {
        let vertex = (self.at(t + 1, to) != 0) as u32;
        let mover = self.at(t, to);
        let swap = (from != to && mover != 0 && self.at(t + 1, from) == mover) as u32;
        vertex + swap
    }

    fn static_from(&self) -> Time {
        self.horizon as Time
    }
}

/// Finds conflicts between paths, reusing one occupancy buffer.
struct ConflictScanner {
    /// Per cell: (tick stamp, robot) of the last robot seen there.
    occupant: Vec<(u32, usize)>,
    stamp: u32,
}

impl ConflictScanner {
    fn new(cells: usize) -> Self {
        ConflictScanner { occupant: vec![(0, 0); cells], stamp: 0 }
    }

    /// The earliest conflict and the number of conflicting (robot pair, tick) events. Robots
    /// stay on their last cell after their path ends.
    fn scan(&mut self, paths: &[Path]) -> (Option<Conflict>, usize) {
        let horizon = paths.iter().map(|p| p.len()).max().unwrap_or(0);
        let at = |r: usize, t: usize| paths[r][t.min(paths[r].len() - 1)];
        let mut first = None;
        let mut count = 0;
        for t in 0..horizon {
            self.stamp += 1;
            for r in 0..paths.len() {
                let c = at(r, t);
                let (stamp, other) = self.occupant[c];
                if stamp == self.stamp {
                    count += 1;
                    first = first.or(Some(Conflict::Vertex { a: other, b: r, cell: c, t: t as Time }));
                } else {
                    self.occupant[c] = (self.stamp, r);
                }
            }
            if t + 1 == horizon {
                break;
            }
            for r in 0..paths.len() {
                let (from, to) = (at(r, t), at(r, t + 1));
                let (stamp, other) = self.occupant[to];
                if from != to && stamp == self.stamp && other > r && at(other, t + 1) == from {
                    count += 1;
                    first = first.or(Some(Conflict::Swap { a: r, b: other, from, to, t: t as Time }));
                }
            }
        }
        (first, count)
    }
}
