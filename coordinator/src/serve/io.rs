//! The coordinator's Zenoh side: subscriptions turned into events, the map queryable, and
//! publishing in each robot's encoding.
//!
//! Subscriber callbacks only decode, stamp the arrival time and forward machine [`Input`]s;
//! every decision is taken by the machine. A payload that fails to decode becomes an
//! [`Input::Dropped`] so it is counted there. The sender's session id is not reported by this
//! Zenoh build (it needs Zenoh's unstable `source_info`), so `source` is `None` and trust rests
//! on the liveliness tokens the messages name.

use super::machine::Input;
use qfleet_common::grid::Grid;
use qfleet_common::protocol::Dropped;
use qfleet_common::wire::{
    self, Encoding, IntentMsg, MapMsg, Routed, StateMsg, TrafficMsg, WIRE_VERSION, WireMessage,
};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Timebase;
use qfleet_net::payload::{decode_sample, wire_encoding, zenoh_encoding};
use std::time::Duration;
use tokio::sync::mpsc::UnboundedSender;
use zenoh::Session;
use zenoh::sample::{Sample, SampleKind};

/// An input for the machine, stamped with the time it arrived.
pub type Event = (Duration, Input);

/// Declared entities; dropping this undeclares them.
pub struct Subscriptions {
    _states: zenoh::pubsub::Subscriber<()>,
    _intents: zenoh::pubsub::Subscriber<()>,
    _traffic: zenoh::pubsub::Subscriber<()>,
    _tokens: zenoh::pubsub::Subscriber<()>,
    _alive: zenoh::liveliness::LivelinessToken,
    _map: tokio::task::JoinHandle<()>,
}

/// Decode a robot message and check that the id in the key matches the id in the body.
fn robot_message<T: WireMessage>(
    keys: &FleetKeys,
    sample: &Sample,
    id_of: impl Fn(&T) -> u32,
) -> Result<(T, Encoding), String> {
    let key = sample.key_expr().as_str();
    let (msg, enc) = decode_sample::<T>(sample).map_err(|e| e.to_string())?;
    match keys.robot_id(key) {
        Some(id) if id == id_of(&msg) => Ok((msg, enc)),
        _ => Err(format!("robot id {} in the body does not match the key", id_of(&msg))),
    }
}

/// Declare subscriptions, the coordinator's liveliness token and the map queryable.
pub async fn declare(
    session: &Session,
    keys: &FleetKeys,
    grid: &Grid,
    time: Timebase,
    events: UnboundedSender<Event>,
) -> zenoh::Result<Subscriptions> {
    let tx = events.clone();
    let k = keys.clone();
    let states = session
        .declare_subscriber(keys.all_states())
        .callback(move |sample: Sample| {
            let input = match robot_message::<StateMsg>(&k, &sample, |m| m.robot) {
                Ok((msg, encoding)) => Input::State { msg, encoding, source: None },
                Err(reason) => Input::Dropped(Dropped { key: sample.key_expr().to_string(), reason }),
            };
            let _ = tx.send((time.now(), input));
        })
        .await?;
    let tx = events.clone();
    let k = keys.clone();
    let intents = session
        .declare_subscriber(keys.all_intents())
        .callback(move |sample: Sample| {
            let input = match robot_message::<IntentMsg>(&k, &sample, |m| m.robot) {
                Ok((msg, _)) => Input::Intent { msg, source: None },
                Err(reason) => Input::Dropped(Dropped { key: sample.key_expr().to_string(), reason }),
            };
            let _ = tx.send((time.now(), input));
        })
        .await?;
    let traffic = batched_traffic(session, keys, time, events.clone()).await?;
    let tx = events;
    let k = keys.clone();
    let tokens = session
        .liveliness()
        .declare_subscriber(keys.all_robots_alive())
        .history(true)
        .callback(move |sample: Sample| {
            if let Some((robot, zid)) = k.robot_token(sample.key_expr().as_str()) {
                let alive = sample.kind() == SampleKind::Put;
                let _ = tx.send((time.now(), Input::Token { robot, zid: zid.to_string(), alive }));
            }
        })
        .await?;
    let zid = session.zid().to_string();
    let alive = session.liveliness().declare_token(keys.coordinator_alive(&zid)).await?;
    let map = serve_map(session, keys, grid).await?;
    Ok(Subscriptions {
        _states: states,
        _intents: intents,
        _traffic: traffic,
        _tokens: tokens,
        _alive: alive,
        _map: map,
    })
}

/// Ask the network which of robot `robot`'s liveliness tokens are live (the machine's
/// [`super::machine::Output::AskTokens`]): each token in the replies becomes an
/// [`Input::Token`] that is alive. Replies that name another robot are ignored.
pub fn ask_robot_tokens(
    session: &Session,
    keys: &FleetKeys,
    robot: u32,
    time: Timebase,
    events: UnboundedSender<Event>,
    timeout: Duration,
) {
    let k = keys.clone();
    qfleet_net::liveliness::ask(session, keys.robot_alive_any(robot), timeout, move |key| {
        if let Some((id, zid)) = k.robot_token(key)
            && id == robot
        {
            let _ = events.send((time.now(), Input::Token { robot, zid: zid.to_string(), alive: true }));
        }
    });
}

