//! The agent's Zenoh side: subscriptions turned into events, its liveliness token, the map query.
//!
//! Peers' states and intents come on the plain keys `robot/*/state` and `robot/*/intent` and,
//! with regions on, on the keys of the regions the machine names in
//! [`crate::machine::Output::Area`] ([`AreaSubscriptions`] declares and undeclares them); with
//! regions off the agent hears `robot/*/state/**` and `robot/*/intent/**`, every state and
//! intent on any key, so it also hears agents that do use regions.
//!
//! The robots of one process share its subscriptions: what every robot hears is declared once
//! ([`declare_shared`]), a region once however many of them listen ([`RegionHub`]); a robot
//! has only its plan and errand subscribers and its token to itself ([`declare`]).
//!
//! Callbacks only decode, stamp the arrival time and forward [`Input`]s; the machine decides.
//! Payloads that fail to decode become [`Input::Dropped`] so they are counted. The sender's
//! session id is not reported by this Zenoh build (it needs Zenoh's unstable `source_info`), so
//! `source` is `None` and trust rests on the liveliness tokens the messages name.

use crate::machine::Input;
use qfleet_common::error::Location;
use qfleet_common::grid::Grid;
use qfleet_common::mapfile::grid_from_rows;
use qfleet_common::protocol::Dropped;
use qfleet_common::wire::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, MapMsg, PlanMsg, Routed, StateMsg, TrafficMsg,
    WireMessage,
};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Timebase;
use qfleet_net::payload::decode_sample;
use qfleet_net::regions::{Region, RegionGrid};
use std::collections::BTreeMap;
use std::sync::{Arc, PoisonError, RwLock};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;
use zenoh::Session;
use zenoh::sample::{Sample, SampleKind};

/// An input for the machine, stamped with the time it arrived.
pub type Event = (Duration, Input);

/// A robot's own entities (its plan subscriber and liveliness token); dropping this
/// undeclares them.
pub struct Subscriptions {
    _plan: zenoh::pubsub::Subscriber<()>,
    _errand: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// The robots of a process that hear one subscription: each robot's id and its inbox.
pub type Listeners = Vec<(u32, UnboundedSender<Event>)>;

/// Decode `sample` into the machine's input as `wrap` makes it; `robot_of` names the robot a
/// message is about, which must be the key's. A payload that does not decode, or that names
/// another robot than its key, becomes [`Input::Dropped`], so it is counted.
fn decode_input<T: WireMessage>(
    sample: &Sample,
    keys: &FleetKeys,
    wrap: impl Fn(T) -> Input,
    robot_of: impl Fn(&T) -> Option<u32>,
) -> Input {
    let key = sample.key_expr().as_str();
    match decode_sample::<T>(sample) {
        Ok((msg, _)) => match robot_of(&msg) {
            Some(id) if keys.robot_id(key) != Some(id) => Input::Dropped(Dropped {
                key: key.to_string(),
                reason: format!("robot id {id} does not match the key"),
            }),
            _ => wrap(msg),
        },
        Err(e) => Input::Dropped(Dropped { key: key.to_string(), reason: e.to_string() }),
    }
}

/// Send one input, stamped `at`, to every listener.
fn fan_out(listeners: &[(u32, UnboundedSender<Event>)], at: Duration, input: &Input) {
    for (_, tx) in listeners {
        let _ = tx.send((at, input.clone()));
    }
}

/// A subscriber on `key` whose samples are decoded once and sent to every listener.
async fn shared_subscriber<T: WireMessage + 'static>(
    session: &Session,
    key: String,
    keys: &FleetKeys,
    time: Timebase,
    listeners: Arc<Listeners>,
    wrap: fn(T) -> Input,
    robot_of: fn(&T) -> Option<u32>,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(key)
        .callback(move |s: Sample| {
            let at = time.now();
            fan_out(&listeners, at, &decode_input::<T>(&s, &k, wrap, robot_of));
        })
        .await
}

