//! A whole fleet in one process: the coordinator's and the agents' library entry points
//! (`run_with(config, session, shutdown)`) over real Zenoh sessions on loopback, no binaries.
//! The robots' trajectory files say when they are home; the run is then stopped and checked
//! from what the robots did.

use qfleet_agent::cli::{AgentConfig, HostedRobot};
use qfleet_agent::machine::Sighting;
use qfleet_common::checker;
use qfleet_common::fleet::FleetName;
use qfleet_common::protocol::{FleetTiming, TimingFlags};
use qfleet_common::scenario::{FleetPlanner, Scenario};
use qfleet_common::wire::{Encoding, Mode, StateMsg, decode};
use qfleet_coordinator::serve::{CoordinatorConfig, planner_config, run_with};
use qfleet_harness::trace::{self, TraceEvent, TraceLine, TrackedRobot};
use qfleet_net::regions::RegionGrid;
use qfleet_net::{Role, ZenohArgs};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every state a robot recorded, in order.
fn states(path: &Path) -> Vec<StateMsg> {
    let text = std::fs::read(path).unwrap_or_default();
    text.split(|&b| b == b'\n')
        .filter(|l| !l.is_empty())
        .filter_map(|l| decode(l, Encoding::Json).ok())
        .collect()
}

fn home(path: &Path) -> bool {
    states(path).last().is_some_and(|s| s.mode == Mode::Arrived && s.pos == s.goal)
}

#[test]
fn a_fleet_runs_in_one_process_from_the_library_entry_points() {
    let scenario = Scenario::load(&workspace().join("scenarios/paper/10x10-hard-4.toml")).expect("scenario");
    let dir = tempfile::tempdir().expect("temp dir");
    let fleet: FleetName = format!("in-process-{}", std::process::id()).parse().expect("fleet name");
    let timing = FleetTiming::resolve(Some(&scenario), &TimingFlags::default()).expect("timing");
    let planner_cfg = planner_config(&scenario.planner, Some(1)).expect("planner settings");
    let port = qfleet_harness::process::free_port().expect("a free port");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let coordinator = CoordinatorConfig {
        scenario: scenario.clone(),
        planner_cfg: planner_cfg.clone(),
        planner: FleetPlanner::Living,
        timing,
        expect: scenario.robots.len(),
        epoch: None,
        tasks: None,
        fleet: fleet.clone(),
        impairment: Default::default(),
        seed: 1,
    };
    let trajectory = |id: u32| dir.path().join(format!("robot-{id}.jsonl"));
    let robots: Vec<HostedRobot> = scenario
        .robots
        .iter()
        .map(|r| HostedRobot {
            id: r.id,
            start: r.start,
            goal: r.goal,
            start_time: r.start_time,
            trajectory: Some(std::fs::File::create(trajectory(r.id)).expect("trajectory file")),
            stats_out: None,
            epoch_file: None,
        })
        .collect();
    let agents = AgentConfig {
        robots,
        grid: Some(scenario.grid.clone()),
        fleet,
        timing,
        regions: RegionGrid::off(),
        planner: planner_cfg,
        sightings: scenario
            .robots
            .iter()
            .map(|r| Sighting { robot: r.id, cell: r.start, tick: r.start_time })
            .collect(),
        clock_origin_ms: None,
        encoding: Encoding::default(),
        impairment: Default::default(),
        seed: 1,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
    let paths: Vec<PathBuf> = scenario.robots.iter().map(|r| trajectory(r.id)).collect();
    let (coordinator_stats, agent_stats) = runtime.block_on(async {
        let listen = ZenohArgs { listen: vec![endpoint.clone()], ..ZenohArgs::default() };
        let connect = ZenohArgs { connect: vec![endpoint], ..ZenohArgs::default() };
        let c_session =
            qfleet_net::config::open(&listen, Role::Coordinator).await.expect("coordinator session");
        let a_session = qfleet_net::config::open(&connect, Role::Agent).await.expect("agent session");
        let (stop_c, stopped_c) = tokio::sync::oneshot::channel::<()>();
        let (stop_a, stopped_a) = tokio::sync::oneshot::channel::<()>();
        let c = tokio::spawn(run_with(coordinator, c_session, async move {
            let _ = stopped_c.await;
        }));
        let a = tokio::spawn(qfleet_agent::cli::run_with(agents, a_session, async move {
            let _ = stopped_a.await;
        }));
        let started = Instant::now();
        while !paths.iter().all(|p| home(p)) && started.elapsed() < Duration::from_secs(120) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let _ = stop_a.send(());
        let agent_stats = a.await.expect("agent task").expect("agents ran");
        let _ = stop_c.send(());
        let coordinator_stats = c.await.expect("coordinator task").expect("coordinator ran");
        (coordinator_stats, agent_stats)
    });
    assert!(agent_stats.iter().all(|(s, _)| s.arrived), "every robot home: {agent_stats:?}");
    assert!(coordinator_stats.windows_planned > 0, "the coordinator planned the fleet");
    assert_eq!(agent_stats.iter().map(|(s, _)| s.ticks_in_fallback).sum::<u64>(), 0, "nobody fell back");
    // Checked from what the robots did.
    let lines: Vec<TraceLine> = scenario
        .robots
        .iter()
        .flat_map(|r| states(&trajectory(r.id)))
        .map(|s| TraceLine { t_ms: 0.0, event: TraceEvent::State(s) })
        .collect();
    let tracked: Vec<TrackedRobot> =
        scenario.robots.iter().map(|r| TrackedRobot { id: r.id, start: r.start }).collect();
    let executed = trace::rebuild(&lines, &tracked);
    let report = checker::check(&scenario.grid, &scenario.starts(), &scenario.goals(), &executed.paths);
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    let finals: Vec<_> = executed.paths.iter().filter_map(|p| p.last().copied()).collect();
    assert_eq!(finals, scenario.goals());
}
