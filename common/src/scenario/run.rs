//! The `[run]` and `[[faults]]` sections of a scenario file: how a multi-process fleet run is
//! scripted (tick length, limits, and faults injected at given ticks).

use serde::{Deserialize, Serialize};

/// `[run]`: settings for `qfleet-scenario run`; every key optional, command-line flags win.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Length of one tick of the global clock, in milliseconds.
    pub tick_ms: Option<u64>,
    /// Stop the run after this many ticks even if robots have not arrived.
    pub max_ticks: Option<u64>,
}

/// One `[[faults]]` entry: `action` (e.g. `kill-coordinator`, `kill-agent:3`) applied at `tick`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSection {
    pub action: String,
    pub tick: u64,
}