/// A region key's sample as the machine's input: an intent or a state, told apart by the key.
fn decode_traffic(s: &Sample, keys: &FleetKeys) -> Input {
    if keys.is_intent(s.key_expr().as_str()) {
        decode_input::<IntentMsg>(s, keys, |msg| Input::PeerIntent { msg, source: None }, |m| Some(m.robot))
    } else {
        decode_input::<StateMsg>(s, keys, |msg| Input::PeerState { msg, source: None }, |m| Some(m.robot))
    }
}

/// The robots of a process that listen to each region, shared by its region subscribers and
/// its batched-traffic subscriber, which dispatch by it.
pub type RegionListeners = Arc<RwLock<BTreeMap<Region, Listeners>>>;

/// Send `input` to the robots listening to `region`.
fn to_region(by_region: &RegionListeners, region: Region, at: Duration, input: &Input) {
    if let Some(listeners) = by_region.read().unwrap_or_else(PoisonError::into_inner).get(&region) {
        fan_out(listeners, at, input);
    }
}

/// One subscriber for a region's states and intents (told apart by their keys), heard by the
/// robots of the process that listen to the region.
async fn region_subscriber(
    session: &Session,
    region: Region,
    keys: &FleetKeys,
    time: Timebase,
    by_region: RegionListeners,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(keys.region_traffic(region))
        .callback(move |s: Sample| {
            let at = time.now();
            to_region(&by_region, region, at, &decode_traffic(&s, &k));
        })
        .await
}

/// One subscriber on every region's traffic, each sample sent to the robots listening to its
/// region in `by_region` (decoded only when one does).
async fn whole_subscriber(
    session: &Session,
    keys: &FleetKeys,
    time: Timebase,
    by_region: RegionListeners,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(keys.all_region_traffic())
        .callback(move |s: Sample| {
            let at = time.now();
            let Some(region) = k.traffic_region(s.key_expr().as_str()) else { return };
            let by_region = by_region.read().unwrap_or_else(PoisonError::into_inner);
            if let Some(listeners) = by_region.get(&region) {
                fan_out(listeners, at, &decode_traffic(&s, &k));
            }
        })
        .await
}

/// The batched traffic of processes of many robots (`traffic/*`), each entry handed on as if
/// it had come alone on its key: a region's to the robots of `by_region` that listen to it, a
/// plain-key one to every robot of `everyone`. An entry that names another agent than its
/// batch is dropped and counted, as is a batch that does not decode or whose key names
/// another session than its body.
async fn batched_traffic_subscriber(
    session: &Session,
    keys: &FleetKeys,
    time: Timebase,
    everyone: Arc<Listeners>,
    by_region: RegionListeners,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
    let k = keys.clone();
    session
        .declare_subscriber(keys.all_traffic())
        .callback(move |s: Sample| {
            let at = time.now();
            let key = s.key_expr().as_str();
            let dropped = |reason: String| Input::Dropped(Dropped { key: key.to_string(), reason });
            let traffic = match decode_sample::<TrafficMsg>(&s) {
                Ok((msg, _)) => match msg.refusal(k.traffic_agent(key)) {
                    None => msg,
                    Some(reason) => return fan_out(&everyone, at, &dropped(reason)),
                },
                Err(e) => return fan_out(&everyone, at, &dropped(e.to_string())),
            };
            let route = |region: Option<[u32; 2]>, input: &Input| match region {
                Some([rx, ry]) => to_region(&by_region, Region { rx, ry }, at, input),
                None => fan_out(&everyone, at, input),
            };
            for Routed { region, msg } in &traffic.states {
                let input = match traffic.entry_refusal(&msg.agent, msg.v) {
                    None => Input::PeerState { msg: msg.clone(), source: None },
                    Some(reason) => dropped(reason),
                };
                route(*region, &input);
            }
            for Routed { region, msg } in &traffic.intents {
                let input = match traffic.entry_refusal(&msg.agent, msg.v) {
                    None => Input::PeerIntent { msg: msg.clone(), source: None },
                    Some(reason) => dropped(reason),
                };
                route(*region, &input);
            }
        })
        .await
}

