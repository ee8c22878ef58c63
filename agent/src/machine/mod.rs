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
//!   say the clock is behind set it anew: it was taken from a heartbeat read late). Peers' states and intents count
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

mod clock_sync;
mod coordinator_watch;
mod peers;
mod plans;

use crate::fallback::{Passing, PeerView, intent_needs, obstacles, plan_intent};
use crate::priority::{Claim, Priority, must_yield};
use crate::stats::Stats;
use crate::track::Track;
pub use clock_sync::{AHEAD_TO_RESYNC, MAX_CLOCK_STEP_TICKS};
use clock_sync::{ClockEvidence, ClockSync};
use coordinator_watch::CoordinatorWatch;
pub use coordinator_watch::EPOCH_AHEAD;
use peers::Peers;
use plans::{Pending, PendingOutcome, Plans};
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::protocol::peers::Change;
use qfleet_common::protocol::{DropLog, Dropped, FleetTiming};
use qfleet_common::wire::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, from_wire_pos,
    to_wire_pos,
};
use qfleet_net::clock::Clock;
use qfleet_net::regions::{Region, RegionGrid};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

/// Ticks between two publications of an unchanged fallback intent.
pub const INTENT_REPEAT_TICKS: u64 = 4;
/// How late, in ticks, a robot giving way takes the higher intents to be when no plan clears
/// them on time, tried in turn (see [`Agent::plan_local`]).
pub const HELD_UP_TICKS: [u32; 4] = [0, 2, 4, 8];
/// Ticks in a row a held-up fallback intent is carried on before the robot plans afresh.
pub const MAX_INTENT_DELAYS: u32 = 3;
/// A robot publishes no beacon while it took a state relay of the coordinator's tick this many
/// ticks ago or later: the relay tells the fleet where it is.
pub const RELAY_FRESH_TICKS: u64 = 2;
/// Ticks without a word from any peer or coordinator after which a robot counts itself cut off
/// and stops moving: its peers may by then take it for stopped where they saw it last.
pub const ISOLATION_TICKS: u64 = 2;

