//! The agent's decisions as a pure state machine: [`Agent::step`] takes the time and one
//! [`Input`] (a decoded message with its sender, a liveliness change, a wake-up) and returns
//! the [`Output`]s (messages to publish, the robot's moves, log lines). No Zenoh, no tokio and
//! no clock reads: the Zenoh driver ([`crate::driver`]) and the deterministic simulator feed it.
//!
//! Times are [`Duration`]s since the unix epoch (see [`qfleet_net::clock::Timebase`]).
//!
//! Rules it keeps, whatever the timing of its inputs:
//! - **One cell per executed tick.** At each tick it executes, the robot moves at most one cell
//!   along what it follows, and only if it was on it at the tick before; a robot that missed
//!   ticks (a loaded machine) waits, counts `late_ticks`, and its next state tells the
//!   coordinator where it really is, so the coordinator re-plans from there.
//! - **Fallback never races for a cell.** In fallback the robot enters a cell only when no peer
//!   could be in it at that tick. A peer in fallback moves at the tick after its latest state
//!   only along the intent that state names: when the robot holds that intent (or the state
//!   names none, and is not the first of its fallback) the peer is known up to that tick, and
//!   in doubt after it only by the cells it could reach since (a peer whose clock runs a tick
//!   or more behind is always read a state late); with stale or missing information about any
//!   other peer within reach it stays. In centralised mode the same check is made except that
//!   centralised peers are trusted to go where the plan sends them: a robot still never enters
//!   a cell a peer stood on at the tick before (it might not leave it, e.g. when a plan was
//!   lost), so a late or lost message costs a wait, not a collision.
//! - **Fallback gives way by priority, and parked robots too.** Conflicting intents are settled
//!   by [`crate::priority`] (PIBT's order, inherited by a robot that gives way); a robot idle at
//!   its goal steps aside for an intent through its cell. This only decides who plans around
//!   whom: the rule above still decides every step.
//! - **Cut off, it stops.** With no word from any peer or coordinator for [`ISOLATION_TICKS`]
//!   ticks (a partition) the robot stays where it is; a peer whose token vanishes is avoided, in
//!   either mode, within the cells it could have reached from where it was last seen until its
//!   token was gone (its last states may have been lost: the coordinator alone cannot vouch for
//!   where it stopped; trusting it here let robots collide in the 100 000-seed soak).
//! - **Back from fallback.** While the coordinator talks again, a robot in fallback holds where
//!   it stands (an intent that stays, published) so the coordinator's next window starts where
//!   the robot is, and takes that window; in fallback the intent followed is re-published every
//!   tick, so one lost message does not leave peers and coordinator predicting an old one.
//! - **Silence.** The coordinator counts as gone as soon as its liveliness token is (its process
//!   or its link is gone, and nothing it sends is trusted any more), or when heartbeats have
//!   stopped for `silence` plus a bounded grace while the token stays (a frozen process), and
//!   only while the agent hears someone else (a deaf agent stands). A loaded machine that
//!   delays heartbeats therefore causes no fallback.
//! - **Trust.** A heartbeat or plan counts only when it names a coordinator whose liveliness
//!   token `coordinator/alive/{zid}` is up (and, where the transport reports the sender's session
//!   id, it is that one). A new epoch must be newer than the last and not further than
//!   [`EPOCH_AHEAD`] in the future of the agent's own clock; a heartbeat never moves the running
//!   tick clock by more than [`MAX_CLOCK_STEP_TICKS`] ticks (one read late moves nothing but
//!   still counts, unless it is later than `silence`; only [`AHEAD_TO_RESYNC`] in a row that
//!   say the clock is behind set it anew: it was taken from a heartbeat read late). A clock
//!   from the origin hint (`clock_origin_ms`, read on this machine's clock) is a guess: the
//!   first trusted heartbeat sets it, however far off. Peers' states and intents count
//!   only when they name a live token of that robot.
//! - **Hear the neighbourhood, not the fleet.** With regions on ([`RegionGrid`]), a state goes
//!   on the key of the robot's region except every `beacon` ticks, when it goes on the plain
//!   key every agent hears; the machine says which ([`Output::State`]) and which regions to
//!   listen to ([`Output::Area`]: those meeting the square of `radius` cells around the robot,
//!   with one cell of slack), and the driver subscribes. Nothing in the rules above changes:
//!   a peer heard only by its beacons is stale, so it is avoided within every cell it could have
//!   reached since; it is more than `radius` cells off, and with `beacon + 1 < radius` that
//!   region of doubt does not reach the robot before the next beacon shrinks it again. A peer
//!   not heard at all yet (a restart) blocks everything until its first beacon. While the
//!   coordinator's state relay comes ([`Input::RelayedStates`]: every robot's latest state, once
//!   a tick) there are no beacons: each relayed state counts as that robot's state heard late,
//!   under the same token check, and never replaces a newer one, so far peers stay known to
//!   within a tick or two and the messages an agent receives grow with its neighbourhood. The
//!   relay is taken only from the coordinator followed, while it talks. In fallback the
//!   regions stay: states on the region's key and beacons every `beacon` ticks, and intents
//!   on the key of the region the robot is in (sent again every tick, so a robot that comes
//!   near hears the intent its peer follows a tick later). Peers are then what tells a robot
//!   it is not cut off ([`ISOLATION_TICKS`]), and the staggered beacons of the others bring
//!   a word every tick only in a fleet that has at least two live robots at each beacon
//!   phase: in a smaller one every state is a beacon, as with regions off. So the traffic of a
//!   fleet in fallback grows with the neighbourhoods plus `n / beacon` per robot, not `n`.

use crate::fallback::{Passing, PeerView, intent_needs, obstacles, plan_intent};
use crate::priority::{Claim, Priority, must_yield};
use crate::stats::AgentStats;
use crate::track::Track;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::protocol::peers::Change;
use qfleet_common::protocol::{DropLog, Dropped, FleetTiming, Liveness};
use qfleet_common::wire::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, from_wire_pos,
    to_wire_pos,
};
use qfleet_net::clock::Clock;
use qfleet_net::regions::{Region, RegionGrid};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

/// How far ahead of the agent's own clock a new epoch may be (epochs default to unix ms).
pub const EPOCH_AHEAD: Duration = Duration::from_secs(60);
/// The most a heartbeat may move the running tick clock, in ticks.
pub const MAX_CLOCK_STEP_TICKS: u32 = 2;
/// Ticks between two publications of an unchanged fallback intent.
pub const INTENT_REPEAT_TICKS: u64 = 4;
/// How late, in ticks, a robot giving way takes the higher intents to be when no plan clears
/// them on time, tried in turn (see [`Agent::plan_local`]).
pub const HELD_UP_TICKS: [u32; 4] = [0, 2, 4, 8];
/// Ticks in a row a held-up fallback intent is carried on before the robot plans afresh.
pub const MAX_INTENT_DELAYS: u32 = 3;
/// Heartbeats in a row, agreeing with each other, that must say the clock is behind by more
/// than [`MAX_CLOCK_STEP_TICKS`] before the agent takes theirs.
pub const AHEAD_TO_RESYNC: u32 = 3;
/// A robot publishes no beacon while it took a state relay of the coordinator's tick this many
/// ticks ago or later: the relay tells the fleet where it is.
pub const RELAY_FRESH_TICKS: u64 = 2;
/// Ticks without a word from any peer or coordinator after which a robot counts itself cut off
/// and stops moving: its peers may by then take it for stopped where they saw it last.
pub const ISOLATION_TICKS: u64 = 2;

/// What one heartbeat's tick, read now, says about the agent's tick clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ClockEvidence {
    /// Within the bound: taken (the clock moves to it when it is the least delayed or new).
    Taken,
    /// Read later than the bound allows, but within `silence`: the clock stays.
    Late,
    /// Read more than `silence` late: it does not show the coordinator at work now.
    Stale,
    /// Read earlier than its tick could have begun by the bound: a clock this far ahead is not
    /// taken, unless [`AHEAD_TO_RESYNC`] heartbeats in a row say so.
    Ahead,
}

/// Fixed settings of one agent.
#[derive(Clone, Debug)]
pub struct AgentSettings {
    pub id: u32,
    pub start: Pos,
    pub goal: Pos,
    /// The robot appears (publishes states) from this tick on.
    pub start_time: u64,
    /// The fleet's tick and silence: heartbeats stopped for [`FleetTiming::hold_out`] while
    /// the coordinator's token stays up mean it is frozen (with its token gone it counts as
    /// gone at once).
    pub timing: FleetTiming,
    /// Wall-clock time (unix ms) of tick 0, for runs without a coordinator.
    pub clock_origin_ms: Option<u64>,
    /// This agent's Zenoh session id, named in its states and intents.
    pub zid: String,
    /// The fleet's region grid ([`RegionGrid::off`]: every state on the plain key).
    pub regions: RegionGrid,
    /// Where every other robot of the fleet was at some tick: the scenario's start cells at
    /// their start ticks. A robot moves at most one cell per tick, so this bounds where a peer
    /// can be before this agent hears a word from it; without it, an agent (re)started while a
    /// peer is crashed or cut off would not know that peer exists and could drive into it.
    /// Empty when the fleet is unknown (a robot given by `--start`/`--goal` alone).
    pub fleet: Vec<Sighting>,
}

/// A robot seen in a cell at a tick (and, before a start tick, standing there).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Sighting {
    pub robot: u32,
    pub cell: Pos,
    pub tick: u64,
}

/// Something the agent learns.
#[derive(Clone, Debug)]
pub enum Input {
    /// Nothing arrived; time passed (the driver wakes the machine at [`Agent::next_wake`]).
    Wake,
    /// A plan on this robot's plan key; `source` is the sender's session id when known.
    Plan {
        msg: PlanMsg,
        source: Option<String>,
    },
    Heartbeat {
        msg: HeartbeatMsg,
        source: Option<String>,
    },
    /// An errand on this robot's errand key (a lifelong fleet).
    Errand {
        msg: ErrandMsg,
        source: Option<String>,
    },
    /// A coordinator's liveliness token appeared or vanished.
    CoordinatorToken {
        zid: String,
        alive: bool,
    },
    PeerState {
        msg: StateMsg,
        source: Option<String>,
    },
    /// The coordinator's relay of every robot's latest state (decoded once per process and
    /// shared by the robots it hosts).
    RelayedStates {
        msg: Arc<FleetStatesMsg>,
        source: Option<String>,
    },
    PeerIntent {
        msg: IntentMsg,
        source: Option<String>,
    },
    /// A peer's liveliness token appeared or vanished.
    PeerToken {
        robot: u32,
        zid: String,
        alive: bool,
    },
    /// A payload that could not be taken (counted, and logged within [`DropLog`]'s bounds).
    Dropped(Dropped),
}

/// Log levels of [`Output::Log`] (the fleet's, shared by both machines).
pub use qfleet_common::protocol::Level;

/// Something the agent does.
#[derive(Clone, Debug, PartialEq)]
pub enum Output {
    /// Publish this robot's state: on its region's key, or (`None`) on the plain key.
    State(StateMsg, Option<Region>),
    /// Listen to the states of these regions (and of the plain key) from now on, instead of the
    /// regions named before: the agent's area changed. Never output with regions off.
    Area(Vec<Region>),
    /// Publish this robot's fallback intent: on its region's key, or (`None`, regions off) on
    /// the plain key.
    Intent(IntentMsg, Option<Region>),
    /// The robot moved (or waited, `from == to`) at `tick`; `epoch` is the epoch of the
    /// coordinator plan it moved by (`None`: its own intent, or it waited).
    Moved {
        tick: u64,
        from: Pos,
        to: Pos,
        epoch: Option<u64>,
    },
    Log {
        level: Level,
        message: String,
    },
}

/// What the agent knows about a peer.
#[derive(Clone, Debug)]
struct Peer {
    pos: Pos,
    /// Tick of the latest state (`None`: known from an intent only).
    tick: Option<u64>,
    mode: Mode,
    /// The intent its latest state names.
    intent_start: Option<u64>,
    intent: Option<Track>,
    /// The priority its intent was made with.
    intent_priority: Priority,
    /// The tick of the first state of its current fallback heard (`None`: not in fallback as
    /// far as its states say).
    fallback_since: Option<u64>,
    /// Its liveliness tokens and, once every one is gone, the tick (of this agent's clock, plus
    /// one for the peers' clock offsets) by which it had stopped moving: a crashed agent at
    /// once, a cut-off one after [`ISOLATION_TICKS`], well within a liveliness lease.
    live: Liveness,
}

impl Peer {
    fn new(pos: Pos) -> Self {
        Peer {
            pos,
            tick: None,
            mode: Mode::Centralized,
            intent_start: None,
            intent: None,
            intent_priority: Priority::AT_GOAL,
            fallback_since: None,
            live: Liveness::default(),
        }
    }
}

pub struct Agent {
    settings: AgentSettings,
    grid: Arc<Grid>,
    distances: DistanceCache,
    /// The map with stopped peers walled in (and its distances), for the last set of them.
    walled: Option<(Vec<Pos>, Grid, DistanceCache)>,
    cfg: PlannerConfig,
    pos: Pos,
    clock: Option<Clock>,
    /// The origin the clock was anchored at (first heartbeat of an epoch, or the command line).
    anchor: Option<Duration>,
    /// Heartbeats in a row, of one epoch, read earlier than the clock allows: `(epoch, count,
    /// earliest origin, latest origin)`. See [`Agent::observe_clock`].
    ahead: Option<(u64, u32, Duration, Duration)>,
    /// The clock came from `--clock-origin-ms`, not from a coordinator.
    clock_from_origin: bool,
    last_tick: Option<u64>,
    in_fallback: bool,
    published_mode: Option<Mode>,
    epoch: Option<u64>,
    /// The coordinator the accepted epoch belongs to.
    coordinator: Option<String>,
    /// The coordinators' live tokens (any coordinator's session), by the trust rule.
    coordinator_tokens: Liveness,
    /// Plans of the current epoch: `(window, track)`, oldest first.
    plans: Vec<(u64, Track)>,
    window: Option<u64>,
    /// Epoch of the plan the robot last moved by.
    followed_epoch: Option<u64>,
    /// The intent followed in fallback, and whether it is the committed rest of a window.
    intent: Option<(Track, bool)>,
    /// The priority the intent was made with (see [`crate::priority`]).
    intent_priority: Priority,
    /// The last tick the robot stood on its goal (0 if it never did): it has been away since.
    last_at_goal: u64,
    /// A lifelong fleet: the errand the robot is on (its goal is the errand's cell), and the
    /// last one it finished.
    errand: Option<u64>,
    errand_done: Option<u64>,
    /// Start tick of the last intent made: every new intent starts later, so a start tick
    /// names one intent.
    last_intent_start: Option<u64>,
    /// The intent last published, by its start tick, and the tick it went out at.
    intent_sent: Option<(u64, u64)>,
    /// The higher intents the robot's own intent was planned around, by robot and start tick: a
    /// conflict with one of them was accepted when the plan was made (see
    /// [`Agent::plan_local`]) and is no reason to plan again.
    planned_around: BTreeMap<u32, u64>,
    /// Times in a row the fallback intent was carried on a tick later instead of re-planned.
    intent_delays: u32,
    /// A peer's intent this robot must yield to came after it had already re-planned in this
    /// tick: it re-plans once at its next tick (see [`Agent::on_peer_intent`]).
    yield_due: bool,
    /// A coordinator plan waiting for its start tick to end the fallback: `(window, epoch, track)`.
    pending: Option<(u64, u64, Track)>,
    peers: BTreeMap<u32, Peer>,
    last_heartbeat: Option<Duration>,
    /// The coordinator's tick of the last state relay taken.
    last_relay: Option<u64>,
    /// When a trusted message from anyone last arrived.
    last_heard: Option<Duration>,
    /// The robot is cut off (see [`ISOLATION_TICKS`]) as of the last wake-up.
    isolated: bool,
    /// The tick whose step waits for a peer's state (see [`Agent::waits_for_news`]).
    news_wait: Option<u64>,
    /// Fallback began with nothing committed left: the first local plan is made at the next
    /// step, right after the mode change went out (see [`Agent::enter_fallback`]).
    local_plan_due: bool,
    /// When the machine took its first input.
    started: Option<Duration>,
    /// The time of the step being taken, for the statistics' stamps.
    now: Duration,
    last_idle_state: Option<Duration>,
    /// The regions the agent listens to (as last output in [`Output::Area`]).
    area: Vec<Region>,
    stats: AgentStats,
    /// The log lines of dropped messages, at most one per kind per interval.
    drops: DropLog,
    out: Vec<Output>,
}

