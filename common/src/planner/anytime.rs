//! The anytime whole-scenario planner: LaCAM's first solution as soon as it is found, then
//! large-neighbourhood refinement (QUBO path selection, prioritised re-planning, or none) until
//! the budget, and the best checked plan out.
//!
//! Under the fleet's rules ([`Rules::NoFollowing`] in the refinement settings) LaCAM's plan is
//! made rotation-free and carried out in its order first (so no robot follows another), and
//! the refinement keeps those rules: the plan out is one a fleet carries out tick for tick.

use crate::checker;
use crate::classical::{LacamLimits, LacamResult, OrderedPlan, Time, lacam_with_start_times, path_cost};
use crate::distance::DistanceCache;
use crate::grid::{Grid, Pos};
use crate::lns::{self, LnsConfig, LnsStats, Rules};
use std::time::{Duration, Instant};

/// Settings of [`plan_anytime`].
#[derive(Clone, Debug)]
pub struct AnytimeConfig {
    /// The whole plan's budget: first solution and refinement together.
    pub time_limit: Duration,
    pub seed: u64,
    /// Refinement settings (`lns.refiner` picks QUBO, prioritised or none; `lns.rules` the
    /// rules every plan keeps).
    pub lns: LnsConfig,
    /// PIBT's swap technique inside LaCAM.
    pub swap: bool,
}

impl Default for AnytimeConfig {
    fn default() -> Self {
        AnytimeConfig { time_limit: Duration::from_secs(3), seed: 0, lns: LnsConfig::default(), swap: true }
    }
}

/// The result of [`plan_anytime`].
#[derive(Clone, Debug)]
pub struct AnytimePlan {
    /// `paths[r][t]`, padded; empty when not solved.
    pub paths: Vec<Vec<Pos>>,
    pub solved: bool,
    /// Why not, when not solved.
    pub reason: Option<String>,
    pub first_solution_ms: f64,
    pub soc_first: u64,
    pub lacam_nodes: usize,
    pub stats: LnsStats,
}

/// Plan every robot from `starts` to `goals` (robot `r` waiting on its start until
/// `start_times[r]`), refining until `cfg.time_limit`. Every returned plan passed the checker.
pub fn plan_anytime(
    grid: &Grid,
    starts: &[Pos],
    goals: &[Pos],
    start_times: &[Time],
    cfg: &AnytimeConfig,
) -> AnytimePlan {
    let started = Instant::now();
    let deadline = started + cfg.time_limit;
    let distances = DistanceCache::new();
    let fleet = cfg.lns.rules == Rules::NoFollowing;
    let limits = LacamLimits {
        time_limit: Some(cfg.time_limit),
        max_nodes: None,
        seed: cfg.seed,
        swap: cfg.swap,
        rotations: !fleet,
    };
    let unsolved = |reason: String, nodes: usize| AnytimePlan {
        paths: Vec::new(),
        solved: false,
        reason: Some(reason),
        first_solution_ms: 0.0,
        soc_first: 0,
        lacam_nodes: nodes,
        stats: LnsStats::default(),
    };
    let first = match lacam_with_start_times(grid, &distances, starts, goals, start_times, &limits) {
        LacamResult::Solved(s) => s,
        LacamResult::Unsolvable { reason, nodes } => return unsolved(format!("unsolvable: {reason}"), nodes),
        LacamResult::GaveUp { nodes } => {
            return unsolved(format!("no solution found within {} ms", cfg.time_limit.as_millis()), nodes);
        }
    };
    let mut first = first;
    if fleet {
        match OrderedPlan::new(first.paths).carried_out(&vec![0; starts.len()]) {
            Some(paths) => {
                first.soc = paths.iter().zip(goals).map(|(p, &g)| path_cost(p, g)).sum();
                first.paths = paths;
            }
            None => return unsolved("LaCAM's plan has a rotation".into(), first.nodes),
        }
    }
    let first_solution_ms = started.elapsed().as_secs_f64() * 1000.0;
    let inst = lns::Instance { grid, distances: &distances, starts, goals, start_times };
    let lns_cfg = LnsConfig { seed: cfg.seed, ..cfg.lns.clone() };
    let (refined, stats) = lns::refine(&inst, &first.paths, &lns_cfg, deadline);
    // the refined plan is the one that leaves; LaCAM's is checked (after the budget, so the
    // check costs no refinement time) only when the refined one fails
    let valid = |paths: &[Vec<Pos>]| -> Result<(), String> {
        let report = checker::check_feasibility(grid, starts, goals, paths);
        if !report.feasible {
            return Err(report.summary(3));
        }
        match checker::following(paths).first() {
            Some((t, r, s)) if fleet => Err(format!("robot {r} follows robot {s} at tick {t}")),
            _ => Ok(()),
        }
    };
    let paths = if valid(&refined).is_ok() {
        refined
    } else {
        if let Err(why) = valid(&first.paths) {
            return unsolved(format!("LaCAM's plan failed the checker: {why}"), first.nodes);
        }
        first.paths
    };
    AnytimePlan {
        paths,
        solved: true,
        reason: None,
        first_solution_ms,
        soc_first: first.soc,
        lacam_nodes: first.nodes,
        stats,
    }
}
