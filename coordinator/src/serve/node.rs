//! The coordinator's event loop: clock and heartbeat, readiness, the window pipeline, recovery.
//!
//! One task owns all state. Incoming messages arrive as [`Event`]s; after each event or timer
//! wake-up, [`Coordinator::step`] publishes the heartbeat when a tick has begun, decides whether
//! the fleet is ready, and starts planning the next window when its inputs are in. Planning runs
//! off the loop (see [`super::pipeline`]) while the robots execute the current window.
//!
//! Timeline of window `k` starting at tick `s`: it is planned once the states of tick
//! `s - 1 - lead_ticks` are in (or a quarter tick after that tick began), from each robot's
//! predicted cell at `s`, and must be published `lead` before tick `s` begins. Its first
//! `commit` steps are sent; window `k + 1` starts at `s + commit`.
//!
//! Recovery is stateless: a coordinator that starts while agents are running adopts their clock
//! from their states, and one that wakes up from a freeze starts a new epoch; either way it
//! gathers states for a few ticks and resumes at a window boundary just ahead.

use super::fleet::{Fleet, Rejected, SentPlan};
use super::io::Event;
use super::pipeline::{Outcome, WindowJob, WindowPlanner};
use super::stats::Stats;
use qfleet_common::grid::Pos;
use qfleet_common::planner::WindowRobot;
use qfleet_common::scenario::RobotSpec;
use qfleet_common::wire::{Encoding, HeartbeatMsg, Mode, PlanMsg, WIRE_VERSION, to_wire_pos};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Clock;
use qfleet_net::payload::put;
use std::collections::HashSet;
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedReceiver;
use tokio::task::JoinHandle;
use zenoh::Session;

/// Fixed settings of a serve run.
pub struct Settings {
    pub tick: Duration,
    pub lead: Duration,
    /// Robots that must be seen before tick 0.
    pub expect: usize,
    pub epoch: u64,
    /// The scenario's robots (to keep the start cells of late starters free).
    pub scenario_robots: Vec<RobotSpec>,
}

#[derive(Debug, PartialEq, Eq)]
enum Phase {
    /// Waiting for the fleet (fresh start), or collecting states after a restart or freeze.
    Gathering {
        since: Instant,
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
    session: Session,
    keys: FleetKeys,
    planner: WindowPlanner,
    fleet: Fleet,
    settings: Settings,
    pub stats: Stats,
    epoch: u64,
    clock: Option<Clock>,
    /// Earliest clock origin implied by states carrying a tick (agents already running).
    adopted_origin: Option<Instant>,
    phase: Phase,
    next: Option<NextWindow>,
    planning_since: Option<Instant>,
    last_heartbeat: Option<u64>,
    warned_unknown: HashSet<u32>,
}

async fn join_planning(h: &mut Option<JoinHandle<Outcome>>) -> Result<Outcome, tokio::task::JoinError> {
    match h {
        Some(handle) => handle.await,
        None => std::future::pending().await,
    }
}

fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

impl Coordinator {
    pub fn new(
        session: Session,
        keys: FleetKeys,
        planner: WindowPlanner,
        fleet: Fleet,
        settings: Settings,
    ) -> Self {
        let epoch = settings.epoch;
        let settings_tick = settings.tick;
        Coordinator {
            session,
            keys,
            planner,
            fleet,
            settings,
            stats: Stats { epochs: 1, ..Stats::default() },
            epoch,
            clock: None,
            adopted_origin: None,
            phase: Phase::Gathering { since: Instant::now(), min_wait: settings_tick },
            next: None,
            planning_since: None,
            last_heartbeat: None,
            warned_unknown: HashSet::new(),
        }
    }

    /// Run until `shutdown` resolves.
    pub async fn run(
        &mut self,
        mut events: UnboundedReceiver<Event>,
        shutdown: impl std::future::Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        let mut planning: Option<JoinHandle<Outcome>> = None;
        loop {
            let wake = self.next_wake(Instant::now());
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                res = join_planning(&mut planning) => {
                    planning = None;
                    match res {
                        Ok(outcome) => self.on_planned(outcome).await,
                        Err(e) => tracing::error!("planning task failed: {e}"),
                    }
                }
                event = events.recv() => match event {
                    Some(event) => self.on_event(event),
                    None => break,
                },
                _ = tokio::time::sleep_until(wake.into()) => {}
            }
            self.step(&mut planning).await;
        }
        if let Some(h) = planning {
            h.abort();
        }
    }

    fn lead_ticks(&self) -> u64 {
        (self.settings.lead.as_nanos() / self.settings.tick.as_nanos().max(1)) as u64
    }

