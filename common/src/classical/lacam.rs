//! LaCAM (Okumura, AAAI 2023): complete search over configurations with PIBT as the lazy
//! successor generator.
//!
//! A search node is a configuration (every robot's cell). Expanding it does not enumerate its
//! up-to-5^N successors; each node instead keeps a queue of *constraints* ("robot i goes to
//! cell v", built up one robot at a time, breadth first), and each visit of the node pops one
//! constraint and lets PIBT produce the one successor that honours it. The open list is a
//! stack (depth first), configurations seen before are not expanded again but pushed back
//! (LaCAM*'s re-insertion), and the search stops at the goal configuration. Because every
//! node's constraint tree eventually lists every joint move, the search is complete: an empty
//! stack means no plan exists.
//!
//! Robots that start late (`start_times`) are pinned to their start until their tick; while any
//! robot is still pinned the node's depth is part of its identity, so completeness holds.
//!
//! Memory per search node is linear in the robot count (cells and priorities), plus the map-sized
//! tables of [`crate::classical::pibt`] and one BFS table per distinct goal.

use crate::classical::ordered::RotationCheck;
use crate::classical::pibt::{Adjacency, NONE, Pibt};
use crate::classical::{Time, sum_of_costs};
use crate::distance::{DistanceCache, DistanceTable, UNREACHABLE};
use crate::grid::{Grid, Pos};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Budget and options of one LaCAM run.
#[derive(Clone, Debug)]
pub struct LacamLimits {
    /// Give up after this long (`None`: run until solved or exhausted).
    pub time_limit: Option<Duration>,
    /// Give up after generating this many search nodes.
    pub max_nodes: Option<usize>,
    /// Seed of PIBT's tie-breaking and the constraint order.
    pub seed: u64,
    /// PIBT's swap technique (on by default; off gives vanilla LaCAM).
    pub swap: bool,
    /// Allow rotations: steps in which robots on a cycle each enter the cell the next one
    /// leaves, all at once (on by default, as in LaCAM). Off, such steps are discarded, so
    /// every step of the plan can be carried out by robots that enter a cell only after its
    /// occupant has left it (see [`super::ordered`]); the search stays complete for
    /// plans of that kind.
    pub rotations: bool,
}

impl Default for LacamLimits {
    fn default() -> Self {
        LacamLimits {
            time_limit: Some(Duration::from_secs(60)),
            max_nodes: None,
            seed: 0,
            swap: true,
            rotations: true,
        }
    }
}

/// A plan found by LaCAM.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LacamSolution {
    /// `paths[r][t]`, all of one length.
    pub paths: Vec<Vec<Pos>>,
    pub soc: u64,
    pub makespan: u64,
    /// Search nodes (configurations) generated.
    pub nodes: usize,
}

/// The outcome of a LaCAM run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LacamResult {
    Solved(LacamSolution),
    /// The search space is exhausted, or a robot's goal is unreachable, or the input is not a
    /// valid instance (`reason` says which).
    Unsolvable {
        reason: String,
        nodes: usize,
    },
    /// The time or node budget ran out first.
    GaveUp {
        nodes: usize,
    },
}

impl LacamResult {
    pub fn solution(&self) -> Option<&LacamSolution> {
        match self {
            LacamResult::Solved(s) => Some(s),
            _ => None,
        }
    }
}

/// One lazily built constraint: the first `who.len()` robots of the node's order go where.
struct Constraint {
    who: Vec<u32>,
    cell: Vec<u32>,
}

struct Node {
    config: Box<[u32]>,
    parent: Option<usize>,
    depth: u32,
    priorities: Box<[f32]>,
    /// Robot order by decreasing priority, built on the node's first visit.
    order: Option<Box<[u32]>>,
    tree: VecDeque<Constraint>,
    /// Next node with the same configuration hash.
    next_same_hash: Option<usize>,
}

/// Plan all robots from `starts` to `goals` with LaCAM.
pub fn lacam(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    limits: &LacamLimits,
) -> LacamResult {
    lacam_with_start_times(grid, distances, starts, goals, &[], limits)
}

