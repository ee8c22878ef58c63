//! Anytime refinement of a complete plan by large-neighbourhood search (MAPF-LNS, Li et al.
//! 2021; MAPF-LNS2, 2022).
//!
//! Each iteration frees a small group of robots (chosen by [`neighbourhood`]), keeps everyone
//! else as space-time obstacles ([`table`]), re-plans the group and keeps the result when the
//! sum of costs drops. The group is re-planned by one of:
//! - [`Refiner::Pp`]: prioritised planning in a random order with space-time A* ([`astar`]);
//! - [`Refiner::Qubo`]: candidate paths per robot (its current path, its shortest path ignoring
//!   the group, and the paths of several prioritised orders) and a path-selection QUBO
//!   ([`path_select`]) that picks one per robot, solved by exact enumeration, simulated
//!   annealing or simulated QAOA;
//! - [`Refiner::None`]: no refinement (the first solution is the plan).
//!
//! Deterministic for a seed: the only randomness is the seeded generator, and the time budget
//! only decides how many iterations run.

pub mod astar;
pub mod neighbourhood;
pub mod path_select;
pub mod table;

use crate::classical::pibt::Adjacency;
use crate::classical::{Time, path_cost};
use crate::distance::{DistanceCache, DistanceTable};
use crate::grid::{Grid, Pos};
use neighbourhood::{Adaptive, Context, RULES};
use path_select::SelectSolver;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::HashSet;
use std::sync::Arc;
use std::time::Instant;
use table::PathTable;

/// How a freed group is re-planned.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default)]
pub enum Refiner {
    /// Keep the first solution.
    None,
    /// Prioritised re-planning in a random order.
    Pp,
    /// Path-selection QUBO over candidate paths.
    #[default]
    Qubo,
}

impl Refiner {
    pub fn name(self) -> &'static str {
        match self {
            Refiner::None => "none",
            Refiner::Pp => "pp",
            Refiner::Qubo => "qubo",
        }
    }
}

/// Settings of the search.
#[derive(Clone, Debug)]
pub struct LnsConfig {
    pub refiner: Refiner,
    /// Robots freed per iteration.
    pub group_size: usize,
    /// Prioritised orders whose paths become candidates of the QUBO.
    pub pp_orders: usize,
    /// Also give each robot its shortest path ignoring the rest of the group as a candidate.
    pub shortest_candidates: bool,
    pub seed: u64,
    pub solver: SelectSolver,
    /// Annealing reads and sweeps for selection QUBOs above the exact limit.
    pub reads: usize,
    pub sweeps: usize,
    /// Stop after this many iterations (`None`: only the deadline stops it).
    pub max_iterations: Option<usize>,
}

impl Default for LnsConfig {
    fn default() -> Self {
        LnsConfig {
            refiner: Refiner::Qubo,
            group_size: 8,
            pp_orders: 1,
            shortest_candidates: true,
            seed: 0,
            solver: SelectSolver::Auto,
            reads: 16,
            sweeps: 200,
            max_iterations: None,
        }
    }
}

/// What the search did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LnsStats {
    pub iterations: u64,
    /// Iterations whose result was kept (sum of costs strictly lower).
    pub accepted: u64,
    pub soc_first: u64,
    pub soc_final: u64,
    /// Sum of costs removed by accepted QUBO moves.
    pub qubo_improved_soc: u64,
    /// Sum of costs removed by accepted prioritised moves.
    pub pp_improved_soc: u64,
    /// QUBO iterations whose choice beat every complete prioritised candidate set.
    pub qubo_beat_pp: u64,
    /// The part of `qubo_improved_soc` beyond the best prioritised candidate set.
    pub qubo_beyond_pp_soc: u64,
    /// Largest selection QUBO (variables).
    pub qubo_vars_max: u64,
    /// Selection QUBOs solved, by solver: exact, sa, qaoa.
    pub qubo_solves: [u64; 3],
    /// Accepted iterations per neighbourhood rule (random walk, intersection, random).
    pub accepted_by_rule: [u64; 3],
}

/// The instance being refined.
pub struct Instance<'a> {
    pub grid: &'a Grid,
    pub distances: &'a DistanceCache,
    pub starts: &'a [Pos],
    pub goals: &'a [Pos],
    /// Robot `r` stays on its start until `start_times[r]` (missing: 0).
    pub start_times: &'a [Time],
}

struct State<'a> {
    adj: Adjacency,
    dist: Vec<Arc<DistanceTable>>,
    starts: Vec<u32>,
    goals: Vec<u32>,
    pinned: Vec<Time>,
    paths: Vec<Vec<u32>>,
    table: PathTable,
    max_expansions: usize,
    grid: &'a Grid,
}

