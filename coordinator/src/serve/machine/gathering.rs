//! Becoming ready: a fresh fleet waits for every robot and the planner's warm-up, then sets
//! tick 0; a restarted coordinator (or one back from a freeze, in a new epoch) adopts the
//! running fleet's clock from its robots' states and gathers until its robots in fallback hold
//! where they stand, then resumes at a window boundary just ahead.

use super::windows::NextWindow;
use super::{Coordinator, Level, Output, Phase, WarmUp};
use qfleet_common::planner::WindowRobot;
use qfleet_common::wire::Mode;
use qfleet_net::clock::Clock;
use std::time::Duration;

/// Ticks after a restarted coordinator's first window during which, while fewer robots are
/// active than it expects, each window commits a single step: a robot heard after the
/// gathering then gets its plan at the next tick's window, not two ticks on (its rejoin, at
/// 100 processes, took about 1.1 s for the robots that missed window 0, against 0.8 s).
pub const JOINING_TICKS: u64 = 10;

impl Coordinator {
    /// The loop stood still for several ticks (the process was frozen): start a new epoch and
    /// rebuild from fresh states, since the robots have moved on without us.
    pub(super) fn resync(&mut self, now: Duration, tick: u64) {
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
    pub(super) fn clock_or_adopted(&self) -> Option<Clock> {
        self.clock.or_else(|| self.adopted_origin.map(|o| Clock::new(o, self.settings.timing.tick)))
    }

    /// Decide whether the fleet is ready; fix the clock and the first window when it is.
    pub(super) fn check_ready(&mut self, now: Duration, since: Duration, min_wait: Duration) {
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

    pub(super) fn start_running(&mut self, start_tick: u64, robots: usize, inputs_in: bool) {
        self.log(
            Level::Info,
            format!("fleet ready ({robots} robots, epoch {}): planning from tick {start_tick}", self.epoch),
        );
        self.phase = Phase::Running;
        let index = self.next.map_or(0, |n| n.index);
        self.next = Some(NextWindow { index, start_tick, inputs_in });
    }
}
