//! The window pipeline's timing: when the next window is due (its input states in, or a
//! quarter tick into its input tick), the job handed to the planner, and what comes back:
//! checked, made executable without following, and published, or dropped when it is late.

use super::{Coordinator, Level, Output};
use crate::serve::fleet::SentPlan;
use crate::serve::pipeline::{Outcome, WindowJob};
use qfleet_common::checker::check_window_with_static;
use qfleet_common::classical::ordered::without_following;
use qfleet_common::grid::Pos;
use qfleet_common::planner::WindowRobot;
use qfleet_common::wire::{Encoding, PlanMsg, WIRE_VERSION, to_wire_pos};
use std::collections::HashMap;
use std::time::Duration;

/// The most of a tick one window's planning may take (its deadline is the earlier of this and
/// the time it must be published by). The QUBO anneals until its deadline, so the window time
/// followed the publish deadline, up to most of a tick; a cap well under half a tick leaves
/// room for a planning thread that starts late on a loaded machine.
pub fn planning_budget(tick: Duration) -> Duration {
    tick * 3 / 10
}

/// The next window to plan.
#[derive(Copy, Clone, Debug)]
pub(super) struct NextWindow {
    pub(super) index: u64,
    pub(super) start_tick: u64,
    /// Its inputs are in already: the first window after a restart's gathering, whose robots
    /// all hold where their states say. It is planned at once, not from its input tick's
    /// states on: waiting for those left a 100-robot window 0 on a loaded machine finishing
    /// after its start, and its robots a tick late onto it.
    pub(super) inputs_in: bool,
}

impl Coordinator {
    /// The next window's job, when its inputs are in and it is due.
    pub(super) fn due_window(&mut self, now: Duration) -> Option<WindowJob> {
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

    pub(super) fn build_job(&mut self, now: Duration, next: NextWindow, deadline: Duration) -> WindowJob {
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

    pub(super) fn on_planned(&mut self, now: Duration, outcome: Outcome) {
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

    /// Check the window's executable paths and send them.
    pub(super) fn publish(&mut self, job: &WindowJob, executable: Vec<Vec<Pos>>) {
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