impl State<'_> {
    fn prefix(&self, r: usize) -> Option<Vec<u32>> {
        let t0 = self.pinned[r] as usize;
        (t0 > 0).then(|| vec![self.starts[r]; t0 + 1])
    }

    fn pin(&mut self, r: usize) {
        if let Some(p) = self.prefix(r) {
            self.table.add(r as u32, &p, false);
        }
    }

    fn unpin(&mut self, r: usize) {
        if let Some(p) = self.prefix(r) {
            self.table.remove(r as u32, &p);
        }
    }

    /// Shortest path of `r` against the table (its own pin taken out meanwhile).
    fn shortest(&mut self, r: usize) -> Option<Vec<u32>> {
        self.unpin(r);
        let t0 = self.pinned[r];
        let found = astar::plan(&astar::Query {
            table: &self.table,
            adj: &self.adj,
            dist: &self.dist[r],
            start: self.starts[r],
            goal: self.goals[r],
            t0,
            max_expansions: self.max_expansions,
        });
        self.pin(r);
        found.map(|tail| {
            let mut full = vec![self.starts[r]; t0 as usize];
            full.extend(tail);
            full
        })
    }

    /// Prioritised planning of `order`; the table is left as it was (group out, pins in).
    fn plan_order(&mut self, order: &[usize]) -> Option<Vec<Vec<u32>>> {
        let mut planned: Vec<(usize, Vec<u32>)> = Vec::new();
        let mut ok = true;
        for &r in order {
            match self.shortest(r) {
                Some(p) => {
                    self.unpin(r);
                    self.table.add(r as u32, &p, true);
                    planned.push((r, p));
                }
                None => {
                    ok = false;
                    break;
                }
            }
        }
        for (r, p) in &planned {
            self.table.remove(*r as u32, p);
            self.pin(*r);
        }
        if !ok {
            return None;
        }
        let mut by_robot: Vec<(usize, Vec<u32>)> = planned;
        by_robot.sort_by_key(|(r, _)| order.iter().position(|x| x == r));
        Some(by_robot.into_iter().map(|(_, p)| p).collect())
    }

    fn take_out(&mut self, group: &[usize]) {
        for &r in group {
            let p = std::mem::take(&mut self.paths[r]);
            self.table.remove(r as u32, &p);
            self.paths[r] = p;
        }
        for &r in group {
            self.pin(r);
        }
    }

    fn put_in(&mut self, group: &[usize], new: Option<Vec<Vec<u32>>>) {
        for (i, &r) in group.iter().enumerate() {
            self.unpin(r);
            if let Some(paths) = &new {
                self.paths[r] = paths[i].clone();
            }
            let p = std::mem::take(&mut self.paths[r]);
            self.table.add(r as u32, &p, true);
            self.paths[r] = p;
        }
    }

    fn soc(&self) -> u64 {
        self.paths.iter().map(|p| p.len() as u64 - 1).sum()
    }
}

fn group_cost(paths: &[Vec<u32>]) -> u64 {
    paths.iter().map(|p| p.len() as u64 - 1).sum()
}

