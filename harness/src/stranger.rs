//! The `forge` fault: a stranger on the network, with no credentials and no liveliness token,
//! that reads what it can and publishes forged fleet messages every tick.
//!
//! What it forges is what would hurt most if it were believed: a heartbeat with a huge epoch
//! and clock (an agent that adopts it ignores the real coordinator), for every robot it has seen
//! a plan from that huge epoch stepping it into its neighbour's cell, and for every robot a state
//! that puts it in another robot's cell. A fleet that holds its trust rules (or, in secured mode,
//! its access control) finishes the run as if the stranger were not there.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use qfleet_common::wire::{
    self, Encoding, HeartbeatMsg, Mode, PlanMsg, Routed, StateMsg, TrafficMsg, WIRE_VERSION,
};
use qfleet_net::config::build_config;
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use serde::Serialize;
use zenoh::Wait;

/// The forged epoch: far in the future of any real coordinator's.
pub const FORGED_EPOCH: u64 = 1 << 62;
/// The forged clock.
pub const FORGED_TICK: u64 = 1_000_000_000;

/// What the stranger managed, for the run report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct StrangerReport {
    /// Forged messages published.
    pub forged_sent: u64,
    /// Fleet messages the stranger received from others (its own are not counted).
    pub messages_read: u64,
    /// Zenoh peers the stranger's session was linked to at the end.
    pub peers_linked: usize,
}

/// A session with no credentials on the fleet's endpoints.
pub struct Stranger {
    session: zenoh::Session,
    keys: FleetKeys,
    read: Arc<AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    sent: u64,
    last_tick: Option<u64>,
}

impl Stranger {
    /// Connects (plain TCP, no credentials) to `endpoints` and subscribes to the whole fleet.
    pub fn join(endpoints: &[String], fleet: &str) -> Result<Self, String> {
        let args = ZenohArgs { connect: endpoints.to_vec(), ..Default::default() };
        let mut config = build_config(&args, Role::Observer).map_err(|e| e.to_string())?;
        // Do not wait at start-up for links a secured fleet will never grant.
        config.insert_json5("connect/timeout_ms", "0").map_err(|e| e.to_string())?;
        let session = zenoh::open(config).wait().map_err(|e| format!("stranger: cannot open zenoh: {e}"))?;
        let keys = FleetKeys::new(fleet);
        let read = Arc::new(AtomicU64::new(0));
        let counter = read.clone();
        let subscriber = session
            .declare_subscriber(keys.everything())
            .allowed_origin(zenoh::sample::Locality::Remote)
            .callback(move |_| {
                counter.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .map_err(|e| format!("stranger: cannot subscribe: {e}"))?;
        Ok(Stranger { session, keys, read, _subscriber: subscriber, sent: 0, last_tick: None })
    }

    /// Publishes one round of forgeries for `tick`, once per tick: a heartbeat, a plan per robot
    /// in `cells` stepping it into the next robot's cell, a state per robot claiming that cell.
    pub fn forge(&mut self, tick: u64, cells: &BTreeMap<u32, [u32; 2]>) {
        if self.last_tick.is_some_and(|t| t >= tick) {
            return;
        }
        self.last_tick = Some(tick);
        // It names its own session: it holds no coordinator or robot token for it.
        let me = self.session.zid().to_string();
        let heartbeat = HeartbeatMsg {
            v: WIRE_VERSION,
            tick: FORGED_TICK + tick,
            epoch: FORGED_EPOCH,
            robots: 0,
            coordinator: me.clone(),
        };
        self.put(&self.keys.heartbeat(), &heartbeat);
        let robots: Vec<(u32, [u32; 2])> = cells.iter().map(|(&id, &pos)| (id, pos)).collect();
        let mut batch =
            TrafficMsg { v: WIRE_VERSION, agent: me.clone(), states: Vec::new(), intents: Vec::new() };
        for (i, &(id, pos)) in robots.iter().enumerate() {
            let (_, target) = robots[(i + 1) % robots.len()];
            let plan = PlanMsg {
                v: WIRE_VERSION,
                robot: id,
                window: FORGED_TICK,
                epoch: FORGED_EPOCH,
                start_tick: tick + 1,
                path: vec![pos, target, target],
                coordinator: me.clone(),
            };
            self.put(&self.keys.plan(id), &plan);
            let state = StateMsg {
                v: WIRE_VERSION,
                robot: id,
                tick,
                pos: target,
                goal: target,
                mode: Mode::Centralized,
                plan_window: None,
                agent: me.clone(),
                intent_start: None,
                errand: None,
                errand_done: None,
            };
            self.put(&self.keys.state(id), &state);
            batch.states.push(Routed { region: None, msg: state });
        }
        // The same states again, batched as a process of many robots sends them.
        self.put(&self.keys.traffic(&me), &batch);
    }

    fn put<M: wire::WireMessage>(&mut self, key: &str, message: &M) {
        let bytes = wire::encode(message, Encoding::Json);
        if self.session.put(key, bytes).encoding(zenoh::bytes::Encoding::APPLICATION_JSON).wait().is_ok() {
            self.sent += 1;
        }
    }

    /// What it sent and read so far.
    pub fn report(&self) -> StrangerReport {
        StrangerReport {
            forged_sent: self.sent,
            messages_read: self.read.load(Ordering::Relaxed),
            peers_linked: self.session.info().peers_zid().wait().count(),
        }
    }
}
