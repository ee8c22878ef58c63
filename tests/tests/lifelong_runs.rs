//! Lifelong fleets over real Zenoh: the coordinator and agent binaries as processes, robots
//! getting their next errand on arrival for a fixed number of ticks, checked on what the robots
//! did (their trajectories and their own errand reports), through a coordinator kill and
//! restart too.

use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_harness::errands::LifelongReport;
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, Ended, RunOptions, RunOutcome, Source};
use std::collections::BTreeSet;
use std::path::PathBuf;

fn data(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/mapf").join(file)
}

/// Eight robots of the random 32x32 map in two processes, `ticks` ticks of 100 ms.
fn run_lifelong(ticks: u64, faults: Vec<FaultSection>) -> (RunOutcome, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("temp dir");
    let source = Source::MovingAi {
        map: data("random-32-32-10.map"),
        scen: data("random-32-32-10-random-1.scen"),
        agents: 8,
    };
    let opts = RunOptions {
        tick_ms: Some(100),
        lifelong: Some(ticks),
        seed: Some(3),
        agents_per_process: Some(4),
        faults: Some(faults),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        ..RunOptions::default()
    };
    let outcome = runner::run(&source, &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    (outcome, dir)
}

/// Zero conflicts by the trajectories, every errand checked against them, none twice.
fn assert_clean(outcome: &RunOutcome) -> LifelongReport {
    let dir = outcome.work_dir.display();
    assert!(outcome.check.violations.is_empty(), "{}\nrun dir {dir}", outcome.check.summary(10));
    assert_eq!(outcome.ended, Ended::MaxTicks, "a lifelong run ends at its tick; run dir {dir}");
    let lifelong =
        outcome.report.lifelong.clone().unwrap_or_else(|| panic!("no lifelong report; run dir {dir}"));
    assert_eq!(lifelong.errand_violation, None, "run dir {dir}");
    let ids: BTreeSet<u64> = outcome.errands.iter().map(|e| e.id).collect();
    assert_eq!(ids.len(), outcome.errands.len(), "an errand id twice; run dir {dir}");
    for e in outcome.errands.iter().filter(|e| e.done_tick.is_some()) {
        let at = e.done_tick.map(|t| outcome.executed.paths[e.robot][t as usize]);
        assert_eq!(at, Some(e.cell), "errand {} done off its cell; run dir {dir}", e.id);
    }
    assert!(outcome.report.success, "run dir {dir}");
    lifelong
}

#[test]
fn a_lifelong_fleet_does_errand_after_errand_without_a_conflict() {
    let (outcome, _dir) = run_lifelong(200, Vec::new());
    let lifelong = assert_clean(&outcome);
    let m = &lifelong.measures;
    assert!(m.errands_done >= 8, "{lifelong:?}");
    assert_eq!(lifelong.errands_skipped, 0, "{lifelong:?}");
    assert!(m.throughput > 0.0 && m.free_flow_bound > 0.0, "{lifelong:?}");
    assert_eq!(lifelong.idle_ticks.len(), 8);
    // Every robot did more than its first errand: errands keep coming.
    let robots: BTreeSet<usize> =
        outcome.errands.iter().filter(|e| e.done_tick.is_some() && e.id >= 8).map(|e| e.robot).collect();
    assert!(robots.len() >= 4, "robots with a second errand done: {robots:?}");
}

#[test]
fn no_errand_is_lost_or_done_twice_over_a_coordinator_kill_and_restart() {
    let faults = vec![
        FaultSection { action: FaultAction::KillCoordinator, tick: 60 },
        FaultSection { action: FaultAction::RestartCoordinator, tick: 80 },
    ];
    let (outcome, _dir) = run_lifelong(220, faults);
    let lifelong = assert_clean(&outcome);
    let dir = outcome.work_dir.display();
    assert!(outcome.unapplied.is_empty(), "faults not applied; run dir {dir}");
    assert!(outcome.report.fallback.agents_switched > 0, "nobody noticed the kill; run dir {dir}");
    // The restarted coordinator went on after the ids its robots held, learned from their states.
    let restarted = std::fs::read_to_string(outcome.work_dir.join("coordinator-1.stats.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .unwrap_or_else(|| panic!("no stats of the restarted coordinator; run dir {dir}"));
    let skipped = restarted["errands_skipped_at_start"].as_u64().unwrap_or(0);
    assert!(skipped >= 8, "the restarted coordinator began at id {skipped}; run dir {dir}");
    // Errands open at the kill were finished (none lost: the check above), and the restarted
    // coordinator handed out new ones that were done too.
    let done_after = outcome.errands.iter().filter(|e| e.assigned_tick > 90 && e.done_tick.is_some()).count();
    assert!(done_after > 0, "no errand of the restarted coordinator done; run dir {dir}");
    // An id is skipped only if the killed coordinator had sent it and no robot took it, while
    // a robot took a higher one: at most the errands it sent in its last tick.
    assert!(lifelong.errands_skipped <= 2, "{lifelong:?}; run dir {dir}");
}

#[test]
fn an_agent_process_restarted_mid_errand_finishes_the_errands_of_its_robots() {
    let faults = vec![
        FaultSection { action: FaultAction::KillAgent(1), tick: 60 },
        FaultSection { action: FaultAction::RestartAgent(1), tick: 70 },
    ];
    let (outcome, _dir) = run_lifelong(200, faults);
    let dir = outcome.work_dir.display();
    // The restarted agents forgot their errands; the coordinator sent each robot its own again
    // (none lost: assert_clean's check), and they were done.
    let lifelong = assert_clean(&outcome);
    assert!(outcome.unapplied.is_empty(), "faults not applied; run dir {dir}");
    let stats = std::fs::read_to_string(outcome.work_dir.join("coordinator-0.stats.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .unwrap_or_else(|| panic!("no coordinator stats; run dir {dir}"));
    assert!(stats["errands_resumed"].as_u64().unwrap_or(0) > 0, "{stats}; run dir {dir}");
    assert_eq!(lifelong.errands_skipped, 0, "{lifelong:?}");
}
