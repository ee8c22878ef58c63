//! The coordinator's decisions as a pure state machine: clock and heartbeat, readiness, the
//! window pipeline's timing, recovery. [`Coordinator::step`] takes the time and one [`Input`]
//! (a robot's message, a liveliness change, a wake-up, a planned window) and returns the
//! [`Output`]s (heartbeats and plans to publish, windows to plan, log lines). No Zenoh, no tokio
//! and no clock reads: the Zenoh driver ([`super::node`]) and the deterministic simulator feed it.
//! Times are [`Duration`]s since the unix epoch (see [`qfleet_net::clock::Timebase`]).
//!
//! Timeline of window `k` starting at tick `s`: it is planned once the states of tick
//! `s - 1 - lead_ticks` are in (or a quarter tick after that tick began), from each robot's
//! predicted cell at `s`, and must be published `lead` before tick `s` begins. Its first
//! `commit` steps are sent; window `k + 1` starts at `s + commit`.
//!
//! Every window is sent as the robots can carry it out ([`without_following`]): an agent never
//! enters a cell another robot stood on at the tick before, so a robot planned in right behind
//! another waits a tick. When the windows make no progress for [`STALL_WINDOWS`] (the window
//! planner sees a few ticks ahead and can lock robots in a corridor), the fleet follows a whole
//! LaCAM plan, window by window, while the robots keep to it. Stopped robots are kept free of
//! on every cell they may have reached by what they were sent.
//!
//! Recovery is stateless: a coordinator that starts while agents are running adopts their clock
//! from their states, and one that wakes up from a freeze starts a new epoch; either way it
//! beats at once, gathers states for a few ticks (until its robots in fallback hold where they
//! stand) and resumes at a window boundary just ahead. Heartbeats and
//! plans name this coordinator's session id, the one in its liveliness token.

use super::errands::Errands;
use super::fleet::{Rejected, Robot, RobotBook, SentPlan};
use super::pipeline::{Outcome, WindowJob};
use super::stats::CoordinatorStats;
use qfleet_common::checker::{check_feasibility, check_window_with_static};
use qfleet_common::classical::ordered::without_following;
use qfleet_common::classical::{LacamLimits, LacamResult, OrderedPlan, lacam};
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::WindowRobot;
use qfleet_common::protocol::{DropLog, Dropped, FleetTiming};
use qfleet_common::scenario::RobotSpec;
use qfleet_common::wire::{
    Encoding, ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION,
    to_wire_pos,
};
use qfleet_net::clock::Clock;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::Duration;

/// Fixed settings of a coordinator.
#[derive(Clone, Debug)]
pub struct CoordinatorSettings {
    /// The fleet's tick, lead and silence (the agents' hold-out decides when a stall of this
    /// coordinator's loop was a freeze).
    pub timing: FleetTiming,
    /// Robots that must be seen before tick 0.
    pub expect: usize,
    pub epoch: u64,
    /// Steps of each window sent to the robots.
    pub commit: usize,
    /// Steps planned per window.
    pub window: usize,
    /// The scenario's robots (to keep the start cells of late starters free).
    pub scenario_robots: Vec<RobotSpec>,
    /// This coordinator's Zenoh session id, named in heartbeats and plans.
    pub zid: String,
}

/// Something the coordinator learns.
#[derive(Clone, Debug)]
pub enum Input {
    Wake,
    /// A robot's state, in the encoding it came in; `source` is the sender's session id if known.
    State {
        msg: StateMsg,
        encoding: Encoding,
        source: Option<String>,
    },
    Intent {
        msg: IntentMsg,
        source: Option<String>,
    },
    /// A robot's liveliness token `alive/robot/{robot}/{zid}` appeared or vanished.
    Token {
        robot: u32,
        zid: String,
        alive: bool,
    },
    /// A payload that could not be taken (counted, and logged within [`DropLog`]'s bounds).
    Dropped(Dropped),
    /// A window asked for with [`Output::Plan`] has been planned.
    Planned(Box<Outcome>),
    /// The warm-up asked for with [`Output::WarmUp`] is done.
    WarmedUp,
}

/// Log levels of [`Output::Log`] (the fleet's, shared by both machines).
pub use qfleet_common::protocol::Level;

/// Something the coordinator does.
#[derive(Clone, Debug)]
pub enum Output {
    /// Publish a heartbeat in each of these encodings.
    Heartbeat {
        msg: HeartbeatMsg,
        encodings: Vec<Encoding>,
    },
    /// Relay every robot's latest state, in each of these encodings (once a tick).
    Relay {
        msg: FleetStatesMsg,
        encodings: Vec<Encoding>,
    },
    /// Publish a plan to its robot.
    Send {
        msg: PlanMsg,
        encoding: Encoding,
    },
    /// Publish an errand to its robot (a lifelong fleet).
    Errand {
        msg: ErrandMsg,
        encoding: Encoding,
    },
    /// Plan this window (off the loop) and answer with [`Input::Planned`].
    Plan(WindowJob),
    /// Forget the window being planned (a resync): its outcome is ignored.
    CancelPlanning,
    /// Plan these robots' first window once, within `budget` a pass, and answer with
    /// [`Input::WarmedUp`]: a fresh fleet's planner starts warm, with the backbone's plan from
    /// where its robots stand in hand for window 0.
    WarmUp {
        robots: Vec<WindowRobot>,
        budget: Duration,
    },
    Log {
        level: Level,
        message: String,
    },
}

#[derive(Debug, PartialEq, Eq)]
enum Phase {
    /// Waiting for the fleet (fresh start), or collecting states after a restart or freeze.
    Gathering {
        since: Duration,
        /// How long to gather at least once the clock runs: a tick, so the states queued during
        /// a freeze are replaced by fresh ones and the agents' intents are in.
        min_wait: Duration,
        /// When the first state came in since `since`: the waits run from there, not from the
        /// start of the process. On a loaded machine a restarted coordinator took 2.5 s to hear
        /// its first state and, counting from its start, began at once with the one robot it
        /// had heard.
        first_state: Option<Duration>,
    },
    Running,
}

/// The next window to plan.
#[derive(Copy, Clone, Debug)]
struct NextWindow {
    index: u64,
    start_tick: u64,
    /// Its inputs are in already: the first window after a restart's gathering, whose robots
    /// all hold where their states say. It is planned at once, not from its input tick's
    /// states on: waiting for those left a 100-robot window 0 on a loaded machine finishing
    /// after its start, and its robots a tick late onto it.
    inputs_in: bool,
}

pub struct Coordinator {
    grid: Arc<Grid>,
    distances: Arc<DistanceCache>,
    fleet: RobotBook,
    settings: CoordinatorSettings,
    stats: CoordinatorStats,
    epoch: u64,
    clock: Option<Clock>,
    /// Earliest clock origin implied by states carrying a tick (agents already running).
    adopted_origin: Option<Duration>,
    phase: Phase,
    next: Option<NextWindow>,
    /// The window being planned and when it was asked for.
    planning: Option<(u64, Duration)>,
    last_heartbeat: Option<u64>,
    /// The tick of the last state relay sent.
    last_relay: Option<u64>,
    /// Robots whose state of the last relay's tick was not in when it went out.
    relay_behind: Vec<u32>,
    warned_unknown: HashSet<u32>,
    /// The log lines of dropped messages, at most one per kind per interval.
    drops: DropLog,
    /// Progress of the windows: the robots planned, the least summed distance to their goals
    /// seen, and how many windows since it last fell.
    progress: Option<(Vec<u32>, u64, u32)>,
    /// A whole plan being carried out because the window planner stalled.
    route: Option<Route>,
    /// Where the fresh start's warm-up is ([`Output::WarmUp`]).
    warm_up: WarmUp,
    /// After a restart's gathering: windows starting before this tick commit one step each
    /// while robots are still missing ([`JOINING_TICKS`]).
    joining_until: Option<u64>,
    /// A lifelong fleet's errands, and the tick they were last sent at and the phase began.
    errands: Option<Errands>,
    errands_sent: Option<u64>,
    running_since: Option<u64>,
    out: Vec<Output>,
}

