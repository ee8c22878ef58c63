//! Multi-process fleet runs: the real coordinator and agent binaries over Zenoh on ephemeral
//! loopback ports, with faults injected by the runner, checked on the executed trajectories.
//!
//! The binaries are built (once per test process) with the cargo that runs the tests, so a
//! plain `cargo test --workspace` on a clean clone runs these against fresh binaries.

use qfleet_common::checker::ViolationKind;
use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_common::wire::Mode;
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, Ended, RunOptions, RunOutcome, Source};
use qfleet_harness::trace::TraceEvent;
use std::path::PathBuf;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn hard_4() -> Source {
    Source::Toml(workspace().join("scenarios/paper/10x10-hard-4.toml"))
}

fn fault(action: FaultAction, tick: u64) -> FaultSection {
    FaultSection { action, tick }
}

/// Runs the 10x10 hard scenario with 100 ms ticks and the given faults.
fn run_hard_4(faults: Vec<FaultSection>) -> (RunOutcome, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("temp dir");
    let binaries = Binaries::locate_once().expect("fleet binaries");
    let opts = RunOptions {
        tick_ms: Some(100),
        max_ticks: Some(150),
        faults: Some(faults),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(binaries),
        ..RunOptions::default()
    };
    let outcome = runner::run(&hard_4(), &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    (outcome, dir)
}

/// No vertex, swap, jump, obstacle or start violation in the executed trajectories.
fn assert_valid_motion(outcome: &RunOutcome, allowed_unfinished: &[usize]) {
    for v in &outcome.check.violations {
        let unfinished = v.kind == ViolationKind::GoalNotReached
            && v.robots.iter().all(|r| allowed_unfinished.contains(r));
        assert!(
            unfinished,
            "executed run has a violation: {}\nrun dir {}",
            v.message,
            outcome.work_dir.display()
        );
    }
}

fn plans_after(outcome: &RunOutcome, t_ms: f64) -> Vec<qfleet_common::wire::PlanMsg> {
    outcome
        .trace
        .iter()
        .filter(|l| l.t_ms > t_ms)
        .filter_map(|l| match &l.event {
            TraceEvent::Plan(p) => Some(p.clone()),
            _ => None,
        })
        .collect()
}

fn plan_epochs_after(outcome: &RunOutcome, t_ms: f64) -> Vec<u64> {
    let mut epochs: Vec<u64> = outcome
        .trace
        .iter()
        .filter(|l| l.t_ms > t_ms)
        .filter_map(|l| match &l.event {
            TraceEvent::Plan(p) => Some(p.epoch),
            _ => None,
        })
        .collect();
    epochs.dedup();
    epochs
}

fn fault_time(outcome: &RunOutcome, action: FaultAction) -> f64 {
    outcome
        .trace
        .iter()
        .find_map(|l| match &l.event {
            TraceEvent::Fault { action: a, .. } if *a == action.to_string() => Some(l.t_ms),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{action} was never applied"))
}

#[test]
fn four_agents_arrive_with_a_valid_executed_trajectory() {
    let (outcome, _dir) = run_hard_4(vec![]);
    let r = &outcome.report;
    assert_eq!(outcome.ended, Ended::AllArrived);
    assert!(r.success, "report: {r:?}");
    assert_eq!((r.agents, r.arrived), (4, 4));
    assert_valid_motion(&outcome, &[]);
    assert_eq!(r.conflicts.vertex + r.conflicts.swap, 0);
    assert!(r.windows.planned > 0, "no window was planned: {r:?}");
    assert_eq!(r.fallback.agents_switched, 0, "a healthy coordinator must not be abandoned");
    assert!(r.soc >= r.soc_lb && r.soc_lb > 0);
    // The executed run is the robots' own record: every agent wrote its trajectory file.
    assert_eq!(r.trajectories.source, "agents", "{:?}", r.trajectories);
    for id in 1..=4 {
        let file = outcome.work_dir.join(format!("agent-{id}.trajectory.jsonl"));
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        assert!(text.lines().count() > 5, "{}: {} lines", file.display(), text.lines().count());
    }
    // The solution file round-trips and checks clean.
    let path = outcome.work_dir.join("run.solution");
    outcome.solution.write(&path, &outcome.scenario.grid).unwrap();
    let back = qfleet_common::solution::Solution::load(&path).unwrap();
    assert_eq!(back.paths, outcome.solution.paths);
}

#[test]
fn killed_coordinator_every_agent_falls_back_and_arrives() {
    let (outcome, _dir) = run_hard_4(vec![fault(FaultAction::KillCoordinator, 4)]);
    let r = &outcome.report;
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}");
    assert_eq!(r.fallback.agents_switched, 4);
    assert!(r.fallback.detection_ms_max.is_some());
    assert!(r.fallback.ticks_in_fallback > 0);
    assert_valid_motion(&outcome, &[]);
    assert!(r.success);
    // Nothing plans after the kill: any plan recorded after it was already in flight, for a
    // window that starts within a few ticks of the kill (no wall-clock margin involved).
    let killed = fault_time(&outcome, FaultAction::KillCoordinator);
    let late: Vec<u64> =
        plans_after(&outcome, killed).iter().map(|p| p.start_tick).filter(|&s| s > 4 + 8).collect();
    assert!(late.is_empty(), "windows planned after the kill start at ticks {late:?}");
}

#[test]
fn frozen_then_resumed_coordinator_agents_fall_back_and_arrive() {
    let (outcome, _dir) =
        run_hard_4(vec![fault(FaultAction::FreezeCoordinator, 4), fault(FaultAction::ResumeCoordinator, 14)]);
    let r = &outcome.report;
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}");
    assert_eq!(r.fallback.agents_switched, 4, "a coordinator frozen for 10 ticks must be noticed");
    assert!(r.fallback.detection_ms_max.is_some());
    assert_valid_motion(&outcome, &[]);
    assert!(r.success);
}

#[test]
fn restarted_coordinator_agents_rejoin_and_plans_resume() {
    let (outcome, _dir) =
        run_hard_4(vec![fault(FaultAction::KillCoordinator, 4), fault(FaultAction::RestartCoordinator, 8)]);
    let r = &outcome.report;
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}");
    assert_eq!(r.fallback.agents_switched, 4);
    assert!(r.fallback.rejoin_ms_max.is_some(), "no agent rejoined: {r:?}");
    let restarted = fault_time(&outcome, FaultAction::RestartCoordinator);
    let killed = fault_time(&outcome, FaultAction::KillCoordinator);
    let first_epoch = *plan_epochs_after(&outcome, 0.0).first().expect("the first coordinator planned");
    // Plans of the second coordinator: those recorded after the restart that are not stragglers
    // of the first epoch; each must be newer, and there must be some.
    let after: Vec<u64> =
        plan_epochs_after(&outcome, restarted).into_iter().filter(|&e| e != first_epoch).collect();
    assert!(!after.is_empty(), "the new coordinator published no plan");
    assert!(
        after.iter().all(|&e| e > first_epoch),
        "plans after the restart carry epochs {after:?}, not newer than {first_epoch}"
    );
    // Agents followed the new epoch: some robot moved while executing one of its windows.
    let followed = outcome.trace.iter().any(|l| {
        l.t_ms > restarted && matches!(&l.event, TraceEvent::State(s) if s.mode == Mode::Centralized && s.plan_window.is_some())
    });
    assert!(followed, "no robot executed a window of the new coordinator");
    // Centralised operation resumes: some robot reports `centralized` after the restart.
    let rejoined = outcome.trace.iter().any(|l| {
        l.t_ms > restarted && matches!(&l.event, TraceEvent::State(s) if s.mode == Mode::Centralized)
    });
    assert!(rejoined && restarted > killed);
    assert_valid_motion(&outcome, &[]);
}