    fn next_wake(&self, now: Instant) -> Instant {
        let housekeeping = now + self.settings.tick / 4;
        match (&self.clock, self.last_heartbeat) {
            (Some(clock), Some(h)) => clock.start_of(h + 1).min(housekeeping),
            (Some(clock), None) => clock.start_of(0).max(now).min(housekeeping),
            _ => housekeeping,
        }
    }

    fn on_event(&mut self, event: Event) {
        let rejected = match event {
            Event::State { msg, encoding, at } => {
                let seen =
                    self.fleet.observe_state(&msg, encoding, at, &self.planner.grid, &self.planner.distances);
                if msg.tick > 0 && self.clock.is_none() && seen.is_ok() {
                    let origin = Clock::origin_from(at, msg.tick, self.settings.tick);
                    self.adopted_origin = Some(self.adopted_origin.map_or(origin, |o| o.min(origin)));
                }
                match seen {
                    Ok(true) => {
                        self.stats.robots_seen += 1;
                        tracing::info!(
                            robot = msg.robot,
                            tick = msg.tick,
                            "robot joined the fleet ({encoding})"
                        );
                        None
                    }
                    Ok(false) => None,
                    Err(r) => Some(r),
                }
            }
            Event::Intent { msg } => self.fleet.observe_intent(&msg, &self.planner.grid).err(),
            Event::Token { robot, alive } => {
                if !alive {
                    tracing::warn!(robot, "robot's agent is gone: an obstacle at its last cell");
                }
                self.fleet.set_token(robot, alive).err()
            }
            Event::Dropped { key, reason } => {
                self.stats.malformed_dropped += 1;
                tracing::warn!("dropped a message on {key}: {reason}");
                None
            }
        };
        match rejected {
            Some(Rejected::UnknownRobot(id)) => {
                self.stats.unknown_robot_ids += 1;
                if self.warned_unknown.insert(id) {
                    tracing::warn!(robot = id, "ignoring messages of a robot that is not part of the fleet");
                }
            }
            Some(Rejected::Inconsistent(why)) => {
                self.stats.malformed_dropped += 1;
                tracing::warn!("dropped a message: {why}");
            }
            None => {}
        }
    }

    /// Heartbeat, readiness and the planning trigger.
    async fn step(&mut self, planning: &mut Option<JoinHandle<Outcome>>) {
        let now = Instant::now();
        self.heartbeat(now, planning).await;
        if let Phase::Gathering { since, min_wait } = self.phase {
            self.check_ready(now, since, min_wait);
        }
        if self.phase == Phase::Running
            && planning.is_none()
            && let Some(job) = self.due_window(now)
        {
            self.planning_since = Some(Instant::now());
            let planner = self.planner.clone();
            *planning = Some(tokio::spawn(async move { planner.plan(job).await }));
        }
    }

    /// Publish the heartbeat when a new tick has begun; notice a freeze (a jump of ticks).
    async fn heartbeat(&mut self, now: Instant, planning: &mut Option<JoinHandle<Outcome>>) {
        let Some(clock) = self.clock else { return };
        if now < clock.start_of(0) {
            return;
        }
        let tick = clock.tick_at_or_zero(now);
        if self.last_heartbeat.is_some_and(|h| tick <= h) {
            return;
        }
        if let Some(h) = self.last_heartbeat
            && now.saturating_duration_since(clock.start_of(h + 1)) > self.settings.tick * 3
        {
            self.resync(now, tick, planning);
        }
        self.last_heartbeat = Some(tick);
        let robots = self.fleet.active(now).count() as u32;
        let msg = HeartbeatMsg { v: WIRE_VERSION, tick, epoch: self.epoch, robots };
        let mut encodings = vec![Encoding::Bincode];
        if self.fleet.active(now).any(|r| r.encoding == Encoding::Json) {
            encodings.push(Encoding::Json);
        }
        for enc in encodings {
            match put(&self.session, &self.keys.heartbeat(), &msg, enc).await {
                Ok(()) => self.stats.messages_sent += 1,
                Err(e) => tracing::warn!("heartbeat not sent: {e}"),
            }
        }
    }

    /// The loop stood still for several ticks (the process was frozen): start a new epoch and
    /// rebuild from fresh states, since the robots have moved on without us.
    fn resync(&mut self, now: Instant, tick: u64, planning: &mut Option<JoinHandle<Outcome>>) {
        self.epoch = (self.epoch + 1).max(unix_ms());
        self.stats.epochs += 1;
        tracing::warn!(
            tick,
            epoch = self.epoch,
            "clock jumped (the coordinator was stalled): new epoch, resynchronising"
        );
        if let Some(h) = planning.take() {
            h.abort();
        }
        self.fleet.forget_plans();
        self.next = None;
        self.phase = Phase::Gathering { since: now, min_wait: self.settings.tick };
    }