/// The planner's warm-up, which only a fresh fleet waits for: it runs once the whole fleet is
/// in, before tick 0 is set. A restarted coordinator's robots wait in fallback, so it starts
/// cold; warmed up before it opened its session, it came up a tick or two later for a plan
/// from the scenario's starts, which no robot of a running fleet stands on.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum WarmUp {
    Cold,
    Asked,
    Done,
}

/// Windows without progress (the summed distance to the goals not falling) after which the
/// windows come from a whole plan of a complete solver: the windowed planner sees only a few
/// ticks ahead and can lock robots that must pass each other in a corridor.
pub const STALL_WINDOWS: u32 = 4;

/// Ticks after a restarted coordinator's first window during which, while fewer robots are
/// active than it expects, each window commits a single step: a robot heard after the
/// gathering then gets its plan at the next tick's window, not two ticks on (its rejoin, at
/// 100 processes, took about 1.1 s for the robots that missed window 0, against 0.8 s).
pub const JOINING_TICKS: u64 = 10;

/// The most of a tick one window's planning may take (its deadline is the earlier of this and
/// the time it must be published by). The QUBO anneals until its deadline, so the window time
/// followed the publish deadline, up to most of a tick; a cap well under half a tick leaves
/// room for a planning thread that starts late on a loaded machine.
pub fn planning_budget(tick: Duration) -> Duration {
    tick * 3 / 10
}

/// Ticks of running after which a lifelong fleet's errands go out even though some robot
/// expected was not heard (its agent is gone, or starts late).
pub const ERRAND_LEARN_TICKS: u64 = 5;

/// The search budget of that whole plan (LaCAM nodes; a node budget, not a time limit, so the
/// same inputs give the same plan).
pub const ROUTE_NODES: usize = 50_000;

/// A whole plan (LaCAM, complete) carried out window by window while the robots keep to it.
#[derive(Clone, Debug)]
struct Route {
    ids: Vec<u32>,
    statics: Vec<Pos>,
    /// The plan, carried out in its order (rotation-free, so it never stops short).
    plan: OrderedPlan,
    /// How far along its path each robot is at `tick`.
    at: Vec<usize>,
    tick: u64,
}

impl Route {
    fn cells(&self) -> Vec<Pos> {
        self.at.iter().enumerate().map(|(r, &i)| self.plan.cell(r, i)).collect()
    }
}

impl Coordinator {
    pub fn new(
        now: Duration,
        grid: Arc<Grid>,
        distances: Arc<DistanceCache>,
        fleet: RobotBook,
        settings: CoordinatorSettings,
    ) -> Self {
        let epoch = settings.epoch;
        let min_wait = settings.timing.tick;
        Coordinator {
            grid,
            distances,
            fleet,
            settings,
            stats: CoordinatorStats { epochs: 1, ..CoordinatorStats::default() },
            epoch,
            clock: None,
            adopted_origin: None,
            phase: Phase::Gathering { since: now, min_wait, first_state: None },
            next: None,
            planning: None,
            last_heartbeat: None,
            last_relay: None,
            relay_behind: Vec::new(),
            warned_unknown: HashSet::new(),
            drops: DropLog::default(),
            progress: None,
            route: None,
            warm_up: WarmUp::Cold,
            joining_until: None,
            errands: None,
            errands_sent: None,
            running_since: None,
            out: Vec::new(),
        }
    }

    pub fn stats(&self) -> &CoordinatorStats {
        &self.stats
    }

    /// Make this a lifelong fleet's coordinator, handing out these errands.
    pub fn set_errands(&mut self, errands: Errands) {
        self.errands = Some(errands);
    }

