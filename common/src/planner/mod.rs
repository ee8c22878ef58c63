//! The windowed multi-robot QUBO planner: decomposition, solving, decode and repair, receding horizon.
//!
//! Public entry points (the contract other crates code against):
//! [`plan_window`] / [`plan_window_with`] (one window for many robots: the QUBO against the
//! backbone's steps along a complete LaCAM plan), [`plan_window_backbone`] (the backbone's steps
//! alone, the fallback), [`plan_window_classical`] (the same window planned with prioritised
//! space-time A*), [`plan_single`] (one robot among known space-time
//! obstacles), [`plan_scenario`] (receding horizon over a whole scenario) and [`plan_anytime`]
//! (LaCAM's first solution refined by QUBO large-neighbourhood search); [`plan_window_rolling`]
//! (a lifelong fleet's window: fleet-rule PIBT steps from where the robots are).

pub mod anytime;
pub mod backbone;
pub mod classical_window;
pub mod config;
pub mod decompose;
pub mod horizon;
pub mod living;
pub mod obstacles;
pub mod repair;
pub mod request;
pub mod rolling;
pub(crate) mod seed;
pub mod single;
pub mod solve;
pub mod window;

pub use anytime::{AnytimeConfig, AnytimePlan, plan_anytime};
pub use backbone::{Backbone, BackboneSource, LivingStats, REPLAN_CAUSES};
pub use classical_window::plan_window_classical;
pub use config::{Annealer, PenaltyPreset, PlannerConfig};
pub use horizon::{PlanStats, ScenarioPlan, ScenarioRobot, plan_scenario, plan_scenario_with};
pub use obstacles::SpaceTimeObstacles;
pub use request::{PlanError, WindowPlan, WindowRequest, WindowRobot, WindowStats};
pub use rolling::{RollingMemory, plan_window_rolling};
pub use single::plan_single;
pub use window::{DetailedWindowPlan, WindowContext, plan_window, plan_window_backbone, plan_window_with};

/// The solver for a component of `n` variables: simulated QAOA for tiny ones when chosen, exact
/// enumeration up to the exact limit, simulated annealing above. `beta_range` overrides the
/// annealer's temperatures (warm starts use a range scaled to the hard weight).
pub(crate) fn solver_for(
    n: usize,
    cfg: &PlannerConfig,
    beta_range: Option<(f64, f64)>,
) -> Box<dyn crate::solver::Solver> {
    let exact_limit = cfg.exact_limit.min(30);
    if cfg.annealer == Annealer::Qaoa && n <= solve::QAOA_LIMIT {
        Box::new(crate::solver::Qaoa::default())
    } else if n <= exact_limit {
        Box::new(crate::solver::ExactSolver { limit: exact_limit })
    } else {
        Box::new(crate::solver::SimulatedAnnealing { beta_range })
    }
}
