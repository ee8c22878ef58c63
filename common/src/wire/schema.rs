//! The JSON Schema of every wire message, derived from the Rust types with `schemars`, so the
//! files in the repo's `schemas/` folder (for clients in other languages) cannot drift from
//! what the fleet sends: a test regenerates them and compares. A schema's `required` is what the
//! fleet takes a message with: the fields the decoder needs, and the session ids its trust rules
//! check (the decoder lets those default to empty, so that such a message is counted as
//! untrusted rather than malformed, but it is dropped all the same).

use super::messages::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, MapMsg, PlanMsg, StateMsg, TrafficMsg, WireMessage,
};
use serde_json::Value;

/// `(file name, schema)` for every message, e.g. `("state.schema.json", {...})`.
pub fn all() -> Vec<(String, Value)> {
    vec![
        of::<StateMsg>("robot/{id}/state (or robot/{id}/state/{rx}_{ry}, its region's key)", &["agent"]),
        of::<PlanMsg>("robot/{id}/plan", &["coordinator"]),
        of::<ErrandMsg>("robot/{id}/errand", &["coordinator"]),
        of::<IntentMsg>("robot/{id}/intent (or robot/{id}/intent/{rx}_{ry}, its region's key)", &["agent"]),
        of::<HeartbeatMsg>("coordinator/heartbeat", &["coordinator"]),
        of::<FleetStatesMsg>("coordinator/states", &[]),
        of::<MapMsg>("map (queryable reply)", &[]),
        of::<TrafficMsg>("traffic/{zid} (the states and intents of a process of many robots)", &[]),
    ]
}

/// The schema of `T` on `key`, with `trusted` (the session-id fields its trust rules check)
/// required and without their decoder's default.
fn of<T: WireMessage + schemars::JsonSchema>(key: &str, trusted: &[&str]) -> (String, Value) {
    let mut schema = schemars::schema_for!(T).to_value();
    if let Value::Object(map) = &mut schema {
        for field in trusted {
            if let Some(Value::Object(property)) = map.get_mut("properties").and_then(|p| p.get_mut(*field)) {
                property.remove("default");
            }
            if let Some(Value::Array(required)) = map.get_mut("required") {
                required.push(Value::String((*field).to_string()));
                required.sort_by(|a, b| a.as_str().cmp(&b.as_str()));
            }
        }
        map.insert(
            "$comment".into(),
            Value::String(format!(
                "qfleet wire message `{}` on key expression qfleet/{{fleet}}/{key}, sent as JSON when tagged application/json. Generated from the Rust type; do not edit.",
                T::KIND
            )),
        );
    }
    (format!("{}.schema.json", T::KIND), schema)
}

/// A schema as it is written to its file: pretty JSON with a final newline.
pub fn to_file_text(schema: &Value) -> String {
    let mut text = serde_json::to_string_pretty(schema).unwrap_or_default();
    text.push('\n');
    text
}
