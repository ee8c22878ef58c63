//! The agent's decisions as a pure state machine: [`Agent::step`] takes the time and one
//! [`Input`] (a decoded message with its sender, a liveliness change, a wake-up) and returns
//! the [`Output`]s (messages to publish, the robot's moves, log lines). No Zenoh, no tokio and
//! no clock reads: the Zenoh driver ([`crate::driver`]) and the deterministic simulator feed it.
//!
//! Times are [`Duration`]s since the unix epoch (see [`qfleet_net::clock::Timebase`]).
//!
//! The machine is its parts, each a module with its own tests, composed by [`Agent`]:
//! - `clock_sync`: the tick clock, and how heartbeats may move it;
//! - `coordinator_watch`: the coordinator followed, the trust, epoch and silence rules;
//! - `peers`: what is known of each peer, and where it may be at a tick;
//! - `plans`: the coordinator's window plans held, and the one the robot moves by;
//! - `local`: the robot on its own in fallback (its intent, priority, giving way, holding);
//! - `area`: which key each state goes on, the regions listened to, the relay read;
//! - `intake`: each message checked and taken into the parts it concerns;
//! - this module: the tick itself (when a step is due, the one-cell step, the state published).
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
//!   id, it is that one). A new epoch must be newer than the last, not below the floor an
//!   earlier run of the agent left ([`AgentSettings::epoch_floor`]), and not further than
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

mod area;
mod clock_sync;
mod coordinator_watch;
mod intake;
mod local;
mod peers;
mod plans;

use crate::stats::AgentStats;
pub use area::RELAY_FRESH_TICKS;
use clock_sync::ClockSync;
pub use clock_sync::{AHEAD_TO_RESYNC, MAX_CLOCK_STEP_TICKS};
use coordinator_watch::CoordinatorWatch;
pub use coordinator_watch::EPOCH_AHEAD;
use local::LocalIntent;
pub use local::{HELD_UP_TICKS, INTENT_REPEAT_TICKS, MAX_INTENT_DELAYS};
use peers::Peers;
use plans::{PendingOutcome, Plans};
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::protocol::{DropLog, Dropped, FleetTiming, TokenAsks, TokenOwner};
use qfleet_common::wire::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, to_wire_pos,
};
use qfleet_net::regions::{Region, RegionGrid};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

/// Ticks without a word from any peer or coordinator after which a robot counts itself cut off
/// and stops moving: its peers may by then take it for stopped where they saw it last.
pub const ISOLATION_TICKS: u64 = 2;

/// Errands done whose ids an agent keeps, so a late or repeated send of one is never taken
/// again: the coordinator resends an errand only until the robot's state names it, a few ticks.
pub const REMEMBERED_ERRANDS: usize = 64;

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
    /// No coordinator epoch below this one is taken: the newest an earlier run of this agent
    /// took ([`Output::EpochTaken`], kept on disk by the driver). `None`: a first start.
    pub epoch_floor: Option<u64>,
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
    /// Ask the network which liveliness tokens of `owner` are live, and answer with a
    /// [`Input::CoordinatorToken`] or [`Input::PeerToken`] for each: its messages name a
    /// session holding no token known here, and a token event may have been missed
    /// ([`TokenAsks`]).
    AskTokens(TokenOwner),
    /// A coordinator epoch was taken (newer than any before in this run, and not below the
    /// floor): keep it where a restart of this agent finds it ([`AgentSettings::epoch_floor`]).
    /// Output before anything the robot does by that epoch's word in the same step.
    EpochTaken(u64),
    Log {
        level: Level,
        message: String,
    },
}

pub struct Agent {
    settings: AgentSettings,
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
    /// In fallback: the intent followed and how it was made.
    local: LocalIntent,
    /// The last tick the robot stood on its goal (0 if it never did): it has been away since.
    last_at_goal: u64,
    /// A lifelong fleet: the errand the robot is on (its goal is the errand's cell).
    errand: Option<u64>,
    /// The ids of the last [`REMEMBERED_ERRANDS`] errands done, the latest last (its state's
    /// `errand_done`), never taken again: ids do not rise for a robot (an errand held back for
    /// a busy cell goes out after higher ones), so the last one done does not tell a done
    /// errand from a new one.
    errands_done: VecDeque<u64>,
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
    /// When the coordinators' and each peer's tokens were last asked for.
    token_asks: TokenAsks,
    out: Vec<Output>,
}

impl Agent {
    pub fn new(settings: AgentSettings, grid: Arc<Grid>, cfg: PlannerConfig) -> Self {
        let sync = ClockSync::new(settings.clock_origin_ms, settings.timing.tick);
        let token_asks = TokenAsks::new(settings.timing.token_ask_interval());
        let stats = AgentStats { robot: settings.id, ..AgentStats::default() };
        let peers = Peers::sighted(settings.fleet.iter().map(|s| (s.robot, s.cell, s.tick)), settings.id);
        let watch = CoordinatorWatch::with_floor(settings.epoch_floor);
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
            watch,
            local: LocalIntent::default(),
            plans: Plans::default(),
            last_at_goal: 0,
            errand: None,
            errands_done: VecDeque::new(),
            peers,
            last_relay: None,
            last_heard: None,
            isolated: false,
            news_wait: None,
            started: None,
            now: Duration::ZERO,
            last_idle_state: None,
            area: Vec::new(),
            stats,
            drops: DropLog::default(),
            token_asks,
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

    /// A message of `owner` named a session holding no token known here: ask the network for
    /// its tokens, if it is due ([`TokenAsks`]).
    fn ask_tokens(&mut self, owner: TokenOwner, now: Duration) {
        if self.token_asks.due(owner, now) {
            self.out.push(Output::AskTokens(owner));
        }
    }

    /// [`Self::ask_tokens`] for a peer this agent knows of (from a token or a sighting): the
    /// robot ids a stranger can name are unbounded, the peers are not.
    fn ask_peer_tokens(&mut self, robot: u32, now: Duration) {
        if self.peers.get(robot).is_some() {
            self.ask_tokens(TokenOwner::Robot(robot), now);
        }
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
        if self.local.local_plan_due {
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
            if self.local.local_plan_due {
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
        let intent_start = match (&self.local.intent, self.in_fallback) {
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
            errand_done: self.errands_done.back().copied(),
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
                if self.errands_done.len() == REMEMBERED_ERRANDS {
                    self.errands_done.pop_front();
                }
                self.errands_done.push_back(done);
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
            let yield_due = std::mem::take(&mut self.local.yield_due);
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
        if let Some((track, _)) = &self.local.intent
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
                self.local.intent = None;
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

    /// Heartbeats of the coordinator the robot trusts come again (fresh, its token up).
    fn coordinator_talking(&self) -> bool {
        self.watch.talking(&self.sync, self.last_tick, self.settings.timing.tick)
    }
}

/// A machine time (time since the unix epoch, see [`qfleet_net::clock`]) in whole ms.
fn unix_ms(t: Duration) -> u64 {
    u64::try_from(t.as_millis()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests;
