//! Multi-process fleet runs under an injected network impairment (every sample each process
//! receives delayed 40 ms ± 40 ms, so reordered, and 5% of them dropped) and a stalled agent
//! (SIGSTOP, then SIGCONT): outcomes only, on the robots' own trajectories.

use qfleet_common::grid::Pos;
use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, Ended, RunOptions, Source};
use std::collections::HashMap;
use std::path::PathBuf;

fn random_32(agents: usize) -> Source {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/mapf");
    Source::MovingAi {
        map: data.join("random-32-32-10.map"),
        scen: data.join("random-32-32-10-random-1.scen"),
        agents,
    }
}

/// Vertex conflicts, swaps and jumps (more than one cell in a tick) in executed paths, as text.
fn violations(paths: &[Vec<Pos>], ids: &[u32]) -> Vec<String> {
    let mut found = Vec::new();
    let len = paths.iter().map(Vec::len).max().unwrap_or(0);
    // A robot whose path ended stays on its last cell.
    let at = |r: usize, t: usize| paths[r].get(t).or(paths[r].last()).copied();
    for t in 0..len {
        let mut cells: HashMap<Pos, u32> = HashMap::new();
        for (r, &id) in ids.iter().enumerate() {
            let Some(here) = at(r, t) else { continue };
            if let Some(other) = cells.insert(here, id) {
                found.push(format!("tick {t}: robots {other} and {id} both on {here}"));
            }
            if t == 0 {
                continue;
            }
            let Some(before) = at(r, t - 1) else { continue };
            if before.manhattan(here) > 1 {
                found.push(format!("tick {t}: robot {id} jumped from {before} to {here}"));
            }
            for (q, &other) in ids.iter().enumerate().take(r) {
                if at(q, t - 1) == Some(here) && at(q, t) == Some(before) && before != here {
                    found.push(format!("tick {t}: robots {other} and {id} swapped {before} and {here}"));
                }
            }
        }
    }
    found
}

/// Eight robots; every process receives its samples 0 to 80 ms late and loses 5% of them, and
/// robot 2's agent is stopped for ten ticks (its Zenoh links time out, the coordinator and its
/// peers see its token go, it misses nine ticks and resumes). Before the relay kept liveliness
/// changes in order, the stalled agent's reconnection handed on a peer's "gone" after its "back",
/// so the robot took a live peer for stopped for good and never moved past it.
#[test]
fn a_fleet_under_delay_loss_and_a_frozen_agent_arrives_without_a_conflict() {
    let dir = tempfile::tempdir().expect("temp dir");
    let frozen = 2;
    let faults = vec![
        FaultSection { action: FaultAction::FreezeAgent(frozen), tick: 6 },
        FaultSection { action: FaultAction::ResumeAgent(frozen), tick: 16 },
    ];
    let opts = RunOptions {
        tick_ms: Some(100),
        // The robots need about 60 ticks; the cap leaves room for a loaded machine.
        max_ticks: Some(600),
        faults: Some(faults),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        net_delay: Some((40, 40)),
        net_loss: Some(0.05),
        ..RunOptions::default()
    };
    let outcome = runner::run(&random_32(8), &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    let r = &outcome.report;
    let shown = format!("{r:?}\nrun dir {}", outcome.work_dir.display());
    assert!(outcome.unapplied.is_empty(), "faults not applied: {:?}\n{shown}", outcome.unapplied);
    assert_eq!(r.trajectories.source, "agents", "{shown}");

    // Ground truth: the robots' own trajectories.
    let ids: Vec<u32> = outcome.scenario.robots.iter().map(|s| s.id).collect();
    let paths = &outcome.executed.paths;
    assert_eq!(paths.len(), 8, "{shown}");
    let bad = violations(paths, &ids);
    assert!(bad.is_empty(), "{}\n{shown}", bad.join("\n"));
    for (spec, path) in outcome.scenario.robots.iter().zip(paths) {
        assert_eq!(path.first(), Some(&spec.start), "robot {} did not start on its start: {shown}", spec.id);
        assert_eq!(path.last(), Some(&spec.goal), "robot {} did not arrive: {shown}", spec.id);
    }
    assert_eq!(outcome.ended, Ended::AllArrived, "{shown}");
    // The report agrees with the trajectories.
    assert!(r.success, "{shown}\n{}", outcome.check.summary(10));
    assert_eq!((r.agents, r.arrived), (8, 8), "{shown}");
    assert_eq!((r.conflicts.vertex, r.conflicts.swap), (0, 0), "{shown}");

    // The report says what was injected, and that it did something.
    assert_eq!((r.network.delay_ms, r.network.jitter_ms, r.network.loss), (40, 40, 0.05));
    assert!(r.network.samples_delayed > 0 && r.network.samples_dropped > 0, "{shown}");
    assert_eq!(r.freezes.count, 1);
    assert_eq!(r.freezes.ticks_by_robot.get(&frozen), Some(&10), "{shown}");
    // The frozen robot executed no tick while stopped: those ticks are late, not caught up.
    assert!(r.late_ticks > 0, "the freeze left no late ticks: {shown}");
    assert!(r.stalls > 0, "{shown}");
    assert!(r.trajectories.missed_ticks_by_robot.contains_key(&frozen), "{shown}");
}
