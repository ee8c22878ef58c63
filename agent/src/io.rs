//! The agent's Zenoh side: subscriptions turned into events, its liveliness token, the map query.
//!
//! Peers' states and intents come on the plain keys `robot/*/state` and `robot/*/intent` and,
//! with regions on, on the keys of the regions the machine names in
//! [`crate::machine::Output::Area`] ([`AreaSubscriptions`] declares and undeclares them); with
//! regions off the agent hears `robot/*/state/**` and `robot/*/intent/**`, every state and
//! intent on any key, so it also hears agents that do use regions.
//!
//! Callbacks only decode, stamp the arrival time and forward [`Input`]s; the machine decides.
//! Payloads that fail to decode become [`Input::Dropped`] so they are counted. The sender's
//! session id is not reported by this Zenoh build (it needs Zenoh's unstable `source_info`), so
//! `source` is `None` and trust rests on the liveliness tokens the messages name.

use crate::machine::Input;
use qfleet_common::error::Location;
use qfleet_common::grid::Grid;
use qfleet_common::mapfile::grid_from_rows;
use qfleet_common::wire::{FleetStatesMsg, HeartbeatMsg, IntentMsg, MapMsg, PlanMsg, StateMsg, WireMessage};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Timebase;
use qfleet_net::payload::decode_sample;
use qfleet_net::regions::{Region, RegionGrid};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;
use zenoh::Session;
use zenoh::sample::{Sample, SampleKind};

/// An input for the machine, stamped with the time it arrived.
pub type Event = (Duration, Input);

/// Declared entities; dropping this undeclares them.
pub struct Subscriptions {
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

fn forward<T: WireMessage>(
    tx: &UnboundedSender<Event>,
    time: &Timebase,
    sample: &Sample,
    keys: &FleetKeys,
    wrap: impl Fn(T) -> Input,
    robot_of: impl Fn(&T) -> Option<u32>,
) {
    let at = time.now();
    let key = sample.key_expr().as_str();
    let input = match decode_sample::<T>(sample) {
        Ok((msg, _)) => match robot_of(&msg) {
            Some(id) if keys.robot_id(key) != Some(id) => Input::Dropped {
                key: key.to_string(),
                reason: format!("robot id {id} does not match the key"),
            },
            _ => wrap(msg),
        },
        Err(e) => Input::Dropped { key: key.to_string(), reason: e.to_string() },
    };
    let _ = tx.send((at, input));
}

/// A subscriber on `key` forwarding each decoded message to the machine as `wrap` makes it;
/// `robot_of` names the robot a message is about, which must be the key's.
async fn subscriber<T: WireMessage + 'static>(
    session: &Session,
    key: String,
    keys: &FleetKeys,
    time: Timebase,
    tx: UnboundedSender<Event>,
    wrap: fn(T) -> Input,
    robot_of: fn(&T) -> Option<u32>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(key)
        .callback(move |s: Sample| forward::<T>(&tx, &time, &s, &k, wrap, robot_of))
        .await
}

/// A subscriber forwarding peers' states on `key` to the machine.
async fn state_subscriber(
    session: &Session,
    key: String,
    keys: &FleetKeys,
    time: Timebase,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let wrap = |msg| Input::PeerState { msg, source: None };
    subscriber::<StateMsg>(session, key, keys, time, tx, wrap, |m| Some(m.robot)).await
}

/// One subscriber for a region's states and intents, told apart by their keys.
async fn region_subscriber(
    session: &Session,
    region: Region,
    keys: &FleetKeys,
    time: Timebase,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(keys.region_traffic(region))
        .callback(move |s: Sample| {
            if k.is_intent(s.key_expr().as_str()) {
                let wrap = |msg| Input::PeerIntent { msg, source: None };
                forward::<IntentMsg>(&tx, &time, &s, &k, wrap, |m| Some(m.robot));
            } else {
                let wrap = |msg| Input::PeerState { msg, source: None };
                forward::<StateMsg>(&tx, &time, &s, &k, wrap, |m| Some(m.robot));
            }
        })
        .await
}

/// The subscribers of the regions the agent listens to, kept in step with the machine's area.
pub struct AreaSubscriptions {
    session: Session,
    keys: FleetKeys,
    time: Timebase,
    tx: UnboundedSender<Event>,
    subs: BTreeMap<Region, zenoh::pubsub::Subscriber<()>>,
}

