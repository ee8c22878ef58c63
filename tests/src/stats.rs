//! The statistics files the coordinator and the agents write on exit (`--stats-out`), read
//! into the few numbers the report needs.
//!
//! The files belong to the binaries; this module reads them leniently (a missing number is
//! zero, a few spellings are accepted) so a process killed before it could flush, or a new key,
//! does not lose the rest of the report.

use serde_json::Value;
use std::path::Path;

/// What one coordinator process reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CoordinatorStats {
    pub windows_planned: u64,
    pub missed_deadline: u64,
    pub repaired: u64,
    /// Plan latency of every window, in milliseconds.
    pub plan_ms: Vec<f64>,
    pub messages_sent: u64,
    pub malformed_dropped: u64,
}

/// What one agent process reports.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AgentStats {
    pub stalls: u64,
    pub messages_sent: u64,
    pub malformed_dropped: u64,
    pub ticks_in_fallback: u64,
}

/// The first of `names` present in `value` (also looked up one level down, e.g. under
/// `"messages"`) as a non-negative integer.
fn number(value: &Value, names: &[&str]) -> u64 {
    let lookup = |v: &Value| names.iter().find_map(|n| v.get(*n).and_then(Value::as_u64));
    lookup(value).or_else(|| value.as_object().and_then(|o| o.values().find_map(&lookup))).unwrap_or(0)
}

fn numbers(value: &Value, names: &[&str]) -> Vec<f64> {
    names
        .iter()
        .find_map(|n| value.get(*n).and_then(Value::as_array))
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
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

impl CoordinatorStats {
    pub fn from_json(v: &Value) -> Self {
        CoordinatorStats {
            windows_planned: number(v, &["windows_planned", "planned", "windows"]),
            missed_deadline: number(v, &["missed_deadline", "missed_deadlines", "deadline_misses"]),
            repaired: number(v, &["repaired", "repairs", "windows_repaired"]),
            plan_ms: numbers(v, &["plan_ms", "plan_latency_ms", "window_plan_ms"]),
            messages_sent: number(v, &["messages_sent", "sent"]),
            malformed_dropped: number(v, &["malformed_dropped", "malformed"]),
        }
    }
}

impl AgentStats {
    pub fn from_json(v: &Value) -> Self {
        AgentStats {
            stalls: number(v, &["stalls"]),
            messages_sent: number(v, &["messages_sent", "sent"]),
            malformed_dropped: number(v, &["malformed_dropped", "messages_dropped", "malformed"]),
            ticks_in_fallback: number(v, &["ticks_in_fallback"]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn coordinator_stats_read_flat_and_nested_keys() {
        let v = json!({"windows_planned": 4, "missed_deadline": 1, "repairs": 2,
                       "plan_ms": [1.5, 2.0], "messages": {"sent": 9, "malformed_dropped": 3}});
        let s = CoordinatorStats::from_json(&v);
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
            AgentStats::from_json(&json!({"stalls": 2})),
            AgentStats { stalls: 2, ..Default::default() }
        );
        assert_eq!(read_json(Path::new("/nonexistent/stats.json")), None);
    }
}