/// The batched states and intents of processes of many robots (`traffic/*`), each entry an
/// input as if it had come on its own key ([`traffic_inputs`]).
async fn batched_traffic(
    session: &Session,
    keys: &FleetKeys,
    time: Timebase,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(keys.all_traffic())
        .callback(move |sample: Sample| {
            let at = time.now();
            let decoded = decode_sample::<TrafficMsg>(&sample).map_err(|e| e.to_string());
            for input in traffic_inputs(&k, sample.key_expr().as_str(), decoded) {
                let _ = tx.send((at, input));
            }
        })
        .await
}

/// A batch received on `key` as the machine's inputs: a state or intent per entry. A batch
/// that did not decode, or whose key names another session than its body, is one
/// [`Input::Dropped`]; so is each entry that names another agent than its batch.
fn traffic_inputs(
    keys: &FleetKeys,
    key: &str,
    decoded: Result<(TrafficMsg, Encoding), String>,
) -> Vec<Input> {
    let dropped = |reason: String| Input::Dropped(Dropped { key: key.to_string(), reason });
    let (traffic, encoding) = match decoded {
        Ok((msg, enc)) => match msg.refusal(keys.traffic_agent(key)) {
            None => (msg, enc),
            Some(reason) => return vec![dropped(reason)],
        },
        Err(reason) => return vec![dropped(reason)],
    };
    let states =
        traffic.states.iter().map(|Routed { msg, .. }| match traffic.entry_refusal(&msg.agent, msg.v) {
            None => Input::State { msg: msg.clone(), encoding, source: None },
            Some(reason) => dropped(reason),
        });
    let intents =
        traffic.intents.iter().map(|Routed { msg, .. }| match traffic.entry_refusal(&msg.agent, msg.v) {
            None => Input::Intent { msg: msg.clone(), source: None },
            Some(reason) => dropped(reason),
        });
    states.chain(intents).collect()
}

/// Answer `map` queries with the grid: JSON when the query asks for it (`?encoding=json`, or a
/// JSON payload), bincode otherwise.
async fn serve_map(
    session: &Session,
    keys: &FleetKeys,
    grid: &Grid,
) -> zenoh::Result<tokio::task::JoinHandle<()>> {
    let msg = MapMsg { v: WIRE_VERSION, width: grid.width(), height: grid.height(), rows: grid.to_rows() };
    let queryable = session.declare_queryable(keys.map()).await?;
    let key = keys.map();
    Ok(tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let wants_json = query.parameters().get("encoding") == Some("json")
                || query.encoding().is_some_and(|e| wire_encoding(e) == Encoding::Json);
            let enc = if wants_json { Encoding::Json } else { Encoding::Bincode };
            let reply =
                query.reply(key.as_str(), wire::encode(&msg, enc)).encoding(zenoh_encoding(enc)).await;
            if let Err(e) = reply {
                tracing::warn!("map reply failed: {e}");
            }
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::Mode;

    fn state(robot: u32, agent: &str) -> Routed<StateMsg> {
        let msg = StateMsg {
            v: WIRE_VERSION,
            robot,
            tick: 1,
            pos: [0, 0],
            goal: [1, 1],
            mode: Mode::Centralized,
            plan_window: None,
            agent: agent.into(),
            intent_start: None,
            errand: None,
            errand_done: None,
        };
        Routed { region: Some([0, 0]), msg }
    }

    #[test]
    fn a_batch_is_its_entries_and_what_does_not_add_up_is_dropped() {
        let keys = FleetKeys::new("f");
        let intent = IntentMsg {
            v: WIRE_VERSION,
            robot: 3,
            start_tick: 1,
            path: vec![[0, 0]],
            agent: "z1".into(),
            priority: 1,
        };
        let batch = TrafficMsg {
            v: WIRE_VERSION,
            agent: "z1".into(),
            states: vec![state(1, "z1"), state(2, "z2")],
            intents: vec![Routed { region: None, msg: intent }],
        };
        let inputs = traffic_inputs(&keys, &keys.traffic("z1"), Ok((batch.clone(), Encoding::Json)));
        assert!(
            matches!(inputs.as_slice(), [
                Input::State { msg, encoding: Encoding::Json, .. },
                Input::Dropped(Dropped { reason, .. }),
                Input::Intent { msg: intent, .. },
            ] if msg.robot == 1 && reason.contains("`z2`") && intent.robot == 3),
            "{inputs:?}"
        );
        let mut newer = batch.clone();
        newer.states[0].msg.v = WIRE_VERSION + 1;
        let inputs = traffic_inputs(&keys, &keys.traffic("z1"), Ok((newer, Encoding::Json)));
        assert!(
            matches!(inputs.first(), Some(Input::Dropped(Dropped { reason, .. })) if reason.contains("schema version")),
            "an entry of another version is dropped as on its own key: {inputs:?}"
        );
        let on_another_key = traffic_inputs(&keys, &keys.traffic("z9"), Ok((batch, Encoding::Bincode)));
        assert!(matches!(on_another_key.as_slice(), [Input::Dropped(Dropped { .. })]), "{on_another_key:?}");
        let garbage = traffic_inputs(&keys, &keys.traffic("z1"), Err("bad bytes".into()));
        assert!(
            matches!(garbage.as_slice(), [Input::Dropped(Dropped { reason, .. })] if reason == "bad bytes"),
            "{garbage:?}"
        );
    }
}
