//! The anytime whole-scenario planner: LaCAM's first solution as soon as it is found, then
//! large-neighbourhood refinement (QUBO path selection, prioritised re-planning, or none) until
//! the budget, and the best checked plan out.

use crate::checker;
use crate::classical::{LacamLimits, LacamResult, Time, lacam_with_start_times};
use crate::distance::DistanceCache;
use crate::grid::{Grid, Pos};
use crate::lns::{self, LnsConfig, LnsStats};
use std::time::{Duration, Instant};

/// Settings of [`plan_anytime`].
#[derive(Clone, Debug)]
pub struct AnytimeConfig {
    /// The whole plan's budget: first solution and refinement together.
    pub time_limit: Duration,
    pub seed: u64,
    /// Refinement settings (`lns.refiner` picks QUBO, prioritised or none).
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
    let limits = LacamLimits {
        time_limit: Some(cfg.time_limit),
        max_nodes: None,
        seed: cfg.seed,
        swap: cfg.swap,
        rotations: true,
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
    let first_solution_ms = started.elapsed().as_secs_f64() * 1000.0;
    let inst = lns::Instance { grid, distances: &distances, starts, goals, start_times };
    let lns_cfg = LnsConfig { seed: cfg.seed, ..cfg.lns.clone() };
    let (refined, stats) = lns::refine(&inst, &first.paths, &lns_cfg, deadline);
    // the refined plan is the one that leaves; LaCAM's is checked (after the budget, so the
    // check costs no refinement time) only when the refined one fails
    let paths = if checker::check_feasibility(grid, starts, goals, &refined).feasible {
        refined
    } else {
        let report = checker::check_feasibility(grid, starts, goals, &first.paths);
        if !report.feasible {
            return unsolved(format!("LaCAM's plan failed the checker: {}", report.summary(3)), first.nodes);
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