/// [`lacam`] where robot `r` stands on its start until tick `start_times[r]` (missing: 0).
pub fn lacam_with_start_times(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    start_times: &[Time],
    limits: &LacamLimits,
) -> LacamResult {
    let started = Instant::now();
    if let Err(reason) = validate(grid, starts, goals) {
        return LacamResult::Unsolvable { reason, nodes: 0 };
    }
    let n = starts.len();
    let dist: Vec<Arc<DistanceTable>> = goals.iter().map(|&g| distances.to_goal(grid, g)).collect();
    for r in 0..n {
        if dist[r].get(grid.index(starts[r])) == UNREACHABLE {
            return LacamResult::Unsolvable { reason: format!("robot {r} cannot reach its goal"), nodes: 0 };
        }
    }
    let pinned: Vec<Time> = (0..n).map(|r| start_times.get(r).copied().unwrap_or(0)).collect();
    let pin_horizon = pinned.iter().copied().max().unwrap_or(0);
    let adj = Adjacency::new(grid);
    let goal_ids: Vec<u32> = goals.iter().map(|&g| grid.index(g) as u32).collect();
    let mut search = Search {
        grid,
        adj: &adj,
        dist: &dist,
        goals: &goal_ids,
        pinned: &pinned,
        pin_horizon,
        nodes: Vec::new(),
        by_hash: HashMap::new(),
    };
    let start_ids: Vec<u32> = starts.iter().map(|&p| grid.index(p) as u32).collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(limits.seed);
    let mut pibt = Pibt::new(grid, &adj, &dist, &goal_ids);
    pibt.swap = limits.swap;
    let root = search.push_node(start_ids.into_boxed_slice(), None);
    if search.is_goal(root) {
        return search.solved(root);
    }
    let mut open = vec![root];
    let mut next = vec![NONE; n];
    let mut rotation = RotationCheck::new(grid.cell_count());
    let deadline = limits.time_limit.map(|t| started + t);
    let mut iterations = 0u64;
    while let Some(&top) = open.last() {
        iterations += 1;
        if iterations.is_multiple_of(32) && deadline.is_some_and(|d| Instant::now() >= d) {
            return LacamResult::GaveUp { nodes: search.nodes.len() };
        }
        if limits.max_nodes.is_some_and(|m| search.nodes.len() >= m) {
            return LacamResult::GaveUp { nodes: search.nodes.len() };
        }
        let order = search.order(top);
        let Some(constraint) = search.nodes[top].tree.pop_front() else {
            open.pop();
            continue;
        };
        search.expand_constraint(top, &constraint, &order, &mut rng);
        next.fill(NONE);
        for (&r, &c) in constraint.who.iter().zip(&constraint.cell) {
            next[r as usize] = c;
        }
        let node = &search.nodes[top];
        for ((slot, &t0), &here) in next.iter_mut().zip(search.pinned).zip(node.config.iter()) {
            if t0 > node.depth {
                *slot = here;
            }
        }
        let from = search.nodes[top].config.clone();
        if !pibt.step(&from, &mut next, &order, &mut rng) {
            continue;
        }
        if !limits.rotations && rotation.found(&from, &next) {
            continue;
        }
        let depth = search.nodes[top].depth + 1;
        if let Some(seen) = search.find(&next, depth) {
            open.push(seen);
            continue;
        }
        let child = search.push_node(next.clone().into_boxed_slice(), Some(top));
        if search.is_goal(child) {
            return search.solved(child);
        }
        open.push(child);
    }
    LacamResult::Unsolvable {
        reason: "search space exhausted: no plan exists".into(),
        nodes: search.nodes.len(),
    }
}

/// Starts and goals must be free, inside the map and pairwise distinct.
fn validate(grid: &Grid, starts: &[Pos], goals: &[Pos]) -> Result<(), String> {
    if starts.len() != goals.len() {
        return Err(format!("{} starts but {} goals", starts.len(), goals.len()));
    }
    for (what, cells) in [("start", starts), ("goal", goals)] {
        let mut seen = HashMap::new();
        for (r, &p) in cells.iter().enumerate() {
            if !grid.is_free(p) {
                return Err(format!("robot {r}'s {what} {p} is not a free cell"));
            }
            if let Some(other) = seen.insert(p, r) {
                return Err(format!("robots {other} and {r} share the {what} {p}"));
            }
        }
    }
    Ok(())
}

struct Search<'a> {
    grid: &'a Grid,
    adj: &'a Adjacency,
    dist: &'a [Arc<DistanceTable>],
    goals: &'a [u32],
    pinned: &'a [Time],
    pin_horizon: Time,
    nodes: Vec<Node>,
    by_hash: HashMap<u64, usize>,
}