impl Agent {
    pub fn new(settings: AgentSettings, grid: Arc<Grid>, cfg: PlannerConfig) -> Self {
        let clock = settings.clock_origin_ms.map(|ms| Clock::from_unix_origin(ms, settings.timing.tick));
        let stats = AgentStats { robot: settings.id, ..AgentStats::default() };
        let peers = settings
            .fleet
            .iter()
            .filter(|s| s.robot != settings.id)
            .map(|s| (s.robot, Peer { tick: Some(s.tick), ..Peer::new(s.cell) }))
            .collect();
        Agent {
            pos: settings.start,
            settings,
            grid,
            distances: DistanceCache::new(),
            walled: None,
            cfg,
            clock_from_origin: clock.is_some(),
            anchor: clock.map(|c| c.origin()),
            ahead: None,
            clock,
            last_tick: None,
            in_fallback: false,
            published_mode: None,
            epoch: None,
            coordinator: None,
            coordinator_tokens: Liveness::default(),
            plans: Vec::new(),
            window: None,
            followed_epoch: None,
            intent: None,
            intent_priority: Priority::AT_GOAL,
            last_at_goal: 0,
            errand: None,
            errand_done: None,
            last_intent_start: None,
            intent_delays: 0,
            planned_around: BTreeMap::new(),
            yield_due: false,
            intent_sent: None,
            pending: None,
            peers,
            last_heartbeat: None,
            last_relay: None,
            last_heard: None,
            isolated: false,
            news_wait: None,
            local_plan_due: false,
            started: None,
            now: Duration::ZERO,
            last_idle_state: None,
            area: Vec::new(),
            stats,
            drops: DropLog::default(),
            out: Vec::new(),
        }
    }

    /// The robot's cell.
    pub fn pos(&self) -> Pos {
        self.pos
    }

    /// The last tick the robot executed.
    pub fn last_tick(&self) -> Option<u64> {
        self.last_tick
    }

    pub fn in_fallback(&self) -> bool {
        self.in_fallback
    }

    /// The newest coordinator epoch accepted.
    pub fn epoch(&self) -> Option<u64> {
        self.epoch
    }

    /// The epoch of the plan the robot last moved by.
    pub fn followed_epoch(&self) -> Option<u64> {
        self.followed_epoch
    }

    pub fn settings(&self) -> &AgentSettings {
        &self.settings
    }

    /// The counters so far (final position and arrival filled in).
    pub fn stats(&self) -> AgentStats {
        let mut s = self.stats.clone();
        s.final_tick = self.last_tick;
        s.final_pos = Some(to_wire_pos(self.pos));
        s.arrived = self.pos == self.settings.goal;
        s
    }

    fn log(&mut self, level: Level, message: String) {
        self.out.push(Output::Log { level, message });
    }

    /// A message of `kind` was dropped (and counted by the caller): its line goes out only if
    /// that kind's interval allows ([`DropLog`]), so a flood costs counters, not logs.
    fn log_drop(&mut self, level: Level, kind: &'static str, detail: impl FnOnce() -> String) {
        if let Some((level, message)) = self.drops.note(self.now, level, kind, detail) {
            self.log(level, message);
        }
    }

    /// When the machine wants to be woken next, at the latest (it may be woken earlier).
    pub fn next_wake(&self, now: Duration) -> Duration {
        if self.local_plan_due {
            return now;
        }
        let mut wake = now + self.settings.timing.tick / 4;
        if let Some(clock) = &self.clock {
            let next_tick = self.last_tick.map_or(0, |t| t + 1);
            let start = clock.start_of(next_tick);
            let patience = start + self.news_patience();
            // A tick begun and not taken waits for a peer's state, at most until `patience`.
            let due = if (start..patience).contains(&now) { patience } else { start };
            wake = wake.min(due.max(now));
        }
        if !self.in_fallback
            && let Some(hb) = self.last_heartbeat
        {
            wake = wake.min((hb + self.settings.timing.silence).max(now));
        }
        wake
    }

    /// The regions the agent listens to (empty with regions off).
    pub fn area(&self) -> &[Region] {
        &self.area
    }

    /// Take one input at `now`; return what to do.
    pub fn step(&mut self, now: Duration, input: Input) -> Vec<Output> {
        self.step_all(now, std::iter::once(input))
    }

    /// One step over every input that is in by `now`: all of them are taken before the
    /// robot's ticks and plans come due, so those are decided on everything heard.
    ///
    /// An agent whose process was starved finds a backlog of peers' news, heartbeats and
    /// tokens. Stepped one input at a time, the first of them brought each missed tick due,
    /// with a local plan made on news a second old, and while that plan ran on the starved
    /// machine more news came in behind: at 100 processes on 2 cores a robot in fallback read
    /// its restarted coordinator's heartbeat 12 s late, replanning all the while.
    pub fn step_all(&mut self, now: Duration, inputs: impl IntoIterator<Item = Input>) -> Vec<Output> {
        self.now = now;
        self.plan_if_due();
        for input in inputs {
            self.on_input(now, input);
        }
        self.advance(now);
        self.update_area();
        for (level, message) in self.drops.flush(now) {
            self.log(level, message);
        }
        std::mem::take(&mut self.out)
    }

    /// Listen to the regions around the robot's cell (see [`RegionGrid::next_area`]).
    fn update_area(&mut self) {
        let (w, h) = (self.grid.width(), self.grid.height());
        if let Some(area) = self.settings.regions.next_area(&self.area, self.pos, w, h) {
            self.area = area.clone();
            self.out.push(Output::Area(area));
        }
    }

    /// Where the state of `tick` goes: the robot's region, or (`None`) the plain key for a
    /// beacon and with regions off. While the coordinator's state relays come in, there are no
    /// beacons: the relay tells every agent where this robot was. With the coordinator silent
    /// (fallback) the beacons are what tells a robot it is not cut off, so when the fleet is
    /// too small for the beacons of others to come every tick
    /// ([`Agent::beacons_come_every_tick`]) every state is a beacon.
    fn state_region(&self, tick: u64) -> Option<Region> {
        let regions = self.settings.regions;
        if self.relay_fresh(tick) {
            return regions.region_of(self.pos);
        }
        let heard_anyway = self.coordinator_talking() || self.beacons_come_every_tick();
        if regions.beacon_at(self.settings.id, tick) || !heard_anyway {
            return None;
        }
        regions.region_of(self.pos)
    }

    /// A state relay of the coordinator's tick `tick - RELAY_FRESH_TICKS` or later was taken,
    /// and the coordinator still talks.
    fn relay_fresh(&self, tick: u64) -> bool {
        self.last_relay.is_some_and(|r| r + RELAY_FRESH_TICKS >= tick) && self.coordinator_talking()
    }

    /// At every tick at least two live peers (a token up) other than this robot beacon: the staggered
    /// beacons ([`RegionGrid::beacon_at`]) of the fleet this agent knows cover each phase twice,
    /// so one lost or dead peer still leaves a word a tick from far off, and a robot alone in
    /// its area does not take itself for cut off ([`ISOLATION_TICKS`]).
    fn beacons_come_every_tick(&self) -> bool {
        let period = self.settings.regions.beacon.max(1);
        if (self.peers.len() as u64) < 2 * period {
            return false;
        }
        let mut per_phase: BTreeMap<u64, u32> = BTreeMap::new();
        for (id, _) in self.peers.iter().filter(|(_, p)| p.live.has_token()) {
            *per_phase.entry(u64::from(*id) % period).or_insert(0) += 1;
        }
        per_phase.len() as u64 == period && per_phase.values().all(|&n| n >= 2)
    }

    fn token_up(&self) -> bool {
        self.coordinator.as_ref().is_some_and(|z| self.coordinator_tokens.holds(z))
    }

    /// Why the coordinator counts as silent now, if it does.
    fn coordinator_silence(&self, now: Duration) -> Option<String> {
        match (self.last_heartbeat, &self.clock) {
            // Its token gone, the coordinator is gone by Zenoh's own word (its session closed or
            // cut off): nothing it sends counts any more, so waiting for its silence would only
            // delay the fallback. Its token up, only a long silence says it is frozen.
            (Some(_), _) if !self.token_up() => Some("its liveliness token is gone".into()),
            (Some(hb), _) => {
                let quiet = now.saturating_sub(hb);
                (quiet > self.settings.timing.hold_out() && self.hears_the_fleet(now))
                    .then(|| format!("no heartbeat for {} ms", quiet.as_millis()))
            }
            (None, Some(clock)) if self.clock_from_origin => {
                let silent = now.saturating_sub(clock.start_of(0)) > self.settings.timing.silence
                    && clock.tick_at(now).is_some();
                silent.then(|| "no heartbeat since the clock's origin".into())
            }
            _ => None,
        }
    }

    /// With the coordinator's token up, its silence counts only while this agent hears the rest
    /// of the fleet: a word from anyone within `silence`, or no live peer to hear. An agent that
    /// hears no one cannot tell a frozen coordinator from its own deafness (its process starved,
    /// the router's link to it backed up), and falling back would not move it: isolated, it
    /// stands either way. At 100 processes on 2 cores the runner's router held every message up
    /// for 1.2-2.9 s at a time in one run, and all 100 robots fell back with no fault; a frozen
    /// coordinator still leaves the peers' states and beacons coming, so it is found as before.
    fn hears_the_fleet(&self, now: Duration) -> bool {
        let live_peer = self.peers.values().any(|p| p.live.has_token());
        !live_peer || self.last_heard.is_some_and(|t| now.saturating_sub(t) <= self.settings.timing.silence)
    }

    fn advance(&mut self, now: Duration) {
        let limit = self.settings.timing.tick * ISOLATION_TICKS as u32;
        let started = *self.started.get_or_insert(now);
        // Not a word from anyone since it started (a restarted agent that has not yet heard
        // where its peers are): it waits, unless it has been alone for long (a fleet of one).
        let unheard = self.last_heard.is_none()
            && now.saturating_sub(started) <= self.settings.timing.silence + self.settings.timing.tick * 2;
        self.isolated = unheard
            || (!self.peers.is_empty()
                && self
                    .last_heard
                    .is_some_and(|t| now.saturating_sub(t) > limit + self.settings.timing.tick / 2));
        if !self.in_fallback
            && let Some(why) = self.coordinator_silence(now)
        {
            self.enter_fallback(&why);
            if self.local_plan_due {
                // A tick due now waits for the first local plan, made at the wake-up right
                // after this step's outputs went out, so the robot moves by it this tick.
                return;
            }
        }
        let Some(tick) = self.clock.and_then(|c| c.tick_at(now)) else {
            self.idle_state(now);
            return;
        };
        if self.last_tick.is_none_or(|t| tick > t) {
            let patience = self.clock.map_or(now, |c| c.start_of(tick) + self.news_patience());
            if now < patience && self.last_tick == tick.checked_sub(1) && self.waits_for_news(tick) {
                if self.news_wait != Some(tick) {
                    self.news_wait = Some(tick);
                    self.stats.news_waits += 1;
                }
                return;
            }
            self.on_tick(tick);
        }
    }

    /// How long into a tick its step may wait for a peer's state: half a tick, as long as the
    /// coordinator waits for late states before it relays them once more.
    fn news_patience(&self) -> Duration {
        self.settings.timing.tick / 2
    }

    /// Following the coordinator, the robot's step of `tick` is held up only by peers it has
    /// not heard of since before the tick before. Their states may be on the way (a loaded
    /// machine publishes late, and the coordinator relays late states once more): the step
    /// waits a little into the tick for them, rather than being lost, and the rest of the
    /// window with it (a robot off its plan's timing waits for the next window). The rule
    /// is the same as at the tick's start, only decided later, on fresher news.
    fn waits_for_news(&self, tick: u64) -> bool {
        if self.in_fallback || self.isolated {
            return false;
        }
        let Some((_, cell)) = self.planned_step(tick) else { return false };
        if cell == self.pos {
            return false;
        }
        let mut stale = false;
        for peer in self.peers.values() {
            if self.peer_may_be_at(peer, tick, cell, false) {
                if !peer.live.alive() || peer.tick.is_none_or(|seen| seen + 1 >= tick) {
                    return false;
                }
                stale = true;
            }
        }
        stale
    }

    /// Before the clock runs: announce the robot once a tick so the coordinator can see it.
    fn idle_state(&mut self, now: Duration) {
        if self.settings.start_time > 0 {
            return;
        }
        if self.last_idle_state.is_some_and(|t| now.saturating_sub(t) < self.settings.timing.tick) {
            return;
        }
        self.last_idle_state = Some(now);
        self.publish_state(0);
    }

    fn mode(&self) -> Mode {
        if self.in_fallback {
            Mode::Fallback
        } else if self.pos == self.settings.goal {
            Mode::Arrived
        } else {
            Mode::Centralized
        }
    }

    fn publish_state(&mut self, tick: u64) {
        let mode = self.mode();
        // A hold that has run its course still holds: naming it, the robot tells peers and the
        // coordinator it stays (they predict a robot on an ended intent at its last cell).
        let intent_start = match (&self.intent, self.in_fallback) {
            (Some((t, _)), true) if t.cell_at(tick) == Some(self.pos) => Some(t.start_tick),
            (Some((t, _)), true) if tick > t.end_tick() && self.holding() => Some(t.start_tick),
            _ => None,
        };
        let msg = StateMsg {
            v: WIRE_VERSION,
            robot: self.settings.id,
            tick,
            pos: to_wire_pos(self.pos),
            goal: to_wire_pos(self.settings.goal),
            mode,
            plan_window: self.window,
            agent: self.settings.zid.clone(),
            intent_start,
            errand: self.errand,
            errand_done: self.errand_done,
        };
        self.published_mode = Some(mode);
        self.stats.messages_sent += 1;
        let region = self.state_region(tick);
        if region.is_none() {
            self.stats.plain_states_sent += 1;
        }
        self.out.push(Output::State(msg, region));
    }

