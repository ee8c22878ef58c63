//! Anytime refinement of a complete plan by large-neighbourhood search (MAPF-LNS, Li et al.
//! 2021; MAPF-LNS2, 2022).
//!
//! Each iteration frees a small group of robots (rule and size chosen adaptively by
//! [`neighbourhood`]), keeps everyone else as space-time obstacles ([`table`]), re-plans the
//! group with space-time A* ([`astar`]) and keeps the result when the sum of costs drops. The
//! group is re-planned by one of:
//! - [`Refiner::Pp`]: prioritised planning in a random order; the iteration is lost when a robot
//!   finds no path;
//! - [`Refiner::Qubo`]: the same prioritised pass (a robot that finds no path keeps its old
//!   one and the pass goes on), optionally more orders and each robot's shortest path ignoring
//!   the group; every robot then has its old path and its re-planned ones as candidates, and a
//!   path-selection QUBO ([`path_select`]) picks one per robot: the cheapest conflict-free
//!   combination, solved by exact enumeration, simulated annealing or simulated QAOA. The
//!   prioritised set and the old paths are both combinations the QUBO can pick, so its choice is
//!   never worse than either, and it salvages passes that prioritised planning alone would drop
//!   ([`Encoding::Path`]); or, with [`Encoding::Cells`], the group's paths are freed over a time
//!   window that is encoded as the windowed planner's space-time-cell QUBO and annealed, and the
//!   paths after the window re-planned ([`cells`]);
//! - [`Refiner::None`]: no refinement (the first solution is the plan).
//!
//! Deterministic for a seed: the only randomness is the seeded generator, and the time budget
//! only decides how many iterations run.

pub mod astar;
pub mod cells;
pub mod neighbourhood;
pub mod path_select;
pub mod table;

use crate::classical::pibt::Adjacency;
use crate::classical::{Time, path_cost};
use crate::distance::{DistanceCache, DistanceTable};
use crate::grid::{Grid, Pos};
use astar::Searcher;
use neighbourhood::{Adaptive, Context, RULES};
use path_select::SelectSolver;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::collections::HashSet;
use std::sync::Arc;
use std::time::{Duration, Instant};
use table::PathTable;

/// How a freed group is re-planned (`plan --refine`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Refiner {
    /// Path-selection QUBO over candidate paths.
    #[default]
    #[cfg_attr(
        feature = "cli",
        value(help = "Large-neighbourhood search, groups re-planned by a path-selection QUBO")
    )]
    Qubo,
    /// Prioritised re-planning in a random order.
    #[cfg_attr(
        feature = "cli",
        value(help = "Large-neighbourhood search, groups re-planned by prioritised planning")
    )]
    Pp,
    /// Keep the first solution.
    None,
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

/// Which plans are valid: the rules the refinement keeps (`plan --rules`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Rules {
    /// The standard MAPF rules: no two robots on one cell, no swaps.
    #[default]
    #[cfg_attr(feature = "cli", value(help = "No two robots on one cell, no swaps"))]
    Standard,
    /// The fleet's rules besides: no robot enters a cell another stood on at the tick before
    /// (robots may be late, so none follows another closely). A plan valid under them is
    /// carried out by the fleet tick for tick; its input plan must be valid under them too
    /// (see [`crate::classical::OrderedPlan::carried_out`]). Only the path encoding keeps them.
    #[cfg_attr(
        feature = "cli",
        value(
            name = "fleet",
            help = "Also: no robot enters a cell occupied at the tick before; no rotations"
        )
    )]
    NoFollowing,
}

impl Rules {
    pub fn name(self) -> &'static str {
        match self {
            Rules::Standard => "standard",
            Rules::NoFollowing => "fleet",
        }
    }
}

/// Which QUBO re-plans a freed group under [`Refiner::Qubo`] (`plan --lns-encoding`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Encoding {
    /// Path selection: each robot picks one of its candidate paths ([`path_select`]).
    #[default]
    #[cfg_attr(
        feature = "cli",
        value(help = "Path selection: each robot of the group picks one of its candidate paths (default)")
    )]
    Path,
    /// Space-time cells of a time window, the windowed planner's encoding ([`cells`]).
    #[cfg_attr(
        feature = "cli",
        value(
            help = "Space-time cells: the group's paths over a time window, as the windowed planner encodes a window (others are obstacles in time), paths after the window re-planned"
        )
    )]
    Cells,
}

impl Encoding {
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Path => "path",
            Encoding::Cells => "cells",
        }
    }
}

