//! qfleet-common: everything qfleet does that needs no network.
//!
//! Data flows one way through these modules, and no module reaches back up the chain:
//!
//! scenario ([`scenario`], [`mapfile`]) -> map ([`grid`], [`distance`]) -> window encoding
//! ([`mapf`]) -> QUBO ([`qubo`]) -> solver ([`solver`]) -> decode/repair and the windowed
//! planner ([`planner`], with the classical planners of [`classical`] as yardstick and safety
//! net) -> validated plan ([`solution`], [`checker`]) -> wire messages ([`wire`]); [`protocol`] holds
//! the rules the fleet's machines share (timing, drop reports).

pub mod checker;
pub mod classical;
pub mod distance;
pub mod error;
pub mod fleet;
pub mod grid;
pub mod lifelong;
pub mod lns;
pub mod mapf;
pub mod mapfile;
pub mod planner;
pub mod protocol;
pub mod qubo;
pub mod render;
pub mod scenario;
pub mod solution;
pub mod solver;
pub mod stats;
pub mod wire;

pub use grid::{CellId, Grid, Pos};