    pub fn errands(&self) -> Option<&Errands> {
        self.errands.as_ref()
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn settings(&self) -> &CoordinatorSettings {
        &self.settings
    }

    fn log(&mut self, level: Level, message: String) {
        self.out.push(Output::Log { level, message });
    }

    /// A message of `kind` was dropped at `now` (and counted by the caller): its line goes out
    /// only if that kind's interval allows ([`DropLog`]), so a flood costs counters, not logs.
    fn log_drop(&mut self, now: Duration, level: Level, kind: &'static str, detail: impl FnOnce() -> String) {
        if let Some((level, message)) = self.drops.note(now, level, kind, detail) {
            self.log(level, message);
        }
    }

    fn lead_ticks(&self) -> u64 {
        self.settings.timing.lead_ticks()
    }

    /// When the machine wants to be woken next, at the latest.
    pub fn next_wake(&self, now: Duration) -> Duration {
        let housekeeping = now + self.settings.timing.tick / 4;
        match (&self.clock, self.last_heartbeat) {
            (Some(clock), Some(h)) => clock.start_of(h + 1).min(housekeeping),
            (Some(clock), None) => clock.start_of(0).max(now).min(housekeeping),
            _ => housekeeping,
        }
    }

    /// Take one input at `now`; return what to do.
    pub fn step(&mut self, now: Duration, input: Input) -> Vec<Output> {
        match input {
            Input::Planned(outcome) => self.on_planned(now, *outcome),
            other => self.on_input(now, other),
        }
        self.advance(now);
        for (level, message) in self.drops.flush(now) {
            self.log(level, message);
        }
        std::mem::take(&mut self.out)
    }

    fn on_input(&mut self, now: Duration, input: Input) {
        let rejected = match input {
            Input::Wake | Input::Planned(_) => None,
            Input::WarmedUp => {
                self.warm_up = WarmUp::Done;
                None
            }
            Input::State { msg, encoding, source } => {
                if source.is_some_and(|s| s != msg.agent) {
                    Some(Rejected::Untrusted(msg.robot))
                } else {
                    let seen = self.fleet.observe_state(&msg, encoding, now, &self.grid, &self.distances);
                    if let (Ok(_), Phase::Gathering { first_state, .. }) = (&seen, &mut self.phase) {
                        first_state.get_or_insert(now);
                    }
                    if msg.tick > 0 && self.clock.is_none() && seen.is_ok() {
                        let origin = Clock::origin_from(now, msg.tick, self.settings.timing.tick);
                        self.adopted_origin = Some(self.adopted_origin.map_or(origin, |o| o.min(origin)));
                    }
                    if seen.is_ok()
                        && let (Some(errands), Some(robot)) = (&mut self.errands, self.fleet.get(msg.robot))
                    {
                        errands.observe(&robot.last_state);
                    }
                    match seen {
                        Ok(true) => {
                            self.stats.robots_seen += 1;
                            self.log(
                                Level::Info,
                                format!(
                                    "robot {} joined the fleet at tick {} ({encoding})",
                                    msg.robot, msg.tick
                                ),
                            );
                            None
                        }
                        Ok(false) => None,
                        Err(r) => Some(r),
                    }
                }
            }
            Input::Intent { msg, source } => {
                if source.is_some_and(|s| s != msg.agent) {
                    Some(Rejected::Untrusted(msg.robot))
                } else {
                    self.fleet.observe_intent(&msg, &self.grid).err()
                }
            }
            Input::Token { robot, zid, alive } => {
                if !alive {
                    self.log(
                        Level::Warn,
                        format!("robot {robot}'s agent is gone: an obstacle at its last cell"),
                    );
                }
                let tick = self.clock.and_then(|c| c.tick_at(now));
                self.fleet.set_token(robot, &zid, alive, tick).err()
            }
            Input::Dropped(dropped) => {
                self.stats.malformed_dropped += 1;
                self.log_drop(now, Level::Warn, "malformed messages", || dropped.to_string());
                None
            }
        };
        match rejected {
            Some(Rejected::UnknownRobot(id)) => {
                self.stats.unknown_robot_ids += 1;
                if self.warned_unknown.insert(id) {
                    self.log(
                        Level::Warn,
                        format!("ignoring messages of robot {id}, which is not part of the fleet"),
                    );
                }
            }
            Some(Rejected::Inconsistent(why)) => {
                self.stats.malformed_dropped += 1;
                self.log_drop(now, Level::Warn, "inconsistent messages", || {
                    format!("dropped a message: {why}")
                });
            }
            Some(Rejected::Untrusted(id)) => {
                self.stats.untrusted_dropped += 1;
                self.log_drop(now, Level::Debug, "untrusted messages", || {
                    format!("robot {id}: a message naming no live token of it; dropped")
                });
            }
            None => {}
        }
    }

    /// Heartbeat, readiness and the planning trigger.
    fn advance(&mut self, now: Duration) {
        self.heartbeat(now);
        self.relay(now);
        if let Phase::Gathering { since, min_wait, first_state } = self.phase {
            let since = first_state.unwrap_or(since);
            self.check_ready(now, since, min_wait);
        }
        self.send_errands(now);
        if self.phase == Phase::Running
            && self.planning.is_none()
            && let Some(job) = self.due_window(now)
        {
            if let Some(paths) = self.route_window(&job) {
                self.publish(&job, paths);
            } else {
                self.planning = Some((job.window, now));
                self.out.push(Output::Plan(job));
            }
        }
    }

    /// Publish the heartbeat when a new tick has begun; notice a freeze (a jump of ticks).
    ///
    /// A restarted coordinator beats from its first state on, on the clock its robots' states
    /// imply, while it still gathers: its robots in fallback hold where they stand once they
    /// hear it, so its first window starts where they really are. (Silent until ready, it
    /// planned that window from their fallback intents, which their own checks make them leave
    /// or which cross: robots were left out, or not where their plans began, for seconds.)
    fn heartbeat(&mut self, now: Duration) {
        let Some(clock) = self.clock_or_adopted() else { return };
        if now < clock.start_of(0) {
            return;
        }
        let tick = clock.tick_at_or_zero(now);
        if self.last_heartbeat.is_some_and(|h| tick <= h) {
            return;
        }
        if let Some(h) = self.last_heartbeat
            && now.saturating_sub(clock.start_of(h + 1)) > self.settings.timing.hold_out()
        {
            self.resync(now, tick);
        }
        self.last_heartbeat = Some(tick);
        let robots = self.fleet.active(now).count() as u32;
        let msg = HeartbeatMsg {
            v: WIRE_VERSION,
            tick,
            epoch: self.epoch,
            robots,
            coordinator: self.settings.zid.clone(),
        };
        let encodings = self.broadcast_encodings(now);
        self.stats.messages_sent += encodings.len() as u64;
        self.out.push(Output::Heartbeat { msg, encodings });
    }

    /// While running, a lifelong fleet's errands: the next one to each robot that has none, as
    /// soon as its state shows it, and once a tick again each one its robot's state does not
    /// name yet. Nothing goes out until the errand book has heard every robot expected (or the
    /// fleet has run a few ticks without some), so a restarted coordinator goes on after the
    /// ids its robots hold.
    fn send_errands(&mut self, now: Duration) {
        let (Some(tick), true) = (self.last_heartbeat, self.phase == Phase::Running) else { return };
        if self.errands.is_none() {
            return;
        }
        let resend = self.errands_sent.is_none_or(|t| t < tick);
        self.errands_sent = Some(tick);
        let since = *self.running_since.get_or_insert(tick);
        let mut active: Vec<(u32, Encoding)> = self.fleet.active(now).map(|r| (r.id, r.encoding)).collect();
        active.sort_by_key(|a| a.0);
        let expected: Vec<u32> =
            self.settings.scenario_robots.iter().filter(|r| r.start_time <= tick).map(|r| r.id).collect();
        let Some(errands) = &mut self.errands else { return };
        if !errands.learn(&expected, tick >= since + ERRAND_LEARN_TICKS) {
            return;
        }
        let ids: Vec<u32> = active.iter().map(|a| a.0).collect();
        for (robot, sent) in errands.due(tick, &ids, resend) {
            let encoding = active.iter().find(|a| a.0 == robot).map_or(Encoding::Bincode, |a| a.1);
            let msg = ErrandMsg {
                v: WIRE_VERSION,
                robot,
                errand: sent.errand.id,
                cell: to_wire_pos(sent.errand.cell),
                tick: sent.tick,
                epoch: self.epoch,
                coordinator: self.settings.zid.clone(),
            };
            self.stats.messages_sent += 1;
            self.out.push(Output::Errand { msg, encoding });
        }
        self.stats.errands_handed = errands.handed;
        self.stats.errands_sent = errands.sends;
        self.stats.errands_returned = errands.returned_count;
        self.stats.errands_skipped_at_start = errands.skipped_at_start;
        self.stats.errands_resumed = errands.resumed;
        self.stats.errands_deferred = errands.deferred;
        self.stats.errands_held = errands.held();
    }

    /// The encodings of a message to the whole fleet: bincode, and JSON too while a robot
    /// speaks it.
    fn broadcast_encodings(&self, now: Duration) -> Vec<Encoding> {
        let mut encodings = vec![Encoding::Bincode];
        if self.fleet.active(now).any(|r| r.encoding == Encoding::Json) {
            encodings.push(Encoding::Json);
        }
        encodings
    }

    /// Relay every robot's latest state once a tick: as soon as the states of the current tick
    /// are all in, else a quarter tick after it began, so the agents hear where the fleet was
    /// at this tick before the next one begins.
    fn relay(&mut self, now: Duration) {
        let (Some(clock), Some(tick)) = (self.clock, self.last_heartbeat) else { return };
        if self.last_relay.is_some_and(|r| r >= tick) {
            self.relay_late_states(now, clock, tick);
            return;
        }
        let all_in = self.fleet.active(now).all(|r| r.tick >= tick);
        if !all_in && now < clock.start_of(tick) + self.settings.timing.tick / 4 {
            return;
        }
        self.last_relay = Some(tick);
        self.relay_behind = self.fleet.active(now).filter(|r| r.tick < tick).map(|r| r.id).collect();
        let states = self.fleet.relayed_states();
        self.send_relay(now, tick, states);
    }

    /// The states of the relay's tick that came in after it went out, relayed once more when
    /// they are all in, or half a tick in with those that are (only robots still holding the
    /// token their state names, as in every relay). A robot whose next cell is near
    /// a late one waits into the tick for its state rather than losing its step (see the
    /// agent's `waits_for_news`), and the relay is how it hears.
    fn relay_late_states(&mut self, now: Duration, clock: Clock, tick: u64) {
        if self.relay_behind.is_empty() || self.last_relay != Some(tick) {
            return;
        }
        let late: Vec<&Robot> = self
            .relay_behind
            .iter()
            .filter_map(|&id| self.fleet.get(id))
            .filter(|r| self.fleet.is_active(r, now) && self.fleet.holds_token(r.id, &r.last_state.agent))
            .collect();
        let arrived: Vec<StateMsg> =
            late.iter().filter(|r| r.tick >= tick).map(|r| r.last_state.clone()).collect();
        if arrived.len() < late.len() && now < clock.start_of(tick) + self.settings.timing.tick / 2 {
            return;
        }
        self.relay_behind.clear();
        if !arrived.is_empty() {
            self.send_relay(now, tick, arrived);
        }
    }

    fn send_relay(&mut self, now: Duration, tick: u64, states: Vec<StateMsg>) {
        let msg = FleetStatesMsg {
            v: WIRE_VERSION,
            tick,
            epoch: self.epoch,
            coordinator: self.settings.zid.clone(),
            states,
        };
        let encodings = self.broadcast_encodings(now);
        self.stats.messages_sent += encodings.len() as u64;
        self.stats.states_relayed += msg.states.len() as u64;
        self.out.push(Output::Relay { msg, encodings });
    }

    /// The loop stood still for several ticks (the process was frozen): start a new epoch and
    /// rebuild from fresh states, since the robots have moved on without us.
    fn resync(&mut self, now: Duration, tick: u64) {
        self.epoch = (self.epoch + 1).max(now.as_millis() as u64);
        self.stats.epochs += 1;
        self.log(
            Level::Warn,
            format!(
                "tick {tick}: clock jumped (the coordinator was stalled): new epoch {}, resynchronising",
                self.epoch
            ),
        );
        if self.planning.take().is_some() {
            self.out.push(Output::CancelPlanning);
        }
        self.fleet.forget_plans();
        self.progress = None;
        self.route = None;
        self.next = None;
        self.phase = Phase::Gathering { since: now, min_wait: self.settings.timing.tick, first_state: None };
    }

    /// The fleet's clock: the one fixed when the fleet became ready, else (a restarted
    /// coordinator still gathering) the one its robots' states imply. A running coordinator
    /// always has the first.
    fn clock_or_adopted(&self) -> Option<Clock> {
        self.clock.or_else(|| self.adopted_origin.map(|o| Clock::new(o, self.settings.timing.tick)))
    }

    /// Decide whether the fleet is ready; fix the clock and the first window when it is.
    fn check_ready(&mut self, now: Duration, since: Duration, min_wait: Duration) {
        let active = self.fleet.active(now).count();
        let tick = self.settings.timing.tick;
        if let Some(clock) = self.clock_or_adopted() {
            // Restart or resync: the clock runs already.
            let waited = now.saturating_sub(since);
            // Robots in fallback hold where they stand once they hear our heartbeats, and say so
            // by an intent: wait for those, so the first windows start where they are.
            let movers: Vec<u32> = self
                .fleet
                .active(now)
                .filter(|r| r.mode == Mode::Fallback && r.pos != r.goal && !r.holds())
                .map(|r| r.id)
                .collect();
            let moving = movers.len();
            let enough = active >= self.settings.expect.max(1)
                && waited >= min_wait
                && (moving == 0 || waited >= tick * 3);
            if !(enough || (active > 0 && waited >= tick * 4)) {
                return;
            }
            self.log(
                Level::Debug,
                format!(
                    "gathered in {} ms: {active} of {} robots active, {moving} in fallback not yet holding {:?}",
                    waited.as_millis(),
                    self.settings.expect,
                    &movers[..moving.min(10)]
                ),
            );
            if self.clock.is_none() {
                self.log(
                    Level::Info,
                    format!("adopting the running fleet's clock at tick {}", clock.tick_at_or_zero(now)),
                );
                self.clock = Some(clock);
            }
            let start = clock.tick_at_or_zero(now) + 2 + self.lead_ticks();
            self.joining_until = Some(start + JOINING_TICKS);
            // Every robot holds or is home: where it stands now is where the window starts.
            let settled =
                self.fleet.active(now).all(|r| r.pos == r.goal || (r.mode == Mode::Fallback && r.holds()));
            self.start_running(start, active, settled);
        } else if active >= self.settings.expect.max(1) {
            match self.warm_up {
                WarmUp::Cold => {
                    let mut robots: Vec<WindowRobot> = self
                        .fleet
                        .active(now)
                        .map(|r| WindowRobot { id: r.id, pos: r.pos, goal: r.goal })
                        .collect();
                    robots.sort_by_key(|r| r.id);
                    self.out.push(Output::WarmUp { robots, budget: tick });
                    self.warm_up = WarmUp::Asked;
                    return;
                }
                WarmUp::Asked => return,
                WarmUp::Done => {}
            }
            // Fresh start: tick 0 begins once the first window has had time to be planned.
            let startup = (tick * 3).max(Duration::from_millis(300)) + self.settings.timing.lead;
            self.clock = Some(Clock::new(now + startup, tick));
            self.start_running(0, active, false);
        }
    }

    fn start_running(&mut self, start_tick: u64, robots: usize, inputs_in: bool) {
        self.log(
            Level::Info,
            format!("fleet ready ({robots} robots, epoch {}): planning from tick {start_tick}", self.epoch),
        );
        self.phase = Phase::Running;
        let index = self.next.map_or(0, |n| n.index);
        self.next = Some(NextWindow { index, start_tick, inputs_in });
    }

    /// The next window's job, when its inputs are in and it is due.
    fn due_window(&mut self, now: Duration) -> Option<WindowJob> {
        let clock = self.clock?;
        let next = self.next?;
        let deadline = clock.start_of(next.start_tick).checked_sub(self.settings.timing.lead)?;
        if now >= deadline {
            // Too late for this start: move to a boundary just ahead.
            let start_tick = clock.tick_at_or_zero(now) + 2 + self.lead_ticks();
            self.log(
                Level::Warn,
                format!("window {}: start passed before planning; moved to {start_tick}", next.index),
            );
            self.next = Some(NextWindow { start_tick, inputs_in: false, ..next });
            return None;
        }
        if next.start_tick > 0 && !next.inputs_in {
            let input_tick = next.start_tick.saturating_sub(1 + self.lead_ticks());
            let input_begins = clock.start_of(input_tick);
            if now < input_begins {
                return None;
            }
            let all_in = self.fleet.active(now).all(|r| r.tick >= input_tick);
            if !all_in && now < input_begins + self.settings.timing.tick / 4 {
                return None;
            }
        }
        let job = self.build_job(now, next, deadline.min(now + planning_budget(self.settings.timing.tick)));
        if job.robots.iter().all(|r| r.pos == r.goal) {
            // Nobody needs to move: look again next tick.
            self.next = Some(NextWindow { start_tick: next.start_tick + 1, inputs_in: false, ..next });
            return None;
        }
        Some(job)
    }

    fn build_job(&mut self, now: Duration, next: NextWindow, deadline: Duration) -> WindowJob {
        let s = next.start_tick;
        let mut taken = HashMap::new();
        let mut robots = Vec::new();
        let mut left_out = Vec::new();
        // Cells a robot left out of this window may be on: it gets no plan and waits wherever it
        // really is (a prediction can be wrong: a robot refuses to enter a cell a peer may still
        // hold), so the others are planned around all of them.
        let mut held: Vec<Pos> = Vec::new();
        let predicted = self.fleet.predicted_at(s, now);
        for r in self.fleet.active(now) {
            if r.may_be_rejoining(s) {
                // On the plan sent to it or holding: it gets no plan this window, and every
                // cell it may be on is kept free of the others.
                held.extend(self.fleet.possible_cells(r));
                continue;
            }
            let pos = predicted.get(&r.id).copied().unwrap_or(r.pos);
            if let Some(&first) = taken.get(&pos) {
                left_out.push((r.id, pos, first));
                held.extend(self.fleet.possible_cells(r));
            } else {
                taken.insert(pos, r.id);
                robots.push(WindowRobot { id: r.id, pos, goal: r.goal });
            }
        }
        self.stats.robots_left_out += left_out.len() as u64;
        for (id, pos, first) in left_out {
            let seen =
                |id| self.fleet.get(id).map_or(String::new(), |r| format!("{} at tick {}", r.pos, r.tick));
            self.log(
                Level::Warn,
                format!(
                    "robot {id}: predicted on {pos} with robot {first} (last seen {} and {}); left out of this window",
                    seen(id),
                    seen(first)
                ),
            );
        }
        // A stopped robot may have moved on after its last state (which was lost, or it was cut
        // off): every cell it may be on is kept free of the others; so is every cell a robot
        // left out of the window may be on.
        let mut statics: Vec<Pos> = self
            .fleet
            .stopped(now)
            .flat_map(|r| self.fleet.possible_cells(r))
            .chain(held)
            .filter(|p| !taken.contains_key(p))
            .collect();
        let horizon = s + self.settings.window as u64;
        for spec in &self.settings.scenario_robots {
            if spec.start_time > 0
                && spec.start_time <= horizon
                && self.fleet.get(spec.id).is_none()
                && !taken.contains_key(&spec.start)
            {
                statics.push(spec.start);
            }
        }
        statics.sort();
        statics.dedup();
        WindowJob { window: next.index, start_tick: s, robots, statics, deadline }
    }

    fn on_planned(&mut self, now: Duration, outcome: Outcome) {
        let job = &outcome.job;
        if self.planning.is_none_or(|(w, _)| w != job.window) {
            return; // cancelled by a resync
        }
        let since = self.planning.take().map(|(_, at)| at);
        if let Some(clock) = self.clock
            && now > clock.start_of(job.start_tick).saturating_sub(self.settings.timing.lead)
        {
            self.stats.windows_late += 1;
        }
        self.stats.missed_deadlines += u64::from(outcome.missed_deadline);
        self.stats.classical_windows += u64::from(outcome.classical && outcome.paths.is_some());
        self.stats.repairs += outcome.repairs;
        self.stats.lacam_searches += u64::from(outcome.lacam_run);
        self.stats.qubo_won += u64::from(outcome.qubo_won && outcome.paths.is_some());
        self.stats.invalid_rejected += u64::from(outcome.invalid_rejected);
        if let Some(e) = &outcome.error {
            self.log(Level::Warn, e.clone());
        }
        let (Some(clock), Some(paths)) = (self.clock, outcome.paths.as_ref()) else {
            self.stats.failed_windows += 1;
            let start_tick = job.start_tick + 1;
            self.next = Some(NextWindow { index: job.window, start_tick, inputs_in: false });
            return;
        };
        // Usable while the first move (start -> start + 1) has not begun.
        if now >= clock.start_of(job.start_tick + 1) {
            self.log(Level::Warn, format!("window {} planned too late; dropped", job.window));
            self.stats.failed_windows += 1;
            self.next = Some(NextWindow {
                index: job.window,
                start_tick: clock.tick_at_or_zero(now) + 2 + self.lead_ticks(),
                inputs_in: false,
            });
            return;
        }
        let joining = self.joining_until.is_some_and(|until| job.start_tick < until)
            && self.fleet.active(now).count() < self.settings.expect;
        let commit = if joining { 1 } else { self.settings.commit.max(1) };
        let steps = paths.iter().map(|p| p.len().saturating_sub(1)).min().unwrap_or(commit).clamp(1, commit);
        if let Some(since) = since {
            let ms = now.saturating_sub(since).as_secs_f64() * 1000.0;
            self.stats.plan_ms.push(ms);
            self.log(
                Level::Debug,
                format!(
                    "window {}: {ms:.1} ms, {} robots, QUBO {}, LaCAM searched {}",
                    job.window,
                    job.robots.len(),
                    if outcome.qubo_won {
                        "won"
                    } else if outcome.missed_deadline {
                        "missed its deadline"
                    } else {
                        "lost"
                    },
                    outcome.lacam_run
                ),
            );
        }
        let job = outcome.job.clone();
        let executable =
            if self.stalled(&job) && self.start_route(&job) { self.route_window(&job) } else { None };
        let executable = executable.unwrap_or_else(|| without_following(paths, steps));
        self.publish(&job, executable);
    }

    /// Count a window's progress; true when the windows have stalled (see [`STALL_WINDOWS`]).
    fn stalled(&mut self, job: &WindowJob) -> bool {
        let ids: Vec<u32> = job.robots.iter().map(|r| r.id).collect();
        let total: u64 = job
            .robots
            .iter()
            .map(|r| {
                let d = self.distances.to_goal(&self.grid, r.goal).distance(self.grid.index(r.pos));
                u64::from(d.unwrap_or(0))
            })
            .sum();
        let stale = match &mut self.progress {
            Some((known, best, stale)) if *known == ids => {
                if total < *best {
                    *best = total;
                    *stale = 0;
                } else {
                    *stale += 1;
                }
                *stale
            }
            _ => {
                self.progress = Some((ids, total, 0));
                0
            }
        };
        stale >= STALL_WINDOWS && self.route.is_none()
    }

    /// Plan the whole way home from the window's start with LaCAM (stopped robots as walls).
    fn start_route(&mut self, job: &WindowJob) -> bool {
        let mut grid = (*self.grid).clone();
        for &p in &job.statics {
            if grid.in_bounds(p) {
                grid.set_free(p, false);
            }
        }
        let starts: Vec<Pos> = job.robots.iter().map(|r| r.pos).collect();
        let goals: Vec<Pos> = job.robots.iter().map(|r| r.goal).collect();
        let limits = LacamLimits {
            time_limit: None,
            max_nodes: Some(ROUTE_NODES),
            seed: 0,
            swap: true,
            rotations: false,
        };
        let solved = match lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits) {
            LacamResult::Solved(s) if check_feasibility(&grid, &starts, &goals, &s.paths).feasible => s,
            other => {
                let why = match other {
                    LacamResult::Solved(_) => "its plan failed the checker".to_string(),
                    LacamResult::Unsolvable { reason, .. } => reason,
                    LacamResult::GaveUp { nodes } => format!("no plan within {nodes} nodes"),
                };
                self.log(
                    Level::Warn,
                    format!("window {}: windows stalled, no whole plan: {why}", job.window),
                );
                if let Some((_, _, stale)) = &mut self.progress {
                    *stale = 0;
                }
                return false;
            }
        };
        self.log(
            Level::Info,
            format!(
                "window {}: windows stalled for {STALL_WINDOWS}: following a whole plan (makespan {})",
                job.window, solved.makespan
            ),
        );
        self.route = Some(Route {
            ids: job.robots.iter().map(|r| r.id).collect(),
            statics: job.statics.clone(),
            at: vec![0; solved.paths.len()],
            plan: OrderedPlan::new(solved.paths),
            tick: job.start_tick,
        });
        true
    }