/// Refine a valid plan (`paths[r][t]`, any padding) until `deadline`. Returns the best plan
/// (padded to one length) and the statistics; the plan is never worse than the input.
pub fn refine(
    inst: &Instance,
    paths: &[Vec<Pos>],
    cfg: &LnsConfig,
    deadline: Instant,
) -> (Vec<Vec<Pos>>, LnsStats) {
    let grid = inst.grid;
    let n = inst.starts.len();
    let mut state = State {
        adj: Adjacency::new(grid),
        dist: inst.goals.iter().map(|&g| inst.distances.to_goal(grid, g)).collect(),
        starts: inst.starts.iter().map(|&p| grid.index(p) as u32).collect(),
        goals: inst.goals.iter().map(|&p| grid.index(p) as u32).collect(),
        pinned: (0..n).map(|r| inst.start_times.get(r).copied().unwrap_or(0)).collect(),
        paths: Vec::with_capacity(n),
        table: PathTable::new(grid.cell_count()),
        max_expansions: 8 * grid.free_count() + 10_000,
        grid,
    };
    for (r, path) in paths.iter().enumerate() {
        let cost = path_cost(path, inst.goals[r]) as usize;
        let cells: Vec<u32> =
            path[..=cost.min(path.len() - 1)].iter().map(|&p| grid.index(p) as u32).collect();
        state.table.add(r as u32, &cells, true);
        state.paths.push(cells);
    }
    let lb: u64 = (0..n).map(|r| u64::from(state.dist[r].get(state.starts[r] as usize))).sum();
    let mut stats = LnsStats { soc_first: state.soc(), ..LnsStats::default() };
    let junctions: Vec<u32> = (0..grid.cell_count() as u32)
        .filter(|&c| grid.is_free_id(c as usize) && state.adj.degree(c) >= 3)
        .collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(cfg.seed ^ 0x6c6e_735f_7365_6564);
    let mut adaptive = Adaptive::default();
    let mut tabu = HashSet::new();
    while cfg.refiner != Refiner::None
        && n > 0
        && state.soc() > lb
        && Instant::now() < deadline
        && cfg.max_iterations.is_none_or(|m| stats.iterations < m as u64)
    {
        stats.iterations += 1;
        let rule = adaptive.pick(&mut rng);
        let group = {
            let ctx = Context {
                adj: &state.adj,
                table: &state.table,
                paths: &state.paths,
                dist: &state.dist,
                junctions: &junctions,
            };
            neighbourhood::select(RULES[rule], &ctx, cfg.group_size, &mut tabu, &mut rng)
        };
        let old: Vec<Vec<u32>> = group.iter().map(|&r| state.paths[r].clone()).collect();
        let old_cost = group_cost(&old);
        state.take_out(&group);
        let new = match cfg.refiner {
            Refiner::Pp => {
                let mut order = group.clone();
                order.shuffle(&mut rng);
                state.plan_order(&order).map(|set| {
                    // back to group order
                    let mut out = vec![Vec::new(); group.len()];
                    for (k, &r) in order.iter().enumerate() {
                        let i = group.iter().position(|&x| x == r).unwrap_or(0);
                        out[i] = set[k].clone();
                    }
                    out
                })
            }
            Refiner::Qubo => Some(qubo_step(&mut state, &group, &old, cfg, &mut rng, &mut stats)),
            Refiner::None => None,
        };
        let improved = new.as_ref().is_some_and(|p| group_cost(p) < old_cost);
        let gain = if improved { old_cost - new.as_ref().map_or(old_cost, |p| group_cost(p)) } else { 0 };
        state.put_in(&group, if improved { new } else { None });
        adaptive.update(rule, gain);
        if improved {
            stats.accepted += 1;
            stats.accepted_by_rule[rule] += 1;
            match cfg.refiner {
                Refiner::Qubo => stats.qubo_improved_soc += gain,
                _ => stats.pp_improved_soc += gain,
            }
        }
    }
    stats.soc_final = state.soc();
    let mut out: Vec<Vec<Pos>> =
        state.paths.iter().map(|p| p.iter().map(|&c| state.grid.pos(c as usize)).collect()).collect();
    crate::classical::pad_paths(&mut out);
    (out, stats)
}

/// Candidates, selection QUBO, solve: the group's new paths in group order (never worse than
/// `old`, which is always a candidate).
fn qubo_step(
    state: &mut State,
    group: &[usize],
    old: &[Vec<u32>],
    cfg: &LnsConfig,
    rng: &mut Xoshiro256PlusPlus,
    stats: &mut LnsStats,
) -> Vec<Vec<u32>> {
    let mut candidates: Vec<Vec<Vec<u32>>> = old.iter().map(|p| vec![p.clone()]).collect();
    let add = |candidates: &mut Vec<Vec<Vec<u32>>>, i: usize, p: Vec<u32>| {
        if !candidates[i].contains(&p) {
            candidates[i].push(p);
        }
    };
    if cfg.shortest_candidates {
        for (i, &r) in group.iter().enumerate() {
            if let Some(p) = state.shortest(r) {
                add(&mut candidates, i, p);
            }
        }
    }
    let mut best_pp = group_cost(old);
    for _ in 0..cfg.pp_orders {
        let mut order: Vec<usize> = (0..group.len()).collect();
        order.shuffle(rng);
        let robots: Vec<usize> = order.iter().map(|&i| group[i]).collect();
        if let Some(set) = state.plan_order(&robots) {
            best_pp = best_pp.min(group_cost(&set));
            for (k, p) in set.into_iter().enumerate() {
                add(&mut candidates, order[k], p);
            }
        }
    }
    let enc = path_select::encode(&candidates);
    stats.qubo_vars_max = stats.qubo_vars_max.max(enc.vars.len() as u64);
    let current = vec![0; group.len()];
    let (choice, solver) = path_select::solve(
        &enc,
        &candidates,
        &current,
        cfg.solver,
        rand::Rng::random(rng),
        cfg.reads,
        cfg.sweeps,
    );
    let slot = match solver {
        "exact" => 0,
        "sa" => 1,
        _ => 2,
    };
    stats.qubo_solves[slot] += 1;
    let chosen: Vec<Vec<u32>> = choice.iter().enumerate().map(|(i, &k)| candidates[i][k].clone()).collect();
    let cost = group_cost(&chosen);
    if cost < best_pp {
        stats.qubo_beat_pp += 1;
        stats.qubo_beyond_pp_soc += best_pp - cost;
    }
    chosen
}