/// Robot `robot` (inbox `tx`) among a region's listeners, once.
fn join(listeners: &mut Listeners, robot: u32, tx: &UnboundedSender<Event>) {
    if !listeners.iter().any(|(id, _)| *id == robot) {
        listeners.push((robot, tx.clone()));
    }
}

/// Robot `robot` no longer among a region's listeners; true while others still listen.
fn leave(listeners: &mut Listeners, robot: u32) -> bool {
    listeners.retain(|(id, _)| *id != robot);
    !listeners.is_empty()
}

/// From this many robots a process takes every region's traffic on one subscription
/// ([`RegionHub::new`]) and sends its robots' states and intents batched
/// (`crate::batch::Outbox`).
pub const WHOLE_TRAFFIC_FROM_ROBOTS: usize = 8;

/// How a [`RegionHub`] subscribes.
enum Subscribing {
    /// One subscriber per region some robot of the process listens to.
    PerRegion(BTreeMap<Region, zenoh::pubsub::Subscriber<()>>),
    /// One subscriber on every region's traffic, declared on first use.
    Whole(Option<zenoh::pubsub::Subscriber<()>>),
}

/// The region subscriptions of one process, shared by its robots: each sample decoded once,
/// however many of the process's robots listen to its region.
///
/// Zenoh checks every sample a session receives against each of the session's subscribers, so
/// a process of 50 robots that each declared their own nine regions paid 450 key matches per
/// sample, and the CPU that took made its robots late. One subscriber per region, shared, still
/// left a 50-robot process on a large map with hundreds of region subscribers, about a quarter
/// of its CPU in Zenoh's key matching; from [`WHOLE_TRAFFIC_FROM_ROBOTS`] robots a process
/// takes every region's traffic on one subscriber and sends each sample on by its region
/// itself. Its robots' areas cover much of the map anyway; a process of a few robots keeps
/// hearing only its neighbourhood.
pub struct RegionHub {
    session: Session,
    keys: FleetKeys,
    time: Timebase,
    by_region: RegionListeners,
    subscribing: tokio::sync::Mutex<Subscribing>,
}

impl RegionHub {
    /// The hub of a process that runs `robots` robots.
    pub fn new(session: &Session, keys: &FleetKeys, time: Timebase, robots: usize) -> Arc<Self> {
        let subscribing = if robots >= WHOLE_TRAFFIC_FROM_ROBOTS {
            Subscribing::Whole(None)
        } else {
            Subscribing::PerRegion(BTreeMap::new())
        };
        Arc::new(RegionHub {
            session: session.clone(),
            keys: keys.clone(),
            time,
            by_region: Arc::default(),
            subscribing: tokio::sync::Mutex::new(subscribing),
        })
    }

    /// Which robots listen to which region (what batched traffic is dispatched by).
    pub fn listeners(&self) -> RegionListeners {
        self.by_region.clone()
    }

    /// Robot `robot` (inbox `tx`) listens to exactly the regions of `area`: new ones are
    /// subscribed and joined before old ones are left, so a robot moving on hears its
    /// neighbourhood throughout; a region no robot listens to any more is undeclared.
    async fn set(&self, robot: u32, tx: &UnboundedSender<Event>, area: &[Region]) -> zenoh::Result<()> {
        let mut subscribing = self.subscribing.lock().await;
        match &mut *subscribing {
            Subscribing::PerRegion(subscribers) => {
                for &region in area {
                    if let std::collections::btree_map::Entry::Vacant(entry) = subscribers.entry(region) {
                        let by_region = self.by_region.clone();
                        entry.insert(
                            region_subscriber(&self.session, region, &self.keys, self.time, by_region)
                                .await?,
                        );
                    }
                }
            }
            Subscribing::Whole(subscriber) => {
                if subscriber.is_none() {
                    let by_region = self.by_region.clone();
                    *subscriber =
                        Some(whole_subscriber(&self.session, &self.keys, self.time, by_region).await?);
                }
            }
        }
        let mut by_region = self.by_region.write().unwrap_or_else(PoisonError::into_inner);
        for &region in area {
            join(by_region.entry(region).or_default(), robot, tx);
        }
        by_region.retain(|region, listeners| area.contains(region) || leave(listeners, robot));
        if let Subscribing::PerRegion(subscribers) = &mut *subscribing {
            subscribers.retain(|region, _| by_region.contains_key(region));
        }
        Ok(())
    }

