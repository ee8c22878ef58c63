//! Trace recording: the runner's own Zenoh session, subscribed to `qfleet/{fleet}/**`, decoding
//! every message with `qfleet_common::wire` and handing it, stamped on receipt, to the run loop.
//!
//! The session listens on its own loopback port (the fleet's rendezvous point when there is no
//! coordinator) and connects to the coordinator's endpoint, retrying across restarts.

use crate::trace::TraceEvent;
use qfleet_common::wire::{
    self, Encoding, HeartbeatMsg, IntentMsg, PlanMsg, StateMsg, TrafficMsg, WireMessage,
};
use qfleet_net::config::build_config;
use qfleet_net::{Role, ZenohArgs};
use std::path::Path;
use std::sync::mpsc::Sender;
use std::time::Instant;
use zenoh::Wait;

/// A decoded message and when it arrived.
pub type Received = (Instant, TraceEvent);

/// An open recording session; dropping it closes the subscription and the session.
pub struct Recorder {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    session: zenoh::Session,
}

/// The Zenoh configuration of the runner's session: the fleet's embedded default for an
/// observer, listening on `listen` and connecting to `connect` (retried, so it follows
/// coordinator restarts).
/// `secure` is the observer's credentials folder of a secured run.
pub fn session_config(listen: &str, connect: &str, secure: Option<&Path>) -> Result<zenoh::Config, String> {
    let args = ZenohArgs {
        mode: None,
        listen: vec![listen.to_string()],
        connect: vec![connect.to_string()],
        zenoh_config: None,
        secure: secure.map(Path::to_path_buf),
    };
    build_config(&args, Role::Observer).map_err(|e| e.to_string())
}

impl Recorder {
    /// Opens the session and starts forwarding every message under `qfleet/{fleet}/`.
    pub fn start(config: zenoh::Config, fleet: &str, events: Sender<Received>) -> Result<Self, String> {
        let session = zenoh::open(config).wait().map_err(|e| format!("cannot open zenoh: {e}"))?;
        let prefix = format!("qfleet/{fleet}/");
        let key = format!("{prefix}**");
        let subscriber = session
            .declare_subscriber(key.as_str())
            .callback(move |sample| {
                let at = Instant::now();
                let key = sample.key_expr().as_str();
                let encoding = if *sample.encoding() == zenoh::bytes::Encoding::APPLICATION_JSON {
                    Encoding::Json
                } else {
                    Encoding::Bincode
                };
                let rest = key.strip_prefix(&prefix).unwrap_or(key);
                for event in decode(rest, key, &sample.payload().to_bytes(), encoding) {
                    // The run loop may be gone while the session shuts down.
                    let _ = events.send((at, event));
                }
            })
            .wait()
            .map_err(|e| format!("cannot subscribe to {key}: {e}"))?;
        Ok(Recorder { _subscriber: subscriber, session })
    }

    /// Closes the session.
    pub fn close(self) {
        if let Err(err) = self.session.close().wait() {
            tracing::debug!("closing the recorder session: {err}");
        }
    }
}