    /// Publish the state again at once when the mode changed within a tick.
    fn publish_mode_change(&mut self) {
        if self.published_mode != Some(self.mode()) && self.appeared() {
            self.publish_state(self.last_tick.unwrap_or(0));
        }
    }

    fn appeared(&self) -> bool {
        self.settings.start_time == 0 || self.last_tick.is_some_and(|t| t >= self.settings.start_time)
    }

    fn publish_intent(&mut self) {
        let Some((track, _)) = &self.intent else { return };
        let msg = IntentMsg {
            v: WIRE_VERSION,
            robot: self.settings.id,
            start_tick: track.start_tick,
            path: track.path.iter().copied().map(to_wire_pos).collect(),
            agent: self.settings.zid.clone(),
            priority: self.intent_priority.0,
        };
        self.intent_sent = Some((track.start_tick, self.last_tick.unwrap_or(0)));
        self.stats.messages_sent += 1;
        let region = self.settings.regions.region_of(self.pos);
        self.out.push(Output::Intent(msg, region));
    }

    /// In fallback: publish the intent the robot follows again every
    /// [`INTENT_REPEAT_TICKS`] ticks, so a lost intent message costs peers and coordinator a
    /// few ticks of waiting (a peer without the intent a state names does not predict the robot
    /// and keeps clear), not the whole intent. Once a tick, every robot in fallback sent n
    /// intents to n peers each tick on top of its states: half the fallback traffic. With
    /// regions on, an intent reaches only the robots around, and a robot that comes near has
    /// not heard it (it went to the region the robot was in): there it goes out every tick.
    fn republish_intent(&mut self, tick: u64) {
        let period = if self.settings.regions.enabled() { 1 } else { INTENT_REPEAT_TICKS };
        let current = self
            .intent
            .as_ref()
            .is_some_and(|(t, _)| t.start_tick > tick || t.cell_at(tick) == Some(self.pos));
        let sent = self.out.iter().any(|o| matches!(o, Output::Intent(..)));
        let due = match (&self.intent, self.intent_sent) {
            (Some((t, _)), Some((start, at))) => t.start_tick != start || tick >= at + period,
            _ => true,
        };
        if current && !sent && due {
            self.publish_intent();
        }
    }

    /// One tick: at most one step, count, keep the fallback intent going, publish.
    fn on_tick(&mut self, tick: u64) {
        if let Some(last) = self.last_tick
            && tick > last + 1
            && self.appeared()
        {
            // The machine was late: those ticks are lost, the robot does not catch up.
            self.stats.late_ticks += tick - last - 1;
            self.log(
                Level::Warn,
                format!("late: ticks {}..{} were not executed; waiting", last + 1, tick - 1),
            );
        }
        let late = self.last_tick.is_some_and(|last| tick > last + 1);
        self.last_tick = Some(tick);
        let from = self.pos;
        let covered = if late { false } else { self.take_step(tick) };
        if self.pos == self.settings.goal {
            self.last_at_goal = tick;
            if let Some(done) = self.errand.take() {
                self.errand_done = Some(done);
                self.stats.errands_done += 1;
                self.log(Level::Debug, format!("tick {tick}: errand {done} done at {}", self.pos));
            }
        }
        if late && self.in_fallback {
            self.take_pending(tick);
        }
        if !self.appeared() {
            return;
        }
        let epoch = if self.pos != from && !self.in_fallback { self.followed_epoch } else { None };
        self.out.push(Output::Moved { tick, from, to: self.pos, epoch });
        self.stats.ticks += 1;
        if !covered && self.pos != self.settings.goal && tick > self.settings.start_time {
            self.stats.stalls += 1;
        }
        if self.in_fallback {
            self.stats.ticks_in_fallback += 1;
            let yield_due = std::mem::take(&mut self.yield_due);
            if self.coordinator_talking() {
                self.hold(tick);
            } else {
                self.keep_intent(tick, yield_due);
            }
            self.rejoin_at_goal(tick);
            self.republish_intent(tick);
        }
        self.publish_state(tick);
    }

    /// The cells `peer` may occupy at `tick` as far as this agent can tell; `None` when it
    /// cannot tell (stale or missing information): then any cell within `reach` may be taken.
    fn peer_may_be_at(&self, peer: &Peer, tick: u64, cell: Pos, fallback: bool) -> bool {
        let Some(seen) = peer.tick else {
            // Never heard where it is (known from its token or an intent only): it may be
            // anywhere, unless it is gone.
            return peer.live.alive();
        };
        if seen >= tick {
            return peer.pos == cell;
        }
        if !peer.live.alive() {
            // Stopped (crashed) or cut off: it moved at most until its tokens were gone, by
            // whatever it followed, from where it was seen last (its last states may have been
            // lost: that can be more than ISOLATION_TICKS + 1 cells).
            return peer.pos.manhattan(cell) as u64 <= peer.live.reach(seen, tick);
        }
        let reach = tick - seen;
        if peer.pos.manhattan(cell) as u64 > reach {
            return false;
        }
        if let Some(next) = Self::named_step(peer, seen) {
            // Known up to the tick after its state; from there it may go one cell a tick.
            let doubt = reach - 1;
            let near = |from: Pos| from.manhattan(cell) as u64 <= doubt;
            return near(peer.pos) || next.is_some_and(near);
        }
        if reach > 1 {
            return true; // stale
        }
        if peer.pos == cell {
            return true;
        }
        match peer.mode {
            // In fallback, its next move unknown.
            Mode::Fallback => true,
            // Following the coordinator itself, a robot trusts the plan about where its
            // centralised peers go; only that they might stay where they are is checked.
            Mode::Arrived | Mode::Centralized => fallback,
        }
    }

    /// A peer in fallback moves at the tick after its state of `seen` only along the intent
    /// that state names: `Some(step)` when that move is known (the cell the intent steps to,
    /// `None` for no intent), `None` when it is not (not in fallback, or that intent unheard,
    /// or no intent named by the state that begins its fallback: the first local plan is made
    /// after that state went out and may start at its tick, see [`Agent::plan_if_due`]).
    /// Either way it may also stay, held up. Its later moves are as unknown as any: a peer
    /// read two ticks late is in doubt by one cell, not two, so a robot whose clock runs more
    /// than a tick behind the reader's (its state of the tick before comes in during the
    /// reader's tick) does not hold up every robot within two cells of it for as long as it
    /// stays there.
    fn named_step(peer: &Peer, seen: u64) -> Option<Option<Pos>> {
        if peer.mode != Mode::Fallback {
            return None;
        }
        match (peer.intent_start, &peer.intent) {
            (None, _) if peer.fallback_since.is_some_and(|since| since < seen) => Some(None),
            (Some(s), Some(i)) if i.start_tick == s => Some(i.step(seen + 1, peer.pos)),
            _ => None,
        }
    }

    /// A peer that may be in `cell` at `tick`, which keeps the robot out of it. `all_peers` (in
    /// fallback): any peer that may be there; else (following the coordinator) a peer that may
    /// still stand there, or be there by its own fallback intent or after it stopped: a robot
    /// never follows another into a cell it might not have left.
    fn blocker(&self, cell: Pos, tick: u64, all_peers: bool) -> Option<u32> {
        self.peers.iter().find(|(_, p)| self.peer_may_be_at(p, tick, cell, all_peers)).map(|(id, _)| *id)
    }

    /// The coordinator's step for `tick` from where the robot stands, and the window it is of:
    /// the newest plan the robot is on.
    fn planned_step(&self, tick: u64) -> Option<(u64, Pos)> {
        self.plans.iter().rev().find_map(|(w, t)| t.step(tick, self.pos).map(|c| (*w, c)))
    }

    /// Move for `tick` along whatever the robot follows; true when something covered the move.
    fn take_step(&mut self, tick: u64) -> bool {
        if self.isolated {
            self.stats.isolated_ticks += 1;
            return self.in_fallback && self.take_pending(tick);
        }
        if !self.in_fallback {
            let next = self.planned_step(tick);
            let Some((window, cell)) = next else { return false };
            if cell != self.pos
                && let Some(peer) = self.blocker(cell, tick, false)
            {
                self.stats.blocked_moves += 1;
                self.log(Level::Debug, format!("tick {tick}: robot {peer} may be on {cell}; waiting"));
                return false;
            }
            self.pos = cell;
            self.window = Some(window);
            self.followed_epoch = self.epoch;
            return true;
        }
        let mut covered = false;
        if let Some((track, _)) = &self.intent
            && let Some(cell) = track.step(tick, self.pos)
        {
            match self.blocker(cell, tick, true).filter(|_| cell != self.pos) {
                None => {
                    self.pos = cell;
                    covered = true;
                }
                Some(peer) => {
                    self.stats.blocked_moves += 1;
                    self.log(Level::Debug, format!("tick {tick}: robot {peer} may be on {cell}; waiting"));
                }
            }
        }
        covered | self.take_pending(tick)
    }

    /// A pending coordinator plan that starts now, where the robot is, ends the fallback.
    fn take_pending(&mut self, tick: u64) -> bool {
        let Some((window, epoch, plan)) = self.pending.clone() else { return false };
        if plan.start_tick == tick && plan.path.first() == Some(&self.pos) && self.epoch == Some(epoch) {
            self.log(
                Level::Info,
                format!("tick {tick}: coordinator plan {window} taken: back to centralized"),
            );
            self.in_fallback = false;
            self.plans = vec![(window, plan)];
            self.window = Some(window);
            self.followed_epoch = Some(epoch);
            self.intent = None;
            self.pending = None;
            self.count_rejoin();
            return true;
        }
        if plan.start_tick <= tick || self.epoch != Some(epoch) {
            self.pending = None;
            self.stats.plans_ignored += 1;
        }
        false
    }

    fn count_rejoin(&mut self) {
        self.stats.rejoins += 1;
        self.stats.rejoined_unix_ms.push(unix_ms(self.now));
    }

    /// The coordinator went silent: report fallback, publish the committed rest as intent.
    fn enter_fallback(&mut self, why: &str) {
        self.in_fallback = true;
        self.stats.fallback_entries += 1;
        self.stats.fallback_entered_unix_ms.push(unix_ms(self.now));
        let tick = self.last_tick.unwrap_or(0);
        self.log(Level::Warn, format!("tick {tick}: coordinator silent ({why}): fallback"));
        self.intent = self.committed_rest(tick).map(|t| (t, true));
        self.intent_priority = Priority::COMMITTED;
        if let Some((t, _)) = &mut self.intent {
            if self.last_intent_start.is_some_and(|s| s >= t.start_tick) {
                // A start tick names one intent: this one starts a tick later, where it stands.
                let start = t.start_tick + 1;
                *t = t.rest_from(start);
            }
            self.last_intent_start = Some(t.start_tick);
            if t.path.len() < 2 {
                self.intent = None;
            }
        }
        self.plans.clear();
        self.pending = None;
        // Nothing committed left: plan at once, so the next tick is not a stall, but only
        // after this step's outputs went out. A local plan takes a while (a whole fleet plans
        // at the same moment on a loaded machine), and the peers and the recorder learn of the
        // fallback from the mode change, which must not wait for it.
        self.local_plan_due = self.intent.is_none();
        self.publish_mode_change();
        self.publish_intent();
    }

    /// The first local plan deferred by [`Agent::enter_fallback`], if it is still wanted.
    fn plan_if_due(&mut self) {
        if !std::mem::take(&mut self.local_plan_due) {
            return;
        }
        if let Some(tick) = self.last_tick
            && self.in_fallback
            && self.intent.is_none()
            && self.appeared()
            && self.pos != self.settings.goal
        {
            self.replan(tick, self.own_priority());
        }
    }

    /// The rest of the coordinator's plans from `tick`, chained, if the robot is on them.
    fn committed_rest(&self, tick: u64) -> Option<Track> {
        let mut plans: Vec<&Track> = self.plans.iter().map(|(_, t)| t).collect();
        plans.sort_by_key(|t| t.start_tick);
        let first = plans.iter().position(|t| t.cell_at(tick) == Some(self.pos) && t.end_tick() > tick)?;
        let mut rest = plans[first].rest_from(tick);
        for next in &plans[first + 1..] {
            if next.start_tick == rest.end_tick() && next.path.first() == rest.path.last() {
                rest.path.extend(next.path.iter().skip(1));
            }
        }
        (rest.path.len() > 1).then_some(rest)
    }

    fn peer_views(&self) -> Vec<PeerView> {
        let now = self.last_tick.unwrap_or(0);
        self.peers
            .values()
            .map(|p| {
                let fallback = p.mode == Mode::Fallback;
                let fresh = p.tick.is_some_and(|seen| seen + ISOLATION_TICKS >= now);
                PeerView {
                    pos: p.pos,
                    intent: p.intent.clone().filter(|_| fallback),
                    priority: p.intent_priority,
                    makes_way: fallback && p.live.alive() && fresh,
                    pushes: false,
                }
            })
            .collect()
    }

    /// The highest priority of the peers' intents that take the robot's cell within the next
    /// window, if any: the robot, idle there, steps aside for them (peers plan through an idle
    /// robot's cell, see [`PeerView::makes_way`]) and pushes on with that priority.
    fn pushed_by(&self, tick: u64) -> Option<Priority> {
        self.peers
            .values()
            .filter(|p| p.mode == Mode::Fallback)
            .filter(|p| p.intent.as_ref().is_some_and(|t| self.needs_my_cell(t, tick)))
            .map(|p| p.intent_priority)
            .max()
    }

    /// A peer's intent takes the robot's cell within the next window.
    fn needs_my_cell(&self, intent: &Track, tick: u64) -> bool {
        intent_needs(intent, self.pos, tick, self.cfg.window.max(1) as u64)
    }

    /// The robot's own priority: last at its goal, else by how long it has been away from it.
    fn own_priority(&self) -> Priority {
        if self.pos == self.settings.goal {
            Priority::AT_GOAL
        } else {
            Priority::away_since(self.last_at_goal, self.settings.id)
        }
    }

    /// In fallback: plan a new local intent when the current one has run out, the robot is off
    /// it (it waited), or (`yield_due`) it still conflicts with a peer's it must yield to.
    fn keep_intent(&mut self, tick: u64, yield_due: bool) {
        if self.pending.is_some() {
            return;
        }
        if yield_due && let Some(higher) = self.must_yield_to(tick) {
            self.intent = None;
            self.replan(tick, self.own_priority().inherit(higher));
            return;
        }
        let running = self.intent.as_ref().is_some_and(|(t, _)| {
            t.end_tick() > tick && (t.start_tick > tick || t.cell_at(tick) == Some(self.pos))
        });
        if running {
            return;
        }
        if let Some(delayed) = self.delayed_intent(tick) {
            self.intent_delays += 1;
            self.stats.intents_delayed += 1;
            self.last_intent_start = Some(delayed.start_tick);
            self.intent = Some((delayed, false));
            self.publish_intent();
            return;
        }
        self.intent = None;
        let pushed = self.pushed_by(tick);
        if self.pos != self.settings.goal || pushed.is_some() {
            self.replan(tick, self.own_priority().inherit(pushed.unwrap_or_default()));
        }
    }

