//! The window request a caller hands to the planner, the validated plan it gets back, errors,
//! and the two gates every window planner passes: the request's validation before planning
//! and the checker's verdict on the plan after it.

use super::config::PlannerConfig;
use crate::checker::check_window_with_static;
use crate::distance::{DistanceCache, UNREACHABLE};
use crate::grid::{Grid, Pos};
use std::collections::HashMap;

/// One robot taking part in a window: where it is now and where it must end up.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct WindowRobot {
    pub id: u32,
    pub pos: Pos,
    pub goal: Pos,
}

/// One planning window: the robots' current cells, goals and the cells nobody may enter.
#[derive(Clone, Copy, Debug)]
pub struct WindowRequest<'a> {
    pub grid: &'a Grid,
    pub distances: &'a DistanceCache,
    pub robots: &'a [WindowRobot],
    /// Cells blocked for the whole window (dead robots, robots about to appear, ...).
    pub static_obstacles: &'a [Pos],
    /// Index of the window, mixed into the solver seed.
    pub window_index: u64,
}

/// Counters and sizes of one window solve.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct WindowStats {
    /// The paper's count: grid cells x window steps x robots.
    pub variables_full: usize,
    /// Position variables kept by the pruning rule (all robots, before any fixing).
    pub variables_kept: usize,
    /// Position variables that went into QUBOs (robots not fixed to their classical path).
    pub variables_in_qubo: usize,
    /// Robots fixed to a classical path that already costs their own lower bound.
    pub robots_fixed: usize,
    /// Auxiliary swap-product variables added on top of the kept ones.
    pub variables_aux: usize,
    /// Linear plus quadratic terms over all components.
    pub qubo_terms: usize,
    /// Independent QUBO components the window split into.
    pub components: usize,
    /// Extra solve attempts after the first.
    pub retries: usize,
    /// Times the pruning slack was widened.
    pub widenings: usize,
    /// Robots re-planned by space-time A* after the QUBO answer was rejected.
    pub repairs: usize,
    /// Components where a solver sample beat the warm starts (strictly lower energy).
    pub solver_improved: usize,
    /// The window was planned classically (prioritised window plan) instead of by the QUBO or
    /// the backbone.
    pub classical: bool,
    /// The QUBO's window was valid, strictly cheaper than the backbone's steps by the window
    /// cost, and committed.
    pub qubo_won: bool,
    /// The backbone's steps were committed (the QUBO's window was not strictly cheaper, or was
    /// not run).
    pub backbone_committed: bool,
    /// The livelock detector handed this window to the backbone; the QUBO was not run.
    pub forced_backbone: bool,
    /// A new LaCAM search ran for this window (the robots were not on the kept plan).
    pub lacam_run: bool,
    /// LaCAM found no plan; the backbone steps are PIBT's.
    pub pibt_backbone: bool,
    /// Why LaCAM found no plan, when it did not.
    pub backbone_failure: Option<String>,
    /// Window cost (see [`crate::planner::window`]) of the backbone's steps and of the
    /// committed window.
    pub backbone_cost: f64,
    pub committed_cost: f64,
    /// Wall time spent inside QUBO solvers.
    pub solver_ms: f64,
    /// Wall time of the whole window.
    pub total_ms: f64,
}

/// A validated window plan: `paths[r]` belongs to `robots[r]` and has `window + 1` cells.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowPlan {
    pub paths: Vec<Vec<Pos>>,
    pub stats: WindowStats,
}

/// Why a window (or a scenario) could not be planned.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("robot {id} stands on {pos}, which is outside the map or blocked")]
    BadStart { id: u32, pos: Pos },
    #[error("robot {id} has goal {pos}, which is outside the map or blocked")]
    BadGoal { id: u32, pos: Pos },
    #[error("robot {id} cannot reach its goal {goal} from {pos}")]
    Unreachable { id: u32, pos: Pos, goal: Pos },
    #[error("robots {a} and {b} both stand on {pos}")]
    SharedStart { a: u32, b: u32, pos: Pos },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("no valid plan found for the window: {0}")]
    NoPlan(String),
    #[error(transparent)]
    Solver(#[from] crate::solver::SolveError),
}

/// Reject requests no planner can serve: robots off the map, on walls, sharing a cell, or with
/// unreachable goals.
pub(crate) fn validate_request(req: &WindowRequest) -> Result<(), PlanError> {
    let mut seen: HashMap<Pos, u32> = HashMap::new();
    for r in req.robots {
        if !req.grid.is_free(r.pos) {
            return Err(PlanError::BadStart { id: r.id, pos: r.pos });
        }
        if !req.grid.is_free(r.goal) {
            return Err(PlanError::BadGoal { id: r.id, pos: r.goal });
        }
        if let Some(&other) = seen.get(&r.pos) {
            return Err(PlanError::SharedStart { a: other, b: r.id, pos: r.pos });
        }
        seen.insert(r.pos, r.id);
        if req.distances.to_goal(req.grid, r.goal).get(req.grid.index(r.pos)) == UNREACHABLE {
            return Err(PlanError::Unreachable { id: r.id, pos: r.pos, goal: r.goal });
        }
    }
    Ok(())
}

/// The final gate: shape and checker verdict. Every plan leaving the planner passes here.
pub(crate) fn checked(
    req: &WindowRequest,
    cfg: &PlannerConfig,
    plan: WindowPlan,
) -> Result<WindowPlan, PlanError> {
    let shape_ok = plan.paths.len() == req.robots.len()
        && plan.paths.iter().zip(req.robots).all(|(p, r)| p.len() == cfg.window + 1 && p[0] == r.pos);
    if !shape_ok {
        return Err(PlanError::NoPlan("window paths have the wrong shape".into()));
    }
    let report = check_window_with_static(req.grid, &plan.paths, req.static_obstacles);
    if !report.feasible {
        return Err(PlanError::NoPlan(format!("window failed validation: {}", report.summary(3))));
    }
    Ok(plan)
}
