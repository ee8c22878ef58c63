//! Multi-process fleet runs under an injected network impairment (every sample each process
//! receives delayed 40 ms ± 40 ms, so reordered, and 5% of them dropped) and a stalled agent
//! (SIGSTOP, then SIGCONT): outcomes only, on the robots' own trajectories.

use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_tests::process::Binaries;
use qfleet_tests::runner::{self, RunOptions, Source};
use std::path::PathBuf;

fn random_32(agents: usize) -> Source {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/mapf");
    Source::MovingAi {
        map: data.join("random-32-32-10.map"),
        scen: data.join("random-32-32-10-random-1.scen"),
        agents,
    }
}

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
        max_ticks: Some(250),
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
    assert_eq!(r.trajectories.source, "agents", "{shown}");
    assert!(r.success, "{shown}\n{}", outcome.check.summary(10));
    assert_eq!((r.agents, r.arrived), (8, 8), "{shown}");
    assert_eq!((r.conflicts.vertex, r.conflicts.swap), (0, 0), "{shown}");
    // The report says what was injected, and that it did something.
    assert_eq!((r.network.delay_ms, r.network.jitter_ms, r.network.loss), (40, 40, 0.05));
    assert!(r.network.samples_delayed > 0 && r.network.samples_dropped > 0, "{shown}");
    assert_eq!(r.freezes.count, 1);
    assert_eq!(r.freezes.ticks_by_robot.get(&frozen), Some(&10), "{shown}");
    // The frozen robot lost ticks: it executed none while stopped.
    assert!(
        r.stalls + r.late_ticks > 0 || r.trajectories.missed_ticks_by_robot.contains_key(&frozen),
        "the freeze left no trace: {shown}"
    );
    // No robot jumps after its stall: one cell at most per tick (the checker's `jump`, counted
    // in `success` above, made explicit for the frozen robot).
    let index = outcome.scenario.robots.iter().position(|s| s.id == frozen).expect("robot in scenario");
    let path = &outcome.executed.paths[index];
    for (t, step) in path.windows(2).enumerate() {
        let d = step[0].x.abs_diff(step[1].x) + step[0].y.abs_diff(step[1].y);
        assert!(d <= 1, "robot {frozen} moved {d} cells from tick {t} to {}: {shown}", t + 1);
    }
}
