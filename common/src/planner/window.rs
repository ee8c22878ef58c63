//! One planning window for many robots: encode, decompose, solve, decode, validate, repair.

use super::config::PlannerConfig;
use super::request::{PlanError, WindowPlan, WindowRequest};

/// Plan one window with the QUBO; the returned paths are validated.
pub fn plan_window(req: &WindowRequest, cfg: &PlannerConfig) -> Result<WindowPlan, PlanError> {
    let _ = (req, cfg);
    Err(PlanError::NoPlan("the QUBO window planner is being built".into()))
}

/// Plan one window with prioritised space-time A* (the classical safety net); validated.
pub fn plan_window_classical(req: &WindowRequest, cfg: &PlannerConfig) -> Result<WindowPlan, PlanError> {
    let _ = (req, cfg);
    Err(PlanError::NoPlan("the classical window planner is being built".into()))
}
