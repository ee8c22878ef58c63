//! The JSON Schemas in `schemas/` are the ones derived from the wire types: regenerate them with
//! `QFLEET_WRITE_SCHEMAS=1 cargo test -p qfleet-common --test wire_schemas` after changing a
//! message, and this test fails until they are.

use qfleet_common::wire::schema;
use std::path::PathBuf;

fn schemas_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../schemas")
}

#[test]
fn schema_files_match_the_wire_types() {
    let write = std::env::var_os("QFLEET_WRITE_SCHEMAS").is_some();
    let mut stale = Vec::new();
    for (name, value) in schema::all() {
        let path = schemas_dir().join(&name);
        let text = schema::to_file_text(&value);
        if write {
            std::fs::write(&path, &text).unwrap();
        } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            stale.push(name);
        }
    }
    assert!(
        stale.is_empty(),
        "schemas/ is out of date for {stale:?}; run QFLEET_WRITE_SCHEMAS=1 cargo test -p qfleet-common --test wire_schemas"
    );
}

#[test]
fn the_state_schema_describes_the_json_a_client_sends() {
    let (_, state) = schema::all().into_iter().find(|(n, _)| n == "state.schema.json").unwrap();
    let required: Vec<&str> =
        state["required"].as_array().unwrap().iter().filter_map(|v| v.as_str()).collect();
    // `agent` too: the coordinator and the agents drop a state that names no live token.
    for field in ["v", "robot", "tick", "pos", "goal", "mode", "agent"] {
        assert!(required.contains(&field), "{field} missing from {required:?}");
    }
    let modes = serde_json::to_string(&state).unwrap();
    for mode in ["centralized", "fallback", "arrived"] {
        assert!(modes.contains(mode), "mode {mode} not in the schema");
    }
}

/// Every field the decoder needs is required in the schema, and so is every session id the
/// trust rules check; what a client may leave out decodes without it.
#[test]
fn required_is_what_the_fleet_takes_a_message_with() {
    let required = |name: &str| -> Vec<String> {
        let (_, schema) = schema::all().into_iter().find(|(n, _)| n == name).unwrap();
        schema["required"].as_array().unwrap().iter().filter_map(|v| v.as_str().map(String::from)).collect()
    };
    assert!(required("plan.schema.json").contains(&"coordinator".to_string()));
    assert!(required("heartbeat.schema.json").contains(&"coordinator".to_string()));
    assert!(required("intent.schema.json").contains(&"agent".to_string()));
    assert!(required("fleet-states.schema.json").contains(&"coordinator".to_string()));
    assert!(required("traffic.schema.json").contains(&"agent".to_string()));
    // The optional ones: a state without its intent, an intent without its priority, a batch
    // without intents.
    assert!(!required("state.schema.json").contains(&"intent_start".to_string()));
    assert!(!required("state.schema.json").contains(&"errand".to_string()));
    assert!(required("errand.schema.json").contains(&"coordinator".to_string()));
    assert!(!required("intent.schema.json").contains(&"priority".to_string()));
    assert!(!required("traffic.schema.json").contains(&"intents".to_string()));
}
