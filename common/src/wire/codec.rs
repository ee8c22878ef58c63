//! The codec: turns [`WireMessage`]s into bytes and back, bincode by default, JSON on request.
//!
//! This is the only module that uses bincode (pinned to 2.0.1, serde mode, standard config).
//! Decoding is defensive because every byte comes from the network: the size is checked before
//! parsing, the schema version is read and checked before the body, and trailing bytes are an
//! error, so garbage fails loudly as a [`WireError`] instead of half-decoding.

use super::messages::{WIRE_VERSION, WireMessage};
use serde::Deserialize;

/// Largest payload accepted (and produced): 1 MiB, enough for a 1000x1000 map.
pub const MAX_MESSAGE_BYTES: usize = 1 << 20;

/// How a payload is encoded on the wire.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// bincode 2 (serde, standard config): compact, the default between qfleet processes.
    #[default]
    Bincode,
    /// JSON text (`application/json`): for clients written with a plain Zenoh library.
    Json,
}

impl std::str::FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "bincode" => Ok(Encoding::Bincode),
            "json" => Ok(Encoding::Json),
            other => Err(format!("unknown encoding `{other}` (expected bincode or json)")),
        }
    }
}

impl std::fmt::Display for Encoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Encoding::Bincode => "bincode",
            Encoding::Json => "json",
        })
    }
}

/// Why a payload was rejected.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WireError {
    #[error("{kind} message of {size} bytes exceeds the {limit}-byte limit")]
    Oversized { kind: &'static str, size: usize, limit: usize },
    #[error("{kind} message has schema version {found}, expected {expected}")]
    WrongVersion { kind: &'static str, found: u32, expected: u32 },
    #[error("malformed {kind} message ({encoding}): {reason}")]
    Malformed { kind: &'static str, encoding: Encoding, reason: String },
}

fn bincode_config() -> bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::Limit<MAX_MESSAGE_BYTES>,
> {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Encode a message.
///
/// Serialising these plain structs (integers, fixed arrays, vectors, strings, unit enums) cannot
/// fail in either format, so this returns bytes directly; the one impossible failure is a bug.
pub fn encode<T: WireMessage>(msg: &T, encoding: Encoding) -> Vec<u8> {
    let bytes = match encoding {
        Encoding::Bincode => {
            bincode::serde::encode_to_vec(msg, bincode::config::standard()).map_err(|e| e.to_string())
        }
        Encoding::Json => serde_json::to_vec(msg).map_err(|e| e.to_string()),
    };
    bytes.expect("wire messages are plain data and always serialise")
}

/// Decode and check a message: size, schema version, body, no trailing bytes.
pub fn decode<T: WireMessage>(bytes: &[u8], encoding: Encoding) -> Result<T, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversized { kind: T::KIND, size: bytes.len(), limit: MAX_MESSAGE_BYTES });
    }
    let malformed = |reason: String| WireError::Malformed { kind: T::KIND, encoding, reason };
    let found = probe_version(bytes, encoding).map_err(malformed)?;
    if found != WIRE_VERSION {
        return Err(WireError::WrongVersion { kind: T::KIND, found, expected: WIRE_VERSION });
    }
    let msg: T = match encoding {
        Encoding::Bincode => {
            let (msg, used) = bincode::serde::decode_from_slice(bytes, bincode_config())
                .map_err(|e| malformed(e.to_string()))?;
            if used != bytes.len() {
                return Err(malformed(format!("{} trailing bytes", bytes.len() - used)));
            }
            msg
        }
        Encoding::Json => serde_json::from_slice(bytes).map_err(|e| malformed(e.to_string()))?,
    };
    Ok(msg)
}