    /// Decide whether the fleet is ready; fix the clock and the first window when it is.
    fn check_ready(&mut self, now: Instant, since: Instant, min_wait: Duration) {
        let active = self.fleet.active(now).count();
        let tick = self.settings.tick;
        if let Some(clock) = self.clock.or_else(|| self.adopted_origin.map(|o| Clock::new(o, tick))) {
            // Restart or resync: the clock runs already.
            let waited = now.saturating_duration_since(since);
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
                tracing::info!(tick = clock.tick_at_or_zero(now), "adopting the running fleet's clock");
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
        tracing::info!(robots, start_tick, epoch = self.epoch, "fleet ready: planning");
        self.phase = Phase::Running;
        let index = self.next.map_or(0, |n| n.index);
        self.next = Some(NextWindow { index, start_tick });
    }

    /// The next window's job, when its inputs are in and it is due.
    fn due_window(&mut self, now: Instant) -> Option<WindowJob> {
        let clock = self.clock?;
        let next = self.next?;
        let deadline = clock.start_of(next.start_tick).checked_sub(self.settings.lead)?;
        if now >= deadline {
            // Too late for this start: move to a boundary just ahead.
            let start_tick = clock.tick_at_or_zero(now) + 2 + self.lead_ticks();
            tracing::warn!(window = next.index, start_tick, "window start passed before planning; moved on");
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

    fn build_job(&self, now: Instant, next: NextWindow, deadline: Instant) -> WindowJob {
        let s = next.start_tick;
        let mut taken = HashSet::new();
        let mut robots = Vec::new();
        for r in self.fleet.active(now) {
            let pos = r.predicted(s);
            if taken.insert(pos) {
                robots.push(WindowRobot { id: r.id, pos, goal: r.goal });
            } else {
                tracing::warn!(robot = r.id, %pos, "two robots predicted on one cell; leaving robot out of this window");
            }
        }
        let mut statics: Vec<Pos> =
            self.fleet.stopped(now).map(|r| r.pos).filter(|p| !taken.contains(p)).collect();
        let horizon = s + self.planner.cfg.window as u64;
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

    async fn on_planned(&mut self, outcome: Outcome) {
        let job = &outcome.job;
        self.stats.missed_deadlines += u64::from(outcome.missed_deadline);
        self.stats.classical_windows += u64::from(outcome.classical && outcome.paths.is_some());
        self.stats.repairs += outcome.repairs;
        self.stats.invalid_rejected += u64::from(outcome.invalid_rejected);
        if let Some(e) = &outcome.error {
            tracing::warn!("{e}");
        }
        let (Some(clock), Some(paths)) = (self.clock, outcome.paths.as_ref()) else {
            self.stats.failed_windows += 1;
            let start_tick = job.start_tick + 1;
            self.next = Some(NextWindow { index: job.window, start_tick });
            return;
        };
        // Usable while the first move (start -> start + 1) has not begun.
        if Instant::now() >= clock.start_of(job.start_tick + 1) {
            tracing::warn!(window = job.window, "window planned too late; dropped");
            self.stats.failed_windows += 1;
            self.next = Some(NextWindow {
                index: job.window,
                start_tick: clock.tick_at_or_zero(Instant::now()) + 2 + self.lead_ticks(),
            });
            return;
        }
        let commit = self.planner.cfg.commit.max(1);
        for (robot, path) in job.robots.iter().zip(paths) {
            let sent: Vec<Pos> = path.iter().take(commit + 1).copied().collect();
            let enc = self.fleet.get(robot.id).map_or(Encoding::Bincode, |r| r.encoding);
            let msg = PlanMsg {
                v: WIRE_VERSION,
                robot: robot.id,
                window: job.window,
                epoch: self.epoch,
                start_tick: job.start_tick,
                path: sent.iter().copied().map(to_wire_pos).collect(),
            };
            match put(&self.session, &self.keys.plan(robot.id), &msg, enc).await {
                Ok(()) => self.stats.messages_sent += 1,
                Err(e) => tracing::warn!(robot = robot.id, "plan not sent: {e}"),
            }
            self.fleet.record_plan(robot.id, SentPlan { start_tick: job.start_tick, path: sent });
        }
        let steps = paths.iter().map(|p| p.len().saturating_sub(1)).min().unwrap_or(commit).clamp(1, commit);
        if let Some(since) = self.planning_since.take() {
            self.stats.plan_ms.push(since.elapsed().as_secs_f64() * 1000.0);
        }
        self.stats.windows_planned += 1;
        tracing::debug!(
            window = job.window,
            start_tick = job.start_tick,
            robots = job.robots.len(),
            "window published"
        );
        self.next = Some(NextWindow { index: job.window + 1, start_tick: job.start_tick + steps as u64 });
    }
}