impl std::str::FromStr for Encoding {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "path" => Ok(Encoding::Path),
            "cells" => Ok(Encoding::Cells),
            other => Err(format!("unknown LNS encoding `{other}`; use one of: path, cells")),
        }
    }
}

/// Settings of the search.
#[derive(Clone, Debug)]
pub struct LnsConfig {
    pub refiner: Refiner,
    /// The QUBO of [`Refiner::Qubo`].
    pub encoding: Encoding,
    /// Settings of the space-time-cell move.
    pub cells: cells::CellsConfig,
    /// Group sizes the adaptive choice draws from (robots freed per iteration).
    pub group_sizes: Vec<usize>,
    /// Prioritised orders whose paths become candidates of the QUBO (at least one).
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
    /// Neighbourhoods re-planned per round, side by side on the worker threads (each against
    /// the plan as the round began); their results are merged in order, a later one only when
    /// it still fits the earlier ones. The plan depends on this number, never on the threads.
    pub batch: usize,
    /// The rules every refined plan keeps.
    pub rules: Rules,
    /// Robots re-optimised first, jointly: the first iterations free these robots (in groups
    /// of the largest group size, in the order given) instead of a neighbourhood rule's pick,
    /// so a repair's prioritised paths are decided again by one selection QUBO. Empty: the
    /// rules pick every neighbourhood.
    pub focus: Vec<usize>,
}