/// Read only the version field, so a message of another schema is reported as such rather
/// than as garbage. Every message starts with `v`, so in bincode it is the leading varint.
fn probe_version(bytes: &[u8], encoding: Encoding) -> Result<u32, String> {
    #[derive(Deserialize)]
    struct Probe {
        v: u32,
    }
    match encoding {
        Encoding::Bincode => bincode::serde::decode_from_slice::<u32, _>(bytes, bincode_config())
            .map(|(v, _)| v)
            .map_err(|e| format!("cannot read the version field: {e}")),
        Encoding::Json => serde_json::from_slice::<Probe>(bytes)
            .map(|p| p.v)
            .map_err(|e| format!("cannot read the version field: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::messages::*;

    fn state() -> StateMsg {
        StateMsg {
            v: WIRE_VERSION,
            robot: 3,
            tick: 42,
            pos: [1, 2],
            goal: [7, 9],
            mode: Mode::Centralized,
            plan_window: Some(5),
            agent: "a1".into(),
            intent_start: None,
            errand: None,
            errand_done: None,
        }
    }

    fn plan() -> PlanMsg {
        PlanMsg {
            v: 1,
            robot: 3,
            window: 5,
            epoch: 1_700_000_000_000,
            start_tick: 40,
            path: vec![[1, 2], [1, 3]],
            coordinator: "c1".into(),
        }
    }

    fn errand() -> ErrandMsg {
        ErrandMsg { v: 1, robot: 3, errand: 8, cell: [4, 5], tick: 40, epoch: 99, coordinator: "c1".into() }
    }

    #[test]
    fn every_message_round_trips_in_both_encodings() {
        let intent = IntentMsg {
            v: 1,
            robot: 2,
            start_tick: 9,
            path: vec![[0, 0], [0, 1], [1, 1]],
            agent: "a2".into(),
            priority: 7,
        };
        let hb = HeartbeatMsg { v: 1, tick: 7, epoch: 99, robots: 4, coordinator: "c1".into() };
        let map = MapMsg { v: 1, width: 2, height: 1, rows: vec![".@".into()] };
        let errand = errand();
        let on_errand = StateMsg { errand: Some(8), errand_done: Some(7), ..state() };
        for enc in [Encoding::Bincode, Encoding::Json] {
            assert_eq!(decode::<ErrandMsg>(&encode(&errand, enc), enc), Ok(errand.clone()));
            assert_eq!(decode::<StateMsg>(&encode(&on_errand, enc), enc), Ok(on_errand.clone()));
            assert_eq!(decode::<StateMsg>(&encode(&state(), enc), enc), Ok(state()));
            assert_eq!(decode::<PlanMsg>(&encode(&plan(), enc), enc), Ok(plan()));
            assert_eq!(decode::<IntentMsg>(&encode(&intent, enc), enc), Ok(intent.clone()));
            assert_eq!(decode::<HeartbeatMsg>(&encode(&hb, enc), enc), Ok(hb.clone()));
            assert_eq!(decode::<MapMsg>(&encode(&map, enc), enc), Ok(map.clone()));
        }
    }

    #[test]
    fn json_shapes_match_the_protocol() {
        let json = String::from_utf8(encode(&state(), Encoding::Json)).unwrap();
        assert_eq!(
            json,
            r#"{"v":1,"robot":3,"tick":42,"pos":[1,2],"goal":[7,9],"mode":"centralized","plan_window":5,"agent":"a1","intent_start":null,"errand":null,"errand_done":null}"#
        );
        let mut s = state();
        s.plan_window = None;
        s.mode = Mode::Fallback;
        let json = String::from_utf8(encode(&s, Encoding::Json)).unwrap();
        assert!(json.contains(r#""mode":"fallback","plan_window":null"#), "{json}");
        let json = String::from_utf8(encode(&plan(), Encoding::Json)).unwrap();
        assert_eq!(
            json,
            r#"{"v":1,"robot":3,"window":5,"epoch":1700000000000,"coordinator":"c1","start_tick":40,"path":[[1,2],[1,3]]}"#
        );
        let hb = HeartbeatMsg { v: 1, tick: 7, epoch: 99, robots: 4, coordinator: "c1".into() };
        assert_eq!(
            String::from_utf8(encode(&hb, Encoding::Json)).unwrap(),
            r#"{"v":1,"tick":7,"epoch":99,"robots":4,"coordinator":"c1"}"#
        );
    }

    #[test]
    fn errand_json_has_the_documented_shape_and_a_state_of_an_older_client_has_no_errand() {
        assert_eq!(
            String::from_utf8(encode(&errand(), Encoding::Json)).unwrap(),
            r#"{"v":1,"robot":3,"errand":8,"cell":[4,5],"tick":40,"epoch":99,"coordinator":"c1"}"#
        );
        let old = br#"{"v":1,"robot":3,"tick":42,"pos":[1,2],"goal":[7,9],"mode":"centralized","plan_window":5,"agent":"a1","intent_start":null}"#;
        let s: StateMsg = decode(old, Encoding::Json).unwrap();
        assert_eq!((s.errand, s.errand_done), (None, None));
        // bincode is positional: a state without the errand fields is cut short, and refused.
        let mut short = encode(&state(), Encoding::Bincode);
        short.truncate(short.len() - 2);
        assert!(decode::<StateMsg>(&short, Encoding::Bincode).is_err());
    }

    #[test]
    fn a_hand_written_json_state_decodes() {
        let text = br#"{ "v": 1, "robot": 0, "tick": 0, "pos": [0, 0], "goal": [3, 3],
                         "mode": "arrived", "plan_window": null, "battery": 0.9 }"#;
        let s: StateMsg = decode(text, Encoding::Json).unwrap();
        assert_eq!(s.mode, Mode::Arrived);
        assert_eq!(s.goal, [3, 3]);
    }

    #[test]
    fn wrong_version_is_reported_as_such() {
        let mut s = state();
        s.v = 2;
        for enc in [Encoding::Bincode, Encoding::Json] {
            let err = decode::<StateMsg>(&encode(&s, enc), enc).unwrap_err();
            assert_eq!(err, WireError::WrongVersion { kind: "state", found: 2, expected: 1 });
        }
        let err = decode::<StateMsg>(br#"{"v":7,"something":"else"}"#, Encoding::Json).unwrap_err();
        assert!(matches!(err, WireError::WrongVersion { found: 7, .. }));
    }

    #[test]
    fn garbage_and_truncation_are_malformed() {
        let cases: Vec<Vec<u8>> = vec![
            vec![],
            vec![0xff; 3],
            b"hello world".to_vec(),
            encode(&state(), Encoding::Bincode)[..5].to_vec(),
            [encode(&state(), Encoding::Bincode), vec![0]].concat(),
        ];
        for bytes in &cases {
            let err = decode::<StateMsg>(bytes, Encoding::Bincode).unwrap_err();
            assert!(
                matches!(err, WireError::Malformed { .. } | WireError::WrongVersion { .. }),
                "{bytes:?}: {err}"
            );
        }
        for text in [&b"{"[..], b"[1,2]", br#"{"v":1,"robot":"x"}"#, br#"{"v":1}"#, b"\xff\xfe"] {
            let err = decode::<StateMsg>(text, Encoding::Json).unwrap_err();
            assert!(matches!(err, WireError::Malformed { .. }), "{err}");
        }
        let bad_mode =
            br#"{"v":1,"robot":0,"tick":0,"pos":[0,0],"goal":[0,0],"mode":"flying","plan_window":null}"#;
        assert!(decode::<StateMsg>(bad_mode, Encoding::Json).is_err());
    }

    #[test]
    fn oversized_payloads_are_rejected_before_parsing() {
        let big = vec![b' '; MAX_MESSAGE_BYTES + 1];
        for enc in [Encoding::Bincode, Encoding::Json] {
            assert!(matches!(decode::<PlanMsg>(&big, enc), Err(WireError::Oversized { .. })));
        }
        // A length prefix claiming a huge vector must fail on the limit, not allocate.
        let mut bytes = encode(&plan(), Encoding::Bincode);
        bytes.truncate(bytes.len() - 5);
        bytes.extend_from_slice(&[0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f]);
        assert!(decode::<PlanMsg>(&bytes, Encoding::Bincode).is_err());
    }

    #[test]
    fn encoding_parses_from_cli_names() {
        assert_eq!("json".parse::<Encoding>(), Ok(Encoding::Json));
        assert_eq!("bincode".parse::<Encoding>(), Ok(Encoding::Bincode));
        assert!("xml".parse::<Encoding>().is_err());
    }
}
