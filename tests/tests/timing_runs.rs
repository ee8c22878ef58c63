//! The fleet's timing rules with real processes over Zenoh: a non-default `--silence-ms`
//! reaches the coordinator and every agent alike, so when the coordinator freezes the agents
//! give up on it after their silence and grace, and the coordinator, back from the freeze,
//! agrees that they did: it starts a new epoch and gathers them, instead of sending plans to
//! robots that no longer follow its epoch.

use qfleet_common::checker::ViolationKind;
use qfleet_common::protocol::FleetTiming;
use qfleet_common::scenario::Topology;
use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_common::wire::Mode;
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, RunOptions, RunOutcome, Source};
use qfleet_harness::trace::TraceEvent;
use std::path::PathBuf;
use std::time::Duration;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// When the runner applied `action` (runner clock, ms).
fn fault_time(outcome: &RunOutcome, action: FaultAction) -> f64 {
    let name = action.to_string();
    outcome
        .trace
        .iter()
        .find_map(|l| match &l.event {
            TraceEvent::Fault { action, .. } if *action == name => Some(l.t_ms),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{name} was never applied"))
}

/// A coordinator frozen for 10 ticks (1 s) in a fleet with a silence of 150 ms: the agents'
/// hold-out is then 600 ms (silence plus three silences of grace), well under the freeze and
/// under the router's 2 s link lease, so they fall back by the silence rule with the frozen
/// coordinator's token still up. With the default silence (300 ms, a hold-out of 1.2 s) the
/// same freeze is one the agents sit out; a coordinator that took its agents to run on the
/// default would keep its epoch after it, as if they had.
#[test]
fn with_a_short_silence_a_frozen_coordinator_is_left_and_knows_it() {
    let timing = FleetTiming {
        silence: Duration::from_millis(150),
        ..FleetTiming::with_tick(Duration::from_millis(100))
    };
    let freeze = Duration::from_millis(1000);
    assert!(timing.hold_out() < freeze && freeze < FleetTiming::with_tick(timing.tick).hold_out());
    let dir = tempfile::tempdir().expect("temp dir");
    let opts = RunOptions {
        tick_ms: Some(100),
        silence_ms: Some(150),
        max_ticks: Some(200),
        faults: Some(vec![
            FaultSection { action: FaultAction::FreezeCoordinator, tick: 4 },
            FaultSection { action: FaultAction::ResumeCoordinator, tick: 14 },
        ]),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        topology: Some(Topology::Router),
        ..RunOptions::default()
    };
    let source = Source::Toml(workspace().join("scenarios/paper/10x10-hard-4.toml"));
    let outcome = runner::run(&source, &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    let r = &outcome.report;
    let run_dir = outcome.work_dir.display().to_string();
    assert_eq!(outcome.settings.timing, timing, "the runner resolved the fleet's timing");
    assert_eq!((r.agents, r.arrived), (4, 4), "report: {r:?}\nrun dir {run_dir}");
    for v in &outcome.check.violations {
        assert!(
            v.kind == ViolationKind::GoalNotReached,
            "executed run has a violation: {}\nrun dir {run_dir}",
            v.message
        );
    }
    // The agents fell back, each by the heartbeats' silence: the coordinator's token was up.
    assert_eq!(r.fallback.agents_switched, 4, "report: {r:?}\nrun dir {run_dir}");
    for id in 1..=4 {
        let log = outcome.work_dir.join(format!("agent-{id}.log"));
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        assert!(
            text.contains("coordinator silent (no heartbeat for"),
            "{} fell back for another reason, or not at all:\n{text}",
            log.display()
        );
    }
    // The coordinator agrees: back from the freeze it plans in a new epoch, and the robots
    // follow that epoch's windows again.
    let resumed = fault_time(&outcome, FaultAction::ResumeCoordinator);
    let plans: Vec<(f64, u64)> = outcome
        .trace
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::Plan(p) => Some((l.t_ms, p.epoch)),
            _ => None,
        })
        .collect();
    let first_epoch = plans.first().map(|p| p.1).expect("the coordinator planned before the freeze");
    let after: Vec<u64> = plans.iter().filter(|p| p.0 > resumed).map(|p| p.1).collect();
    assert!(
        after.iter().any(|&e| e > first_epoch),
        "after the freeze every plan is of epoch {first_epoch}: the coordinator did not know its agents had left\nrun dir {run_dir}"
    );
    let rejoined = outcome.trace.iter().any(|l| {
        l.t_ms > resumed
            && matches!(&l.event, TraceEvent::State(s) if s.mode == Mode::Centralized && s.plan_window.is_some())
    });
    assert!(rejoined, "no robot followed the coordinator again after the freeze\nrun dir {run_dir}");
}
