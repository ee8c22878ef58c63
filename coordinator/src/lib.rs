//! qfleet-coordinator: offline planning, validation and QUBO tools, and the fleet coordinator.
//!
//! [`plan`], [`plan_qubo`], [`lifelong`], [`validate`] and [`qubo`] are the offline commands (with [`source`]
//! reading what they plan, and [`outcome`] what a solver of `plan` hands back); [`serve`] is the
//! fleet coordinator, whose decisions live in the pure
//! state machine [`machine`] so the deterministic simulator can drive it without Zenoh.

pub mod lifelong;
pub mod outcome;
pub mod plan;
pub mod plan_args;
pub mod plan_qubo;
pub mod qubo;
pub mod serve;
pub mod source;
pub mod validate;

pub use serve::machine;
pub use serve::stats;
