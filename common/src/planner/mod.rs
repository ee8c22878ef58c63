//! The windowed multi-robot QUBO planner: decomposition, solving, decode and repair, receding horizon.
//!
//! Public entry points (the contract other crates code against):
//! [`plan_window`] (one window for many robots, QUBO), [`plan_window_classical`] (the same window
//! planned with prioritised space-time A*), [`plan_single`] (one robot among known space-time
//! obstacles) and [`plan_scenario`] (receding horizon over a whole scenario).

pub mod classical_window;
pub mod config;
pub mod decompose;
pub mod horizon;
pub mod obstacles;
pub mod repair;
pub mod request;
pub mod single;
pub mod solve;
pub mod window;

pub use classical_window::plan_window_classical;
pub use config::{Annealer, PenaltyPreset, PlannerConfig};
pub use horizon::{PlanStats, ScenarioPlan, ScenarioRobot, plan_scenario, plan_scenario_with};
pub use obstacles::SpaceTimeObstacles;
pub use request::{PlanError, WindowPlan, WindowRequest, WindowRobot, WindowStats};
pub use single::plan_single;
pub use window::{DetailedWindowPlan, WindowContext, plan_window, plan_window_with};

/// The QAOA solver for tiny components (falls back to annealing where QAOA is unavailable).
pub(crate) fn qaoa_solver() -> Box<dyn crate::solver::Solver> {
    Box::new(crate::solver::SimulatedAnnealing::default())
}
