//! The fleet protocol both machines keep, coordinator and agent alike, with no network in it:
//! the fleet's [`timing`] (tick, lead, silence and what follows from them), what a machine
//! knows of the other members and the trust and "where may a stopped robot be" rules
//! ([`peers`]), when it asks the network again for a member's tokens ([`token_asks`]), and
//! how it reports the messages it drops ([`drops`], [`Dropped`]).

pub mod drops;
pub mod peers;
pub mod timing;
pub mod token_asks;

pub use drops::DropLog;
pub use peers::{Liveness, PeerBook};
pub use timing::{FleetTiming, TimingError, TimingFlags};
pub use token_asks::{TokenAsks, TokenOwner};

/// Log levels of the machines' log lines (the drivers hand them to `tracing`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Debug,
    Info,
    Warn,
}

/// A payload that could not be taken as a message (undecodable, oversized, of another schema
/// version, or naming another robot than its key): counted and dropped by the machine.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dropped {
    /// The key expression it came on.
    pub key: String,
    pub reason: String,
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "dropped a message on {}: {}", self.key, self.reason)
    }
}