    /// The highest priority of the fallback peers' intents the robot's own intent conflicts
    /// with and must yield to (see [`must_yield`]), if any.
    fn must_yield_to(&self, tick: u64) -> Option<Priority> {
        let Some((mine, false)) = &self.intent else { return None };
        let mine = Claim { track: mine, priority: self.intent_priority, robot: self.settings.id };
        self.peers
            .iter()
            .filter(|(_, p)| p.mode == Mode::Fallback)
            .filter_map(|(id, p)| {
                let theirs = Claim { track: p.intent.as_ref()?, priority: p.intent_priority, robot: *id };
                let yields = !self.planned_around(*id, theirs.track)
                    && mine.track.conflicts_with(theirs.track, tick)
                    && must_yield(mine, theirs);
                yields.then_some(p.intent_priority)
            })
            .max()
    }

    /// The intent the robot was held up on, carried on from where it waited and starting now,
    /// when that is still clear of every peer's intent (a robot that waited has learnt nothing
    /// a new plan would use: the peer that held it up is what the step rule saw, not an
    /// obstacle of the plan). Saves a QUBO solve per robot and tick while a crowd waits; after
    /// [`MAX_INTENT_DELAYS`] in a row the robot plans afresh, as the peers may have moved on.
    fn delayed_intent(&self, tick: u64) -> Option<Track> {
        let (intent, _) = self.intent.as_ref()?;
        if self.intent_delays >= MAX_INTENT_DELAYS || self.last_intent_start.is_some_and(|s| s >= tick) {
            return None;
        }
        let waited_on = usize::try_from(tick.checked_sub(1)?.checked_sub(intent.start_tick)?).ok()?;
        if intent.path.get(waited_on) != Some(&self.pos) {
            return None;
        }
        let track = Track { start_tick: tick, path: intent.path[waited_on..].to_vec() };
        let clear = track.path.len() > 1
            && track.path.iter().any(|c| *c != self.pos)
            && obstacles(&self.peer_views(), tick, Passing::Around).path_is_clear(&track.path);
        clear.then_some(track)
    }

    /// Heartbeats of the coordinator the robot trusts come again (fresh, its token up).
    fn coordinator_talking(&self) -> bool {
        self.heartbeat_fresh() && self.token_up()
    }

    /// True when the intent keeps the robot where it is.
    fn holding(&self) -> bool {
        self.intent.as_ref().is_some_and(|(t, _)| t.path.iter().all(|c| *c == self.pos))
    }

    /// In fallback while the coordinator talks again: stop where it stands and say so, so the
    /// coordinator predicts the robot on its cell and the next window starts there, where the
    /// robot takes it. (Going on by its own intent, a robot held up by a peer is never where
    /// the coordinator predicted it, and never takes a plan.)
    fn hold(&mut self, tick: u64) {
        if self.pending.is_some() || self.holding() {
            return;
        }
        self.window = None;
        let start = tick.max(self.last_intent_start.map_or(0, |s| s + 1));
        self.last_intent_start = Some(start);
        self.intent = Some((Track { start_tick: start, path: vec![self.pos, self.pos] }, false));
        self.intent_priority = self.own_priority();
        self.log(Level::Debug, format!("tick {tick}: the coordinator is back: holding on {}", self.pos));
        self.publish_intent();
    }

    /// The map to plan on: stopped peers become walls so the distances guide round them,
    /// unless that cuts the robot off from its goal.
    fn refresh_walls(&mut self) {
        let mut dead: Vec<Pos> =
            self.peers.values().filter(|p| !p.live.alive() && p.pos != self.pos).map(|p| p.pos).collect();
        dead.sort();
        dead.dedup();
        if dead.is_empty() {
            self.walled = None;
        } else if self.walled.as_ref().is_none_or(|(walls, _, _)| *walls != dead) {
            let mut grid = (*self.grid).clone();
            for &p in &dead {
                if grid.in_bounds(p) {
                    grid.set_free(p, false);
                }
            }
            self.walled = Some((dead, grid, DistanceCache::new()));
        }
    }

    fn planning_map(&self) -> (&Grid, &DistanceCache) {
        let (pos, goal) = (self.pos, self.settings.goal);
        match &self.walled {
            Some((_, grid, distances))
                if grid.is_free(goal)
                    && distances.to_goal(grid, goal).distance(grid.index(pos)).is_some() =>
            {
                (grid, distances)
            }
            _ => (&self.grid, &self.distances),
        }
    }

    /// Plan a new local intent of `priority` from tick `tick` (or the first tick after the
    /// last intent's start).
    fn replan(&mut self, tick: u64, priority: Priority) {
        self.window = None;
        self.intent_delays = 0;
        // A start tick names one intent: a second plan within a tick starts a tick later.
        let tick = tick.max(self.last_intent_start.map_or(0, |s| s + 1));
        self.refresh_walls();
        match self.plan_local(tick, priority) {
            Ok(track) => {
                self.stats.local_plans += 1;
                self.last_intent_start = Some(track.start_tick);
                self.intent = Some((track, false));
                self.intent_priority = priority;
                self.planned_around = self.higher_intents(priority);
                self.publish_intent();
            }
            Err(e) => {
                self.stats.local_plan_failures += 1;
                self.intent = None;
                self.log(Level::Debug, format!("tick {tick}: no local plan, waiting: {e}"));
            }
        }
    }

    /// A local plan of `priority` from `tick`: around every peer if that brings the robot at
    /// least half a window nearer its goal (or keeps it there), else through the peers that
    /// give way to it (a parked robot in a corridor, a queue in the way), if that works. One
    /// that gives way to a higher intent and finds no way clear of it on that intent's timing
    /// takes the higher intents as held up a few ticks: in a queue the robots in front have to
    /// move first, and the robot that pushes cannot come on faster than they do anyway (it
    /// never enters a cell that was taken at the tick before).
    fn plan_local(&self, tick: u64, priority: Priority) -> Result<Track, String> {
        let yielding = priority > self.own_priority();
        let mut peers = self.peer_views();
        if yielding {
            for (view, id) in peers.iter_mut().zip(self.peers.keys()) {
                view.pushes = self.gives_way_to(*id, tick);
            }
        }
        let map = self.planning_map();
        let plan = |passing| {
            plan_intent(map, self.pos, self.settings.goal, &obstacles(&peers, tick, passing), tick, &self.cfg)
        };
        let around = plan(Passing::Around);
        if around.as_ref().is_ok_and(|track| self.gets_on(track)) {
            return around;
        }
        let delays: &[u32] = if yielding { &HELD_UP_TICKS } else { &HELD_UP_TICKS[..1] };
        let mut failure = None;
        for &held_up in delays {
            match plan(Passing::Through { priority, held_up }) {
                Ok(track) => return Ok(track),
                Err(e) => failure = failure.or(Some(e)),
            }
        }
        around.map_err(|e| failure.unwrap_or(e))
    }

    /// Peer `robot` has an intent of a higher priority than the robot's own that needs its cell
    /// within the next window or conflicts with its intent: the robot gives way to it.
    fn gives_way_to(&self, robot: u32, tick: u64) -> bool {
        let Some(peer) = self.peers.get(&robot) else { return false };
        let Some(theirs) = peer.intent.as_ref().filter(|_| peer.mode == Mode::Fallback) else { return false };
        let in_the_way = self.needs_my_cell(theirs, tick)
            || self.intent.as_ref().is_some_and(|(mine, _)| mine.conflicts_with(theirs, tick));
        peer.intent_priority > self.own_priority() && in_the_way
    }

    /// The track ends at least half a window nearer the robot's goal than it starts, or at the
    /// goal.
    fn gets_on(&self, track: &Track) -> bool {
        let (grid, distances) = self.planning_map();
        let to_goal = distances.to_goal(grid, self.settings.goal);
        let distance = |p: &Pos| to_goal.distance(grid.index(*p)).map_or(u64::MAX, u64::from);
        let (Some(first), Some(last)) = (track.path.first(), track.path.last()) else { return false };
        let half = (track.path.len() as u64 / 2).max(1);
        distance(last) == 0 || distance(last).saturating_add(half) <= distance(first)
    }

    /// The intents a plan of `priority` keeps clear of (or of them held up): those of peers in
    /// fallback that do not give way to it, by robot and start tick.
    fn higher_intents(&self, priority: Priority) -> BTreeMap<u32, u64> {
        self.peers
            .iter()
            .filter(|(_, p)| p.mode == Mode::Fallback && p.intent_priority >= priority)
            .filter_map(|(id, p)| Some((*id, p.intent.as_ref()?.start_tick)))
            .collect()
    }

    /// The robot's plan was made around this intent of `robot` (see [`Agent::plan_local`]).
    fn planned_around(&self, robot: u32, intent: &Track) -> bool {
        self.planned_around.get(&robot) == Some(&intent.start_tick)
    }

    /// In fallback at the goal with nothing left to do while the coordinator talks again: the
    /// coordinator does not plan for robots that are all home, so switch back by ourselves.
    fn rejoin_at_goal(&mut self, tick: u64) {
        let idle = self.holding() || self.intent.as_ref().is_none_or(|(t, _)| t.end_tick() <= tick);
        let talking = self.coordinator_talking();
        if self.pos == self.settings.goal && idle && self.pending.is_none() && talking {
            self.in_fallback = false;
            self.intent = None;
            self.count_rejoin();
            self.log(Level::Info, format!("tick {tick}: at goal and the coordinator is back: centralized"));
        }
    }

    /// The coordinator's word of tick `tick`, read late, moves its last heartbeat up to the start
    /// of that tick at most.
    fn heard_from_coordinator_at(&mut self, tick: u64) {
        if let Some(clock) = self.clock {
            let sent = clock.start_of(tick);
            self.last_heartbeat = Some(self.last_heartbeat.map_or(sent, |hb| hb.max(sent)));
        }
    }

    /// A heartbeat came within the last two ticks (as of the last wake-up).
    fn heartbeat_fresh(&self) -> bool {
        match (self.last_heartbeat, self.clock, self.last_tick) {
            (Some(hb), Some(clock), Some(t)) => clock.start_of(t) <= hb + self.settings.timing.tick * 2,
            _ => false,
        }
    }

    /// A heartbeat or plan names a coordinator this agent can tie to a live token.
    fn trusted(&self, named: &str, source: Option<&str>) -> bool {
        self.coordinator_tokens.vouches_for(named, source)
    }

    /// An epoch from a trusted coordinator: true when it may be taken (not older than the
    /// current one, not absurdly far in the future).
    fn epoch_acceptable(&self, now: Duration, epoch: u64) -> bool {
        let limit = (now + EPOCH_AHEAD).as_millis() as u64;
        match self.epoch {
            Some(e) if epoch < e => false,
            Some(e) if epoch == e => true,
            _ => epoch <= limit,
        }
    }

    fn on_input(&mut self, now: Duration, input: Input) {
        match &input {
            Input::Plan { .. } | Input::Heartbeat { .. } | Input::Errand { .. } | Input::Dropped(_) => {
                self.stats.messages_received += 1;
            }
            Input::PeerState { .. } | Input::PeerIntent { .. } | Input::RelayedStates { .. } => {
                self.stats.messages_received += 1;
                self.stats.peer_messages_received += 1;
            }
            Input::Wake | Input::CoordinatorToken { .. } | Input::PeerToken { .. } => {}
        }
        match input {
            Input::Wake => {}
            Input::Plan { msg, source } => self.on_plan(now, msg, source),
            Input::Errand { msg, source } => self.on_errand(now, msg, source),
            Input::Heartbeat { msg, source } => self.on_heartbeat(now, msg, source),
            Input::CoordinatorToken { zid, alive } => {
                let word = if alive { "up" } else { "gone" };
                self.log(Level::Debug, format!("coordinator token {zid} {word}"));
                self.coordinator_tokens.set_token(&zid, alive, None);
                if alive && self.in_fallback {
                    // A (new) coordinator predicts robots in fallback from their intents.
                    self.publish_intent();
                }
            }
            Input::PeerState { msg, source } => self.on_peer_state(now, &msg, source.as_deref(), false),
            Input::RelayedStates { msg, source } => self.on_relayed_states(now, &msg, source),
            Input::PeerIntent { msg, source } => self.on_peer_intent(msg, source),
            Input::PeerToken { robot, zid, alive } => {
                if robot == self.settings.id {
                    return;
                }
                let now_tick = self.clock.and_then(|c| c.tick_at(now)).or(self.last_tick);
                let peer = self.peers.entry(robot).or_insert_with(|| Peer::new(Pos::new(0, 0)));
                let change = peer.live.set_token(&zid, alive, now_tick);
                let seen = peer.tick;
                if !peer.live.alive() {
                    peer.intent = None;
                }
                match change {
                    Change::Lost => self.log(
                        Level::Info,
                        format!("robot {robot}'s agent is gone (last state of tick {seen:?}): avoided"),
                    ),
                    Change::Back => self.log(Level::Info, format!("robot {robot}'s agent is back")),
                    Change::Same => {}
                }
            }
            Input::Dropped(dropped) => {
                self.stats.messages_dropped += 1;
                self.log_drop(Level::Warn, "malformed messages", || dropped.to_string());
            }
        }
    }

    fn on_heartbeat(&mut self, now: Duration, hb: HeartbeatMsg, source: Option<String>) {
        if !self.trusted(&hb.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.log_drop(Level::Debug, "untrusted heartbeats", || {
                format!("heartbeat naming coordinator `{}`, which has no live token: ignored", hb.coordinator)
            });
            return;
        }
        if !self.epoch_acceptable(now, hb.epoch) {
            self.stats.epochs_refused += 1;
            let current = self.epoch;
            self.log_drop(Level::Warn, "heartbeats of a refused epoch", || {
                format!("heartbeat epoch {} refused (current {current:?})", hb.epoch)
            });
            return;
        }
        let origin = Clock::origin_from(now, hb.tick, self.settings.timing.tick);
        let new_epoch = self.epoch != Some(hb.epoch);
        // The word of the coordinator this agent already follows, in its epoch.
        let followed = !new_epoch && self.coordinator.as_deref() == Some(hb.coordinator.as_str());
        match self.observe_clock(origin, hb.epoch, new_epoch) {
            // One read late (delayed on the way, or by a starved agent) shows the coordinator
            // at work, and says nothing about the clock.
            ClockEvidence::Taken | ClockEvidence::Late => {}
            ClockEvidence::Stale => {
                self.stats.stale_heartbeats += 1;
                self.log(
                    Level::Debug,
                    format!("heartbeat tick {} read late: counted from its tick", hb.tick),
                );
                // Too late to say anything of the clock or to count as fresh, it still shows the
                // coordinator at work when it was sent: the silence counts from then. Dropped,
                // an agent that read every heartbeat a few hundred ms late (a starved process,
                // a backed-up router) fell back while the coordinator worked.
                if followed {
                    self.heard_from_coordinator_at(hb.tick);
                }
                return;
            }
            ClockEvidence::Ahead => {
                self.stats.clock_jumps_refused += 1;
                self.log_drop(Level::Warn, "heartbeats moving the clock too far", || {
                    format!("heartbeat tick {} would move the clock too far: ignored", hb.tick)
                });
                // Still the word of the coordinator followed, with its token up: it is at work,
                // whatever the clock says, so it does not count as silent while the clock
                // re-syncs (under load, a clock taken from a late heartbeat made every on-time
                // heartbeat after it look early, and the robot fell back with no fault).
                if followed {
                    self.last_heartbeat = Some(now);
                    self.last_heard = Some(now);
                }
                return;
            }
        }
        if new_epoch {
            self.take_epoch(hb.epoch, &hb.coordinator);
        }
        self.last_heartbeat = Some(now);
        self.last_heard = Some(now);
        self.clock_from_origin = false;
        if self.in_fallback {
            // A new coordinator learns the robot's intent either way: the hold, or the old one.
            let held = self.hold_at_once();
            if new_epoch && !held {
                self.publish_intent();
            }
        }
    }