/// Kills agent `id` at `tick` and checks the other three finish without a conflict while the
/// dead robot stays at its last cell.
fn assert_others_finish_around_dead_agent(id: u32, tick: u64) {
    let (outcome, _dir) = run_hard_4(vec![fault(FaultAction::KillAgent(id), tick)]);
    let r = &outcome.report;
    let dead = outcome.scenario.robots.iter().position(|rb| rb.id == id).unwrap();
    assert_eq!((r.agents, r.arrived), (4, 3), "report: {r:?}, run dir {}", outcome.work_dir.display());
    assert!(!r.success, "a robot that never arrives is not a success");
    assert_valid_motion(&outcome, &[dead]);
    // The dead robot stays where it was killed: from what robots reported (not the executed
    // trajectories, which fill gaps with the last cell), its last state is of about the kill's
    // tick (a state sent just before SIGKILL may be recorded just after it on a loaded
    // machine, so the runner's kill time does not separate before from after), and no other
    // robot ever reported standing on that cell after it.
    let killed = fault_time(&outcome, FaultAction::KillAgent(id));
    let (final_ms, final_state) = outcome
        .trace
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::State(s) if s.robot == id => Some((l.t_ms, s.clone())),
            _ => None,
        })
        .next_back()
        .expect("the robot reported before it was killed");
    let before_kill = outcome
        .trace
        .iter()
        .filter(|l| l.t_ms <= killed)
        .filter_map(|l| match &l.event {
            TraceEvent::State(s) if s.robot == id => Some(s.tick),
            _ => None,
        })
        .max()
        .expect("the robot reported before it was killed");
    assert!(final_state.tick <= before_kill + 1, "the dead robot kept going: {final_state:?}");
    let last = final_state.pos;
    assert_ne!(qfleet_common::wire::from_wire_pos(last), outcome.scenario.robots[dead].goal);
    let trespass: Vec<u32> = outcome
        .trace
        .iter()
        .filter(|l| l.t_ms > final_ms)
        .filter_map(|l| match &l.event {
            TraceEvent::State(s) if s.robot != id && s.pos == last => Some(s.robot),
            _ => None,
        })
        .collect();
    assert!(trespass.is_empty(), "robots {trespass:?} reported standing on the dead robot's cell");
    assert_eq!(outcome.ended, Ended::AllArrived);
}