impl AreaSubscriptions {
    pub fn new(session: &Session, keys: &FleetKeys, time: Timebase, tx: UnboundedSender<Event>) -> Self {
        AreaSubscriptions { session: session.clone(), keys: keys.clone(), time, tx, subs: BTreeMap::new() }
    }

    /// Listen to exactly the regions of `area`: new ones are declared before old ones go, so a
    /// robot moving on hears its neighbourhood throughout.
    pub async fn set(&mut self, area: &[Region]) -> zenoh::Result<()> {
        for &region in area {
            if !self.subs.contains_key(&region) {
                let sub =
                    region_subscriber(&self.session, region, &self.keys, self.time, self.tx.clone()).await?;
                self.subs.insert(region, sub);
            }
        }
        self.subs.retain(|r, _| area.contains(r));
        Ok(())
    }

    /// The regions listened to.
    pub fn regions(&self) -> Vec<Region> {
        self.subs.keys().copied().collect()
    }
}

/// Subscribe to the agent's plan, the coordinator and the peers; declare its liveliness token.
/// With `regions` on, peers' states come from the plain key here and from the regions of
/// [`AreaSubscriptions`].
pub async fn declare(
    session: &Session,
    keys: &FleetKeys,
    me: u32,
    regions: RegionGrid,
    time: Timebase,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<Subscriptions> {
    let mut subs = Vec::new();
    let plan = |msg| Input::Plan { msg, source: None };
    subs.push(
        subscriber::<PlanMsg>(session, keys.plan(me), keys, time, tx.clone(), plan, |m| Some(m.robot))
            .await?,
    );
    let heartbeat = |msg| Input::Heartbeat { msg, source: None };
    subs.push(
        subscriber::<HeartbeatMsg>(session, keys.heartbeat(), keys, time, tx.clone(), heartbeat, |_| None)
            .await?,
    );
    let (states, intents) = if regions.enabled() {
        (keys.plain_states(), keys.plain_intents())
    } else {
        (keys.all_states(), keys.all_intents())
    };
    subs.push(state_subscriber(session, states, keys, time, tx.clone()).await?);
    let intent = |msg| Input::PeerIntent { msg, source: None };
    subs.push(
        subscriber::<IntentMsg>(session, intents, keys, time, tx.clone(), intent, |m| Some(m.robot)).await?,
    );
    let (t, k) = (tx.clone(), keys.clone());
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.all_coordinators_alive())
            .history(true)
            .callback(move |s: Sample| {
                if let Some(zid) = k.coordinator_zid(s.key_expr().as_str()) {
                    let alive = s.kind() == SampleKind::Put;
                    let _ = t.send((time.now(), Input::CoordinatorToken { zid: zid.to_string(), alive }));
                }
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
                if let Some((robot, zid)) = k.robot_token(s.key_expr().as_str())
                    && robot != me
                {
                    let alive = s.kind() == SampleKind::Put;
                    let _ = t.send((time.now(), Input::PeerToken { robot, zid: zid.to_string(), alive }));
                }
            })
            .await?,
    );
    let zid = session.zid().to_string();
    let token = session.liveliness().declare_token(keys.robot_alive(me, &zid)).await?;
    Ok(Subscriptions { _subs: subs, _token: token })
}

/// Subscribe to the coordinator's state relay for every robot of the process: each relay is
/// decoded once and shared (it carries the whole fleet's states, and a process may host
/// hundreds of robots), then sent to each robot's machine through its own channel.
pub async fn declare_relay(
    session: &Session,
    keys: &FleetKeys,
    time: Timebase,
    robots: Vec<UnboundedSender<Event>>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let key = keys.relayed_states();
    session
        .declare_subscriber(key)
        .callback(move |sample: Sample| {
            let at = time.now();
            let input = match decode_sample::<FleetStatesMsg>(&sample) {
                Ok((msg, _)) => Input::RelayedStates { msg: std::sync::Arc::new(msg), source: None },
                Err(e) => Input::Dropped { key: sample.key_expr().to_string(), reason: e.to_string() },
            };
            for tx in &robots {
                let _ = tx.send((at, input.clone()));
            }
        })
        .await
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
