//! Counters the agent keeps and writes to `--stats-out` when it stops: the one schema the
//! scenario runner reads them with.

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct AgentStats {
    pub robot: u32,
    /// Ticks processed.
    pub ticks: u64,
    /// Ticks the robot waited off its goal because nothing told it where to go (or it was late).
    pub stalls: u64,
    /// Ticks the process did not execute in time (a loaded machine): the robot waited instead
    /// of catching up.
    pub late_ticks: u64,
    /// Moves not made because a peer might take the cell at that tick.
    pub blocked_moves: u64,
    /// Ticks whose step waited into the tick for a peer's late state (see the agent's
    /// `waits_for_news`).
    pub news_waits: u64,
    /// Ticks the robot stood still because it heard nobody (cut off from the fleet).
    pub isolated_ticks: u64,
    /// Ticks spent in fallback.
    pub ticks_in_fallback: u64,
    /// Times the agent switched to fallback.
    pub fallback_entries: u64,
    /// Times it switched back to the coordinator's plans.
    pub rejoins: u64,
    /// When each switch to fallback was made, in ms since the unix epoch on the agent's clock:
    /// the moment the silence was seen, before the fleet's transport carried the news. With the
    /// runner's fault times (same machine, same wall clock) it gives the detection as the robots
    /// had it, apart from a loaded recorder.
    pub fallback_entered_unix_ms: Vec<u64>,
    /// When each switch back was made (the tick the robot first moved on the coordinator's plan
    /// again, or it took itself back at its goal), in ms since the unix epoch.
    pub rejoined_unix_ms: Vec<u64>,
    /// Local plans made in fallback.
    pub local_plans: u64,
    /// Local plans that failed (the robot waited).
    pub local_plan_failures: u64,
    /// Held-up fallback intents carried on a tick later instead of planned again.
    pub intents_delayed: u64,
    /// Coordinator plans read in fallback during their own start tick, taken a tick late.
    pub late_plans_taken: u64,
    /// Plans ignored: older epoch, not starting where the robot will be, or too late.
    pub plans_ignored: u64,
    /// A lifelong fleet: errands taken and done, and errands not taken (an errand open already,
    /// one done already, in fallback, or of an older epoch).
    pub errands_taken: u64,
    pub errands_done: u64,
    pub errands_ignored: u64,
    pub messages_sent: u64,
    /// States sent on the plain key (beacons, and all of them with regions off or while the
    /// coordinator's heartbeats are not fresh); the rest went on region keys.
    pub plain_states_sent: u64,
    /// Peers' states taken from the coordinator's relays (each checked like a state heard).
    pub relayed_states_taken: u64,
    /// Peers' relayed states left unread: the peer was too far off to matter yet.
    pub relayed_states_skipped: u64,
    /// Messages that reached the agent: plans, heartbeats, peers' states and intents, and
    /// payloads dropped as malformed (not liveliness changes).
    pub messages_received: u64,
    /// Of those, peers' states and intents: what regions cut down.
    pub peer_messages_received: u64,
    /// Incoming payloads dropped: malformed, oversized, wrong version or for another robot.
    pub messages_dropped: u64,
    /// Heartbeats, plans, states and intents that named no live liveliness token.
    pub untrusted_dropped: u64,
    /// Heartbeats whose epoch was older than the current one or too far in the future.
    pub epochs_refused: u64,
    /// Heartbeats that would have moved the tick clock by more than the bound.
    pub clock_jumps_refused: u64,
    /// Times the clock was set anew because heartbeats kept saying it was behind.
    pub clock_resyncs: u64,
    /// Heartbeats read more than `silence` after their tick began: not counted as fresh.
    pub stale_heartbeats: u64,
    /// Received samples the injected impairment (`--net-loss`) dropped.
    pub net_samples_dropped: u64,
    /// Received samples the injected impairment (`--net-delay-ms`) delayed.
    pub net_samples_delayed: u64,
    pub arrived: bool,
    pub final_tick: Option<u64>,
    pub final_pos: Option<[u32; 2]>,
}

impl AgentStats {
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
    }

    /// Read a stats file written by [`AgentStats::write`]; missing keys are zero.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: not an agent stats file: {e}", path.display()))
    }
}
