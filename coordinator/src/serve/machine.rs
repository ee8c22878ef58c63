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
//! Recovery is stateless: a coordinator that starts while agents are running adopts their clock
//! from their states, and one that wakes up from a freeze starts a new epoch; either way it
//! gathers states for a few ticks and resumes at a window boundary just ahead. Heartbeats and
//! plans name this coordinator's session id, the one in its liveliness token.

use super::fleet::{Fleet, Rejected, SentPlan};
use super::pipeline::{Outcome, WindowJob};
use super::stats::Stats;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::WindowRobot;
use qfleet_common::scenario::RobotSpec;
use qfleet_common::wire::{
    Encoding, HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, to_wire_pos,
};
use qfleet_net::clock::Clock;
use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

/// Fixed settings of a coordinator.
#[derive(Clone, Debug)]
pub struct Settings {
    pub tick: Duration,
    pub lead: Duration,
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
    /// A robot's liveliness token `robot/{robot}/alive/{zid}` appeared or vanished.
    Token {
        robot: u32,
        zid: String,
        alive: bool,
    },
    /// A payload that could not be decoded (counted).
    Dropped {
        key: String,
        reason: String,
    },
    /// A window asked for with [`Output::Plan`] has been planned.
    Planned(Box<Outcome>),
}

/// Log levels of [`Output::Log`].
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warn,
}

/// Something the coordinator does.
#[derive(Clone, Debug)]
pub enum Output {
    /// Publish a heartbeat in each of these encodings.
    Heartbeat {
        msg: HeartbeatMsg,
        encodings: Vec<Encoding>,
    },
    /// Publish a plan to its robot.
    Send {
        msg: PlanMsg,
        encoding: Encoding,
    },
    /// Plan this window (off the loop) and answer with [`Input::Planned`].
    Plan(WindowJob),
    /// Forget the window being planned (a resync): its outcome is ignored.
    CancelPlanning,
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
    },
    Running,
}

/// The next window to plan.
#[derive(Copy, Clone, Debug)]
struct NextWindow {
    index: u64,
    start_tick: u64,
}

pub struct Coordinator {
    grid: Arc<Grid>,
    distances: Arc<DistanceCache>,
    fleet: Fleet,
    settings: Settings,
    stats: Stats,
    epoch: u64,
    clock: Option<Clock>,
    /// Earliest clock origin implied by states carrying a tick (agents already running).
    adopted_origin: Option<Duration>,
    phase: Phase,
    next: Option<NextWindow>,
    /// The window being planned and when it was asked for.
    planning: Option<(u64, Duration)>,
    last_heartbeat: Option<u64>,
    warned_unknown: HashSet<u32>,
    out: Vec<Output>,
}

impl Coordinator {
    pub fn new(
        now: Duration,
        grid: Arc<Grid>,
        distances: Arc<DistanceCache>,
        fleet: Fleet,
        settings: Settings,
    ) -> Self {
        let epoch = settings.epoch;
        let min_wait = settings.tick;
        Coordinator {
            grid,
            distances,
            fleet,
            settings,
            stats: Stats { epochs: 1, ..Stats::default() },
            epoch,
            clock: None,
            adopted_origin: None,
            phase: Phase::Gathering { since: now, min_wait },
            next: None,
            planning: None,
            last_heartbeat: None,
            warned_unknown: HashSet::new(),
            out: Vec::new(),
        }
    }

    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    fn log(&mut self, level: Level, message: String) {
        self.out.push(Output::Log { level, message });
    }

    fn lead_ticks(&self) -> u64 {
        (self.settings.lead.as_nanos() / self.settings.tick.as_nanos().max(1)) as u64
    }

    /// When the machine wants to be woken next, at the latest.
    pub fn next_wake(&self, now: Duration) -> Duration {
        let housekeeping = now + self.settings.tick / 4;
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
        std::mem::take(&mut self.out)
    }

