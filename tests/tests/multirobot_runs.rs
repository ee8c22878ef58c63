//! Fleet runs with several robots per agent process (`agents_per_process`): the real binaries
//! over Zenoh, each `qfleet-agent --robots` process running K robots on one session, checked on
//! the outcome (arrivals, the executed trajectories from every robot's own file, conflicts).

use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, RunOptions, RunOutcome, Source};
use std::path::PathBuf;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The first `agents` robots of the random 32x32 map's scenario.
fn random_32(agents: usize) -> Source {
    let mapf = workspace().join("data/mapf");
    Source::MovingAi {
        map: mapf.join("random-32-32-10.map"),
        scen: mapf.join("random-32-32-10-random-1.scen"),
        agents,
    }
}

fn run(source: &Source, per_process: usize, faults: Vec<FaultSection>) -> (RunOutcome, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("temp dir");
    let opts = RunOptions {
        tick_ms: Some(100),
        max_ticks: Some(250),
        faults: Some(faults),
        agents_per_process: Some(per_process),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        ..RunOptions::default()
    };
    let outcome = runner::run(source, &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    (outcome, dir)
}

/// Every robot arrived without a conflict, on the robots' own trajectory files, one file per
/// robot, and one stats file per robot whose process was not killed.
fn assert_clean_finish(outcome: &RunOutcome, robots: usize) {
    let r = &outcome.report;
    let shown = format!("report: {r:?}\nrun dir {}", outcome.work_dir.display());
    assert!(r.success, "{shown}");
    assert_eq!((r.agents, r.arrived), (robots, robots), "{shown}");
    assert_eq!((r.conflicts.vertex, r.conflicts.swap), (0, 0), "{shown}");
    assert!(outcome.check.violations.is_empty(), "{}", outcome.check.summary(5));
    assert_eq!(r.trajectories.source, "agents", "{shown}");
    for robot in &outcome.scenario.robots {
        let id = robot.id;
        let trajectory = outcome.work_dir.join(format!("agent-{id}.trajectory.jsonl"));
        assert!(std::fs::metadata(&trajectory).is_ok_and(|m| m.len() > 0), "no {}", trajectory.display());
        if r.processes.process_faults.iter().any(|f| f.stopped.contains(&id)) {
            continue;
        }
        let stats = outcome.work_dir.join(format!("agent-{id}.stats.json"));
        let text = std::fs::read_to_string(&stats).unwrap_or_else(|e| panic!("{}: {e}", stats.display()));
        let json: serde_json::Value = serde_json::from_str(&text).expect("stats JSON");
        assert_eq!(json["robot"], id, "{}", stats.display());
    }
}

#[test]
fn twelve_robots_in_three_processes_ride_out_a_coordinator_restart() {
    let faults = vec![
        FaultSection { action: FaultAction::KillCoordinator, tick: 4 },
        FaultSection { action: FaultAction::RestartCoordinator, tick: 12 },
    ];
    let (outcome, _dir) = run(&random_32(12), 4, faults);
    assert_clean_finish(&outcome, 12);
    let r = &outcome.report;
    assert_eq!((r.processes.agent_processes, r.processes.agents_per_process), (3, 4), "{r:?}");
    assert!(r.processes.process_faults.is_empty(), "{r:?}");
    assert!(outcome.unapplied.is_empty(), "the run ended before the restart: {:?}", outcome.unapplied);
}

/// Processes of [`WHOLE_TRAFFIC_FROM_ROBOTS`] robots, which take every region's traffic on one
/// subscriber and dispatch it themselves and send their robots' states and intents batched,
/// the restarted one too.
#[test]
fn restarting_one_robot_restarts_its_whole_process() {
    let k = qfleet_agent::io::WHOLE_TRAFFIC_FROM_ROBOTS;
    let faults = vec![FaultSection { action: FaultAction::RestartAgent(5), tick: 4 }];
    let (outcome, _dir) = run(&random_32(2 * k), k, faults);
    assert_clean_finish(&outcome, 2 * k);
    let r = &outcome.report;
    assert_eq!(r.processes.agent_processes, 2, "{r:?}");
    assert_eq!(r.processes.process_faults.len(), 1, "{r:?}");
    let first: Vec<u32> = (0..k as u32).collect();
    assert_eq!(
        (r.processes.process_faults[0].robot, r.processes.process_faults[0].stopped.clone()),
        (5, first)
    );
    // The restarted process wrote its robots' stats under the restart's own names.
    for id in 0..k {
        assert!(outcome.work_dir.join(format!("agent-{id}-1.stats.json")).is_file(), "robot {id}");
    }
}