    /// In fallback, a coordinator heard: hold from the next tick on and say so now, rather
    /// than at the next tick, so a restarted coordinator sees the fleet held and plans a tick
    /// sooner (it takes an intent made after a robot's latest state as the one it follows).
    /// Staying put is always safe: no peer enters a cell the robot was seen on last. True when
    /// it published a hold.
    fn hold_at_once(&mut self) -> bool {
        let Some(tick) = self.last_tick else { return false };
        if !self.appeared() || !self.coordinator_talking() || self.pending.is_some() || self.holding() {
            return false;
        }
        self.hold(tick + 1);
        true
    }

    /// Take the clock a heartbeat implies, within bounds, and say what the heartbeat shows.
    ///
    /// A message never arrives before it is sent, so a heartbeat read early (its tick began
    /// sooner than ours says) is the only evidence that the clock is wrong; one read late is
    /// what delay and a starved process look like, and moves nothing. Refusing late heartbeats
    /// kept an agent whose loop lagged in fallback for good, refusing every heartbeat of the
    /// coordinator it was waiting for.
    fn observe_clock(&mut self, origin: Duration, epoch: u64, new_epoch: bool) -> ClockEvidence {
        let tick = self.settings.timing.tick;
        let bound = tick * MAX_CLOCK_STEP_TICKS;
        // A clock from the origin hint was read on this machine's clock, which may be off the
        // coordinator's by any amount: the first trusted heartbeat sets it, however far off.
        let hinted = self.clock_from_origin;
        let (Some(clock), Some(anchor), false) = (self.clock, self.anchor, hinted) else {
            self.clock = Some(Clock::new(origin, tick));
            self.anchor = Some(origin);
            return ClockEvidence::Taken;
        };
        let current = clock.origin();
        if origin + bound < current {
            if !self.ahead_for_sure(origin, epoch, bound) {
                return ClockEvidence::Ahead;
            }
            // The clock itself came from a heartbeat read late (a process starting under load):
            // the coordinator's steady word wins over it.
            self.stats.clock_resyncs += 1;
            let earliest = self.ahead.take().map_or(origin, |(_, _, lo, _)| lo);
            self.clock = Some(Clock::new(earliest, tick));
            self.anchor = Some(earliest);
            return ClockEvidence::Taken;
        }
        self.ahead = None;
        if origin > current + bound {
            let lateness = origin - current;
            return if lateness > self.settings.timing.silence {
                ClockEvidence::Stale
            } else {
                ClockEvidence::Late
            };
        }
        if new_epoch {
            // A new coordinator: its clock, within the bound, becomes the reference.
            self.clock = Some(Clock::new(origin, tick));
            self.anchor = Some(origin);
        } else if origin < current && anchor.saturating_sub(origin) <= bound {
            // The least delayed heartbeat is the best estimate, as long as it stays near the anchor.
            self.clock = Some(Clock::new(origin, tick));
        }
        ClockEvidence::Taken
    }

    /// One more heartbeat of `epoch` read earlier than the clock allows; true once
    /// [`AHEAD_TO_RESYNC`] in a row agree with each other within `bound`. A single early
    /// heartbeat (a replay, a forgery past the token check, a coordinator's hiccup) moves
    /// nothing; a coordinator that keeps saying so is right, and the agent's clock, taken from
    /// a heartbeat it read late, is what is off.
    fn ahead_for_sure(&mut self, origin: Duration, epoch: u64, bound: Duration) -> bool {
        let streak = match self.ahead {
            Some((e, n, lo, hi)) if e == epoch && origin.max(hi) - origin.min(lo) <= bound => {
                (e, n + 1, lo.min(origin), hi.max(origin))
            }
            _ => (epoch, 1, origin, origin),
        };
        self.ahead = Some(streak);
        streak.1 >= AHEAD_TO_RESYNC
    }

    /// A newer epoch: plans of older ones no longer count.
    fn take_epoch(&mut self, epoch: u64, coordinator: &str) {
        if self.epoch.is_some() {
            self.log(Level::Info, format!("new coordinator epoch {epoch} from {coordinator}"));
        }
        self.epoch = Some(epoch);
        self.coordinator = Some(coordinator.to_string());
        self.plans.clear();
        if self.pending.as_ref().is_some_and(|(_, e, _)| *e != epoch) {
            self.pending = None;
        }
    }

    fn on_plan(&mut self, now: Duration, msg: PlanMsg, source: Option<String>) {
        if !self.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if !self.epoch_acceptable(now, msg.epoch) {
            self.stats.plans_ignored += 1;
            return;
        }
        let path: Vec<Pos> = msg.path.iter().copied().map(from_wire_pos).collect();
        let legal = !path.is_empty()
            && path.iter().all(|p| self.grid.is_free(*p))
            && path.windows(2).all(|w| w[0].is_step_to(w[1]));
        if !legal || msg.robot != self.settings.id {
            self.stats.messages_dropped += 1;
            self.log_drop(Level::Warn, "illegal plans", || {
                format!("dropped plan {}: not a legal path for this robot", msg.window)
            });
            return;
        }
        if self.epoch != Some(msg.epoch) {
            // A plan may overtake the first heartbeat of its epoch; it starts the epoch, but the
            // clock still only comes from heartbeats.
            self.take_epoch(msg.epoch, &msg.coordinator);
        }
        let track = Track { start_tick: msg.start_tick, path };
        if !self.in_fallback {
            self.plans.retain(|(w, _)| *w != msg.window);
            self.plans.push((msg.window, track));
            if self.plans.len() > 3 {
                self.plans.remove(0);
            }
            return;
        }
        // In fallback: a plan is taken only if it starts where the robot will be.
        let now_tick = self.last_tick.unwrap_or(0);
        let expected = self.expected_cell(track.start_tick);
        if track.start_tick > now_tick && track.path.first() == Some(&expected) {
            self.pending = Some((msg.window, msg.epoch, track));
        } else if track.start_tick == now_tick && track.path.first() == Some(&self.pos) && self.holding() {
            // Read during its own start tick (a delayed link, a starved agent): the robot holds
            // on the plan's first cell, so it takes the plan a tick late, as a robot held up
            // for a tick would follow it. It reports itself centralised for that tick before
            // its first move, as on time; a plan refused here would leave it holding for as
            // long as every plan comes late.
            self.stats.late_plans_taken += 1;
            let late = Track { start_tick: now_tick + 1, path: track.path };
            self.pending = Some((msg.window, msg.epoch, late));
        } else {
            self.stats.plans_ignored += 1;
            self.log(Level::Debug, format!("plan {} does not start where the robot will be", msg.window));
        }
    }

