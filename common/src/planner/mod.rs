//! The windowed multi-robot QUBO planner: decomposition, solving, decode and repair, receding horizon.
//!
//! Public entry points (the contract other crates code against):
//! [`plan_window`] (one window for many robots, QUBO), [`plan_window_classical`] (the same window
//! planned with prioritised space-time A*), [`plan_single`] (one robot among known space-time
//! obstacles) and [`plan_scenario`] (receding horizon over a whole scenario).

pub mod config;
pub mod obstacles;
pub mod request;
pub mod single;
pub mod window;

pub use config::{Annealer, PenaltyPreset, PlannerConfig};
pub use obstacles::SpaceTimeObstacles;
pub use request::{PlanError, WindowPlan, WindowRequest, WindowRobot, WindowStats};
pub use single::plan_single;
pub use window::{plan_window, plan_window_classical};