    /// The regions some robot of the process listens to, and how many Zenoh subscribers the
    /// hub holds for them.
    #[cfg(test)]
    async fn listened(&self) -> (Vec<Region>, usize) {
        let regions = self.by_region.read().unwrap_or_else(PoisonError::into_inner).keys().copied().collect();
        let subscribers = match &*self.subscribing.lock().await {
            Subscribing::PerRegion(subscribers) => subscribers.len(),
            Subscribing::Whole(subscriber) => usize::from(subscriber.is_some()),
        };
        (regions, subscribers)
    }
}

/// One robot's share of its process's [`RegionHub`], kept in step with the machine's area.
pub struct AreaSubscriptions {
    hub: Arc<RegionHub>,
    robot: u32,
    tx: UnboundedSender<Event>,
}

impl AreaSubscriptions {
    pub fn new(hub: Arc<RegionHub>, robot: u32, tx: UnboundedSender<Event>) -> Self {
        AreaSubscriptions { hub, robot, tx }
    }

    /// Listen to exactly the regions of `area`.
    pub async fn set(&mut self, area: &[Region]) -> zenoh::Result<()> {
        self.hub.set(self.robot, &self.tx, area).await
    }
}

/// Subscribe to robot `me`'s plan and declare its liveliness token.
pub async fn declare(
    session: &Session,
    keys: &FleetKeys,
    me: u32,
    time: Timebase,
    tx: UnboundedSender<Event>,
) -> zenoh::Result<Subscriptions> {
    let plan = |msg| Input::Plan { msg, source: None };
    let listeners = Arc::new(vec![(me, tx)]);
    let plan =
        shared_subscriber::<PlanMsg>(session, keys.plan(me), keys, time, listeners.clone(), plan, |m| {
            Some(m.robot)
        })
        .await?;
    let errand = |msg| Input::Errand { msg, source: None };
    let errand =
        shared_subscriber::<ErrandMsg>(session, keys.errand(me), keys, time, listeners, errand, |m| {
            Some(m.robot)
        })
        .await?;
    let zid = session.zid().to_string();
    let token = session.liveliness().declare_token(keys.robot_alive(me, &zid)).await?;
    Ok(Subscriptions { _plan: plan, _errand: errand, _token: token })
}

