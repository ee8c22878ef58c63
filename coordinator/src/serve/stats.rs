//! Counters the coordinator keeps and writes to `--stats-out` when it stops.

use serde::Serialize;
use std::path::Path;

/// Everything counted during a serve run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stats {
    /// Windows published.
    pub windows_planned: u64,
    /// Windows whose QUBO solve missed its deadline and were planned classically instead.
    pub missed_deadlines: u64,
    /// Windows planned classically for any reason (deadline, planner error, `--planner classical`).
    pub classical_windows: u64,
    /// Robots repaired by space-time A* inside the planner, summed over windows.
    pub repairs: u64,
    /// Windows for which no valid plan was found (robots wait in place).
    pub failed_windows: u64,
    /// Planned windows rejected by the coordinator's own check before publishing (should be 0).
    pub invalid_rejected: u64,
    /// Per window: milliseconds from the fleet snapshot (latest states in) to the last plan out.
    pub plan_ms: Vec<f64>,
    /// Zenoh messages published (plans, heartbeats, map replies).
    pub messages_sent: u64,
    /// Incoming payloads dropped: malformed, oversized, wrong version or inconsistent.
    pub malformed_dropped: u64,
    /// Incoming messages about robot ids that are not part of the fleet.
    pub unknown_robot_ids: u64,
    /// Epochs started (1 + resynchronisations after a freeze).
    pub epochs: u64,
    /// Robots ever seen.
    pub robots_seen: u64,
}

impl Stats {
    /// Write the counters as pretty JSON.
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
    }
}