impl Search<'_> {
    /// Identity of a node: its configuration, and its depth while robots are still pinned.
    fn key_depth(&self, depth: u32) -> u32 {
        depth.min(self.pin_horizon)
    }

    fn hash(&self, config: &[u32], depth: u32) -> u64 {
        let mut h: u64 = 0x9e37_79b9_7f4a_7c15 ^ u64::from(self.key_depth(depth));
        for &c in config {
            h = (h ^ u64::from(c)).wrapping_mul(0x0100_0000_01b3).rotate_left(23);
        }
        h ^ (h >> 29)
    }

    fn find(&self, config: &[u32], depth: u32) -> Option<usize> {
        let mut at = self.by_hash.get(&self.hash(config, depth)).copied();
        let kd = self.key_depth(depth);
        while let Some(i) = at {
            let node = &self.nodes[i];
            if self.key_depth(node.depth) == kd && *node.config == *config {
                return Some(i);
            }
            at = node.next_same_hash;
        }
        None
    }

    fn push_node(&mut self, config: Box<[u32]>, parent: Option<usize>) -> usize {
        let n = config.len();
        let priorities: Box<[f32]> = match parent {
            None => (0..n).map(|r| self.dist[r].get(config[r] as usize) as f32 / n as f32).collect(),
            Some(p) => {
                let pp = &self.nodes[p].priorities;
                (0..n)
                    .map(|r| if config[r] != self.goals[r] { pp[r] + 1.0 } else { pp[r] - pp[r].floor() })
                    .collect()
            }
        };
        let depth = parent.map_or(0, |p| self.nodes[p].depth + 1);
        let h = self.hash(&config, depth);
        let id = self.nodes.len();
        let next_same_hash = self.by_hash.insert(h, id);
        let mut tree = VecDeque::new();
        tree.push_back(Constraint { who: Vec::new(), cell: Vec::new() });
        self.nodes.push(Node { config, parent, depth, priorities, order: None, tree, next_same_hash });
        id
    }

    fn order(&mut self, i: usize) -> Box<[u32]> {
        if let Some(o) = &self.nodes[i].order {
            return o.clone();
        }
        let pr = &self.nodes[i].priorities;
        let mut order: Vec<u32> = (0..pr.len() as u32).collect();
        order.sort_by(|&a, &b| pr[b as usize].total_cmp(&pr[a as usize]).then(a.cmp(&b)));
        let order: Box<[u32]> = order.into_boxed_slice();
        self.nodes[i].order = Some(order.clone());
        order
    }

    /// Add the children of `constraint` to node `i`'s tree: every move of the next robot.
    fn expand_constraint(
        &mut self,
        i: usize,
        constraint: &Constraint,
        order: &[u32],
        rng: &mut Xoshiro256PlusPlus,
    ) {
        let depth = constraint.who.len();
        if depth >= order.len() {
            return;
        }
        let r = order[depth];
        let here = self.nodes[i].config[r as usize];
        let mut moves: Vec<u32> = if self.pinned[r as usize] > self.nodes[i].depth {
            vec![here]
        } else {
            let mut m: Vec<u32> = self.adj.of(here).to_vec();
            m.push(here);
            m
        };
        moves.shuffle(rng);
        for c in moves {
            let mut who = constraint.who.clone();
            let mut cell = constraint.cell.clone();
            who.push(r);
            cell.push(c);
            self.nodes[i].tree.push_back(Constraint { who, cell });
        }
    }

    fn is_goal(&self, i: usize) -> bool {
        *self.nodes[i].config == *self.goals && self.nodes[i].depth >= self.pin_horizon
    }

    fn solved(&self, goal: usize) -> LacamResult {
        let mut chain = Vec::new();
        let mut at = Some(goal);
        while let Some(i) = at {
            chain.push(i);
            at = self.nodes[i].parent;
        }
        chain.reverse();
        let n = self.goals.len();
        let mut paths: Vec<Vec<Pos>> = vec![Vec::with_capacity(chain.len()); n];
        for &i in &chain {
            for (r, path) in paths.iter_mut().enumerate() {
                path.push(self.grid.pos(self.nodes[i].config[r] as usize));
            }
        }
        let goals: Vec<Pos> = self.goals.iter().map(|&g| self.grid.pos(g as usize)).collect();
        let (soc, makespan) = sum_of_costs(&paths, &goals);
        LacamResult::Solved(LacamSolution { paths, soc, makespan, nodes: self.nodes.len() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solve(grid: &Grid, starts: &[Pos], goals: &[Pos]) -> LacamResult {
        lacam(grid, &DistanceCache::new(), starts, goals, &LacamLimits::default())
    }

    #[test]
    fn corridor_swap_with_a_pocket_is_solved() {
        let mut g = Grid::open(5, 2);
        for x in [0, 1, 3, 4] {
            g.set_free(Pos::new(x, 1), false);
        }
        let starts = [Pos::new(0, 0), Pos::new(4, 0)];
        let goals = [Pos::new(4, 0), Pos::new(0, 0)];
        let s = solve(&g, &starts, &goals);
        let sol = s.solution().unwrap_or_else(|| panic!("not solved: {s:?}"));
        let report = crate::checker::check(&g, &starts, &goals, &sol.paths);
        assert!(report.feasible, "{}", report.summary(5));
        assert!(sol.soc >= 11);
    }

    #[test]
    fn pure_corridor_swap_is_unsolvable() {
        let g = Grid::open(3, 1);
        let r = solve(&g, &[Pos::new(0, 0), Pos::new(2, 0)], &[Pos::new(2, 0), Pos::new(0, 0)]);
        assert!(matches!(r, LacamResult::Unsolvable { .. }), "{r:?}");
    }

    #[test]
    fn a_pinned_robot_waits_its_turn() {
        let g = Grid::open(5, 1);
        let starts = [Pos::new(0, 0), Pos::new(1, 0)];
        let goals = [Pos::new(3, 0), Pos::new(4, 0)];
        let r = lacam_with_start_times(
            &g,
            &DistanceCache::new(),
            &starts,
            &goals,
            &[0, 3],
            &LacamLimits::default(),
        );
        let sol = r.solution().unwrap_or_else(|| panic!("not solved: {r:?}"));
        assert_eq!(sol.paths[1][..4], [Pos::new(1, 0); 4]);
        assert!(crate::checker::check(&g, &starts, &goals, &sol.paths).feasible);
    }
}
