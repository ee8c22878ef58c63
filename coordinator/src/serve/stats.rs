//! Counters the coordinator keeps and writes to `--stats-out` when it stops: the one schema the
//! scenario runner reads them with.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Everything counted during a serve run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CoordinatorStats {
    /// Windows published.
    pub windows_planned: u64,
    /// Windows whose QUBO solve missed its deadline and were planned classically instead.
    pub missed_deadlines: u64,
    /// Windows planned classically for any reason (deadline, planner error,
    /// `--window-planner classical`).
    pub classical_windows: u64,
    /// Robots repaired by space-time A* inside the planner, summed over windows.
    pub repairs: u64,
    /// Windows for which no valid plan was found (robots wait in place).
    pub failed_windows: u64,
    /// Planned windows rejected by the coordinator's own check before publishing (should be 0).
    pub invalid_rejected: u64,
    /// Windows whose robots were not on the backbone's kept plan, so LaCAM searched again.
    pub lacam_searches: u64,
    /// Windows whose plan came after the time it had to be published by (0 in a calm run).
    pub windows_late: u64,
    /// The living plan (`--window-planner living`): its first sum of costs (carried out in
    /// its order) and its latest, refinements spliced in and dropped (the robots had passed
    /// where they began), the sum of costs refinement removed and the part QUBO moves did, and
    /// the searches for a new plan by cause.
    pub living_soc_start: Option<u64>,
    pub living_soc_end: Option<u64>,
    pub living_adopted: u64,
    pub living_dropped: u64,
    pub living_improved_soc: u64,
    pub qubo_improved_soc: u64,
    pub replans: BTreeMap<String, u64>,
    /// Repairs of the living plan by cause (robots re-planned with the rest as obstacles in
    /// time instead of a new search), the robots they re-planned, and the sum of costs the
    /// selection QUBO removed deciding those robots together.
    pub living_repairs: BTreeMap<String, u64>,
    pub living_repaired_robots: u64,
    pub living_repair_qubo_soc: u64,
    /// Windows that committed the QUBO's window (it beat the backbone's steps).
    pub qubo_won: u64,
    /// Robots left out of a window (two predicted on one cell), summed over windows.
    pub robots_left_out: u64,
    /// Per window: milliseconds from the fleet snapshot (latest states in) to the last plan out.
    pub plan_ms: Vec<f64>,
    /// Zenoh messages published (plans, heartbeats, state relays, map replies).
    pub messages_sent: u64,
    /// Robot states carried by the state relays, summed over ticks.
    pub states_relayed: u64,
    /// Incoming payloads dropped: malformed, oversized, wrong version or inconsistent.
    pub malformed_dropped: u64,
    /// Incoming messages about robot ids that are not part of the fleet.
    pub unknown_robot_ids: u64,
    /// States and intents that named no live liveliness token of their robot.
    pub untrusted_dropped: u64,
    /// Epochs started (1 + resynchronisations after a freeze).
    pub epochs: u64,
    /// A lifelong fleet: errands handed out, sends of them in all (one a tick until the
    /// robot's state names it), errands sent back because their robot turned out to be on
    /// another, and ids the stream moved past at start (handed out before this coordinator).
    pub errands_handed: u64,
    pub errands_sent: u64,
    pub errands_returned: u64,
    pub errands_skipped_at_start: u64,
    /// Errands sent again to a robot whose agent restarted and forgot the one it was on.
    pub errands_resumed: u64,
    /// Errands held back while another robot was bound for their cell.
    pub errands_deferred: u64,
    /// Ids this coordinator still held when it stopped (in the queue, or sent and not yet
    /// taken): not lost, not yet handed out.
    pub errands_held: Vec<u64>,
    /// Robots ever seen.
    pub robots_seen: u64,
    /// Received samples the injected impairment (`--net-loss`) dropped.
    pub net_samples_dropped: u64,
    /// Received samples the injected impairment (`--net-delay-ms`) delayed.
    pub net_samples_delayed: u64,
}

impl CoordinatorStats {
    /// Write the counters as pretty JSON.
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
    }

    /// Read a stats file written by [`CoordinatorStats::write`]; missing keys are zero.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        serde_json::from_str(&text)
            .map_err(|e| format!("{}: not a coordinator stats file: {e}", path.display()))
    }
}