    fn on_input(&mut self, now: Duration, input: Input) {
        let rejected = match input {
            Input::Wake | Input::Planned(_) => None,
            Input::State { msg, encoding, source } => {
                if source.is_some_and(|s| s != msg.agent) {
                    Some(Rejected::Untrusted(msg.robot))
                } else {
                    let seen = self.fleet.observe_state(&msg, encoding, now, &self.grid, &self.distances);
                    if msg.tick > 0 && self.clock.is_none() && seen.is_ok() {
                        let origin = Clock::origin_from(now, msg.tick, self.settings.tick);
                        self.adopted_origin = Some(self.adopted_origin.map_or(origin, |o| o.min(origin)));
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
                    self.fleet.observe_intent(&msg, &self.grid, now).err()
                }
            }
            Input::Token { robot, zid, alive } => {
                if !alive {
                    self.log(
                        Level::Warn,
                        format!("robot {robot}'s agent is gone: an obstacle at its last cell"),
                    );
                }
                self.fleet.set_token(robot, &zid, alive).err()
            }
            Input::Dropped { key, reason } => {
                self.stats.malformed_dropped += 1;
                self.log(Level::Warn, format!("dropped a message on {key}: {reason}"));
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
                self.log(Level::Warn, format!("dropped a message: {why}"));
            }
            Some(Rejected::Untrusted(id)) => {
                self.stats.untrusted_dropped += 1;
                self.log(Level::Debug, format!("robot {id}: a message naming no live token of it; dropped"));
            }
            None => {}
        }
    }

    /// Heartbeat, readiness and the planning trigger.
    fn advance(&mut self, now: Duration) {
        self.heartbeat(now);
        if let Phase::Gathering { since, min_wait } = self.phase {
            self.check_ready(now, since, min_wait);
        }
        if self.phase == Phase::Running
            && self.planning.is_none()
            && let Some(job) = self.due_window(now)
        {
            self.planning = Some((job.window, now));
            self.out.push(Output::Plan(job));
        }
    }

    /// Publish the heartbeat when a new tick has begun; notice a freeze (a jump of ticks).
    fn heartbeat(&mut self, now: Duration) {
        let Some(clock) = self.clock else { return };
        if now < clock.start_of(0) {
            return;
        }
        let tick = clock.tick_at_or_zero(now);
        if self.last_heartbeat.is_some_and(|h| tick <= h) {
            return;
        }
        if let Some(h) = self.last_heartbeat
            && now.saturating_sub(clock.start_of(h + 1)) > self.settings.tick * 3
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
        let mut encodings = vec![Encoding::Bincode];
        if self.fleet.active(now).any(|r| r.encoding == Encoding::Json) {
            encodings.push(Encoding::Json);
        }
        self.stats.messages_sent += encodings.len() as u64;
        self.out.push(Output::Heartbeat { msg, encodings });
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
        self.next = None;
        self.phase = Phase::Gathering { since: now, min_wait: self.settings.tick };
    }

    /// Decide whether the fleet is ready; fix the clock and the first window when it is.
    fn check_ready(&mut self, now: Duration, since: Duration, min_wait: Duration) {
        let active = self.fleet.active(now).count();
        let tick = self.settings.tick;
        if let Some(clock) = self.clock.or_else(|| self.adopted_origin.map(|o| Clock::new(o, tick))) {
            // Restart or resync: the clock runs already.
            let waited = now.saturating_sub(since);
            // Robots in fallback are predicted from their intents, which they re-publish when
            // they see us: wait for those too, so the first windows start where they will be.
            let intents_in = self.fleet.active(now).all(|r| {
                r.mode != Mode::Fallback || r.pos == r.goal || r.intent_seen.is_some_and(|t| t >= since)
            });
            let enough = active >= self.settings.expect.max(1)
                && waited >= min_wait
                && (intents_in || waited >= tick * 2);
            if !(enough || (active > 0 && waited >= tick * 4)) {
                return;
            }
            if self.clock.is_none() {
                self.log(
                    Level::Info,
                    format!("adopting the running fleet's clock at tick {}", clock.tick_at_or_zero(now)),
                );
                self.clock = Some(clock);
            }
            let start = clock.tick_at_or_zero(now) + 2 + self.lead_ticks();
            self.start_running(start, active);
        } else if active >= self.settings.expect.max(1) {
            // Fresh start: tick 0 begins once the first window has had time to be planned.
            let startup = (tick * 3).max(Duration::from_millis(300)) + self.settings.lead;
            self.clock = Some(Clock::new(now + startup, tick));
            self.start_running(0, active);
        }
    }

    fn start_running(&mut self, start_tick: u64, robots: usize) {
        self.log(
            Level::Info,
            format!("fleet ready ({robots} robots, epoch {}): planning from tick {start_tick}", self.epoch),
        );
        self.phase = Phase::Running;
        let index = self.next.map_or(0, |n| n.index);
        self.next = Some(NextWindow { index, start_tick });
    }

    /// The next window's job, when its inputs are in and it is due.
    fn due_window(&mut self, now: Duration) -> Option<WindowJob> {
        let clock = self.clock?;
        let next = self.next?;
        let deadline = clock.start_of(next.start_tick).checked_sub(self.settings.lead)?;
        if now >= deadline {
            // Too late for this start: move to a boundary just ahead.
            let start_tick = clock.tick_at_or_zero(now) + 2 + self.lead_ticks();
            self.log(
                Level::Warn,
                format!("window {}: start passed before planning; moved to {start_tick}", next.index),
            );
            self.next = Some(NextWindow { start_tick, ..next });
            return None;
        }
        if next.start_tick > 0 {
            let input_tick = next.start_tick.saturating_sub(1 + self.lead_ticks());
            let input_begins = clock.start_of(input_tick);
            if now < input_begins {
                return None;
            }
            let all_in = self.fleet.active(now).all(|r| r.tick >= input_tick);
            if !all_in && now < input_begins + self.settings.tick / 4 {
                return None;
            }
        }
        let job = self.build_job(now, next, deadline);
        if job.robots.iter().all(|r| r.pos == r.goal) {
            // Nobody needs to move: look again next tick.
            self.next = Some(NextWindow { start_tick: next.start_tick + 1, ..next });
            return None;
        }
        Some(job)
    }

    fn build_job(&mut self, now: Duration, next: NextWindow, deadline: Duration) -> WindowJob {
        let s = next.start_tick;
        let mut taken = HashSet::new();
        let mut robots = Vec::new();
        let mut left_out = Vec::new();
        for r in self.fleet.active(now) {
            let pos = r.predicted(s);
            if taken.insert(pos) {
                robots.push(WindowRobot { id: r.id, pos, goal: r.goal });
            } else {
                left_out.push((r.id, pos));
            }
        }
        for (id, pos) in left_out {
            self.log(
                Level::Warn,
                format!("robot {id}: two robots predicted on {pos}; left out of this window"),
            );
        }
        let mut statics: Vec<Pos> =
            self.fleet.stopped(now).map(|r| r.pos).filter(|p| !taken.contains(p)).collect();
        let horizon = s + self.settings.window as u64;
        for spec in &self.settings.scenario_robots {
            if spec.start_time > 0
                && spec.start_time <= horizon
                && self.fleet.get(spec.id).is_none()
                && !taken.contains(&spec.start)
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
        self.stats.missed_deadlines += u64::from(outcome.missed_deadline);
        self.stats.classical_windows += u64::from(outcome.classical && outcome.paths.is_some());
        self.stats.repairs += outcome.repairs;
        self.stats.invalid_rejected += u64::from(outcome.invalid_rejected);
        if let Some(e) = &outcome.error {
            self.log(Level::Warn, e.clone());
        }
        let (Some(clock), Some(paths)) = (self.clock, outcome.paths.as_ref()) else {
            self.stats.failed_windows += 1;
            let start_tick = job.start_tick + 1;
            self.next = Some(NextWindow { index: job.window, start_tick });
            return;
        };
        // Usable while the first move (start -> start + 1) has not begun.
        if now >= clock.start_of(job.start_tick + 1) {
            self.log(Level::Warn, format!("window {} planned too late; dropped", job.window));
            self.stats.failed_windows += 1;
            self.next = Some(NextWindow {
                index: job.window,
                start_tick: clock.tick_at_or_zero(now) + 2 + self.lead_ticks(),
            });
            return;
        }
        let commit = self.settings.commit.max(1);
        for (robot, path) in job.robots.iter().zip(paths) {
            let sent: Vec<Pos> = path.iter().take(commit + 1).copied().collect();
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
            self.fleet.record_plan(robot.id, SentPlan { start_tick: job.start_tick, path: sent });
        }
        let steps = paths.iter().map(|p| p.len().saturating_sub(1)).min().unwrap_or(commit).clamp(1, commit);
        if let Some(since) = since {
            self.stats.plan_ms.push(now.saturating_sub(since).as_secs_f64() * 1000.0);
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
        self.next = Some(NextWindow { index: job.window + 1, start_tick: job.start_tick + steps as u64 });
    }
}
