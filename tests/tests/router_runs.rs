//! Multi-process fleet runs in the router topology: every process a Zenoh client of the router
//! the runner keeps up, checked on the robots' own trajectories (outcomes only).

use qfleet_common::scenario::Topology;
use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_tests::process::Binaries;
use qfleet_tests::runner::{self, RunOptions, Source};
use qfleet_tests::trace::{TraceEvent, TraceLine};
use std::collections::BTreeSet;
use std::path::PathBuf;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Ten robots on the 32x32 random map, the first rows of its first scenario file.
fn random_32(agents: usize) -> Source {
    let data = workspace().join("data/mapf");
    Source::MovingAi {
        map: data.join("random-32-32-10.map"),
        scen: data.join("random-32-32-10-random-1.scen"),
        agents,
    }
}

/// When the runner applied `fault` (runner clock, ms), from the trace.
fn fault_time(trace: &[TraceLine], fault: &FaultAction) -> Option<f64> {
    let name = fault.to_string();
    trace.iter().find_map(|l| match &l.event {
        TraceEvent::Fault { action, .. } if *action == name => Some(l.t_ms),
        _ => None,
    })
}

#[test]
fn a_router_fleet_survives_a_killed_and_restarted_coordinator() {
    let dir = tempfile::tempdir().expect("temp dir");
    let faults = vec![
        FaultSection { action: FaultAction::KillCoordinator, tick: 6 },
        FaultSection { action: FaultAction::RestartCoordinator, tick: 14 },
    ];
    let opts = RunOptions {
        tick_ms: Some(100),
        max_ticks: Some(200),
        faults: Some(faults),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        topology: Some(Topology::Router),
        ..RunOptions::default()
    };
    let outcome = runner::run(&random_32(10), &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    let r = &outcome.report;
    assert_eq!(r.topology, "router");
    assert_eq!(r.trajectories.source, "agents", "{:?}", r.trajectories);
    assert!(r.success, "report: {r:?}\nrun dir {}", outcome.work_dir.display());
    assert_eq!((r.agents, r.arrived), (10, 10));
    assert_eq!((r.conflicts.vertex, r.conflicts.swap), (0, 0));
    assert!(r.fallback.agents_switched > 0, "the kill went unnoticed: {r:?}");
    // The router outlives the coordinator: the states of robots still on their way after the
    // kill kept reaching the runner, itself only a client of the router.
    let killed = fault_time(&outcome.trace, &FaultAction::KillCoordinator).expect("the kill was applied");
    let restarted =
        fault_time(&outcome.trace, &FaultAction::RestartCoordinator).expect("the restart was applied");
    let heard: BTreeSet<u32> = outcome
        .trace
        .iter()
        .filter(|l| l.t_ms > killed && l.t_ms < restarted)
        .filter_map(|l| match &l.event {
            TraceEvent::State(s) => Some(s.robot),
            _ => None,
        })
        .collect();
    assert_eq!(heard.len(), 10, "between kill and restart only robots {heard:?} were heard");
    // The new coordinator, a fresh client of the same router, reached the agents.
    let replanned =
        outcome.trace.iter().any(|l| l.t_ms > restarted && matches!(l.event, TraceEvent::Plan(_)));
    assert!(replanned, "the restarted coordinator published no plan: {r:?}");
}

#[test]
fn secured_mode_with_the_router_topology_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let opts = RunOptions {
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        topology: Some(Topology::Router),
        secure: true,
        ..RunOptions::default()
    };
    let err = runner::run(&random_32(2), &opts).err().expect("the combination is refused");
    assert!(err.contains("--secure") && err.contains("router"), "{err}");
    assert!(!dir.path().join("coordinator-0.log").exists(), "a process was started");
}
