//! Counters the agent writes to `--stats-out` when it stops.

use serde::Serialize;
use std::path::Path;

#[derive(Clone, Debug, Default, Serialize)]
pub struct Stats {
    pub robot: u32,
    /// Ticks processed.
    pub ticks: u64,
    /// Ticks the robot waited off its goal because nothing told it where to go.
    pub stalls: u64,
    /// Ticks spent in fallback.
    pub ticks_in_fallback: u64,
    /// Times the agent switched to fallback.
    pub fallback_entries: u64,
    /// Times it switched back to the coordinator's plans.
    pub rejoins: u64,
    /// Local plans made in fallback.
    pub local_plans: u64,
    /// Local plans that failed (the robot waited).
    pub local_plan_failures: u64,
    /// Plans ignored: older epoch, not starting where the robot will be, or too late.
    pub plans_ignored: u64,
    pub messages_sent: u64,
    /// Incoming payloads dropped: malformed, oversized, wrong version or for another robot.
    pub messages_dropped: u64,
    pub arrived: bool,
    pub final_tick: Option<u64>,
    pub final_pos: Option<[u32; 2]>,
}

impl Stats {
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
    }
}
