//! The agent's Zenoh side: subscriptions turned into events, its liveliness token, the map query.
//!
//! Callbacks only decode and forward; the event loop decides. Payloads that fail to decode
//! become [`Event::Dropped`] so they are counted.

use qfleet_common::error::Location;
use qfleet_common::grid::Grid;
use qfleet_common::mapfile::grid_from_rows;
use qfleet_common::wire::{HeartbeatMsg, IntentMsg, MapMsg, PlanMsg, StateMsg, WireMessage};
use qfleet_net::FleetKeys;
use qfleet_net::payload::decode_sample;
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;
use zenoh::Session;
use zenoh::sample::{Sample, SampleKind};

#[derive(Debug)]
pub enum Event {
    Plan(PlanMsg),
    Heartbeat(HeartbeatMsg, Instant),
    /// The coordinator's liveliness token appeared (true) or vanished (false).
    Coordinator(bool),
    PeerState(StateMsg),
    PeerIntent(IntentMsg),
    /// A peer's liveliness token appeared or vanished.
    PeerToken(u32, bool),
    Dropped {
        key: String,
        reason: String,
    },
}

/// Declared entities; dropping this undeclares them.
pub struct Subscriptions {
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

fn forward<T: WireMessage>(
    tx: &UnboundedSender<Event>,
    sample: &Sample,
    keys: &FleetKeys,
    me: u32,
    wrap: impl Fn(T) -> Event,
    robot_of: impl Fn(&T) -> Option<u32>,
) {
    let key = sample.key_expr().as_str();
    let event = match decode_sample::<T>(sample) {
        Ok((msg, _)) => {
            let in_key = keys.robot_id(key);
            match robot_of(&msg) {
                Some(id) if in_key != Some(id) => Event::Dropped {
                    key: key.to_string(),
                    reason: format!("robot id {id} does not match the key"),
                },
                Some(id) if id == me => return,
                _ => wrap(msg),
            }
        }
        Err(e) => Event::Dropped { key: key.to_string(), reason: e.to_string() },
    };
    let _ = tx.send(event);
}

/// Subscribe to the agent's plan, the coordinator and the peers; declare its liveliness token.
pub async fn declare(
    session: &Session,
    keys: &FleetKeys,
    me: u32,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<Subscriptions> {
    let mut subs = Vec::new();
    let (t, k) = (tx.clone(), keys.clone());
    subs.push(
        session
            .declare_subscriber(keys.plan(me))
            .callback(move |s: Sample| {
                // Our own plan: `me` is passed as "someone else" so it is not filtered out.
                forward::<PlanMsg>(&t, &s, &k, u32::MAX, Event::Plan, |m| Some(m.robot))
            })
            .await?,
    );
    let (t, k) = (tx.clone(), keys.clone());
    subs.push(
        session
            .declare_subscriber(keys.heartbeat())
            .callback(move |s: Sample| {
                let at = Instant::now();
                forward::<HeartbeatMsg>(&t, &s, &k, me, |m| Event::Heartbeat(m, at), |_| None)
            })
            .await?,
    );
    let (t, k) = (tx.clone(), keys.clone());
    subs.push(
        session
            .declare_subscriber(keys.all_states())
            .callback(move |s: Sample| {
                forward::<StateMsg>(&t, &s, &k, me, Event::PeerState, |m| Some(m.robot))
            })
            .await?,
    );
    let (t, k) = (tx.clone(), keys.clone());
    subs.push(
        session
            .declare_subscriber(keys.all_intents())
            .callback(move |s: Sample| {
                forward::<IntentMsg>(&t, &s, &k, me, Event::PeerIntent, |m| Some(m.robot))
            })
            .await?,
    );
    let t = tx.clone();
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.coordinator_alive())
            .history(true)
            .callback(move |s: Sample| {
                let _ = t.send(Event::Coordinator(s.kind() == SampleKind::Put));
            })
            .await?,
    );
    let (t, k) = (tx, keys.clone());
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.all_robots_alive())
            .history(true)
            .callback(move |s: Sample| {
                if let Some(id) = k.robot_id(s.key_expr().as_str())
                    && id != me
                {
                    let _ = t.send(Event::PeerToken(id, s.kind() == SampleKind::Put));
                }
            })
            .await?,
    );
    let token = session.liveliness().declare_token(keys.robot_alive(me)).await?;
    Ok(Subscriptions { _subs: subs, _token: token })
}

/// Ask the coordinator's `map` queryable for the grid, retrying until `give_up`.
pub async fn fetch_map(session: &Session, keys: &FleetKeys, give_up: Duration) -> Result<Grid, String> {
    let until = Instant::now() + give_up;
    let mut last_error = "no reply".to_string();
    while Instant::now() < until {
        match session.get(keys.map()).timeout(Duration::from_millis(500)).await {
            Ok(replies) => {
                while let Ok(reply) = replies.recv_async().await {
                    match reply.result() {
                        Ok(sample) => match decode_sample::<MapMsg>(sample) {
                            Ok((map, _)) => {
                                let rows: Vec<&str> = map.rows.iter().map(String::as_str).collect();
                                let width = usize::try_from(map.width).ok();
                                return grid_from_rows(&rows, width, |row| {
                                    Location::file("map from the coordinator")
                                        .with_field(format!("rows[{row}]"))
                                })
                                .map_err(|e| format!("the coordinator's map is invalid: {e}"));
                            }
                            Err(e) => last_error = e.to_string(),
                        },
                        Err(e) => last_error = format!("{e:?}"),
                    }
                }
            }
            Err(e) => last_error = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    Err(format!("no map from the coordinator's `{}` queryable within {give_up:?}: {last_error}", keys.map()))
}
