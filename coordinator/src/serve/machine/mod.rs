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
//! Every window is sent as the robots can carry it out (`without_following`): an agent never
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
//!
//! The machine is its parts, a module each, composed by [`Coordinator`] (the fleet's robots
//! as it knows them are [`super::fleet`], its errand book [`super::errands`]):
//! - `gathering`: becoming ready, fresh or after a restart or freeze, and the new epoch;
//! - `windows`: when a window is due, the job handed to the planner, what is published;
//! - `route`: the whole LaCAM plan the fleet follows when the windows stall;
//! - `relay`: the state relay, once a tick and once more for late states;
//! - `errand_sending`: a lifelong fleet's errands going out;
//! - this module: inputs taken into the fleet, the heartbeat, and the order of a step.

mod errand_sending;
mod gathering;
mod relay;
mod route;
mod windows;

pub use errand_sending::ERRAND_LEARN_TICKS;
pub use gathering::JOINING_TICKS;
pub use route::{ROUTE_NODES, STALL_WINDOWS};
use route::{RobotGoal, Route};
use windows::NextWindow;
pub use windows::planning_budget;

use super::errands::Errands;
use super::fleet::{Rejected, RobotBook};
use super::pipeline::{Outcome, WindowJob};
use super::stats::CoordinatorStats;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::Grid;
use qfleet_common::planner::WindowRobot;
use qfleet_common::protocol::{DropLog, Dropped, FleetTiming, TokenAsks, TokenOwner};
use qfleet_common::scenario::RobotSpec;
use qfleet_common::wire::{
    Encoding, ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, PlanMsg, StateMsg, WIRE_VERSION,
};
use qfleet_net::clock::Clock;
use std::collections::HashSet;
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
    /// Ask the network which of robot `robot`'s liveliness tokens are live, and answer with an
    /// [`Input::Token`] for each: its messages name a session holding no token known here,
    /// and a token event may have been missed ([`TokenAsks`]).
    AskTokens {
        robot: u32,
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
    /// When each robot's tokens were last asked for (its states named none held here).
    token_asks: TokenAsks,
    /// The log lines of dropped messages, at most one per kind per interval.
    drops: DropLog,
    /// Progress of the windows: the robots planned, the least summed distance to their goals
    /// seen, and how many windows since it last fell.
    progress: Option<(Vec<RobotGoal>, u64, u32)>,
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
        let token_asks = TokenAsks::new(settings.timing.token_ask_interval());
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
            token_asks,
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
                    if self.fleet.revive_if_outlived(msg.robot, &msg.agent, msg.tick) {
                        let robot = msg.robot;
                        self.log(
                            Level::Info,
                            format!("robot {robot}'s agent is back: its states go on past its token's loss"),
                        );
                    }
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
                if self.token_asks.due(TokenOwner::Robot(id), now) {
                    self.out.push(Output::AskTokens { robot: id });
                }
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
}

#[cfg(test)]
mod tests;