/// The subscriptions every robot of the process hears, declared once for all of them: the
/// heartbeat, the coordinator's state relay, the plain state and intent keys (with `regions`
/// on; without, every state and intent key), and the coordinator's and robots' liveliness
/// tokens (a robot is not told of its own). Each sample is decoded once and sent to each
/// robot's machine through its own channel; the relay carries the whole fleet's states, and a
/// process may host hundreds of robots. The batched traffic of processes of many robots is
/// heard here too, each entry by the robots its key would have reached (`by_region`, the
/// process's [`RegionHub::listeners`], for region keys).
pub async fn declare_shared(
    session: &Session,
    keys: &FleetKeys,
    regions: RegionGrid,
    time: Timebase,
    robots: Listeners,
    by_region: RegionListeners,
) -> zenoh::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let robots = Arc::new(robots);
    let mut subs = vec![batched_traffic_subscriber(session, keys, time, robots.clone(), by_region).await?];
    let heartbeat = |msg| Input::Heartbeat { msg, source: None };
    subs.push(
        shared_subscriber::<HeartbeatMsg>(
            session,
            keys.heartbeat(),
            keys,
            time,
            robots.clone(),
            heartbeat,
            |_| None,
        )
        .await?,
    );
    let relay = |msg| Input::RelayedStates { msg: Arc::new(msg), source: None };
    subs.push(
        shared_subscriber::<FleetStatesMsg>(
            session,
            keys.relayed_states(),
            keys,
            time,
            robots.clone(),
            relay,
            |_| None,
        )
        .await?,
    );
    let (states, intents) = if regions.enabled() {
        (keys.plain_states(), keys.plain_intents())
    } else {
        (keys.all_states(), keys.all_intents())
    };
    let state = |msg| Input::PeerState { msg, source: None };
    subs.push(
        shared_subscriber::<StateMsg>(session, states, keys, time, robots.clone(), state, |m| Some(m.robot))
            .await?,
    );
    let intent = |msg| Input::PeerIntent { msg, source: None };
    subs.push(
        shared_subscriber::<IntentMsg>(session, intents, keys, time, robots.clone(), intent, |m| {
            Some(m.robot)
        })
        .await?,
    );
    let (to, k) = (robots.clone(), keys.clone());
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.all_coordinators_alive())
            .history(true)
            .callback(move |s: Sample| {
                if let Some(zid) = k.coordinator_zid(s.key_expr().as_str()) {
                    let alive = s.kind() == SampleKind::Put;
                    fan_out(&to, time.now(), &Input::CoordinatorToken { zid: zid.to_string(), alive });
                }
            })
            .await?,
    );
    let k = keys.clone();
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.all_robots_alive())
            .history(true)
            .callback(move |s: Sample| {
                if let Some((robot, zid)) = k.robot_token(s.key_expr().as_str()) {
                    let (at, alive) = (time.now(), s.kind() == SampleKind::Put);
                    for (_, tx) in robots.iter().filter(|(me, _)| *me != robot) {
                        let _ = tx.send((at, Input::PeerToken { robot, zid: zid.to_string(), alive }));
                    }
                }
            })
            .await?,
    );
    Ok(subs)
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use qfleet_common::wire::{Encoding, WIRE_VERSION};
    use qfleet_net::{Role, ZenohArgs};
    use tokio::sync::mpsc::UnboundedReceiver;

    /// A state of `robot` at tick 0 on cell (0, 0), naming no agent.
    pub(crate) fn state(robot: u32) -> StateMsg {
        StateMsg::new(robot, 0, [0, 0], [0, 0])
    }

    /// The robots whose states are waiting in `rx`, after the session had time to deliver.
    async fn heard(rx: &mut UnboundedReceiver<Event>) -> Vec<u32> {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut robots = Vec::new();
        while let Ok((_, input)) = rx.try_recv() {
            if let Input::PeerState { msg, .. } = input {
                robots.push(msg.robot);
            }
        }
        robots
    }

    /// Robots 1 and 2 of one process listen to regions and move on; what each hears, and the
    /// hub's subscribers, for a process of `robots` robots.
    async fn regions_heard(robots: usize) -> Vec<usize> {
        // A lone peer on an ephemeral loopback port, linked to nothing: its own puts reach its
        // own subscribers.
        let args = ZenohArgs { listen: vec!["tcp/127.0.0.1:0".into()], ..ZenohArgs::default() };
        let session = qfleet_net::config::open(&args, Role::Coordinator).await.unwrap();
        let keys = FleetKeys::new("hub-test");
        let hub = RegionHub::new(&session, &keys, Timebase::new(), robots);
        let (a_tx, mut a_rx) = tokio::sync::mpsc::unbounded_channel();
        let (b_tx, mut b_rx) = tokio::sync::mpsc::unbounded_channel();
        let mut a = AreaSubscriptions::new(hub.clone(), 1, a_tx);
        let mut b = AreaSubscriptions::new(hub.clone(), 2, b_tx);
        let (r1, r2, r3) = (Region { rx: 0, ry: 0 }, Region { rx: 1, ry: 0 }, Region { rx: 2, ry: 0 });
        let mut subscribers = Vec::new();
        a.set(&[r1, r2]).await.unwrap();
        b.set(&[r2]).await.unwrap();
        let (listened, subs) = hub.listened().await;
        assert_eq!(listened, [r1, r2]);
        subscribers.push(subs);
        let put = |robot: u32, region| {
            let (session, key) = (session.clone(), keys.state_in(robot, region));
            async move {
                qfleet_net::payload::put(&session, &key, &state(robot), Encoding::Bincode).await.unwrap()
            }
        };
        put(7, r1).await;
        put(8, r2).await;
        assert_eq!(heard(&mut a_rx).await, [7, 8]);
        assert_eq!(heard(&mut b_rx).await, [8]);
        // Robot 1 moves on: r1 has no listener left and goes; r2 keeps robot 2.
        a.set(&[r3]).await.unwrap();
        let (listened, subs) = hub.listened().await;
        assert_eq!(listened, [r2, r3]);
        subscribers.push(subs);
        put(7, r1).await;
        put(8, r2).await;
        put(9, r3).await;
        assert_eq!(heard(&mut a_rx).await, [9]);
        assert_eq!(heard(&mut b_rx).await, [8]);
        let _ = session.close().await;
        subscribers
    }

    /// A batch's entries reach the robots their keys would have: a region's its listeners, a
    /// plain-key one every robot, and an entry naming another agent than its batch none.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn batched_traffic_is_heard_as_if_each_entry_came_on_its_key() {
        let args = ZenohArgs { listen: vec!["tcp/127.0.0.1:0".into()], ..ZenohArgs::default() };
        let session = qfleet_net::config::open(&args, Role::Coordinator).await.unwrap();
        let (keys, time) = (FleetKeys::new("batch-test"), Timebase::new());
        let hub = RegionHub::new(&session, &keys, time, WHOLE_TRAFFIC_FROM_ROBOTS);
        let (a_tx, mut a_rx) = tokio::sync::mpsc::unbounded_channel();
        let (b_tx, mut b_rx) = tokio::sync::mpsc::unbounded_channel();
        let everyone = Arc::new(vec![(1, a_tx.clone()), (2, b_tx.clone())]);
        let _sub =
            batched_traffic_subscriber(&session, &keys, time, everyone, hub.listeners()).await.unwrap();
        let (r1, r2) = (Region { rx: 0, ry: 0 }, Region { rx: 1, ry: 0 });
        AreaSubscriptions::new(hub.clone(), 1, a_tx).set(&[r1, r2]).await.unwrap();
        AreaSubscriptions::new(hub.clone(), 2, b_tx).set(&[r2]).await.unwrap();
        let named = |robot: u32, agent: &str| StateMsg { agent: agent.into(), ..state(robot) };
        let entry = |robot, region: Option<Region>, agent| Routed {
            region: region.map(|r| [r.rx, r.ry]),
            msg: named(robot, agent),
        };
        let batch = TrafficMsg {
            v: WIRE_VERSION,
            agent: "z1".into(),
            states: vec![
                entry(7, Some(r1), "z1"),
                entry(8, Some(r2), "z1"),
                entry(9, None, "z1"),
                entry(6, None, "z2"),
            ],
            intents: Vec::new(),
        };
        qfleet_net::payload::put(&session, &keys.traffic("z1"), &batch, Encoding::Bincode).await.unwrap();
        assert_eq!(heard(&mut a_rx).await, [7, 8, 9]);
        assert_eq!(heard(&mut b_rx).await, [8, 9]);
        // A batch on another session's key is dropped whole.
        qfleet_net::payload::put(&session, &keys.traffic("z2"), &batch, Encoding::Bincode).await.unwrap();
        assert_eq!(heard(&mut a_rx).await, Vec::<u32>::new());
        let _ = session.close().await;
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_region_is_heard_by_the_robots_that_listen_to_it_and_left_when_none_does() {
        assert_eq!(regions_heard(2).await, [2, 2], "one subscriber per region, not per robot");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_process_of_many_robots_hears_the_same_on_one_subscriber() {
        assert_eq!(regions_heard(WHOLE_TRAFFIC_FROM_ROBOTS).await, [1, 1]);
    }
}