impl Default for LnsConfig {
    fn default() -> Self {
        LnsConfig {
            refiner: Refiner::Qubo,
            encoding: Encoding::Path,
            cells: cells::CellsConfig::default(),
            group_sizes: vec![4, 8, 16],
            pp_orders: 1,
            shortest_candidates: false,
            seed: 0,
            solver: SelectSolver::Auto,
            reads: 16,
            sweeps: 200,
            max_iterations: None,
            batch: 1,
            rules: Rules::Standard,
            focus: Vec::new(),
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
    /// The part of `qubo_improved_soc` beyond the best complete prioritised candidate set.
    pub qubo_beyond_pp_soc: u64,
    /// Largest selection QUBO (variables, after presolve).
    pub qubo_vars_max: u64,
    /// Selection QUBOs solved, by solver: exact, sa, qaoa.
    pub qubo_solves: [u64; 3],
    /// QUBO iterations decided by presolve alone (no interacting candidates left).
    pub qubo_presolved: u64,
    /// Cell moves whose annealed window beat the old window (before the tails were re-planned).
    pub cells_window_improved: u64,
    /// Accepted iterations per neighbourhood rule (random walk, intersection, random).
    pub accepted_by_rule: [u64; 3],
    /// Space-time A* searches and the ones that found no path.
    pub searches: u64,
    pub searches_failed: u64,
    /// Expansions over all searches.
    pub expansions: u64,
    /// Improving results of a round dropped because an earlier result of the same round had
    /// changed robots they meet.
    pub merge_conflicts: u64,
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

#[derive(Clone)]
struct State<'a> {
    adj: Adjacency,
    dist: Vec<Arc<DistanceTable>>,
    starts: Vec<u32>,
    goals: Vec<u32>,
    pinned: Vec<Time>,
    paths: Vec<Vec<u32>>,
    table: PathTable,
    max_expansions: usize,
    /// The refinement's deadline: a search still running then gives up (its iteration fails).
    deadline: Option<Instant>,
    searcher: Searcher,
    searches: u64,
    searches_failed: u64,
    expansions: u64,
    grid: &'a Grid,
}

/// A prioritised pass: per robot of the order, its new path or `None` when it found none.
struct Pass {
    paths: Vec<Option<Vec<u32>>>,
}

impl Pass {
    fn complete(&self) -> bool {
        self.paths.iter().all(Option::is_some)
    }
}

impl State<'_> {
    fn prefix_len(&self, r: usize) -> usize {
        self.pinned[r] as usize
    }

    fn pin(&mut self, r: usize) {
        let t0 = self.prefix_len(r);
        if t0 > 0 {
            let p = vec![self.starts[r]; t0 + 1];
            self.table.add(r as u32, &p, false);
        }
    }

    fn unpin(&mut self, r: usize) {
        let t0 = self.prefix_len(r);
        if t0 > 0 {
            let p = vec![self.starts[r]; t0 + 1];
            self.table.remove(r as u32, &p);
        }
    }

    /// Shortest path of `r` against the table (its own pin taken out meanwhile).
    fn shortest(&mut self, r: usize) -> Option<Vec<u32>> {
        self.unpin(r);
        let t0 = self.pinned[r];
        let found = self.searcher.plan_sipp(&astar::Query {
            table: &self.table,
            adj: &self.adj,
            dist: &self.dist[r],
            start: self.starts[r],
            goal: self.goals[r],
            t0,
            max_expansions: self.max_expansions,
            deadline: self.deadline,
        });
        self.pin(r);
        self.searches += 1;
        self.expansions += self.searcher.expansions as u64;
        self.searches_failed += u64::from(found.is_none());
        found.map(|tail| {
            if t0 == 0 {
                return tail;
            }
            let mut full = vec![self.starts[r]; t0 as usize];
            full.extend(tail);
            full
        })
    }

    /// Prioritised planning of `order` (robots of a group that is out of the table). With
    /// `keep_going`, a robot that finds no path is put back on `fallback[r]` and the pass goes
    /// on; without, the pass stops there. The table is left as it was (group out, pins in).
    fn pass(&mut self, order: &[usize], keep_going: bool, fallback: &dyn Fn(usize) -> Vec<u32>) -> Pass {
        let mut placed: Vec<(usize, Vec<u32>)> = Vec::with_capacity(order.len());
        let mut out = Vec::with_capacity(order.len());
        for &r in order {
            match self.shortest(r) {
                Some(p) => {
                    self.unpin(r);
                    self.table.add(r as u32, &p, true);
                    placed.push((r, p.clone()));
                    out.push(Some(p));
                }
                None => {
                    out.push(None);
                    if !keep_going {
                        break;
                    }
                    let p = fallback(r);
                    self.unpin(r);
                    self.table.add(r as u32, &p, true);
                    placed.push((r, p));
                }
            }
        }
        for (r, p) in &placed {
            self.table.remove(*r as u32, p);
            self.pin(*r);
        }
        out.resize(order.len(), None);
        Pass { paths: out }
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
        let mut new = new;
        for (i, &r) in group.iter().enumerate() {
            self.unpin(r);
            if let Some(paths) = &mut new {
                self.paths[r] = std::mem::take(&mut paths[i]);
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

/// One neighbourhood of a round: its rule and size arm (for the adaptive weights), its robots
/// and the seed of its own generator.
struct Job {
    rule: usize,
    size_arm: usize,
    group: Vec<usize>,
    seed: u64,
}

/// What re-planning one neighbourhood gave: its new paths (group order) when they cost less.
struct Outcome {
    new: Option<Vec<Vec<u32>>>,
    old_cost: u64,
    stats: LnsStats,
}

impl LnsStats {
    /// Add the per-move counters of `o` (the ones [`qubo_step`] keeps).
    fn add(&mut self, o: &LnsStats) {
        self.qubo_beat_pp += o.qubo_beat_pp;
        self.qubo_beyond_pp_soc += o.qubo_beyond_pp_soc;
        self.qubo_vars_max = self.qubo_vars_max.max(o.qubo_vars_max);
        for k in 0..3 {
            self.qubo_solves[k] += o.qubo_solves[k];
        }
        self.qubo_presolved += o.qubo_presolved;
        self.cells_window_improved += o.cells_window_improved;
    }
}

impl State<'_> {
    /// Re-plan `job.group` against everyone else; the table is left as it was.
    fn attempt(&mut self, job: &Job, cfg: &LnsConfig) -> Outcome {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(job.seed);
        let mut stats = LnsStats::default();
        let group = &job.group;
        let old: Vec<Vec<u32>> = group.iter().map(|&r| self.paths[r].clone()).collect();
        let old_cost = group_cost(&old);
        self.take_out(group);
        let new = match cfg.refiner {
            Refiner::Pp => {
                let mut order: Vec<usize> = (0..group.len()).collect();
                order.shuffle(&mut rng);
                let robots: Vec<usize> = order.iter().map(|&i| group[i]).collect();
                let pass = self.pass(&robots, false, &|_| Vec::new());
                pass.complete().then(|| {
                    let mut out = vec![Vec::new(); group.len()];
                    for (k, p) in pass.paths.into_iter().enumerate() {
                        out[order[k]] = p.unwrap_or_default();
                    }
                    out
                })
            }
            Refiner::Qubo if cfg.encoding == Encoding::Cells && cfg.rules == Rules::Standard => {
                let (new, o) = cells::cells_step(self, group, &old, &cfg.cells, &mut rng);
                stats.qubo_vars_max = o.vars as u64;
                match o.solver {
                    Some("exact") => stats.qubo_solves[0] += 1,
                    Some(_) => stats.qubo_solves[1] += 1,
                    None => stats.qubo_presolved += 1,
                }
                stats.cells_window_improved += u64::from(o.window_improved);
                new
            }
            Refiner::Qubo => Some(qubo_step(self, group, &old, cfg, &mut rng, &mut stats)),
            Refiner::None => None,
        };
        self.put_in(group, None);
        let new = new.filter(|p| group_cost(p) < old_cost);
        Outcome { new, old_cost, stats }
    }

    /// The group's paths are in the table: do `new` (group order) fit everyone else?
    fn fits(&mut self, group: &[usize], new: &[Vec<u32>]) -> bool {
        for &r in group {
            let p = std::mem::take(&mut self.paths[r]);
            self.table.remove(r as u32, &p);
            self.paths[r] = p;
        }
        let ok = new.iter().all(|p| {
            p.windows(2).enumerate().all(|(t, w)| !self.table.blocked(w[0], w[1], t as u32))
                && p.first().is_some_and(|&c| self.table.at(c, 0) == crate::classical::pibt::NONE)
                && p.last().is_some_and(|&g| self.table.free_from(g, p.len() as u32 - 1))
        });
        for &r in group {
            let p = std::mem::take(&mut self.paths[r]);
            self.table.add(r as u32, &p, true);
            self.paths[r] = p;
        }
        ok
    }

    /// Swap the group's paths in the table for `new` (group order).
    fn replace(&mut self, group: &[usize], new: &[Vec<u32>]) {
        for &r in group {
            let p = std::mem::take(&mut self.paths[r]);
            self.table.remove(r as u32, &p);
        }
        for (&r, p) in group.iter().zip(new) {
            self.table.add(r as u32, p, true);
            self.paths[r] = p.clone();
        }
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
    let began = Instant::now();
    let grid = inst.grid;
    let n = inst.starts.len();
    let mut state = State {
        adj: Adjacency::new(grid),
        dist: inst.goals.iter().map(|&g| inst.distances.to_goal(grid, g)).collect(),
        starts: inst.starts.iter().map(|&p| grid.index(p) as u32).collect(),
        goals: inst.goals.iter().map(|&p| grid.index(p) as u32).collect(),
        pinned: (0..n).map(|r| inst.start_times.get(r).copied().unwrap_or(0)).collect(),
        paths: Vec::with_capacity(n),
        table: match cfg.rules {
            Rules::Standard => PathTable::new(grid.cell_count()),
            Rules::NoFollowing => PathTable::no_following(grid.cell_count()),
        },
        max_expansions: 8 * grid.free_count() + 10_000,
        deadline: Some(deadline),
        searcher: Searcher::default(),
        searches: 0,
        searches_failed: 0,
        expansions: 0,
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
    let mut soc = state.soc();
    let mut stats = LnsStats { soc_first: soc, ..LnsStats::default() };
    let junctions: Vec<u32> = (0..grid.cell_count() as u32)
        .filter(|&c| grid.is_free_id(c as usize) && state.adj.degree(c) >= 3)
        .collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(cfg.seed ^ 0x6c6e_735f_7365_6564);
    let mut rules = Adaptive::new(RULES.len());
    let sizes: Vec<usize> = match (cfg.refiner, cfg.encoding) {
        (Refiner::Qubo, Encoding::Cells) if !cfg.cells.group_sizes.is_empty() => {
            cfg.cells.group_sizes.clone()
        }
        _ if cfg.group_sizes.is_empty() => vec![8],
        _ => cfg.group_sizes.clone(),
    };
    let mut size_choice = Adaptive::new(sizes.len());
    let mut tabu = HashSet::new();
    let mut focus = focus_groups(&cfg.focus, n, sizes.iter().copied().max().unwrap_or(8)).into_iter();
    let batch = cfg.batch.max(1);
    // one copy of the state per neighbourhood of a round, kept equal between rounds
    let mut workers: Vec<State> = (1..batch).map(|_| state.clone()).collect();
    // The longest round so far: one that would not end by the deadline is not begun. A round
    // begun just before it ran on past it by its whole length (searches give up at the
    // deadline, a QUBO selection does not), and on a loaded machine a round is tens of ms: the
    // fleet's windows went up to half a tick past their budget in the backbone's refinement.
    let mut longest_round = Duration::ZERO;
    let setup_done = Instant::now();
    while cfg.refiner != Refiner::None
        && n > 0
        && soc > lb
        && Instant::now() + longest_round < deadline
        && cfg.max_iterations.is_none_or(|m| stats.iterations < m as u64)
    {
        let round_began = Instant::now();
        let room = cfg.max_iterations.map_or(batch as u64, |m| m as u64 - stats.iterations);
        let jobs: Vec<Job> = (0..batch.min(room as usize))
            .map(|_| {
                let rule = rules.pick(&mut rng);
                let size_arm = size_choice.pick(&mut rng);
                let ctx = Context {
                    adj: &state.adj,
                    table: &state.table,
                    paths: &state.paths,
                    dist: &state.dist,
                    junctions: &junctions,
                };
                let group = focus.next().unwrap_or_else(|| {
                    neighbourhood::select(RULES[rule], &ctx, sizes[size_arm].max(1), &mut tabu, &mut rng)
                });
                Job { rule, size_arm, group, seed: rand::Rng::random(&mut rng) }
            })
            .collect();
        let outcomes: Vec<Outcome> = {
            let (first, rest) = jobs.split_first().map_or((None, &[][..]), |(f, r)| (Some(f), r));
            let run_rest = |workers: &mut Vec<State>| -> Vec<Outcome> {
                workers.par_iter_mut().zip(rest.par_iter()).map(|(w, job)| w.attempt(job, cfg)).collect()
            };
            match first {
                Some(job) if rest.is_empty() => vec![state.attempt(job, cfg)],
                Some(job) => {
                    let (a, mut b) = rayon::join(|| state.attempt(job, cfg), || run_rest(&mut workers));
                    b.insert(0, a);
                    b
                }
                None => Vec::new(),
            }
        };
        let mut changed: HashSet<usize> = HashSet::new();
        for (job, out) in jobs.iter().zip(outcomes) {
            stats.iterations += 1;
            stats.add(&out.stats);
            let mut gain = 0;
            if let Some(new) = out.new {
                let fits = changed.is_empty() || {
                    // planned against the round's starting plan: it must still fit the results
                    // merged before it
                    !job.group.iter().any(|r| changed.contains(r)) && state.fits(&job.group, &new)
                };
                if fits {
                    gain = out.old_cost - group_cost(&new);
                    for w in std::iter::once(&mut state).chain(workers.iter_mut()) {
                        w.replace(&job.group, &new);
                    }
                    changed.extend(job.group.iter().copied());
                } else {
                    stats.merge_conflicts += 1;
                }
            }
            soc -= gain;
            // a bigger group costs proportionally more: reward the gain per freed robot
            let reward = gain as f64 / job.group.len().max(1) as f64;
            rules.update(job.rule, reward);
            size_choice.update(job.size_arm, reward);
            if gain > 0 {
                stats.accepted += 1;
                stats.accepted_by_rule[job.rule] += 1;
                match cfg.refiner {
                    Refiner::Qubo => stats.qubo_improved_soc += gain,
                    _ => stats.pp_improved_soc += gain,
                }
            }
        }
        longest_round = longest_round.max(round_began.elapsed());
    }
    let rounds_done = Instant::now();
    for w in &workers {
        state.searches += w.searches;
        state.searches_failed += w.searches_failed;
        state.expansions += w.expansions;
    }
    stats.soc_final = state.soc();
    stats.searches = state.searches;
    stats.searches_failed = state.searches_failed;
    stats.expansions = state.expansions;
    let mut out: Vec<Vec<Pos>> =
        state.paths.iter().map(|p| p.iter().map(|&c| state.grid.pos(c as usize)).collect()).collect();
    crate::classical::pad_paths(&mut out);
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    tracing::debug!(
        "refine: setup {:.1} ms, {} iterations (longest round {:.1} ms), ended {:.1} ms before the deadline, finished in {:.1} ms",
        ms(setup_done - began),
        stats.iterations,
        ms(longest_round),
        ms(deadline.saturating_duration_since(rounds_done))
            - ms(rounds_done.saturating_duration_since(deadline)),
        ms(rounds_done.elapsed())
    );
    (out, stats)
}

/// The neighbourhoods of `focus` (robots below `n`, each once, in the order given) in groups of
/// at most `size`.
fn focus_groups(focus: &[usize], n: usize, size: usize) -> Vec<Vec<usize>> {
    let mut seen = HashSet::new();
    let robots: Vec<usize> = focus.iter().copied().filter(|&r| r < n && seen.insert(r)).collect();
    robots.chunks(size.max(1)).map(<[usize]>::to_vec).collect()
}

/// Candidates, selection QUBO, solve: the group's new paths in group order (never worse than
/// `old`, which is always a candidate, nor than a complete prioritised pass, which is one
/// selection of candidates).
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
    let mut best_pp = group_cost(old);
    let index: Vec<(usize, usize)> = {
        let mut v: Vec<(usize, usize)> = group.iter().enumerate().map(|(i, &r)| (r, i)).collect();
        v.sort_unstable();
        v
    };
    let old_of = |r: usize| -> Vec<u32> {
        index.binary_search_by_key(&r, |&(x, _)| x).map_or_else(|_| Vec::new(), |k| old[index[k].1].clone())
    };
    // valid choices to start from: the old paths, and each complete prioritised pass
    let mut starts: Vec<Vec<usize>> = vec![vec![0; group.len()]];
    for _ in 0..cfg.pp_orders.max(1) {
        let mut order: Vec<usize> = (0..group.len()).collect();
        order.shuffle(rng);
        let robots: Vec<usize> = order.iter().map(|&i| group[i]).collect();
        let pass = state.pass(&robots, true, &old_of);
        let complete = pass.complete();
        if complete {
            best_pp = best_pp.min(pass.paths.iter().flatten().map(|p| p.len() as u64 - 1).sum());
        }
        let mut choice = vec![0; group.len()];
        for (k, p) in pass.paths.into_iter().enumerate() {
            if let Some(p) = p {
                let i = order[k];
                add(&mut candidates, i, p.clone());
                choice[i] = candidates[i].iter().position(|c| *c == p).unwrap_or(0);
            }
        }
        if complete {
            starts.push(choice);
        }
    }
    if cfg.shortest_candidates {
        for (i, &r) in group.iter().enumerate() {
            if let Some(p) = state.shortest(r) {
                add(&mut candidates, i, p);
            }
        }
    }
    let sel = path_select::select(
        &candidates,
        &starts,
        cfg.rules,
        cfg.solver,
        rand::Rng::random(rng),
        cfg.reads,
        cfg.sweeps,
    );
    stats.qubo_vars_max = stats.qubo_vars_max.max(sel.vars as u64);
    match sel.solver {
        Some("exact") => stats.qubo_solves[0] += 1,
        Some("sa") => stats.qubo_solves[1] += 1,
        Some(_) => stats.qubo_solves[2] += 1,
        None => stats.qubo_presolved += 1,
    }
    let chosen: Vec<Vec<u32>> =
        sel.choice.iter().enumerate().map(|(i, &k)| std::mem::take(&mut candidates[i][k])).collect();
    let cost = group_cost(&chosen);
    if cost < best_pp {
        stats.qubo_beat_pp += 1;
        stats.qubo_beyond_pp_soc += best_pp - cost;
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checker;
    use crate::classical::{LacamLimits, LacamResult, lacam};
    use rand::Rng;

    /// A 16x16 map with 15% random obstacles and `n` robots with distinct starts and goals in
    /// its largest connected part, and LaCAM's first plan for it.
    fn instance(n: usize, seed: u64) -> (Grid, Vec<Pos>, Vec<Pos>, Vec<Vec<Pos>>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let free: Vec<bool> = (0..256).map(|_| rng.random::<f64>() >= 0.15).collect();
        let grid = Grid::from_free(16, 16, free);
        let biggest = (0..256)
            .filter(|&c| grid.is_free_id(c))
            .map(|c| DistanceTable::from_target(&grid, c))
            .max_by_key(|t| (0..256).filter(|&x| t.distance(x).is_some()).count())
            .map(|t| (0..256).filter(|&x| t.distance(x).is_some()).collect::<Vec<_>>())
            .unwrap_or_default();
        let mut a = biggest.clone();
        let mut b = biggest;
        a.shuffle(&mut rng);
        b.shuffle(&mut rng);
        let starts: Vec<Pos> = a[..n].iter().map(|&c| grid.pos(c)).collect();
        let goals: Vec<Pos> = b[..n].iter().map(|&c| grid.pos(c)).collect();
        let limits =
            LacamLimits { time_limit: None, max_nodes: Some(1_000_000), seed, swap: true, rotations: true };
        let LacamResult::Solved(first) = lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits) else {
            panic!("LaCAM did not solve the test instance");
        };
        (grid, starts, goals, first.paths)
    }

    fn run(refiner: Refiner, seed: u64, iterations: usize) -> (Vec<Vec<Pos>>, LnsStats, u64) {
        run_batched(refiner, seed, iterations, 1)
    }

    fn run_batched(
        refiner: Refiner,
        seed: u64,
        iterations: usize,
        batch: usize,
    ) -> (Vec<Vec<Pos>>, LnsStats, u64) {
        run_with(refiner, Encoding::Path, seed, iterations, batch)
    }

    fn run_with(
        refiner: Refiner,
        encoding: Encoding,
        seed: u64,
        iterations: usize,
        batch: usize,
    ) -> (Vec<Vec<Pos>>, LnsStats, u64) {
        let (grid, starts, goals, first) = instance(60, seed);
        let distances = DistanceCache::new();
        let inst =
            Instance { grid: &grid, distances: &distances, starts: &starts, goals: &goals, start_times: &[] };
        let cfg = LnsConfig {
            refiner,
            encoding,
            seed,
            max_iterations: Some(iterations),
            batch,
            ..LnsConfig::default()
        };
        let far = Instant::now() + std::time::Duration::from_secs(3600);
        let (paths, stats) = refine(&inst, &first, &cfg, far);
        let report = checker::check(&grid, &starts, &goals, &paths);
        assert!(report.feasible, "{}: {}", refiner.name(), report.summary(3));
        let soc = report.metrics.map_or(u64::MAX, |m| m.soc);
        (paths, stats, soc)
    }

    #[test]
    fn a_focus_frees_exactly_its_robots_first() {
        let (grid, starts, goals, first) = instance(60, 11);
        let distances = DistanceCache::new();
        let inst =
            Instance { grid: &grid, distances: &distances, starts: &starts, goals: &goals, start_times: &[] };
        // the robots whose paths are longest: the ones with the most to gain
        let mut focus: Vec<usize> = (0..starts.len()).collect();
        focus.sort_by_key(|&r| std::cmp::Reverse(path_cost(&first[r], goals[r])));
        focus.truncate(6);
        let cfg =
            LnsConfig { seed: 11, max_iterations: Some(1), focus: focus.clone(), ..LnsConfig::default() };
        let far = Instant::now() + std::time::Duration::from_secs(3600);
        let (paths, stats) = refine(&inst, &first, &cfg, far);
        assert_eq!(stats.iterations, 1);
        let report = checker::check(&grid, &starts, &goals, &paths);
        assert!(report.feasible, "{}", report.summary(3));
        assert!(stats.soc_final <= stats.soc_first);
        for r in (0..starts.len()).filter(|r| !focus.contains(r)) {
            assert_eq!(
                path_cost(&paths[r], goals[r]),
                path_cost(&first[r], goals[r]),
                "robot {r} outside the focus kept its path"
            );
            let cost = path_cost(&first[r], goals[r]) as usize;
            assert_eq!(paths[r][..=cost], first[r][..=cost], "robot {r} outside the focus kept its path");
        }
        assert_eq!(focus_groups(&[3, 1, 3, 99, 2, 0], 10, 2), vec![vec![3, 1], vec![2, 0]]);
    }

    #[test]
    fn refinement_is_valid_lowers_the_sum_of_costs_and_reports_it() {
        for refiner in [Refiner::Pp, Refiner::Qubo] {
            let (_, stats, soc) = run(refiner, 5, 300);
            assert_eq!(stats.iterations, 300, "{}", refiner.name());
            assert_eq!(soc, stats.soc_final, "{}: the checker's SoC is the reported one", refiner.name());
            assert!(stats.soc_final < stats.soc_first, "{}: {stats:?}", refiner.name());
            let gain = stats.soc_first - stats.soc_final;
            match refiner {
                Refiner::Qubo => {
                    assert_eq!(stats.qubo_improved_soc, gain, "every gain came from a QUBO choice")
                }
                _ => assert_eq!(stats.pp_improved_soc, gain),
            }
        }
        let (_, none, _) = run(Refiner::None, 5, 300);
        assert_eq!((none.iterations, none.soc_final), (0, none.soc_first));
    }

    /// The space-time-cell move: valid plans (checked in `run_with`), a lower sum of costs, all
    /// of it from accepted QUBO moves, and every accepted move came from an annealed window
    /// that beat the old one.
    #[test]
    fn cell_windows_refine_validly_and_report_their_gain() {
        for batch in [1, 3] {
            let (_, stats, soc) = run_with(Refiner::Qubo, Encoding::Cells, 5, 200, batch);
            assert_eq!(stats.iterations, 200);
            assert_eq!(soc, stats.soc_final);
            assert!(stats.soc_final < stats.soc_first, "{stats:?}");
            assert_eq!(stats.qubo_improved_soc, stats.soc_first - stats.soc_final);
            assert!(stats.cells_window_improved >= stats.accepted, "{stats:?}");
            assert!(stats.qubo_solves[0] + stats.qubo_solves[1] > 0, "{stats:?}");
        }
    }

    #[test]
    fn same_seed_same_plan_whatever_the_thread_count() {
        let pool =
            |t: usize| rayon::ThreadPoolBuilder::new().num_threads(t).build().map_err(|e| e.to_string());
        for batch in [1, 3] {
            let one = pool(1).map(|p| p.install(|| run_batched(Refiner::Qubo, 9, 150, batch)));
            let two = pool(2).map(|p| p.install(|| run_batched(Refiner::Qubo, 9, 150, batch)));
            let (Ok(one), Ok(two)) = (one, two) else { panic!("no thread pool") };
            assert_eq!(one.0, two.0, "batch {batch}");
            assert_eq!(one.1, two.1, "batch {batch}");
            let one = pool(1).map(|p| p.install(|| run_with(Refiner::Qubo, Encoding::Cells, 9, 60, batch)));
            let two = pool(2).map(|p| p.install(|| run_with(Refiner::Qubo, Encoding::Cells, 9, 60, batch)));
            let (Ok(one), Ok(two)) = (one, two) else { panic!("no thread pool") };
            assert_eq!(one.0, two.0, "cells, batch {batch}");
            assert_eq!(one.1, two.1, "cells, batch {batch}");
        }
    }

    /// Under the fleet's rules: the plan in (LaCAM's, carried out in its order) follows nobody,
    /// and neither does any refined plan, which still improves; the same plan refined under the
    /// standard rules does follow.
    #[test]
    fn refinement_under_the_fleets_rules_never_follows_and_improves() {
        let (grid, starts, goals, _) = instance(60, 7);
        let limits = LacamLimits {
            time_limit: None,
            max_nodes: Some(1_000_000),
            seed: 7,
            swap: true,
            rotations: false,
        };
        let LacamResult::Solved(first) = lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits) else {
            panic!("LaCAM did not solve the test instance");
        };
        let Some(carried) =
            crate::classical::OrderedPlan::new(first.paths).carried_out(&vec![0; starts.len()])
        else {
            panic!("a rotation-free plan stopped");
        };
        assert!(checker::following(&carried).is_empty());
        let distances = DistanceCache::new();
        let inst =
            Instance { grid: &grid, distances: &distances, starts: &starts, goals: &goals, start_times: &[] };
        let far = Instant::now() + std::time::Duration::from_secs(3600);
        for refiner in [Refiner::Pp, Refiner::Qubo] {
            let cfg = LnsConfig {
                refiner,
                seed: 7,
                max_iterations: Some(300),
                rules: Rules::NoFollowing,
                ..LnsConfig::default()
            };
            let (paths, stats) = refine(&inst, &carried, &cfg, far);
            let report = checker::check(&grid, &starts, &goals, &paths);
            assert!(report.feasible, "{}: {}", refiner.name(), report.summary(3));
            assert_eq!(checker::following(&paths), vec![], "{}", refiner.name());
            assert!(stats.soc_final < stats.soc_first, "{}: {stats:?}", refiner.name());
        }
        let standard = LnsConfig { seed: 7, max_iterations: Some(300), ..LnsConfig::default() };
        let (paths, _) = refine(&inst, &carried, &standard, far);
        assert!(!checker::following(&paths).is_empty(), "the standard rules let robots follow");
    }

    /// Rounds of several neighbourhoods planned side by side: the merged plan is valid (the
    /// checker runs in `run_batched`), improves, and the iteration count is exact.
    #[test]
    fn batched_rounds_stay_valid_and_improve() {
        for refiner in [Refiner::Pp, Refiner::Qubo] {
            let (_, stats, soc) = run_batched(refiner, 4, 301, 4);
            assert_eq!(stats.iterations, 301, "{}", refiner.name());
            assert_eq!(soc, stats.soc_final, "{}", refiner.name());
            assert!(stats.soc_final < stats.soc_first, "{}: {stats:?}", refiner.name());
            assert_eq!(stats.qubo_improved_soc + stats.pp_improved_soc, stats.soc_first - stats.soc_final);
        }
    }
}