    /// The next window from the whole plan, while the robots keep to it: the same robots, on
    /// the plan's cells at the window's start, the same stopped robots. Else it is dropped.
    fn route_window(&mut self, job: &WindowJob) -> Option<Vec<Vec<Pos>>> {
        let route = self.route.as_mut()?;
        let cells: Vec<Pos> = job.robots.iter().map(|r| r.pos).collect();
        let ids: Vec<u32> = job.robots.iter().map(|r| r.id).collect();
        if route.tick != job.start_tick
            || route.ids != ids
            || route.cells() != cells
            || route.statics != job.statics
        {
            self.route = None;
            self.log(
                Level::Info,
                format!("window {}: the robots left the whole plan; windows again", job.window),
            );
            if let Some((_, _, stale)) = &mut self.progress {
                *stale = 0;
            }
            return None;
        }
        let steps = self.settings.commit.max(1);
        let before = route.at.clone();
        let paths = route.plan.steps(&mut route.at, steps);
        route.tick += steps as u64;
        if route.at == before || route.plan.done(&route.at) {
            // Done (or, which a rotation-free plan rules out, stuck): back to windows afterwards.
            self.route = None;
        }
        Some(paths)
    }

    /// Check the window's executable paths and send them.
    fn publish(&mut self, job: &WindowJob, executable: Vec<Vec<Pos>>) {
        let report = check_window_with_static(&self.grid, &executable, &job.statics);
        if !report.feasible || executable.len() != job.robots.len() {
            // Cannot happen (see `without_following`); never publish what was not checked.
            self.log(Level::Warn, format!("window {} unexecutable: {}", job.window, report.summary(3)));
            self.stats.failed_windows += 1;
            self.next =
                Some(NextWindow { index: job.window, start_tick: job.start_tick + 1, inputs_in: false });
            return;
        }
        let steps = executable.iter().map(|p| p.len().saturating_sub(1)).min().unwrap_or(1).max(1);
        for (robot, sent) in job.robots.iter().zip(executable) {
            let encoding = self.fleet.get(robot.id).map_or(Encoding::Bincode, |r| r.encoding);
            let msg = PlanMsg {
                v: WIRE_VERSION,
                robot: robot.id,
                window: job.window,
                epoch: self.epoch,
                coordinator: self.settings.zid.clone(),
                start_tick: job.start_tick,
                path: sent.iter().copied().map(to_wire_pos).collect(),
            };
            self.stats.messages_sent += 1;
            self.out.push(Output::Send { msg, encoding });
            self.fleet.record_plan(robot.id, SentPlan::new(job.start_tick, sent));
        }
        self.stats.windows_planned += 1;
        self.log(
            Level::Debug,
            format!(
                "window {} published: start tick {}, {} robots",
                job.window,
                job.start_tick,
                job.robots.len()
            ),
        );
        self.next = Some(NextWindow {
            index: job.window + 1,
            start_tick: job.start_tick + steps as u64,
            inputs_in: false,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_sent_in_behind_another_waits_a_tick() {
        let p = |x, y| Pos::new(x, y);
        // A train: robot 1 follows robot 0 along a row, robot 2 crosses into a free cell.
        let paths = vec![
            vec![p(2, 0), p(3, 0), p(4, 0)],
            vec![p(1, 0), p(2, 0), p(3, 0)],
            vec![p(0, 2), p(1, 2), p(2, 2)],
        ];
        let done = without_following(&paths, 2);
        assert_eq!(done[0], paths[0]);
        assert_eq!(done[1], [p(1, 0), p(1, 0), p(2, 0)], "waits, then enters the cell left a tick ago");
        assert_eq!(done[2], paths[2]);
        let grid = Grid::open(5, 3);
        assert!(qfleet_common::checker::check_window(&grid, &done).feasible);
        // A rotation of four cannot start: nobody may enter an occupied cell.
        let cycle = vec![
            vec![p(0, 0), p(1, 0)],
            vec![p(1, 0), p(1, 1)],
            vec![p(1, 1), p(0, 1)],
            vec![p(0, 1), p(0, 0)],
        ];
        let still = without_following(&cycle, 1);
        assert!(still.iter().zip(&cycle).all(|(d, c)| d == &[c[0], c[0]]));
        // Two robots sent into one free cell at once: the first in the list enters it.
        let clash = vec![vec![p(0, 0), p(1, 0)], vec![p(2, 0), p(1, 0)]];
        let one = without_following(&clash, 1);
        assert_eq!(one, [vec![p(0, 0), p(1, 0)], vec![p(2, 0), p(2, 0)]]);
    }

    fn state(robot: u32, tick: u64, pos: [u32; 2], agent: &str) -> Input {
        let msg = StateMsg {
            v: WIRE_VERSION,
            robot,
            tick,
            pos,
            goal: [9, robot],
            mode: Mode::Centralized,
            plan_window: None,
            agent: agent.into(),
            intent_start: None,
            errand: None,
            errand_done: None,
        };
        Input::State { msg, encoding: Encoding::Bincode, source: None }
    }

    const TICK: Duration = Duration::from_millis(100);
    const T0: Duration = Duration::from_millis(1_700_000_000_000);

    /// A coordinator of `n` robots (robot `id` from `(0, id)` to `(9, id)` on a 10 x n grid),
    /// started at [`T0`], that expects all of them.
    fn coordinator(n: u32) -> Coordinator {
        coordinator_with(n, FleetTiming::with_tick(TICK))
    }

    /// The same on the given timing.
    fn coordinator_with(n: u32, timing: FleetTiming) -> Coordinator {
        let robots: Vec<RobotSpec> = (0..n)
            .map(|id| RobotSpec { id, start: Pos::new(0, id), goal: Pos::new(9, id), start_time: 0 })
            .collect();
        let settings = CoordinatorSettings {
            timing,
            expect: n as usize,
            epoch: 1,
            commit: 2,
            window: 4,
            scenario_robots: robots,
            zid: "c".into(),
        };
        let grid = Arc::new(Grid::open(10, n));
        let fleet = RobotBook::new(0..n, timing.staleness());
        let mut c = Coordinator::new(T0, grid, Arc::new(DistanceCache::new()), fleet, settings);
        // As after the fresh start's warm-up (tested on its own below).
        c.warm_up = WarmUp::Done;
        c
    }

    /// A fresh fleet's coordinator asks for the planner's warm-up once every robot is in, from
    /// where they stand, and sets tick 0 only once it is done; a restarted one, adopting a
    /// running fleet's clock, never asks (its robots wait in fallback).
    #[test]
    fn only_a_fresh_fleet_waits_for_the_planners_warm_up() {
        let mut c = coordinator(2);
        c.warm_up = WarmUp::Cold;
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let mut out = c.step(T0, state(0, 0, [0, 0], "a0"));
        out.extend(c.step(T0, state(1, 0, [3, 1], "a1")));
        let asked: Vec<&Vec<WindowRobot>> = out
            .iter()
            .filter_map(|o| match o {
                Output::WarmUp { robots, budget } if *budget == TICK => Some(robots),
                _ => None,
            })
            .collect();
        assert_eq!(asked.len(), 1, "one warm-up, a tick a pass");
        assert_eq!(
            asked[0].iter().map(|r| (r.id, r.pos)).collect::<Vec<_>>(),
            [(0, Pos::new(0, 0)), (1, Pos::new(3, 1))]
        );
        let out = c.step(T0 + TICK, Input::Wake);
        assert!(
            c.clock.is_none() && !out.iter().any(|o| matches!(o, Output::WarmUp { .. })),
            "waiting for it"
        );
        let done = T0 + TICK * 2;
        c.step(done, Input::WarmedUp);
        let clock = c.clock.expect("warm: the clock is set");
        assert!(
            clock.start_of(0) >= done + TICK * 3,
            "tick 0 leaves the first window its time after the warm-up"
        );

        let mut restarted = coordinator(2);
        restarted.warm_up = WarmUp::Cold;
        let mut out = Vec::new();
        for id in 0..2 {
            out.extend(restarted.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true }));
            out.extend(restarted.step(T0, state(id, 40, [0, id], &format!("a{id}"))));
        }
        out.extend(restarted.step(T0 + TICK * 2, Input::Wake));
        assert!(restarted.next.is_some(), "the running fleet is gathered");
        assert!(!out.iter().any(|o| matches!(o, Output::WarmUp { .. })), "no warm-up after a restart");
    }

    fn errand_state(robot: u32, tick: u64, on: Option<u64>, done: Option<u64>) -> Input {
        let Input::State { mut msg, encoding, source } = state(robot, tick, [0, robot], &format!("a{robot}"))
        else {
            unreachable!("state() makes a state")
        };
        (msg.errand, msg.errand_done) = (on, done);
        Input::State { msg, encoding, source }
    }

    fn errands_sent(out: &[Output]) -> Vec<(u32, u64, u64, String)> {
        out.iter()
            .filter_map(|o| match o {
                Output::Errand { msg, .. } => {
                    Some((msg.robot, msg.errand, msg.epoch, msg.coordinator.clone()))
                }
                _ => None,
            })
            .collect()
    }

    /// A restarted lifelong coordinator hands out nothing while it gathers, then goes on after
    /// the highest errand id its robots' states name, to the robot that has none, naming its
    /// epoch and session; a robot that finishes its errand gets the next one at once.
    #[test]
    fn a_restarted_coordinator_hands_out_errands_after_the_ids_its_robots_hold() {
        let mut c = coordinator(2);
        let cells = (0..20).map(|i| Pos::new(i % 10, i / 10)).collect();
        c.set_errands(Errands::new(qfleet_common::lifelong::tasks::TaskStream::from_cells(cells, "list")));
        let mut out = Vec::new();
        for id in 0..2 {
            out.extend(c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true }));
        }
        out.extend(c.step(T0, errand_state(0, 40, Some(5), Some(4))));
        out.extend(c.step(T0, errand_state(1, 40, None, Some(7))));
        assert!(errands_sent(&out).is_empty(), "nothing while gathering");
        let mut out = c.step(T0 + TICK * 2, Input::Wake);
        out.extend(c.step(T0 + TICK * 3, Input::Wake));
        let epoch = c.epoch();
        let mut sent = errands_sent(&out);
        assert!(!sent.is_empty(), "errands go out once the fleet runs");
        sent.dedup();
        assert_eq!(
            sent,
            [(1, 8, epoch, "c".to_string())],
            "the same errand, sent again each tick until taken"
        );
        c.step(T0 + TICK * 3 + TICK / 20, errand_state(1, 43, Some(8), Some(7)));
        let out = c.step(T0 + TICK * 3 + TICK / 10, errand_state(0, 43, None, Some(5)));
        assert_eq!(errands_sent(&out), [(0, 9, epoch, "c".to_string())], "at once, not a tick later");
        assert_eq!(c.errands().map(|e| e.skipped_at_start), Some(8));
    }

    /// The window job among `out`, if the machine asked for one.
    fn planned_job(out: Vec<Output>) -> Option<WindowJob> {
        out.into_iter().find_map(|o| if let Output::Plan(job) = o { Some(job) } else { None })
    }

    fn relays(out: &[Output]) -> Vec<&FleetStatesMsg> {
        out.iter()
            .filter_map(|o| match o {
                Output::Relay { msg, .. } => Some(msg),
                _ => None,
            })
            .collect()
    }

    /// Once a tick the coordinator relays every robot's latest state: as soon as the states of
    /// the tick are all in, else a quarter tick after it began; a robot whose token is gone is
    /// left out, so the relay never vouches for where a lost robot stopped.
    #[test]
    fn the_state_relay_goes_out_once_a_tick_when_the_states_are_in() {
        let (tick, t0) = (TICK, T0);
        let mut c = coordinator(2);
        for (id, zid) in [(0, "a0"), (1, "a1")] {
            c.step(t0, Input::Token { robot: id, zid: zid.into(), alive: true });
            c.step(t0, state(id, 0, [0, id], zid));
        }
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let begin = |k: u64| clock.start_of(k);
        // Tick 1 begins: a heartbeat, but the states of tick 1 are not in yet.
        let out = c.step(begin(1) + Duration::from_millis(1), Input::Wake);
        assert!(relays(&out).is_empty(), "{out:?}");
        c.step(begin(1) + Duration::from_millis(2), state(0, 1, [0, 0], "a0"));
        let out = c.step(begin(1) + Duration::from_millis(3), state(1, 1, [0, 1], "a1"));
        let sent = relays(&out);
        assert_eq!(sent.len(), 1, "both states of tick 1 are in");
        assert_eq!((sent[0].tick, sent[0].states.len()), (1, 2));
        assert!(sent[0].states.iter().all(|s| s.tick == 1));
        // Once a tick only.
        let out = c.step(begin(1) + Duration::from_millis(50), Input::Wake);
        assert!(relays(&out).is_empty());
        // Tick 2: robot 1's agent is gone and robot 0's state is late; a quarter tick in, the
        // relay goes with what there is, without robot 1.
        c.step(
            begin(2) + Duration::from_millis(1),
            Input::Token { robot: 1, zid: "a1".into(), alive: false },
        );
        let out = c.step(begin(2) + Duration::from_millis(10), Input::Wake);
        assert!(relays(&out).is_empty());
        let out = c.step(begin(2) + tick / 4, Input::Wake);
        let sent = relays(&out);
        assert_eq!(sent.len(), 1);
        let ids: Vec<(u32, u64)> = sent[0].states.iter().map(|s| (s.robot, s.tick)).collect();
        assert_eq!(ids, vec![(0, 1)]);
        assert_eq!(c.stats().states_relayed, 3);
        // Robot 0's state of tick 2 comes in late: it is relayed once more, alone, at once.
        let out = c.step(begin(2) + tick * 3 / 10, state(0, 2, [1, 0], "a0"));
        let sent = relays(&out);
        assert_eq!(sent.len(), 1, "{out:?}");
        let ids: Vec<(u32, u64)> = sent[0].states.iter().map(|s| (s.robot, s.tick)).collect();
        assert_eq!((sent[0].tick, ids), (2, vec![(0, 2)]));
        let out = c.step(begin(2) + tick * 6 / 10, Input::Wake);
        assert!(relays(&out).is_empty(), "once only");
    }

    /// A state still missing half a tick in is not waited for: the late states there are go.
    #[test]
    fn late_states_are_relayed_once_more_by_half_a_tick() {
        let mut c = coordinator(3);
        for id in 0..3 {
            let zid = format!("a{id}");
            c.step(T0, Input::Token { robot: id, zid: zid.clone(), alive: true });
            c.step(T0, state(id, 0, [0, id], &zid));
        }
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let begin = clock.start_of(1);
        c.step(begin + Duration::from_millis(1), state(0, 1, [0, 0], "a0"));
        let out = c.step(begin + TICK / 4, Input::Wake);
        assert_eq!(relays(&out).len(), 1, "a quarter tick in, without robots 1 and 2");
        let out = c.step(begin + TICK * 3 / 10, state(1, 1, [0, 1], "a1"));
        assert!(relays(&out).is_empty(), "robot 2 may still come");
        let out = c.step(begin + TICK / 2, Input::Wake);
        let sent = relays(&out);
        assert_eq!(sent.len(), 1);
        let ids: Vec<u32> = sent[0].states.iter().map(|s| s.robot).collect();
        assert_eq!(ids, vec![1]);
    }

    /// 20 000 garbage payloads and states naming no live token over 30 s: every one is
    /// counted, and a handful of log lines say so.
    #[test]
    fn a_flood_of_garbage_costs_counters_not_log_lines() {
        let mut c = coordinator(1);
        c.step(T0, Input::Token { robot: 0, zid: "a0".into(), alive: true });
        let n = 20_000u64;
        let mut lines = 0;
        for i in 0..n {
            let now = T0 + Duration::from_millis(i * 30_000 / n);
            let input = if i % 2 == 0 {
                Input::Dropped(Dropped {
                    key: "qfleet/f/robot/0/state".into(),
                    reason: format!("garbage {i}"),
                })
            } else {
                state(0, 0, [0, 0], "forger")
            };
            lines += c.step(now, input).iter().filter(|o| matches!(o, Output::Log { .. })).count();
        }
        lines += c
            .step(T0 + Duration::from_secs(45), Input::Wake)
            .iter()
            .filter(|o| matches!(o, Output::Log { .. }))
            .count();
        assert_eq!(c.stats.malformed_dropped, n / 2);
        assert_eq!(c.stats.untrusted_dropped, n / 2);
        // Besides the drops' lines (2 kinds, one at once and one per 10 s), the fleet's own.
        assert!(lines <= 2 * 5 + 10, "{lines} log lines");
    }

    /// For each stall in turn (ticks without a wake-up), whether the coordinator of one robot
    /// on `timing` started a new epoch after it.
    fn new_epoch_after_stalls(timing: FleetTiming, stalls: &[u64]) -> Vec<bool> {
        let mut c = coordinator_with(1, timing);
        c.step(T0, Input::Token { robot: 0, zid: "a0".into(), alive: true });
        c.step(T0, state(0, 0, [0, 0], "a0"));
        let clock = c.clock.expect("the fleet is in: the clock runs");
        let mut tick = 1;
        c.step(clock.start_of(tick), Input::Wake);
        let mut started = Vec::new();
        for stall in stalls {
            let (epoch, epochs) = (c.epoch, c.stats.epochs);
            tick += stall + 1;
            c.step(clock.start_of(tick), Input::Wake);
            started.push(c.epoch > epoch);
            assert_eq!(c.stats.epochs, epochs + u64::from(c.epoch > epoch));
        }
        started
    }

    /// A loop that stood still for less than the agents hold out (a starved process) keeps its
    /// epoch and plans; one that stood still for longer (a frozen process) starts a new epoch.
    #[test]
    fn only_a_stall_longer_than_the_agents_hold_out_starts_a_new_epoch() {
        let timing = FleetTiming::with_tick(TICK);
        assert_eq!(timing.hold_out(), TICK * 12);
        // Starved: the loop wakes 8 ticks late; then frozen: 20 ticks without a wake-up.
        assert_eq!(new_epoch_after_stalls(timing, &[8, 20]), [false, true]);
    }

    /// The hold-out is the agents' own, of the fleet's silence: with a silence of 150 ms the
    /// agents give up after 600 ms, so a loop that stood still for 8 ticks was frozen for them
    /// and starts a new epoch (with the default silence it keeps its epoch, above).
    #[test]
    fn the_hold_out_follows_the_fleet_s_silence() {
        let timing = FleetTiming { silence: TICK * 3 / 2, ..FleetTiming::with_tick(TICK) };
        assert_eq!(timing.hold_out(), TICK * 6);
        assert_eq!(new_epoch_after_stalls(timing, &[3, 8]), [false, true]);
    }

    /// A coordinator started while the fleet runs waits for the fleet from its first state on,
    /// not from its own start: on a loaded machine the first state may come seconds after the
    /// process began, and the others soon after it.
    #[test]
    fn a_restarted_coordinator_gathers_from_its_first_state_not_from_its_start() {
        let t0 = T0;
        let mut c = coordinator(3);
        let ms = Duration::from_millis;
        for id in 0..3 {
            c.step(t0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        // The first state comes 2.5 s after the start (the running fleet is at tick 50).
        let first = t0 + ms(2_500);
        c.step(first, state(0, 50, [0, 0], "a0"));
        c.step(first + ms(150), Input::Wake);
        assert!(c.next.is_none(), "a tick and a half after the first state: still gathering");
        c.step(first + ms(200), state(1, 52, [0, 1], "a1"));
        c.step(first + ms(250), state(2, 52, [0, 2], "a2"));
        c.step(first + ms(260), Input::Wake);
        assert!(c.next.is_some(), "the whole fleet is in: planning");
        assert_eq!(c.fleet.active(first + ms(260)).count(), 3);
    }

    fn fallback_state(robot: u32, tick: u64, pos: [u32; 2], intent_start: u64) -> Input {
        let Input::State { mut msg, encoding, source } = state(robot, tick, pos, &format!("a{robot}")) else {
            unreachable!("state() makes a state")
        };
        msg.mode = Mode::Fallback;
        msg.intent_start = Some(intent_start);
        Input::State { msg, encoding, source }
    }

    fn intent(robot: u32, start_tick: u64, path: &[[u32; 2]]) -> Input {
        let msg = IntentMsg {
            v: WIRE_VERSION,
            robot,
            start_tick,
            path: path.to_vec(),
            agent: format!("a{robot}"),
            priority: 0,
        };
        Input::Intent { msg, source: None }
    }

    /// A coordinator started beside a fleet in fallback beats on the fleet's clock while it
    /// gathers, so its robots hold, and plans once they say they hold (not from the fallback
    /// intents they had, which they leave once they hear it).
    #[test]
    fn a_restarted_coordinator_beats_while_gathering_and_plans_once_its_robots_hold() {
        let mut c = coordinator(2);
        let ms = Duration::from_millis;
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let t = T0 + ms(1_000);
        c.step(t, intent(0, 40, &[[3, 0], [4, 0], [5, 0]]));
        c.step(t, intent(1, 40, &[[3, 1], [4, 1], [5, 1]]));
        let mut out = c.step(t, fallback_state(0, 40, [3, 0], 40));
        out.extend(c.step(t, fallback_state(1, 40, [3, 1], 40)));
        let beat = out.iter().find_map(|o| match o {
            Output::Heartbeat { msg, .. } => Some(msg.tick),
            _ => None,
        });
        assert_eq!(beat, Some(40), "it beats on the fleet's clock from the first states on");
        assert!(c.next.is_none(), "still gathering");
        let t = t + ms(150);
        c.step(t, Input::Wake);
        assert!(c.next.is_none(), "the robots still go by their moving intents: it waits for their holds");
        c.step(t, intent(0, 41, &[[4, 0], [4, 0]]));
        c.step(t, fallback_state(0, 41, [4, 0], 41));
        c.step(t, intent(1, 41, &[[4, 1], [4, 1]]));
        let out = c.step(t, fallback_state(1, 41, [4, 1], 41));
        assert!(c.next.is_some(), "both robots hold: planning");
        // Their cells are known and they stay there: window 0 is planned at once, not once
        // its input tick's states are in (its start is two ticks off).
        let job = planned_job(out).expect("window 0 planned at once");
        assert!(job.start_tick >= 43, "start {}", job.start_tick);
    }

    /// After a restart, while a robot is still missing, each window commits one step, so the
    /// next window (with the robot once it is heard) starts a tick later, not `commit` ticks.
    #[test]
    fn while_robots_are_missing_after_a_restart_windows_commit_one_step() {
        let mut c = coordinator(3);
        let ms = Duration::from_millis;
        for id in 0..3 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let t = T0 + ms(1_000);
        for id in 0..2 {
            c.step(t, state(id, 40, [0, id], &format!("a{id}")));
        }
        let mut job = None;
        for k in 1..=6 {
            let now = t + TICK * k;
            let mut out = Vec::new();
            for id in 0..2 {
                out.extend(c.step(now, state(id, 40 + u64::from(k), [0, id], &format!("a{id}"))));
            }
            out.extend(c.step(now, Input::Wake));
            job = job.or_else(|| planned_job(out));
        }
        let job = job.expect("two of three robots in after the patience: window 0 is planned");
        assert_eq!(job.robots.len(), 2);
        let start = job.start_tick;
        let paths: Vec<Vec<Pos>> =
            job.robots.iter().map(|r| (0..=4).map(|x| Pos::new(r.pos.x + x, r.pos.y)).collect()).collect();
        let outcome = Outcome { paths: Some(paths), ..Outcome::new(job) };
        let clock = c.clock.expect("the fleet's clock");
        c.step(clock.start_of(start) - TICK / 2, Input::Planned(Box::new(outcome)));
        let next = c.next.expect("the next window");
        assert_eq!(next.start_tick, start + 1, "robot 2 is still missing: one step committed (commit is 2)");
    }

    /// A window's planning gets at most [`planning_budget`] from its start, even when its
    /// publish deadline is further off (a fresh start leaves the first window most of a second).
    #[test]
    fn a_window_is_planned_within_its_budget_not_up_to_its_publish_deadline() {
        let mut c = coordinator(2);
        for id in 0..2 {
            c.step(T0, Input::Token { robot: id, zid: format!("a{id}"), alive: true });
        }
        let mut jobs = Vec::new();
        for now in (0..40).map(|k| T0 + Duration::from_millis(10 * k)) {
            let mut out = c.step(now, state(0, 0, [0, 0], "a0"));
            out.extend(c.step(now, state(1, 0, [0, 1], "a1")));
            jobs.extend(out.into_iter().filter_map(|o| match o {
                Output::Plan(job) => Some((now, job)),
                _ => None,
            }));
            if !jobs.is_empty() {
                break;
            }
        }
        let (asked, job) = jobs.first().expect("a window to plan");
        let publish_by = c.clock.expect("running").start_of(job.start_tick) - c.settings.timing.lead;
        assert!(publish_by > *asked + planning_budget(TICK), "the publish deadline is further off");
        assert_eq!(job.deadline, *asked + planning_budget(TICK));
    }
}