#[test]
fn killed_agent_the_others_finish_around_its_last_cell() {
    // Robot 1 runs down the right side of the ring; at tick 15 it is past the others' routes
    // and a few cells from robot 2's goal at (9,0). (Killed nearer to that goal, robot 2 may
    // wait for good: agents keep clear of every cell a stopped peer could have reached before
    // its token went away, and on a loaded machine that can be two or three cells.)
    assert_others_finish_around_dead_agent(1, 15);
}

#[test]
fn killed_agent_in_a_corridor_the_others_go_round_the_ring() {
    // Robot 2 dies at tick 5 in the left corridor robot 4 needs; the way round is ~30 steps.
    assert_others_finish_around_dead_agent(2, 5);
}

#[test]
fn without_a_coordinator_agents_plan_locally_and_arrive() {
    let (outcome, _dir) = run_hard_4(vec![fault(FaultAction::NoCoordinator, 0)]);
    let r = &outcome.report;
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}");
    assert_eq!(r.windows.planned, 0, "no coordinator ran, so nothing was planned centrally");
    assert!(outcome.trace.iter().all(|l| !matches!(l.event, TraceEvent::Plan(_) | TraceEvent::Heartbeat(_))));
    assert!(
        outcome.trace.iter().any(|l| matches!(l.event, TraceEvent::Intent(_))),
        "agents published no intent"
    );
    assert_valid_motion(&outcome, &[]);
}

#[test]
fn a_restarted_agent_resumes_from_its_last_cell_and_arrives() {
    let (outcome, _dir) =
        run_hard_4(vec![fault(FaultAction::KillAgent(1), 6), fault(FaultAction::RestartAgent(1), 10)]);
    let r = &outcome.report;
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}, run dir {}", outcome.work_dir.display());
    assert_valid_motion(&outcome, &[]);
    // Every agent kept the coordinator's epoch as its floor, the restarted one in the same file.
    let epochs = plan_epochs_after(&outcome, 0.0);
    for id in 1..=4 {
        let path = outcome.work_dir.join(format!("agent-{id}.epoch"));
        let floor = qfleet_agent::epoch_file::read(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(floor.is_some_and(|e| epochs.contains(&e)), "robot {id}: floor {floor:?}, epochs {epochs:?}");
    }
}