/// Fixed settings of one agent.
#[derive(Clone, Debug)]
pub struct Settings {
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

pub struct Agent {
    settings: Settings,
    grid: Arc<Grid>,
    distances: DistanceCache,
    /// The map with stopped peers walled in (and its distances), for the last set of them.
    walled: Option<(Vec<Pos>, Grid, DistanceCache)>,
    cfg: PlannerConfig,
    pos: Pos,
    /// The tick clock, as the heartbeats set it.
    sync: ClockSync,
    last_tick: Option<u64>,
    in_fallback: bool,
    published_mode: Option<Mode>,
    /// The coordinator followed, its epoch and heartbeats, and every coordinator's tokens.
    watch: CoordinatorWatch,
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
    /// The coordinator's window plans, and the one the robot moves by.
    plans: Plans,
    peers: Peers,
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
    stats: Stats,
    /// The log lines of dropped messages, at most one per kind per interval.
    drops: DropLog,
    out: Vec<Output>,
}

impl Agent {
    pub fn new(settings: Settings, grid: Arc<Grid>, cfg: PlannerConfig) -> Self {
        let sync = ClockSync::new(settings.clock_origin_ms, settings.timing.tick);
        let stats = Stats { robot: settings.id, ..Stats::default() };
        let peers = Peers::sighted(settings.fleet.iter().map(|s| (s.robot, s.cell, s.tick)), settings.id);
        Agent {
            pos: settings.start,
            settings,
            grid,
            distances: DistanceCache::new(),
            walled: None,
            cfg,
            sync,
            last_tick: None,
            in_fallback: false,
            published_mode: None,
            watch: CoordinatorWatch::default(),
            plans: Plans::default(),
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
            peers,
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
        self.watch.epoch()
    }

    /// The epoch of the plan the robot last moved by.
    pub fn followed_epoch(&self) -> Option<u64> {
        self.plans.followed_epoch()
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The counters so far (final position and arrival filled in).
    pub fn stats(&self) -> Stats {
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
        if let Some(clock) = self.sync.clock() {
            let next_tick = self.last_tick.map_or(0, |t| t + 1);
            let start = clock.start_of(next_tick);
            let patience = start + self.news_patience();
            // A tick begun and not taken waits for a peer's state, at most until `patience`.
            let due = if (start..patience).contains(&now) { patience } else { start };
            wake = wake.min(due.max(now));
        }
        if !self.in_fallback
            && let Some(hb) = self.watch.last_heartbeat()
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
        self.peers.cover_every_beacon_phase(self.settings.regions.beacon)
    }

    /// Why the coordinator counts as silent now, if it does.
    fn coordinator_silence(&self, now: Duration) -> Option<String> {
        self.watch.silence(now, &self.settings.timing, &self.sync, || self.hears_the_fleet(now))
    }

    /// With the coordinator's token up, its silence counts only while this agent hears the rest
    /// of the fleet: a word from anyone within `silence`, or no live peer to hear. An agent that
    /// hears no one cannot tell a frozen coordinator from its own deafness (its process starved,
    /// the router's link to it backed up), and falling back would not move it: isolated, it
    /// stands either way. At 100 processes on 2 cores the runner's router held every message up
    /// for 1.2-2.9 s at a time in one run, and all 100 robots fell back with no fault; a frozen
    /// coordinator still leaves the peers' states and beacons coming, so it is found as before.
    fn hears_the_fleet(&self, now: Duration) -> bool {
        !self.peers.any_live()
            || self.last_heard.is_some_and(|t| now.saturating_sub(t) <= self.settings.timing.silence)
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
        let Some(tick) = self.sync.tick_at(now) else {
            self.idle_state(now);
            return;
        };
        if self.last_tick.is_none_or(|t| tick > t) {
            let patience = self.sync.clock().map_or(now, |c| c.start_of(tick) + self.news_patience());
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
            if peer.may_be_at(tick, cell, false) {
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
            plan_window: self.plans.window(),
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
        let epoch = if self.pos != from && !self.in_fallback { self.plans.followed_epoch() } else { None };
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

    /// A peer that may be in `cell` at `tick`, which keeps the robot out of it. `all_peers` (in
    /// fallback): any peer that may be there; else (following the coordinator) a peer that may
    /// still stand there, or be there by its own fallback intent or after it stopped: a robot
    /// never follows another into a cell it might not have left.
    fn blocker(&self, cell: Pos, tick: u64, all_peers: bool) -> Option<u32> {
        self.peers.blocker(cell, tick, all_peers)
    }

    /// The coordinator's step for `tick` from where the robot stands, and the window it is of:
    /// the newest plan the robot is on.
    fn planned_step(&self, tick: u64) -> Option<(u64, Pos)> {
        self.plans.step(tick, self.pos)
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
            self.plans.moved_by(window, self.watch.epoch());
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
        match self.plans.take_pending(tick, self.pos, self.watch.epoch()) {
            PendingOutcome::Taken { window } => {
                self.log(
                    Level::Info,
                    format!("tick {tick}: coordinator plan {window} taken: back to centralized"),
                );
                self.in_fallback = false;
                self.intent = None;
                self.count_rejoin();
                true
            }
            PendingOutcome::Dropped => {
                self.stats.plans_ignored += 1;
                false
            }
            PendingOutcome::None | PendingOutcome::Waiting => false,
        }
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
        self.intent = self.plans.committed_rest(tick, self.pos).map(|t| (t, true));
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

    fn peer_views(&self) -> Vec<PeerView> {
        let now = self.last_tick.unwrap_or(0);
        self.peers
            .values()
            .map(|p| PeerView {
                pos: p.pos,
                intent: p.fallback_intent().cloned(),
                priority: p.intent_priority,
                makes_way: p.mode == Mode::Fallback && p.live.alive() && p.fresh_at(now),
                pushes: false,
            })
            .collect()
    }

    /// The highest priority of the peers' intents that take the robot's cell within the next
    /// window, if any: the robot, idle there, steps aside for them (peers plan through an idle
    /// robot's cell, see [`PeerView::makes_way`]) and pushes on with that priority.
    fn pushed_by(&self, tick: u64) -> Option<Priority> {
        self.peers
            .values()
            .filter(|p| p.fallback_intent().is_some_and(|t| self.needs_my_cell(t, tick)))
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
        if self.plans.pending().is_some() {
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
            .filter_map(|(id, p)| {
                let theirs = Claim { track: p.fallback_intent()?, priority: p.intent_priority, robot: id };
                let yields = !self.planned_around(id, theirs.track)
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
        self.watch.talking(&self.sync, self.last_tick, self.settings.timing.tick)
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
        if self.plans.pending().is_some() || self.holding() {
            return;
        }
        self.plans.leave_window();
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
        let dead = self.peers.stopped_cells(self.pos);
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
        self.plans.leave_window();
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
            for (view, (id, _)) in peers.iter_mut().zip(self.peers.iter()) {
                view.pushes = self.gives_way_to(id, tick);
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
        let Some(peer) = self.peers.get(robot) else { return false };
        let Some(theirs) = peer.fallback_intent() else { return false };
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
        self.peers.intents_at_least(priority)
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
        if self.pos == self.settings.goal && idle && self.plans.pending().is_none() && talking {
            self.in_fallback = false;
            self.intent = None;
            self.count_rejoin();
            self.log(Level::Info, format!("tick {tick}: at goal and the coordinator is back: centralized"));
        }
    }

    /// The coordinator's word of tick `tick`, read late, moves its last heartbeat up to the start
    /// of that tick at most.
    fn heard_from_coordinator_at(&mut self, tick: u64) {
        if let Some(clock) = self.sync.clock() {
            self.watch.heard_sent_at(clock.start_of(tick));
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
                self.watch.set_token(&zid, alive);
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
                let now_tick = self.sync.tick_at(now).or(self.last_tick);
                let (change, seen) = self.peers.set_token(robot, &zid, alive, now_tick);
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
        if !self.watch.trusted(&hb.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.log_drop(Level::Debug, "untrusted heartbeats", || {
                format!("heartbeat naming coordinator `{}`, which has no live token: ignored", hb.coordinator)
            });
            return;
        }
        if !self.watch.epoch_acceptable(now, hb.epoch) {
            self.stats.epochs_refused += 1;
            let current = self.watch.epoch();
            self.log_drop(Level::Warn, "heartbeats of a refused epoch", || {
                format!("heartbeat epoch {} refused (current {current:?})", hb.epoch)
            });
            return;
        }
        let origin = Clock::origin_from(now, hb.tick, self.settings.timing.tick);
        let new_epoch = self.watch.epoch() != Some(hb.epoch);
        // The word of the coordinator this agent already follows, in its epoch.
        let followed = !new_epoch && self.watch.followed() == Some(hb.coordinator.as_str());
        match self.sync.observe(origin, hb.epoch, new_epoch, self.settings.timing.silence) {
            // One read late (delayed on the way, or by a starved agent) shows the coordinator
            // at work, and says nothing about the clock.
            ClockEvidence::Taken | ClockEvidence::Late => {}
            ClockEvidence::Resynced => self.stats.clock_resyncs += 1,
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
                    self.watch.heard(now);
                    self.last_heard = Some(now);
                }
                return;
            }
        }
        if new_epoch {
            self.take_epoch(hb.epoch, &hb.coordinator);
        }
        self.watch.heard(now);
        self.last_heard = Some(now);
        self.sync.coordinator_heard();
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
        if !self.appeared() || !self.coordinator_talking() || self.plans.pending().is_some() || self.holding()
        {
            return false;
        }
        self.hold(tick + 1);
        true
    }

    /// A newer epoch: plans of older ones no longer count.
    fn take_epoch(&mut self, epoch: u64, coordinator: &str) {
        if self.watch.epoch().is_some() {
            self.log(Level::Info, format!("new coordinator epoch {epoch} from {coordinator}"));
        }
        self.watch.take_epoch(epoch, coordinator);
        self.plans.new_epoch(epoch);
    }

    fn on_plan(&mut self, now: Duration, msg: PlanMsg, source: Option<String>) {
        if !self.watch.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if !self.watch.epoch_acceptable(now, msg.epoch) {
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
        if self.watch.epoch() != Some(msg.epoch) {
            // A plan may overtake the first heartbeat of its epoch; it starts the epoch, but the
            // clock still only comes from heartbeats.
            self.take_epoch(msg.epoch, &msg.coordinator);
        }
        let track = Track { start_tick: msg.start_tick, path };
        if !self.in_fallback {
            self.plans.keep(msg.window, track);
            return;
        }
        // In fallback: a plan is taken only if it starts where the robot will be.
        let now_tick = self.last_tick.unwrap_or(0);
        let expected = self.expected_cell(track.start_tick);
        if track.start_tick > now_tick && track.path.first() == Some(&expected) {
            self.plans.set_pending(Pending { window: msg.window, epoch: msg.epoch, track });
        } else if track.start_tick == now_tick && track.path.first() == Some(&self.pos) && self.holding() {
            // Read during its own start tick (a delayed link, a starved agent): the robot holds
            // on the plan's first cell, so it takes the plan a tick late, as a robot held up
            // for a tick would follow it. It reports itself centralised for that tick before
            // its first move, as on time; a plan refused here would leave it holding for as
            // long as every plan comes late.
            self.stats.late_plans_taken += 1;
            let late = Track { start_tick: now_tick + 1, path: track.path };
            self.plans.set_pending(Pending { window: msg.window, epoch: msg.epoch, track: late });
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
        if !self.watch.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.log_drop(Level::Debug, "untrusted errands", || {
                format!("errand naming coordinator `{}`, which has no live token: ignored", msg.coordinator)
            });
            return;
        }
        if !self.watch.epoch_acceptable(now, msg.epoch) {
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

    /// A peer's state, heard directly or (`relayed`) through the coordinator's relay (see
    /// [`peers::Peer::take_state`]).
    fn on_peer_state(&mut self, now: Duration, s: &StateMsg, source: Option<&str>, relayed: bool) {
        if s.robot == self.settings.id {
            return;
        }
        if !self.peers.trusted(s.robot, &s.agent, source) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if self.sync.is_from_the_future(now, s.tick) {
            self.stats.messages_dropped += 1;
            return;
        }
        self.last_heard = Some(now);
        if let Some(peer) = self.peers.get_mut(s.robot) {
            peer.take_state(s, relayed);
        }
    }

    /// The coordinator's relay: each state in it counts as that robot's state heard late, and
    /// under the same check (it must name a live token of its robot; an older state than the
    /// one held changes nothing). Taken only from the coordinator the robot follows, while it
    /// talks: robots stop beaconing while the relays come, so in fallback every state is heard
    /// directly again.
    fn on_relayed_states(&mut self, now: Duration, msg: &FleetStatesMsg, source: Option<String>) {
        if !self.watch.trusted(&msg.coordinator, source.as_deref())
            || !self.watch.follows(&msg.coordinator, msg.epoch)
        {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if !self.coordinator_talking() {
            return;
        }
        // Nothing from the future: neither a relay ahead of the clock nor a state newer than
        // its relay.
        if self.sync.is_from_the_future(now, msg.tick) {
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
        self.peers.get(robot).is_some_and(|p| p.far_beyond_doubt(self.pos, tick, margin))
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
        let Some(peer) = self.peers.get_mut(state.robot) else { return };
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
        if !self.peers.trusted(msg.robot, &msg.agent, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            return;
        }
        let theirs =
            Track { start_tick: msg.start_tick, path: msg.path.iter().copied().map(from_wire_pos).collect() };
        if theirs.path.is_empty() {
            self.stats.messages_dropped += 1;
            return;
        }
        let Some(peer) = self.peers.get_mut(msg.robot) else { return };
        if !peer.take_intent(theirs.clone(), Priority(msg.priority)) {
            return; // reordered: an older intent
        }
        let Some(tick) = self.last_tick else { return };
        // A robot holding for a coordinator that talks again stays put; any other waits only
        // as long as no higher intent needs its cell.
        if !self.in_fallback || self.plans.pending().is_some() || self.coordinator_talking() {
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
mod tests;