    /// A lifelong fleet's errand, trusted as a plan is (a coordinator with a live token, an
    /// epoch the agent takes). Taken only while following the coordinator (in fallback the
    /// robot finishes the errand it has; the coordinator sends again every tick), with no
    /// errand open, and newer than the last one done: an errand is never done twice. Its cell
    /// becomes the robot's goal.
    fn on_errand(&mut self, now: Duration, msg: ErrandMsg, source: Option<String>) {
        if !self.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.log_drop(Level::Debug, "untrusted errands", || {
                format!("errand naming coordinator `{}`, which has no live token: ignored", msg.coordinator)
            });
            return;
        }
        if !self.epoch_acceptable(now, msg.epoch) {
            self.stats.errands_ignored += 1;
            return;
        }
        let cell = from_wire_pos(msg.cell);
        let reachable = self.grid.is_free(cell)
            && self.distances.to_goal(&self.grid, cell).distance(self.grid.index(self.pos)).is_some();
        if !reachable || msg.robot != self.settings.id {
            self.stats.messages_dropped += 1;
            self.log_drop(Level::Warn, "illegal errands", || {
                format!("dropped errand {}: cell {cell} is not a cell this robot can reach", msg.errand)
            });
            return;
        }
        let stale = self.errand_done.is_some_and(|d| msg.errand <= d);
        if self.errand.is_some() || stale || self.in_fallback {
            self.stats.errands_ignored += 1;
            return;
        }
        self.errand = Some(msg.errand);
        self.settings.goal = cell;
        self.stats.errands_taken += 1;
        self.log(Level::Debug, format!("errand {} to {cell} taken", msg.errand));
    }

    /// Where the robot will be at `tick` following its intent (waiting at its end).
    fn expected_cell(&self, tick: u64) -> Pos {
        match &self.intent {
            Some((t, _)) if t.cell_at(self.last_tick.unwrap_or(0)) == Some(self.pos) => t
                .cell_at(tick)
                .or_else(|| t.path.last().copied().filter(|_| tick > t.end_tick()))
                .unwrap_or(self.pos),
            _ => self.pos,
        }
    }

    /// A peer message names a live token of its robot (and its sender, where known): the
    /// protocol's trust rule ([`Liveness::vouches_for`]).
    fn peer_trusted(&self, robot: u32, named: &str, source: Option<&str>) -> bool {
        self.peers.get(&robot).is_some_and(|p| p.live.vouches_for(named, source))
    }

    /// A peer's state, heard directly or (`relayed`) through the coordinator's relay. A relayed
    /// state must be newer than the one held: one of the same tick may be an earlier copy of a
    /// state the robot re-sent within that tick on a mode change, which must not undo it.
    fn on_peer_state(&mut self, now: Duration, s: &StateMsg, source: Option<&str>, relayed: bool) {
        if s.robot == self.settings.id {
            return;
        }
        if !self.peer_trusted(s.robot, &s.agent, source) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if self.is_from_the_future(now, s.tick) {
            self.stats.messages_dropped += 1;
            return;
        }
        self.last_heard = Some(now);
        let Some(peer) = self.peers.get_mut(&s.robot) else { return };
        if peer.tick.is_some_and(|t| s.tick < t || (relayed && s.tick == t)) {
            return; // reordered: an older state
        }
        peer.pos = from_wire_pos(s.pos);
        peer.tick = Some(s.tick);
        peer.mode = s.mode;
        peer.intent_start = s.intent_start;
        peer.fallback_since = (s.mode == Mode::Fallback).then(|| peer.fallback_since.unwrap_or(s.tick));
        if s.mode != Mode::Fallback {
            peer.intent = None;
        }
    }

    /// A message of `tick` cannot have been sent yet: it is more than [`MAX_CLOCK_STEP_TICKS`]
    /// ahead of the running clock (peers and coordinator keep one clock to within that). Taken,
    /// a far-future state (forged with a copied token id, or broken) would outrank every true
    /// state to come, since an older state never replaces a newer one.
    fn is_from_the_future(&self, now: Duration, tick: u64) -> bool {
        let now_tick = self.clock.and_then(|c| c.tick_at(now));
        now_tick.is_some_and(|t| tick > t + u64::from(MAX_CLOCK_STEP_TICKS))
    }

    /// The coordinator's relay: each state in it counts as that robot's state heard late, and
    /// under the same check (it must name a live token of its robot; an older state than the
    /// one held changes nothing). Taken only from the coordinator the robot follows, while it
    /// talks: robots stop beaconing while the relays come, so in fallback every state is heard
    /// directly again.
    fn on_relayed_states(&mut self, now: Duration, msg: &FleetStatesMsg, source: Option<String>) {
        if !self.trusted(&msg.coordinator, source.as_deref())
            || self.coordinator.as_deref() != Some(msg.coordinator.as_str())
            || self.epoch != Some(msg.epoch)
        {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if !self.coordinator_talking() {
            return;
        }
        // Nothing from the future: neither a relay ahead of the clock nor a state newer than
        // its relay.
        if self.is_from_the_future(now, msg.tick) {
            self.stats.messages_dropped += 1;
            return;
        }
        self.last_relay = Some(self.last_relay.map_or(msg.tick, |r| r.max(msg.tick)));
        self.last_heard = Some(now);
        let margin = self.relay_margin();
        for state in &msg.states {
            if state.tick > msg.tick {
                self.stats.messages_dropped += 1;
                continue;
            }
            if state.robot != self.settings.id {
                if self.far_beyond_doubt(state.robot, msg.tick, margin) {
                    self.stats.relayed_states_skipped += 1;
                    continue;
                }
                self.revive_if_relayed_past_its_loss(state);
                self.stats.relayed_states_taken += 1;
                self.on_peer_state(now, state, None, true);
            }
        }
    }

    /// The live peer `robot`, as last heard, cannot come near this robot for a while: the
    /// cells it may have reached by `tick` (all within its staleness of where it was seen) stay
    /// more than `margin` ([`Agent::relay_margin`]) cells away. Its relayed state is then left unread: the
    /// gap shrinks by two cells a tick at most (each robot one step), so the peer's state is
    /// read again well before its region of doubt could reach anything this robot plans or
    /// checks, and an older state only ever makes that region larger. A process of 50 robots
    /// on the warehouse map read 22 500 relayed states a tick this way, a fifth of the machine.
    fn far_beyond_doubt(&self, robot: u32, tick: u64, margin: u64) -> bool {
        let Some(peer) = self.peers.get(&robot) else { return false };
        let Some(seen) = peer.tick else { return false };
        let reach = tick.saturating_sub(seen);
        peer.live.alive() && u64::from(peer.pos.manhattan(self.pos)) > reach + margin
    }

    /// Cells between this robot and the region of doubt of a peer whose relayed states it
    /// skips: both robots' moves over a planning window, and the ticks until the peer's beacons
    /// take over from the relay if the coordinator stops.
    fn relay_margin(&self) -> u64 {
        let window = self.cfg.window.max(1) as u64;
        2 * (window + 1) + RELAY_FRESH_TICKS + self.settings.regions.beacon.max(1) + ISOLATION_TICKS
    }

    /// A peer taken for gone whose state the coordinator relays from two ticks or more after
    /// the loss was not gone: the token's removal reached this agent after its return (a
    /// partition heals, and the two liveliness messages cross), and the coordinator relays only
    /// robots whose token it sees. A crashed robot publishes nothing after its loss, so this
    /// never revives one. Without it the peer stayed gone for good, and the cells it might have
    /// reached were avoided for the rest of the run.
    fn revive_if_relayed_past_its_loss(&mut self, state: &StateMsg) {
        let Some(peer) = self.peers.get_mut(&state.robot) else { return };
        let past_loss = peer.live.lost_tick().is_some_and(|lost| state.tick > lost + 1);
        if peer.live.alive() || !past_loss || state.agent.is_empty() {
            return;
        }
        peer.live.revive(&state.agent);
        let robot = state.robot;
        self.log(Level::Info, format!("robot {robot}'s agent is back: the coordinator relays its states"));
    }

    fn on_peer_intent(&mut self, msg: IntentMsg, source: Option<String>) {
        if msg.robot == self.settings.id {
            return;
        }
        if !self.peer_trusted(msg.robot, &msg.agent, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        let theirs =
            Track { start_tick: msg.start_tick, path: msg.path.iter().copied().map(from_wire_pos).collect() };
        if theirs.path.is_empty() {
            self.stats.messages_dropped += 1;
            return;
        }
        let Some(peer) = self.peers.get_mut(&msg.robot) else { return };
        if peer.intent.as_ref().is_some_and(|i| i.start_tick > theirs.start_tick) {
            return; // reordered: an older intent
        }
        if peer.tick.is_none() {
            peer.pos = theirs.path[0];
        }
        peer.mode = Mode::Fallback;
        peer.intent = Some(theirs.clone());
        peer.intent_priority = Priority(msg.priority);
        let Some(tick) = self.last_tick else { return };
        // A robot holding for a coordinator that talks again stays put; any other waits only
        // as long as no higher intent needs its cell.
        if !self.in_fallback || self.pending.is_some() || self.coordinator_talking() {
            return;
        }
        let theirs_claim = Claim { track: &theirs, priority: Priority(msg.priority), robot: msg.robot };
        if let Some((mine, committed)) = &self.intent
            && !committed
            && !self.planned_around(msg.robot, &theirs)
            && mine.conflicts_with(&theirs, tick)
            && must_yield(
                Claim { track: mine, priority: self.intent_priority, robot: self.settings.id },
                theirs_claim,
            )
        {
            if self.last_intent_start.is_some_and(|s| s > tick) {
                // Re-planned already in this tick: once more at the next tick, not once per
                // message. In a crowd every intent (each one sent again every tick) made each
                // robot that yields to it plan anew, many QUBO solves a tick per robot: the
                // agents fell behind their ticks and the coordinator behind its windows.
                self.yield_due = true;
                return;
            }
            self.log(
                Level::Debug,
                format!("tick {tick}: intent conflicts with robot {}'s: re-planning", msg.robot),
            );
            // The state of `tick` is out and names the old intent: the new one starts next tick.
            self.replan(tick + 1, self.own_priority().inherit(theirs_claim.priority));
        }
    }
}

/// A machine time (time since the unix epoch, see [`qfleet_net::clock`]) in whole ms.
fn unix_ms(t: Duration) -> u64 {
    u64::try_from(t.as_millis()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: Duration = Duration::from_millis(100);
    const T0: Duration = Duration::from_millis(1_700_000_000_000);
    const EPOCH: u64 = 1_700_000_000_000;

    fn agent(regions: RegionGrid) -> Agent {
        let settings = AgentSettings {
            id: 0,
            start: Pos::new(2, 2),
            goal: Pos::new(12, 2),
            start_time: 0,
            timing: FleetTiming::with_tick(TICK),
            clock_origin_ms: None,
            zid: "a0".into(),
            fleet: Vec::new(),
            regions,
        };
        Agent::new(settings, Arc::new(Grid::open(20, 20)), PlannerConfig::default())
    }

    /// Just after tick `k` starts.
    fn at(k: u64, micros: u64) -> Duration {
        T0 + TICK * k as u32 + Duration::from_micros(micros)
    }

    fn heartbeat(k: u64) -> Input {
        beat(k, EPOCH, "c")
    }

    fn beat(k: u64, epoch: u64, coordinator: &str) -> Input {
        let msg =
            HeartbeatMsg { v: WIRE_VERSION, tick: k, epoch, robots: 2, coordinator: coordinator.into() };
        Input::Heartbeat { msg, source: None }
    }

    fn errand(id: u64, cell: [u32; 2], coordinator: &str) -> Input {
        let msg = ErrandMsg {
            v: WIRE_VERSION,
            robot: 0,
            errand: id,
            cell,
            tick: 3,
            epoch: EPOCH,
            coordinator: coordinator.into(),
        };
        Input::Errand { msg, source: None }
    }

    fn last_state(out: &[Output]) -> Option<StateMsg> {
        out.iter().rev().find_map(|o| match o {
            Output::State(s, _) => Some(s.clone()),
            _ => None,
        })
    }

    #[test]
    fn an_errand_is_taken_from_the_trusted_coordinator_only_done_on_its_cell_and_never_twice() {
        let mut a = led_for(3);
        a.step(at(3, 10), errand(5, [2, 3], "forger"));
        assert_eq!((a.stats().untrusted_dropped, a.settings().goal), (1, Pos::new(12, 2)));
        a.step(at(3, 20), errand(5, [25, 3], "c"));
        assert_eq!(a.stats().messages_dropped, 1, "a cell off the map is dropped");
        // An errand on the robot's own cell: taken, and done at the next tick it stands there.
        a.step(at(3, 30), errand(5, [2, 2], "c"));
        assert_eq!((a.errand, a.settings().goal), (Some(5), Pos::new(2, 2)));
        a.step(at(3, 40), errand(6, [2, 3], "c"));
        assert_eq!((a.errand, a.stats().errands_ignored), (Some(5), 1), "one errand at a time");
        let out = a.step(at(4, 1), heartbeat(4));
        let s = last_state(&out).unwrap_or_else(|| panic!("no state at tick 4: {out:?}"));
        assert_eq!((s.tick, s.errand, s.errand_done, s.pos), (4, None, Some(5), [2, 2]));
        a.step(at(4, 10), errand(5, [2, 2], "c"));
        assert_eq!((a.errand, a.stats().errands_ignored), (None, 2), "an errand done is never taken again");
        a.step(at(4, 20), errand(6, [2, 3], "c"));
        assert_eq!((a.errand, a.settings().goal), (Some(6), Pos::new(2, 3)));
        let out = a.step(at(5, 1), heartbeat(5));
        let s = last_state(&out).unwrap_or_else(|| panic!("no state at tick 5: {out:?}"));
        assert_eq!((s.errand, s.errand_done, s.goal), (Some(6), Some(5), [2, 3]));
        assert_eq!((a.stats().errands_taken, a.stats().errands_done), (2, 1));
    }

    /// An agent with regions off that has heard coordinator "c" for ticks 1 to `k`.
    fn led_for(k: u64) -> Agent {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for t in 1..=k {
            a.step(at(t, 1), heartbeat(t));
        }
        a
    }

    fn states(out: &[Output]) -> Vec<(u64, Option<Region>)> {
        out.iter()
            .filter_map(|o| match o {
                Output::State(s, r) => Some((s.tick, *r)),
                _ => None,
            })
            .collect()
    }

    fn logs(out: &[Output]) -> Vec<String> {
        out.iter()
            .filter_map(|o| match o {
                Output::Log { message, .. } => Some(message.clone()),
                _ => None,
            })
            .collect()
    }

    /// 20 000 garbage payloads and forged heartbeats over 30 s, 660 a tick, while the agent
    /// follows its coordinator: every one is counted, a handful of log lines say so, and the
    /// robot stays with the coordinator.
    #[test]
    fn a_flood_of_garbage_costs_counters_not_log_lines() {
        let mut a = led_for(4);
        let mut lines = Vec::new();
        let n = 20_000u64;
        let mut beaten = 4;
        for i in 0..n {
            let now = at(5, 0) + Duration::from_micros(i * 30_000_000 / n);
            let k = ((now - T0).as_micros() / TICK.as_micros()) as u64;
            if k > beaten {
                beaten = k;
                lines.extend(logs(&a.step(now, heartbeat(k))));
            }
            let input = match i % 4 {
                0 => Input::Dropped(Dropped {
                    key: "qfleet/f/robot/1/state".into(),
                    reason: format!("garbage {i}"),
                }),
                // A heartbeat of a stranger without a token.
                1 => beat(k, EPOCH, "stranger"),
                // A forged heartbeat naming the live coordinator, of an epoch an hour ahead.
                2 => beat(k, EPOCH + 3_600_000, "c"),
                _ => Input::Dropped(Dropped {
                    key: "qfleet/f/coordinator/heartbeat".into(),
                    reason: "truncated".into(),
                }),
            };
            lines.extend(logs(&a.step(now, input)));
        }
        assert!(!a.in_fallback(), "the coordinator was heard all along");
        // Ten seconds on, the last summaries are due.
        lines.extend(logs(&a.step(at(400, 0), Input::Wake)));
        let stats = a.stats();
        assert_eq!(stats.messages_dropped, n / 2);
        assert_eq!(stats.untrusted_dropped, n / 4);
        assert_eq!(stats.epochs_refused, n / 4);
        let dropped: Vec<&String> = lines
            .iter()
            .filter(|l| l.contains("dropped") || l.contains("refused") || l.contains("ignored"))
            .collect();
        // One line per kind at once, then one per kind per 10 s: 3 kinds over 30 s and the tail.
        assert!(dropped.len() <= 3 * 5, "{} lines: {dropped:#?}", dropped.len());
    }

    #[test]
    fn heartbeats_read_late_keep_the_robot_with_the_coordinator_and_leave_the_clock_alone() {
        let mut a = led_for(4);
        // From here every heartbeat is read 250 ms late (a starved agent, a slow link): more
        // than the clock bound, less than the silence.
        for k in 5..=40 {
            let read = at(k, 250_000);
            a.step(read, Input::Wake);
            a.step(read, heartbeat(k));
        }
        assert!(!a.in_fallback(), "late heartbeats count as the coordinator at work");
        let stats = a.stats();
        assert_eq!(stats.clock_jumps_refused, 0);
        assert_eq!(stats.stale_heartbeats, 0);
        // Read at 40 ticks + 250 ms: tick 42 on the first heartbeats' clock (40 on a moved one).
        assert_eq!(stats.final_tick, Some(42), "the clock stayed where the first heartbeats put it");
        // A new coordinator whose heartbeats are read late is taken, on the running clock.
        let next = |k: u64| {
            let msg = HeartbeatMsg {
                v: WIRE_VERSION,
                tick: k,
                epoch: EPOCH + 5_000,
                robots: 2,
                coordinator: "c".into(),
            };
            Input::Heartbeat { msg, source: None }
        };
        a.step(at(41, 250_000), next(41));
        assert_eq!(a.epoch(), Some(EPOCH + 5_000));
        // One read a whole second late no longer shows the coordinator at work.
        a.step(at(43, 1), next(33));
        assert_eq!(a.stats().stale_heartbeats, 1);
        // One that claims a tick three ticks ahead of the clock is refused.
        a.step(at(44, 1), next(47));
        assert_eq!(a.stats().clock_jumps_refused, 1);
        assert_eq!(a.last_tick(), Some(44));
        // Three in a row that agree: the clock was behind, and is set anew.
        a.step(at(45, 1), next(48));
        a.step(at(46, 1), next(49));
        assert_eq!(a.stats().clock_jumps_refused, 2);
        assert_eq!(a.stats().clock_resyncs, 1);
        a.step(at(46, 2), Input::Wake);
        assert_eq!(a.last_tick(), Some(49), "ticks 47 and 48 are skipped, not made up");
    }

    /// Heartbeats that all come half a second late (more than the silence, less than silence and
    /// grace) keep the robot with the coordinator; once they stop, it falls back.
    #[test]
    fn heartbeats_read_too_late_to_count_as_fresh_still_show_the_coordinator_at_work() {
        let mut a = led_for(4);
        for k in 5..=40 {
            let read = at(k + 5, 1);
            a.step(read, Input::Wake);
            a.step(read, heartbeat(k));
        }
        assert!(a.stats().stale_heartbeats > 30, "each one is read too late to be fresh");
        assert!(!a.in_fallback(), "half a second behind is not silence");
        let limit = a.settings().timing.hold_out();
        a.step(at(40, 0) + limit - TICK, Input::Wake);
        assert!(!a.in_fallback(), "the silence counts from the last heartbeat's tick");
        a.step(at(40, 0) + limit + TICK, Input::Wake);
        assert!(a.in_fallback(), "the last word, of tick 40, is now older than the silence allows");
    }

    /// With its coordinator's token up, an agent that hears no one at all (its process starved,
    /// the router backed up) does not take the coordinator's silence for a freeze; it falls back
    /// as soon as it hears a peer while the coordinator stays silent.
    #[test]
    fn the_coordinator_s_silence_counts_only_while_the_fleet_is_heard() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=4 {
            a.step(at(k, 1), heartbeat(k));
            a.step(at(k, 2), Input::PeerState { msg: peer_state(1, k, [9, 9], "p1"), source: None });
        }
        let limit = a.settings().timing.hold_out();
        for k in 5..=40 {
            a.step(at(k, 3), Input::Wake);
        }
        assert!(at(40, 3) > at(4, 2) + limit);
        assert!(!a.in_fallback(), "deaf to everyone: the silence says nothing of the coordinator");
        a.step(at(41, 2), Input::PeerState { msg: peer_state(1, 41, [9, 9], "p1"), source: None });
        a.step(at(41, 3), Input::Wake);
        assert!(a.in_fallback(), "the fleet is heard again and the coordinator is still silent");

        // A frozen coordinator among peers that keep talking is found as before.
        let mut b = agent(RegionGrid::off());
        b.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        b.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=4 {
            b.step(at(k, 1), heartbeat(k));
        }
        let mut fell_back_at = None;
        for k in 1..=40 {
            b.step(at(k, 2), Input::PeerState { msg: peer_state(1, k, [9, 9], "p1"), source: None });
            b.step(at(k, 3), Input::Wake);
            if b.in_fallback() && fell_back_at.is_none() {
                fell_back_at = Some(at(k, 3));
            }
        }
        let fell_back_at = fell_back_at.expect("a frozen coordinator is found");
        assert!(fell_back_at > at(4, 1) + limit && fell_back_at <= at(4, 1) + limit + TICK * 2);
    }

    #[test]
    fn the_fallback_is_announced_before_the_first_local_plan_is_made() {
        let mut a = led_for(3);
        // The coordinator's token goes with nothing committed: the step that sees it says so
        // and plans nothing yet.
        let out = a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        let modes: Vec<Mode> = out
            .iter()
            .filter_map(|o| match o {
                Output::State(s, _) => Some(s.mode),
                _ => None,
            })
            .collect();
        assert_eq!(modes, vec![Mode::Fallback]);
        assert!(!out.iter().any(|o| matches!(o, Output::Intent(..))), "no plan in that step");
        assert_eq!(a.stats().local_plans, 0);
        // It asks to be woken at once, and that wake-up makes and publishes the plan.
        let now = at(3, 600);
        assert_eq!(a.next_wake(now), now);
        let out = a.step(now, Input::Wake);
        assert_eq!(a.stats().local_plans, 1);
        assert!(out.iter().any(|o| matches!(o, Output::Intent(..))), "the plan goes out");
        assert!(a.next_wake(now) > now, "one plan, once");
    }

    #[test]
    fn a_fallback_that_begins_with_a_tick_loses_no_step_to_the_deferred_plan() {
        let mut a = led_for(3);
        let (before, stalls) = (a.pos(), a.stats().stalls);
        // The token goes just as tick 4 begins: the step announces the fallback and leaves
        // the tick to the wake-up that plans.
        a.step(at(4, 1), Input::CoordinatorToken { zid: "c".into(), alive: false });
        assert!(a.in_fallback());
        assert_eq!(a.pos(), before, "no step before the plan");
        a.step(at(4, 2), Input::Wake);
        assert_eq!(a.stats().local_plans, 1);
        assert_eq!(a.pos().manhattan(before), 1, "tick 4's step is taken along the new plan");
        assert_eq!(a.stats().stalls, stalls, "tick 4 is no stall");
    }

    #[test]
    fn a_robot_in_fallback_holds_as_soon_as_it_hears_a_coordinator() {
        let mut a = led_for(3);
        a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        for k in 4..=6 {
            a.step(at(k, 1), Input::Wake);
        }
        assert!(a.in_fallback());
        let epoch = EPOCH + 1_000;
        a.step(at(6, 20_000), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        // Its first heartbeat comes in the middle of tick 6: the hold goes out with it, from
        // tick 7 on, where the robot stands.
        let out = a.step(at(6, 40_000), beat(6, epoch, "c2"));
        let holds: Vec<&IntentMsg> = out
            .iter()
            .filter_map(|o| match o {
                Output::Intent(i, _) => Some(i),
                _ => None,
            })
            .collect();
        assert_eq!(holds.len(), 1, "one intent: the hold");
        let here = to_wire_pos(a.pos());
        assert_eq!(holds[0].start_tick, 7);
        assert!(holds[0].path.iter().all(|c| *c == here), "it stays where it is");
        let before = a.pos();
        // It holds past the hold intent's two cells, and its states keep naming that intent, so
        // the coordinator, gathering, still counts it as holding.
        for k in 7..=12 {
            let out = a.step(at(k, 1), beat(k, epoch, "c2"));
            assert_eq!(a.pos(), before, "tick {k}: it stays");
            let named: Vec<Option<u64>> = out
                .iter()
                .filter_map(|o| match o {
                    Output::State(s, _) => Some(s.intent_start),
                    _ => None,
                })
                .collect();
            assert_eq!(named, vec![Some(7)], "tick {k}");
        }
    }

    #[test]
    fn a_plan_read_during_its_start_tick_ends_the_fallback_a_tick_late() {
        let mut a = led_for(3);
        // The coordinator's token goes: fallback at once.
        a.step(at(3, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        assert!(a.in_fallback());
        assert_eq!(a.stats().fallback_entered_unix_ms, vec![unix_ms(at(3, 500))], "stamped when seen");
        // A new coordinator talks: the robot holds where it stands.
        let epoch = EPOCH + 1_000;
        let new_beat = |k: u64| beat(k, epoch, "c2");
        a.step(at(4, 1), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        for k in 4..=8 {
            a.step(at(k, 1), new_beat(k));
        }
        let held = a.pos();
        assert_eq!(a.stats().ticks_in_fallback, 5, "ticks 4 to 8");
        // Window 0 starts at tick 8 and is read 60 ms into it.
        let next = Pos::new(held.x + 1, held.y);
        let plan = |window: u64, start_tick: u64, path: Vec<Pos>| Input::Plan {
            msg: PlanMsg {
                v: WIRE_VERSION,
                robot: 0,
                window,
                epoch,
                coordinator: "c2".into(),
                start_tick,
                path: path.into_iter().map(to_wire_pos).collect(),
            },
            source: None,
        };
        a.step(at(8, 60_000), plan(0, 8, vec![held, next, next]));
        assert_eq!(a.stats().late_plans_taken, 1);
        // Tick 9: back to centralized where it held; tick 10: the plan's first move.
        a.step(at(9, 1), new_beat(9));
        assert!(!a.in_fallback());
        assert_eq!(a.stats().rejoined_unix_ms, vec![unix_ms(at(9, 1))], "stamped at the tick it follows");
        assert_eq!(a.pos(), held);
        a.step(at(10, 1), new_beat(10));
        assert_eq!(a.pos(), next);
        // A plan read a tick after its start is still refused.
        let mut b = led_for(1);
        b.step(at(1, 500), Input::CoordinatorToken { zid: "c".into(), alive: false });
        b.step(at(2, 1), Input::CoordinatorToken { zid: "c2".into(), alive: true });
        for k in 2..=6 {
            b.step(at(k, 1), new_beat(k));
        }
        let held = b.pos();
        b.step(at(6, 60_000), plan(0, 5, vec![held, held]));
        assert_eq!(b.stats().late_plans_taken, 0);
        assert!(b.stats().plans_ignored >= 1);
    }

    #[test]
    fn states_go_on_region_keys_while_the_coordinator_leads_and_the_area_follows_the_robot() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mut a = agent(regions);
        let out = a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        let first = regions.area(Pos::new(2, 2), 6, 20, 20);
        assert!(out.contains(&Output::Area(first.clone())), "{out:?}");
        assert_eq!(a.area(), first.as_slice());
        let mine = regions.region_of(Pos::new(2, 2));
        for k in 1..=6 {
            let out = a.step(at(k, 1), heartbeat(k));
            let expected = if regions.beacon_at(0, k) { None } else { mine };
            assert_eq!(states(&out), vec![(k, expected)], "tick {k}");
            assert!(!out.iter().any(|o| matches!(o, Output::Area(_))), "the robot did not move");
        }
        // The heartbeats stop: after two ticks every state goes on the plain key.
        let mut late = Vec::new();
        for k in 7..=9 {
            late.extend(states(&a.step(at(k, 1), Input::Wake)));
        }
        assert_eq!(late.last(), Some(&(9, None)), "{late:?}");
        // Regions off: never an area, every state plain.
        let mut off = agent(RegionGrid::off());
        let mut out = off.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for k in 1..=4 {
            out.extend(off.step(at(k, 1), heartbeat(k)));
        }
        assert!(!out.iter().any(|o| matches!(o, Output::Area(_))));
        assert!(states(&out).iter().all(|(_, r)| r.is_none()));
        // Tick 0's idle state, then one a tick.
        assert_eq!(off.stats().plain_states_sent, states(&out).len() as u64);
        assert_eq!(states(&out).len(), 5);
        assert_eq!(off.stats().messages_received, 4);
    }

    /// In fallback the regions stay when the fleet is big enough for the others' staggered
    /// beacons to bring a word every tick (two live peers at each beacon phase): states on the
    /// region's key but for beacons, intents on the region's key. In a smaller fleet, or once
    /// peers are gone, every state is a beacon.
    #[test]
    fn in_fallback_a_big_enough_fleet_keeps_to_its_regions() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mine = regions.region_of(Pos::new(2, 2));
        let run = |peers: u32| {
            let mut a = agent(regions);
            a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
            for id in 1..=peers {
                a.step(T0, Input::PeerToken { robot: id, zid: format!("p{id}"), alive: true });
            }
            let mut out = Vec::new();
            for k in 1..=3 {
                out.extend(a.step(at(k, 1), heartbeat(k)));
            }
            a.step(
                T0 + TICK * 3 + Duration::from_millis(1),
                Input::CoordinatorToken { zid: "c".into(), alive: false },
            );
            let mut fallback = Vec::new();
            for k in 4..=12 {
                fallback.extend(a.step(at(k, 1), Input::Wake));
            }
            assert!(a.in_fallback());
            fallback
        };
        let big = run(6);
        let sent = states(&big);
        assert_eq!(sent.len(), 9, "{sent:?}");
        for (tick, region) in &sent {
            let expected = if regions.beacon_at(0, *tick) { None } else { mine };
            assert_eq!(*region, expected, "tick {tick}: {sent:?}");
        }
        let intents: Vec<Option<Region>> = big
            .iter()
            .filter_map(|o| match o {
                Output::Intent(_, r) => Some(*r),
                _ => None,
            })
            .collect();
        assert!(!intents.is_empty());
        assert!(intents.iter().all(|r| *r == mine), "{intents:?}");
        // Five peers leave one phase with a single robot: every state a beacon.
        let small = run(5);
        assert!(states(&small).iter().all(|(_, r)| r.is_none()), "{:?}", states(&small));
    }

    /// A peer heard only by its beacon (three ticks old) may have come up to three cells
    /// closer: the robot does not step into a cell that near it, and does into one further off.
    #[test]
    fn a_peer_known_from_an_old_beacon_is_avoided_within_its_reach() {
        for (peer_x, moves) in [(6, false), (7, true)] {
            let mut a = agent(RegionGrid::new(4, 5, 3).unwrap());
            a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
            a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
            let mut moved = None;
            for k in 1..=6 {
                let mut out = a.step(at(k, 1), heartbeat(k));
                if k == 2 {
                    let plan = PlanMsg {
                        v: WIRE_VERSION,
                        robot: 0,
                        window: 1,
                        epoch: EPOCH,
                        coordinator: "c".into(),
                        start_tick: 5,
                        path: vec![[2, 2], [3, 2]],
                    };
                    out.extend(a.step(at(k, 2), Input::Plan { msg: plan, source: None }));
                }
                if k == 3 {
                    let beacon = peer_state(1, 3, [peer_x, 2], "p1");
                    out.extend(a.step(at(k, 2), Input::PeerState { msg: beacon, source: None }));
                }
                if k == 6 {
                    // Near the stale peer, the step waits into the tick for its news (none comes).
                    out.extend(a.step(at(k, 60_000), Input::Wake));
                }
                for o in out {
                    if let Output::Moved { tick: 6, from, to, .. } = o {
                        moved = Some(from != to);
                    }
                }
            }
            assert_eq!(moved, Some(moves), "peer at {peer_x},2");
            assert_eq!(a.stats().blocked_moves, u64::from(!moves));
            assert_eq!(a.stats().news_waits, u64::from(!moves));
        }
    }

    fn peer_state(robot: u32, tick: u64, pos: [u32; 2], agent: &str) -> StateMsg {
        StateMsg {
            v: WIRE_VERSION,
            robot,
            tick,
            pos,
            goal: [0, 0],
            mode: Mode::Centralized,
            plan_window: None,
            agent: agent.into(),
            intent_start: None,
            errand: None,
            errand_done: None,
        }
    }

    fn relay(k: u64, coordinator: &str, states: Vec<StateMsg>) -> Input {
        let msg = FleetStatesMsg {
            v: WIRE_VERSION,
            tick: k,
            epoch: EPOCH,
            coordinator: coordinator.into(),
            states,
        };
        Input::RelayedStates { msg: Arc::new(msg), source: None }
    }

    /// A peer's token removal that reaches the agent after the token came back leaves the peer
    /// gone; the coordinator's relay of its states from well after the loss brings it back. A
    /// relayed state from before the loss (what a crashed robot leaves) does not.
    #[test]
    fn a_peer_taken_for_gone_is_back_once_the_coordinator_relays_its_later_states() {
        let mut a = agent(RegionGrid::new(4, 5, 3).unwrap());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        for k in 1..=3 {
            a.step(at(k, 1), heartbeat(k));
        }
        // The partition's removal, arriving late: robot 1 is taken for gone at tick 3.
        a.step(at(3, 2), Input::PeerToken { robot: 1, zid: "p1".into(), alive: false });
        assert!(!a.peers[&1].live.alive());
        let lost = a.peers[&1].live.lost_tick().expect("the loss is dated");
        for k in 4..=lost + 1 {
            a.step(at(k, 1), heartbeat(k));
            a.step(at(k, 2), relay(k, "c", vec![peer_state(1, k - 1, [9, 9], "p1")]));
        }
        assert!(!a.peers[&1].live.alive(), "states up to a tick after the loss prove nothing");
        let k = lost + 2;
        a.step(at(k, 1), heartbeat(k));
        a.step(at(k, 2), relay(k, "c", vec![peer_state(1, k, [9, 8], "p1")]));
        assert!(a.peers[&1].live.alive(), "relayed two ticks after the loss: back");
        assert_eq!((a.peers[&1].tick, a.peers[&1].pos), (Some(k), Pos::new(9, 8)));
    }

    /// While the coordinator's relays come, a robot sends no beacon (its states stay on its
    /// region's key), and a far peer known only from the relay is fresh: it blocks nothing it
    /// cannot reach. Without relays the beacons come back. A relay naming another coordinator,
    /// or a state naming no live token of its robot, counts for nothing.
    #[test]
    fn the_coordinators_relay_replaces_the_beacons() {
        let regions = RegionGrid::new(4, 5, 3).unwrap();
        let mut a = agent(regions);
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        a.step(T0, Input::PeerToken { robot: 1, zid: "p1".into(), alive: true });
        a.step(T0, Input::CoordinatorToken { zid: "x".into(), alive: true });
        let mine = regions.region_of(Pos::new(2, 2));
        let mut sent = Vec::new();
        for k in 1..=9 {
            let mut out = a.step(at(k, 1), heartbeat(k));
            // The relay of tick k names robot 1 far off at tick k - 1.
            let far = peer_state(1, k - 1, [15, 15], "p1");
            out.extend(a.step(at(k, 2), relay(k, "c", vec![far])));
            sent.extend(states(&out));
        }
        // Tick 1's state went out before any relay was in; a beacon only at that tick.
        assert!(sent.iter().skip(1).all(|(_, r)| *r == mine), "{sent:?}");
        assert_eq!(a.stats().relayed_states_taken, 9);
        assert_eq!(a.peers[&1].tick, Some(8), "the relay keeps the far peer fresh");
        // A relay from a coordinator not followed, or naming a dead token, changes nothing.
        a.step(at(9, 3), relay(9, "x", vec![peer_state(1, 9, [15, 14], "p1")]));
        a.step(at(9, 4), relay(9, "c", vec![peer_state(1, 9, [15, 14], "old")]));
        assert_eq!((a.peers[&1].tick, a.peers[&1].pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().untrusted_dropped, 2);
        // Nothing from the future: a state newer than its relay, or a relay far ahead of the
        // clock, is dropped and would not outrank the true states to come.
        a.step(at(9, 5), relay(9, "c", vec![peer_state(1, 50, [15, 14], "p1")]));
        a.step(at(9, 6), relay(40, "c", vec![peer_state(1, 40, [15, 14], "p1")]));
        assert_eq!((a.peers[&1].tick, a.peers[&1].pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().messages_dropped, 2);
        // Nor a far-future state heard directly (a stranger with a copied token id).
        let forged = peer_state(1, 60, [15, 14], "p1");
        a.step(at(9, 7), Input::PeerState { msg: forged, source: None });
        assert_eq!((a.peers[&1].tick, a.peers[&1].pos), (Some(8), Pos::new(15, 15)));
        assert_eq!(a.stats().messages_dropped, 3);
        // The relays stop: beacons again, at their ticks, once the last relay is two ticks old.
        let mut later = Vec::new();
        for k in 10..=16 {
            later.extend(states(&a.step(at(k, 1), heartbeat(k))));
        }
        let beacons: Vec<u64> = later.iter().filter(|(_, r)| r.is_none()).map(|(t, _)| *t).collect();
        let expected: Vec<u64> = (12..=16).filter(|&t| regions.beacon_at(0, t)).collect();
        assert_eq!(beacons, expected, "{later:?}");
    }

    /// On a long map, the relayed states of a peer far down the map are read only as often as
    /// its region of doubt needs to stay clear of the robot; a near peer's are read every tick.
    #[test]
    fn relayed_states_of_far_peers_are_read_only_when_they_could_matter() {
        let settings =
            AgentSettings { fleet: Vec::new(), ..agent(RegionGrid::new(4, 5, 3).unwrap()).settings };
        let mut a = Agent::new(settings, Arc::new(Grid::open(60, 5)), PlannerConfig::default());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for (robot, zid) in [(1, "p1"), (2, "p2")] {
            a.step(T0, Input::PeerToken { robot, zid: zid.into(), alive: true });
        }
        let (far, near) = (Pos::new(50, 2), Pos::new(6, 2));
        let margin = a.relay_margin();
        let mut far_read = Vec::new();
        for k in 1..=60 {
            a.step(at(k, 1), heartbeat(k));
            let states = vec![peer_state(1, k - 1, [50, 2], "p1"), peer_state(2, k - 1, [6, 2], "p2")];
            a.step(at(k, 2), relay(k, "c", states));
            assert_eq!(a.peers[&2].tick, Some(k - 1), "the near peer is read every tick");
            let seen = a.peers[&1].tick.expect("read at the first relay");
            if seen == k - 1 {
                far_read.push(k);
            }
            let doubt = k - seen;
            assert!(u64::from(far.manhattan(a.pos())) >= doubt + margin, "tick {k}: doubt {doubt}");
        }
        assert!(near.manhattan(a.pos()) < 10);
        assert!(far_read.len() > 1 && far_read.len() < 10, "far peer read at {far_read:?}");
        assert_eq!(a.stats().relayed_states_taken, 60 + far_read.len() as u64);
        assert_eq!(a.stats().relayed_states_skipped, 60 - far_read.len() as u64);
    }

    /// Heartbeats read early but not agreeing with each other (a clock taken from a late one,
    /// then jitter) move no clock, and still show the coordinator at work: no fallback.
    #[test]
    fn early_heartbeats_that_do_not_resync_the_clock_still_keep_the_coordinator() {
        let mut a = led_for(4);
        // From tick 5 on the heartbeats claim 3 or 6 ticks more than the agent's clock says.
        for k in 5..=20 {
            let claim = if k % 2 == 0 { k + 3 } else { k + 6 };
            a.step(at(k, 1), Input::Wake);
            a.step(at(k, 2), heartbeat(claim));
        }
        assert!(a.stats().clock_jumps_refused >= 10, "{:?}", a.stats());
        assert_eq!(a.stats().clock_resyncs, 0);
        assert!(!a.in_fallback(), "the coordinator kept talking");
        assert_eq!(a.last_tick(), Some(20), "the clock did not move");
    }

    /// In fallback, intents the robot must yield to come in one after the other within a tick,
    /// each on a cell of its latest intent: it plans anew once in that tick and once more at
    /// the next, not once per intent (a crowd of robots re-planning per message starved the
    /// machine they shared).
    #[test]
    fn a_robot_that_yields_plans_anew_once_a_tick_however_many_intents_it_yields_to() {
        let mut a = agent(RegionGrid::off());
        a.step(T0, Input::CoordinatorToken { zid: "c".into(), alive: true });
        for id in 1..=5 {
            a.step(T0, Input::PeerToken { robot: id, zid: format!("p{id}"), alive: true });
        }
        for k in 1..=3 {
            a.step(at(k, 1), heartbeat(k));
        }
        a.step(at(3, 2), Input::CoordinatorToken { zid: "c".into(), alive: false });
        let latest_intent = |out: &[Output]| {
            out.iter().rev().find_map(|o| match o {
                Output::Intent(m, _) => Some(m.clone()),
                _ => None,
            })
        };
        let mut mine = latest_intent(&a.step(at(4, 1), Input::Wake)).expect("a local intent at tick 4");
        assert!(a.in_fallback());
        let solves = |a: &Agent| a.stats().local_plans + a.stats().local_plan_failures;
        let before = solves(&a);
        let mut conflicts = 0;
        for id in 1..=5u32 {
            // A peer holding, since the tick before, on a cell the robot's intent goes through.
            let Some(&cell) = mine.path.get(2) else { break };
            let theirs = IntentMsg {
                v: WIRE_VERSION,
                robot: id,
                start_tick: 3,
                path: vec![cell, cell],
                agent: format!("p{id}"),
                // Higher than the robot's own: the committed rest of a coordinator window.
                priority: Priority::COMMITTED.0,
            };
            conflicts += 1;
            let out = a.step(at(4, 100 + u64::from(id)), Input::PeerIntent { msg: theirs, source: None });
            if let Some(newer) = latest_intent(&out) {
                mine = newer;
            }
        }
        assert!(conflicts >= 2, "the robot's intents were too short to conflict twice");
        assert_eq!(solves(&a) - before, 1, "one plan in tick 4");
        a.step(at(5, 1), Input::Wake);
        assert!(solves(&a) - before <= 2, "at most one more at tick 5");
    }

    /// A corridor along row 1 of a `width` x 2 map, with one pocket above it at `pocket`.
    fn corridor(width: u32, pocket: u32) -> Grid {
        let mut grid = Grid::open(width, 2);
        for x in (0..width).filter(|&x| x != pocket) {
            grid.set_free(Pos::new(x, 0), false);
        }
        grid
    }

    #[test]
    fn a_clock_from_the_origin_hint_yields_to_the_first_heartbeat() {
        // The hint read on a clock 900 ms fast (its ticks 9 ahead) or slow (9 behind).
        for hint in [EPOCH - 900, EPOCH + 900] {
            let settings =
                AgentSettings { clock_origin_ms: Some(hint), ..agent(RegionGrid::off()).settings().clone() };
            let mut a = Agent::new(settings, Arc::new(Grid::open(20, 20)), PlannerConfig::default());
            a.step(at(20, 0), Input::CoordinatorToken { zid: "c".into(), alive: true });
            for k in 20..=35 {
                a.step(at(k, 5_000), heartbeat(k));
            }
            assert_eq!(
                a.last_tick(),
                Some(35),
                "hint {}: on the coordinator's tick",
                i128::from(hint) - i128::from(EPOCH)
            );
        }
    }

    /// Robots `(start, goal)` with no coordinator on a shared clock: they fall back and plan
    /// among themselves from the start.
    fn fleet_without_coordinator(grid: Grid, robots: &[(Pos, Pos)]) -> Vec<Agent> {
        fleet_with_clocks(grid, robots, &vec![0; robots.len()])
    }

    /// As [`fleet_without_coordinator`], robot `i`'s clock running `behind_ms[i]` behind.
    fn fleet_with_clocks(grid: Grid, robots: &[(Pos, Pos)], behind_ms: &[u64]) -> Vec<Agent> {
        let grid = Arc::new(grid);
        let fleet: Vec<Sighting> = robots
            .iter()
            .enumerate()
            .map(|(i, &(start, _))| Sighting { robot: i as u32, cell: start, tick: 0 })
            .collect();
        let mut agents: Vec<Agent> = robots
            .iter()
            .enumerate()
            .map(|(i, &(start, goal))| {
                let settings = AgentSettings {
                    id: i as u32,
                    start,
                    goal,
                    start_time: 0,
                    timing: FleetTiming::with_tick(TICK),
                    clock_origin_ms: Some(EPOCH + behind_ms[i]),
                    zid: format!("a{i}"),
                    fleet: fleet.clone(),
                    regions: RegionGrid::off(),
                };
                Agent::new(settings, grid.clone(), PlannerConfig::default())
            })
            .collect();
        for (i, a) in agents.iter_mut().enumerate() {
            for j in (0..robots.len()).filter(|&j| j != i) {
                a.step(T0, Input::PeerToken { robot: j as u32, zid: format!("a{j}"), alive: true });
            }
        }
        agents
    }

    /// Run `agents` for `ticks` ticks, every message reaching every other agent at once; the
    /// cells of every robot at every tick.
    fn run_fleet(agents: &mut [Agent], ticks: u64) -> Vec<Vec<Pos>> {
        let mut cells: Vec<Vec<Pos>> = agents.iter().map(|a| vec![a.pos()]).collect();
        for k in 0..=ticks {
            for micros in [1, 10_000, 20_000, 30_000] {
                let now = at(k, micros);
                let mut mail: Vec<(usize, Input)> = (0..agents.len()).map(|i| (i, Input::Wake)).collect();
                while let Some((i, input)) = mail.pop() {
                    for out in agents[i].step(now, input) {
                        let message = |j: usize| {
                            match &out {
                                Output::State(m, _) => {
                                    Some(Input::PeerState { msg: m.clone(), source: None })
                                }
                                Output::Intent(m, _) => {
                                    Some(Input::PeerIntent { msg: m.clone(), source: None })
                                }
                                _ => None,
                            }
                            .map(|input| (j, input))
                        };
                        mail.extend((0..agents.len()).filter(|&j| j != i).filter_map(message));
                    }
                }
            }
            for (i, a) in agents.iter().enumerate() {
                cells[i].push(a.pos());
            }
        }
        cells
    }

    /// The executed cells pass the plan checker: no two robots on one cell at one tick, none
    /// swapping cells, one cell a tick at most, never an obstacle.
    fn assert_safe(grid: &Grid, cells: &[Vec<Pos>]) {
        let report = qfleet_common::checker::check_window(grid, cells);
        assert!(report.feasible, "{}", report.summary(5));
    }

    /// A robot parked on its goal in a corridor steps into the pocket beside it for a peer that
    /// has to pass, and comes back.
    #[test]
    fn a_parked_robot_steps_aside_for_a_peer_that_has_to_pass() {
        let parked = Pos::new(3, 1);
        let robots = [(Pos::new(0, 1), Pos::new(6, 1)), (parked, parked)];
        let mut agents = fleet_without_coordinator(corridor(7, 3), &robots);
        let cells = run_fleet(&mut agents, 40);
        assert_safe(&corridor(7, 3), &cells);
        assert!(cells[1].contains(&Pos::new(3, 0)), "the parked robot stepped aside: {:?}", cells[1]);
        assert_eq!(agents[0].pos(), Pos::new(6, 1), "the peer passed: {:?}", cells[0]);
        assert_eq!(agents[1].pos(), parked, "the parked robot is back on its goal");
    }

    /// Two robots face each other in a corridor, each waiting for the other to get out of the
    /// way: the one that gives way (the higher id) backs off into the pocket behind it.
    #[test]
    fn a_head_on_wait_in_a_corridor_resolves() {
        let robots = [(Pos::new(2, 1), Pos::new(8, 1)), (Pos::new(3, 1), Pos::new(0, 1))];
        let mut agents = fleet_without_coordinator(corridor(9, 6), &robots);
        let cells = run_fleet(&mut agents, 60);
        assert_safe(&corridor(9, 6), &cells);
        assert_eq!(agents[0].pos(), Pos::new(8, 1), "{:?}", cells[0]);
        assert_eq!(agents[1].pos(), Pos::new(0, 1), "{:?}", cells[1]);
        assert!(cells[1].contains(&Pos::new(6, 0)), "robot 1 gave way in the pocket: {:?}", cells[1]);
    }

    /// A peer in fallback two ticks behind is in doubt by one cell past the move its state
    /// names (none, or that of an intent the agent holds), by two when that intent is unheard.
    #[test]
    fn a_fallback_peer_seen_two_ticks_ago_is_in_doubt_past_its_named_step() {
        let robots = [(Pos::new(0, 0), Pos::new(0, 0)), (Pos::new(4, 1), Pos::new(7, 1))];
        let agents = fleet_without_coordinator(Grid::open(8, 3), &robots);
        let may_be_at = |peer: &Peer, x: u32| agents[0].peer_may_be_at(peer, 12, Pos::new(x, 1), true);
        let mut peer = Peer {
            tick: Some(10),
            mode: Mode::Fallback,
            fallback_since: Some(10),
            ..Peer::new(Pos::new(4, 1))
        };
        assert!(may_be_at(&peer, 2), "its first state in fallback: its first local plan may follow");
        let next_tick = |peer: &Peer, x: u32| agents[0].peer_may_be_at(peer, 11, Pos::new(x, 1), true);
        assert!(next_tick(&peer, 5), "in doubt at the tick after, too");
        peer.fallback_since = Some(8);
        assert!(!next_tick(&peer, 5), "no intent named: it stands");
        assert!(may_be_at(&peer, 4) && may_be_at(&peer, 5), "it stands at tick 11");
        assert!(!may_be_at(&peer, 6) && !may_be_at(&peer, 2), "no intent named: not two cells off");
        let path = vec![Pos::new(4, 1), Pos::new(5, 1), Pos::new(6, 1)];
        peer.intent = Some(Track { start_tick: 10, path });
        peer.intent_start = Some(10);
        assert!(may_be_at(&peer, 6) && may_be_at(&peer, 3), "on (5,1) or held up at tick 11");
        assert!(!may_be_at(&peer, 2), "two cells back is not on the way it named");
        peer.intent_start = Some(9);
        assert!(may_be_at(&peer, 2) && may_be_at(&peer, 6), "the intent named is unheard");
        peer.intent_start = None;
        peer.mode = Mode::Centralized;
        assert!(may_be_at(&peer, 2), "following a coordinator: stale");
    }

    /// A robot whose clock runs 1.4 ticks behind its peers' (the fleet's clocks may be two
    /// apart) sends its state of the tick before during their tick: they read it two ticks
    /// old. Parked on its goal beside a robot every step of which lies within two cells of
    /// it, it held that robot up for as long as it stayed there.
    #[test]
    fn a_parked_robot_whose_clock_runs_behind_holds_no_one_up() {
        let grid = Grid::open(6, 3);
        let (start, goal, parked) = (Pos::new(3, 1), Pos::new(0, 1), Pos::new(3, 0));
        let mut agents = fleet_with_clocks(grid.clone(), &[(start, goal), (parked, parked)], &[0, 140]);
        let cells = run_fleet(&mut agents, 30);
        assert_safe(&grid, &cells);
        assert_eq!(agents[1].last_tick(), Some(28), "its clock runs behind");
        assert_eq!(agents[0].pos(), goal, "{:?}", cells[0]);
        assert_eq!(agents[1].pos(), parked);
    }
}