/// Decodes one message by the last part of its key (`robot/{id}/state[/{region}]`,
/// `coordinator/heartbeat`, ...): a process's batch (`traffic/{zid}`) gives each of its states
/// and intents, keys the trace does not record nothing, undecodable payloads a `Malformed`
/// event.
pub fn decode(rest: &str, key: &str, bytes: &[u8], encoding: Encoding) -> Vec<TraceEvent> {
    fn parse<T: WireMessage>(
        bytes: &[u8],
        encoding: Encoding,
        wrap: fn(T) -> TraceEvent,
    ) -> Result<TraceEvent, String> {
        wire::decode::<T>(bytes, encoding).map(wrap).map_err(|e| e.to_string())
    }
    let parts: Vec<&str> = rest.split('/').collect();
    let decoded = match parts.as_slice() {
        // A state on the plain key, or on its region's key `robot/{id}/state/{rx}_{ry}`.
        ["robot", _, "state"] | ["robot", _, "state", _] => {
            parse::<StateMsg>(bytes, encoding, TraceEvent::State)
        }
        ["robot", _, "plan"] => parse::<PlanMsg>(bytes, encoding, TraceEvent::Plan),
        // An intent on the plain key, or on its region's key `robot/{id}/intent/{rx}_{ry}`.
        ["robot", _, "intent"] | ["robot", _, "intent", _] => {
            parse::<IntentMsg>(bytes, encoding, TraceEvent::Intent)
        }
        ["coordinator", "heartbeat"] => parse::<HeartbeatMsg>(bytes, encoding, TraceEvent::Heartbeat),
        ["traffic", _] => match wire::decode::<TrafficMsg>(bytes, encoding) {
            Ok(batch) => {
                let states = batch.states.into_iter().map(|s| TraceEvent::State(s.msg));
                return states.chain(batch.intents.into_iter().map(|i| TraceEvent::Intent(i.msg))).collect();
            }
            Err(e) => Err(e.to_string()),
        },
        _ => return Vec::new(),
    };
    vec![decoded.unwrap_or_else(|reason| TraceEvent::Malformed { key: key.to_string(), reason })]
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::{Mode, WIRE_VERSION};

    #[test]
    fn messages_decode_by_key_and_garbage_is_marked() {
        let state = StateMsg {
            v: WIRE_VERSION,
            robot: 1,
            tick: 2,
            pos: [0, 1],
            goal: [3, 3],
            mode: Mode::Fallback,
            plan_window: None,
            agent: String::new(),
            intent_start: None,
            errand: None,
            errand_done: None,
        };
        for enc in [Encoding::Bincode, Encoding::Json] {
            let bytes = wire::encode(&state, enc);
            assert_eq!(decode("robot/1/state", "k", &bytes, enc), [TraceEvent::State(state.clone())]);
            assert_eq!(decode("robot/1/state/0_2", "k", &bytes, enc), [TraceEvent::State(state.clone())]);
        }
        let intent = IntentMsg {
            v: WIRE_VERSION,
            robot: 1,
            start_tick: 4,
            path: vec![[0, 1], [0, 2]],
            agent: "a".into(),
            priority: 0,
        };
        let bytes = wire::encode(&intent, Encoding::Bincode);
        for key in ["robot/1/intent", "robot/1/intent/0_0"] {
            assert_eq!(decode(key, "k", &bytes, Encoding::Bincode), [TraceEvent::Intent(intent.clone())]);
        }
        let got = decode("robot/1/state", "qfleet/f/robot/1/state", b"\xff\x00", Encoding::Bincode);
        assert!(
            matches!(got.as_slice(), [TraceEvent::Malformed { key, .. }] if key == "qfleet/f/robot/1/state")
        );
        assert_eq!(decode("alive/robot/1/ab", "k", b"", Encoding::Bincode), []);
        let hb = HeartbeatMsg { v: WIRE_VERSION, tick: 3, epoch: 1, robots: 4, coordinator: String::new() };
        let bytes = wire::encode(&hb, Encoding::Bincode);
        assert_eq!(
            decode("coordinator/heartbeat", "k", &bytes, Encoding::Bincode),
            [TraceEvent::Heartbeat(hb)]
        );
        let batch = TrafficMsg {
            v: WIRE_VERSION,
            agent: "a".into(),
            states: vec![wire::Routed { region: Some([0, 2]), msg: state.clone() }],
            intents: vec![wire::Routed { region: None, msg: intent.clone() }],
        };
        let bytes = wire::encode(&batch, Encoding::Bincode);
        assert_eq!(
            decode("traffic/a", "k", &bytes, Encoding::Bincode),
            [TraceEvent::State(state), TraceEvent::Intent(intent)],
            "a batch gives each of its messages"
        );
        let got = decode("traffic/a", "k", b"\xff", Encoding::Bincode);
        assert!(matches!(got.as_slice(), [TraceEvent::Malformed { .. }]), "{got:?}");
    }

    #[test]
    fn session_config_listens_and_connects_where_told_and_retries() {
        let config = session_config("tcp/127.0.0.1:17001", "tcp/127.0.0.1:17002", None).unwrap();
        let listen = config.get_json("listen/endpoints").unwrap();
        let connect = config.get_json("connect/endpoints").unwrap();
        assert!(listen.contains("tcp/127.0.0.1:17001") && !listen.contains("17002"), "{listen}");
        assert!(connect.contains("tcp/127.0.0.1:17002") && !connect.contains("17001"), "{connect}");
        assert_eq!(config.get_json("mode").unwrap(), "\"peer\"");
        // Connecting is retried, so the recorder follows a coordinator that restarts.
        let retry = config.get_json("connect/retry").unwrap();
        assert!(retry.contains("period_max_ms"), "{retry}");
        assert!(session_config("not an endpoint", "tcp/127.0.0.1:17002", None).is_err());
    }
}
