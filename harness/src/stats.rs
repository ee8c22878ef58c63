//! The statistics files the coordinator and the agents write on exit (`--stats-out`), read
//! into the few numbers the report needs.
//!
//! The files belong to the binaries, and so do their schemas: this module reads them with the
//! binaries' own types ([`CoordinatorSchema`], [`AgentSchema`]), whose missing keys are zero, so
//! a process killed before it could flush does not lose the rest of the report.

pub use qfleet_agent::stats::AgentStats as AgentSchema;
pub use qfleet_coordinator::stats::CoordinatorStats as CoordinatorSchema;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// What one coordinator process reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CoordinatorReadout {
    pub windows_planned: u64,
    pub missed_deadline: u64,
    pub repaired: u64,
    pub lacam_searches: u64,
    pub qubo_won: u64,
    pub robots_left_out: u64,
    /// Plan latency of every window, in milliseconds.
    pub plan_ms: Vec<f64>,
    pub messages_sent: u64,
    pub malformed_dropped: u64,
    pub net_dropped: u64,
    pub net_delayed: u64,
    /// Windows planned after the time they had to be published by.
    pub windows_late: u64,
    /// The living plan's first and latest sum of costs, the sum of costs its refinement
    /// removed (and by QUBO moves), refinements spliced in, and re-plans by cause.
    pub living_soc_start: Option<u64>,
    pub living_soc_end: Option<u64>,
    pub living_improved_soc: u64,
    pub qubo_improved_soc: u64,
    pub living_adopted: u64,
    pub replans: BTreeMap<String, u64>,
    /// Repairs by cause, the robots they re-planned, and what the joint QUBO removed.
    pub living_repairs: BTreeMap<String, u64>,
    pub living_repaired_robots: u64,
    pub living_repair_qubo_soc: u64,
    /// Errand ids the coordinator still held when it stopped (queued, or sent and not taken).
    pub errands_held: Vec<u64>,
}

/// What one agent process reports.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AgentReadout {
    pub stalls: u64,
    pub messages_sent: u64,
    pub malformed_dropped: u64,
    pub ticks_in_fallback: u64,
    pub ticks: u64,
    pub messages_received: u64,
    pub peer_messages_received: u64,
    pub plain_states_sent: u64,
    pub late_ticks: u64,
    pub news_waits: u64,
    pub net_dropped: u64,
    pub net_delayed: u64,
    /// When the robot switched to fallback, and back, on its own clock (ms since the unix
    /// epoch).
    pub fallback_entered_unix_ms: Vec<u64>,
    pub rejoined_unix_ms: Vec<u64>,
}

/// Reads a stats file; `None` (with a warning) when it is missing or not JSON.
pub fn read_json(path: &Path) -> Option<Value> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(err) => {
            tracing::warn!("no statistics in {}: {err}", path.display());
            return None;
        }
    };
    match serde_json::from_str(&text) {
        Ok(value) => Some(value),
        Err(err) => {
            tracing::warn!("{}: statistics are not JSON: {err}", path.display());
            None
        }
    }
}

impl CoordinatorReadout {
    /// The numbers the report needs, read with the coordinator's own schema (missing keys are
    /// zero, so a process killed before it flushed loses nothing else).
    pub fn from_json(v: &Value) -> Self {
        let s: CoordinatorSchema = serde_json::from_value(v.clone()).unwrap_or_else(|err| {
            tracing::warn!("coordinator statistics do not match their schema: {err}");
            CoordinatorSchema::default()
        });
        CoordinatorReadout {
            windows_planned: s.windows_planned,
            missed_deadline: s.missed_deadlines,
            repaired: s.repairs,
            lacam_searches: s.lacam_searches,
            qubo_won: s.qubo_won,
            robots_left_out: s.robots_left_out,
            plan_ms: s.plan_ms,
            messages_sent: s.messages_sent,
            malformed_dropped: s.malformed_dropped,
            net_dropped: s.net_samples_dropped,
            net_delayed: s.net_samples_delayed,
            windows_late: s.windows_late,
            living_soc_start: s.living_soc_start,
            living_soc_end: s.living_soc_end,
            living_improved_soc: s.living_improved_soc,
            qubo_improved_soc: s.qubo_improved_soc,
            living_adopted: s.living_adopted,
            replans: s.replans,
            living_repairs: s.living_repairs,
            living_repaired_robots: s.living_repaired_robots,
            living_repair_qubo_soc: s.living_repair_qubo_soc,
            errands_held: s.errands_held,
        }
    }
}

impl AgentReadout {
    /// The numbers the report needs, read with the agent's own schema.
    pub fn from_json(v: &Value) -> Self {
        let s: AgentSchema = serde_json::from_value(v.clone()).unwrap_or_else(|err| {
            tracing::warn!("agent statistics do not match their schema: {err}");
            AgentSchema::default()
        });
        AgentReadout {
            stalls: s.stalls,
            messages_sent: s.messages_sent,
            malformed_dropped: s.messages_dropped,
            ticks_in_fallback: s.ticks_in_fallback,
            ticks: s.ticks,
            messages_received: s.messages_received,
            peer_messages_received: s.peer_messages_received,
            plain_states_sent: s.plain_states_sent,
            late_ticks: s.late_ticks,
            news_waits: s.news_waits,
            net_dropped: s.net_samples_dropped,
            net_delayed: s.net_samples_delayed,
            fallback_entered_unix_ms: s.fallback_entered_unix_ms,
            rejoined_unix_ms: s.rejoined_unix_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn coordinator_stats_read_with_the_coordinators_schema() {
        let written = CoordinatorSchema {
            windows_planned: 4,
            missed_deadlines: 1,
            repairs: 2,
            plan_ms: vec![1.5, 2.0],
            messages_sent: 9,
            malformed_dropped: 3,
            ..Default::default()
        };
        let v = serde_json::to_value(&written).unwrap();
        let s = CoordinatorReadout::from_json(&v);
        assert_eq!(s.windows_planned, 4);
        assert_eq!(s.missed_deadline, 1);
        assert_eq!(s.repaired, 2);
        assert_eq!(s.plan_ms, vec![1.5, 2.0]);
        assert_eq!(s.messages_sent, 9);
        assert_eq!(s.malformed_dropped, 3);
    }

    #[test]
    fn missing_numbers_are_zero() {
        assert_eq!(
            AgentReadout::from_json(&json!({"stalls": 2})),
            AgentReadout { stalls: 2, ..Default::default() }
        );
        assert_eq!(read_json(Path::new("/nonexistent/stats.json")), None);
    }
}
