//! Multi-process fleet runs in the router topologies: every process a Zenoh client of the router
//! the runner keeps up, or of one of two linked routers, checked on the robots' own trajectories
//! (outcomes only).

use qfleet_common::scenario::Topology;
use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_common::wire::Mode;
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, RunOptions, Source};
use qfleet_harness::trace::{TraceEvent, TraceLine};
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

/// Two linked routers, a router per host: the agent processes take them in turn and the
/// coordinator (and the runner's recorder) is a client of the first, so every state, plan and
/// heartbeat of the robots on the second router crosses the link between the two.
#[test]
fn a_fleet_spread_over_two_linked_routers_arrives_without_conflicts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let opts = RunOptions {
        tick_ms: Some(100),
        max_ticks: Some(200),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        topology: Some(Topology::Routers(std::num::NonZeroUsize::new(2).expect("two"))),
        ..RunOptions::default()
    };
    let outcome = runner::run(&random_32(8), &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    let r = &outcome.report;
    assert_eq!((r.topology.as_str(), r.topology_reason.as_str()), ("routers:2", "as given"));
    assert!(r.success, "report: {r:?}\nrun dir {}", outcome.work_dir.display());
    assert_eq!((r.agents, r.arrived), (8, 8));
    assert_eq!((r.conflicts.vertex, r.conflicts.swap), (0, 0));
    assert_eq!(r.trajectories.source, "agents", "{:?}", r.trajectories);
    // The robots on the second router (the odd agent processes) heard the coordinator's clock
    // and followed its plans (a robot knows a tick past 0 only from heartbeats), and their
    // states reached the recorder on the first router.
    let ids: Vec<u32> = outcome.scenario.robots.iter().map(|r| r.id).collect();
    let second: BTreeSet<u32> = ids.iter().skip(1).step_by(2).copied().collect();
    let followed: BTreeSet<u32> = outcome
        .trace
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::State(s)
                if s.mode == Mode::Centralized && s.tick > 0 && second.contains(&s.robot) =>
            {
                Some(s.robot)
            }
            _ => None,
        })
        .collect();
    assert_eq!(followed, second, "robots of the second router that followed plans");
}
