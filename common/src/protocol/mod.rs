//! The fleet protocol both machines keep, coordinator and agent alike, with no network in it:
//! the fleet's [`timing`] (tick, lead, silence and what follows from them), and how a machine
//! reports the messages it drops ([`drops`]).

pub mod drops;
pub mod timing;

pub use drops::DropLog;
pub use timing::{FleetTiming, TimingError, TimingFlags};

/// Log levels of the machines' log lines (the drivers hand them to `tracing`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Debug,
    Info,
    Warn,
}
