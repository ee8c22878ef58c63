//! `qfleet-coordinator serve`: the fleet coordinator over Zenoh.
//!
//! This file owns the command line and start-up; the coordinator itself is split by concern:
//! [`machine`] (every decision, as a pure state machine), [`fleet`] (membership and
//! prediction), [`errands`] (a lifelong fleet's errands), [`pipeline`] (planning a window against a deadline), [`io`] (Zenoh
//! subscriptions and the map queryable), [`node`] (the driver that feeds the machine) and
//! [`stats`] (what `--stats-out` records).

pub mod errands;
pub mod fleet;
pub mod io;
pub mod machine;
pub mod node;
pub mod pipeline;
pub mod stats;

use pipeline::WindowPlanner;
use qfleet_common::distance::DistanceCache;
use qfleet_common::fleet::FleetName;
use qfleet_common::lifelong::{self, tasks::TaskStream};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::planner::config::PlannerOverrides;
use qfleet_common::protocol::{FleetTiming, TimingFlags};
use qfleet_common::scenario::FleetPlanner;
use qfleet_common::scenario::PlannerSection;
use qfleet_common::scenario::tasks::TaskSource;
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct ServeArgs {
    #[command(flatten)]
    pub source: crate::source::ScenarioSource,
    /// Fleet name: key expressions live under qfleet/{fleet}/.
    #[arg(long, default_value = "default")]
    pub fleet: FleetName,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub impair: qfleet_net::impair::ImpairArgs,
    #[command(flatten)]
    pub priority: qfleet_net::process::PriorityArgs,
    /// Tick length in milliseconds (default: the scenario's [run] tick_ms, else 100).
    #[arg(long)]
    pub tick_ms: Option<u64>,
    /// How long before its start a window must be published, in milliseconds (default: the
    /// scenario's [run] lead_ms, else tick/5).
    #[arg(long)]
    pub lead_ms: Option<u64>,
    /// The agents' `--silence-ms`, the coordinator silence after which they start to give up on
    /// it (default: the scenario's [run] silence_ms, else three ticks). Give the coordinator the
    /// agents' value: a stall of its loop longer than their hold-out (silence plus grace) was a
    /// freeze for them, and it then starts a new epoch.
    #[arg(long)]
    pub silence_ms: Option<u64>,
    /// Planner seed (default: the scenario's [planner] seed, else 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// How the windows are planned (`[run] window_planner`; default: rolling with --lifelong,
    /// else living).
    #[arg(long = "window-planner", alias = "planner", value_enum)]
    pub planner: Option<FleetPlanner>,
    /// Robots that must be seen before tick 0 (default: the scenario's robots starting at 0).
    #[arg(long)]
    pub expect: Option<usize>,
    /// Epoch of this coordinator (default: unix time in ms); agents ignore older epochs.
    #[arg(long)]
    pub epoch: Option<u64>,
    /// A lifelong fleet: hand each robot its next errand when it finishes one (the scenario's
    /// goals are only where the robots head before their first errand comes).
    #[arg(long)]
    pub lifelong: bool,
    /// Errands from this MovingAI .scen file's goal columns, in order (default: the scenario's
    /// [tasks], else uniformly random free cells seeded by --seed, as `plan --lifelong`).
    #[arg(long, value_name = "FILE", requires = "lifelong")]
    pub tasks: Option<PathBuf>,
    /// Write counters and per-window latencies as JSON here when stopping.
    #[arg(long)]
    pub stats_out: Option<PathBuf>,
}

/// The planner settings: defaults, then the scenario's [planner] section, then flags
/// (`PlannerConfig::resolve`, the same as `plan`).
pub fn planner_config(section: &PlannerSection, seed: Option<u64>) -> Result<PlannerConfig, String> {
    PlannerConfig::resolve(section, &PlannerOverrides { seed, ..PlannerOverrides::default() })
        .map_err(|e| e.to_string())
}

/// The errands of `--lifelong`: `--tasks`, else the scenario's `[tasks]`, else random free
/// cells seeded as `plan --lifelong` seeds them, so both runs hand out the same stream.
fn task_stream(args: &ServeArgs, scenario: &qfleet_common::scenario::Scenario) -> Result<TaskStream, String> {
    let region = lifelong::region(&scenario.grid, &scenario.starts())
        .map_err(|e| format!("{}: {e}", scenario.source.display()))?;
    let source = match (&args.tasks, &scenario.tasks) {
        (Some(file), _) => TaskSource::Scen(file.clone()),
        (None, Some(section)) => section.source.clone(),
        (None, None) => TaskSource::Random { seed: None },
    };
    let seed = args.seed.or(scenario.planner.seed).unwrap_or(0);
    TaskStream::from_source(&source, &scenario.grid, &region, seed).map_err(|e| e.to_string())
}

pub fn run(args: ServeArgs) -> ExitCode {
    qfleet_net::process::init_logging();
    match serve(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("qfleet-coordinator serve: {e}");
            ExitCode::from(2)
        }
    }
}

/// Everything a coordinator runs with, resolved once from its flags and its scenario (the
/// network session aside, which the caller opens).
pub struct CoordinatorConfig {
    pub scenario: qfleet_common::scenario::Scenario,
    pub planner_cfg: PlannerConfig,
    pub planner: FleetPlanner,
    pub timing: FleetTiming,
    /// Robots that must be seen before tick 0.
    pub expect: usize,
    /// This coordinator's epoch (default: unix time in ms when it starts).
    pub epoch: Option<u64>,
    /// A lifelong fleet's errands.
    pub tasks: Option<TaskStream>,
    pub fleet: FleetName,
    pub impairment: qfleet_common::scenario::run::Impairment,
    /// The seed of the impairment's draws.
    pub seed: u64,
}

impl CoordinatorConfig {
    /// Resolve `serve`'s flags against the scenario they name (defaults, then the scenario,
    /// then the flags).
    pub fn from_args(args: &ServeArgs) -> Result<Self, String> {
        let scenario = args.source.load().map_err(|e| e.to_string())?;
        let planner_cfg = planner_config(&scenario.planner, args.seed)?;
        let flags = TimingFlags { tick_ms: args.tick_ms, lead_ms: args.lead_ms, silence_ms: args.silence_ms };
        let timing = FleetTiming::resolve(Some(&scenario), &flags).map_err(|e| e.to_string())?;
        let expect =
            args.expect.unwrap_or_else(|| scenario.robots.iter().filter(|r| r.start_time == 0).count());
        let tasks = if args.lifelong { Some(task_stream(args, &scenario)?) } else { None };
        Ok(CoordinatorConfig {
            scenario,
            planner_cfg,
            planner: args.planner.unwrap_or(if args.lifelong {
                FleetPlanner::Rolling
            } else {
                FleetPlanner::Living
            }),
            timing,
            expect,
            epoch: args.epoch,
            tasks,
            fleet: args.fleet.clone(),
            impairment: args.impair.impairment(),
            seed: args.seed.unwrap_or(1),
        })
    }
}

fn serve(args: ServeArgs) -> Result<(), String> {
    args.priority.apply()?;
    let cfg = CoordinatorConfig::from_args(&args)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    let stats = runtime.block_on(async {
        let session =
            qfleet_net::config::open(&args.zenoh, Role::Coordinator).await.map_err(|e| e.to_string())?;
        run_with(cfg, session, qfleet_net::process::shutdown_signal()).await
    })?;
    if let Some(path) = &args.stats_out {
        stats.write(path)?;
    }
    Ok(())
}

/// Run a coordinator on `session` until `shutdown` completes; returns its statistics. The
/// session is closed at the end.
pub async fn run_with(
    cfg: CoordinatorConfig,
    session: zenoh::Session,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<stats::CoordinatorStats, String> {
    let CoordinatorConfig {
        scenario,
        planner_cfg: cfg,
        planner: kind,
        timing,
        expect,
        epoch,
        tasks,
        fleet,
        impairment,
        seed,
    } = cfg;
    let grid = Arc::new(scenario.grid.clone());
    // BFS tables for every known goal now, so the first window does not pay for them.
    let distances = Arc::new(DistanceCache::new());
    for robot in &scenario.robots {
        distances.to_goal(&grid, robot.goal);
    }
    let time = qfleet_net::clock::Timebase::new();
    let planner = WindowPlanner {
        grid: grid.clone(),
        distances: distances.clone(),
        cfg: cfg.clone(),
        kind,
        walled: Arc::default(),
        time,
    };
    let members = fleet::RobotBook::new(scenario.robots.iter().map(|r| r.id), timing.staleness());
    let keys = FleetKeys::new(&fleet);
    let net = Arc::new(qfleet_net::impair::Counters::default());
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    // The coordinator's draws: member id u32::MAX + 1, beside every robot id.
    let seed = qfleet_net::impair::process_seed(seed, 1 << 32);
    let droppable = |i: &machine::Input| !matches!(i, machine::Input::Token { .. });
    let tx = qfleet_net::impair::relay(impairment, seed, time, tx, droppable, net.clone());
    let subs = io::declare(&session, &keys, &grid, time, tx.clone())
        .await
        .map_err(|e| format!("cannot declare: {e}"))?;
    let settings = machine::CoordinatorSettings {
        timing,
        expect,
        epoch: epoch.unwrap_or_else(qfleet_net::clock::unix_ms_now),
        commit: cfg.commit,
        window: cfg.window,
        scenario_robots: scenario.robots.clone(),
        zid: session.zid().to_string(),
    };
    tracing::info!(
        %fleet, robots = scenario.robots.len(), expect, tick_ms = timing.tick.as_millis(), lead_ms = timing.lead.as_millis(),
        silence_ms = timing.silence.as_millis(), planner = ?kind,
        zid = %settings.zid, "coordinator up: {}", scenario.name
    );
    let mut coordinator = machine::Coordinator::new(time.now(), grid.clone(), distances, members, settings);
    if let Some(stream) = tasks {
        coordinator.set_errands(errands::Errands::new(stream));
    }
    let living = planner.clone();
    let refiner = living.start_refiner(timing.tick * cfg.commit.max(1) as u32);
    let driver = node::CoordinatorDriver {
        publishers: qfleet_net::payload::Publishers::new(session.clone()),
        keys,
        planner,
        time,
        session: session.clone(),
        events: tx,
        query_timeout: timing.token_ask_interval(),
    };
    driver.run(&mut coordinator, rx, shutdown).await;
    drop(refiner);
    let mut stats = coordinator.stats().clone();
    if let Some(l) = living.living_stats() {
        living_stats_into(&l, &mut stats);
    }
    drop(subs);
    let _ = session.close().await;
    stats.net_samples_dropped = net.dropped.load(std::sync::atomic::Ordering::Relaxed);
    stats.net_samples_delayed = net.delayed.load(std::sync::atomic::Ordering::Relaxed);
    tracing::info!(windows = stats.windows_planned, missed = stats.missed_deadlines, "coordinator stopped");
    Ok(stats)
}

/// The living plan's statistics into the coordinator's.
fn living_stats_into(l: &qfleet_common::planner::LivingStats, s: &mut stats::CoordinatorStats) {
    s.living_soc_start = l.soc_start;
    s.living_soc_end = l.soc_end;
    s.living_adopted = l.adopted;
    s.living_dropped = l.dropped;
    s.living_improved_soc = l.improved_soc;
    s.qubo_improved_soc = l.qubo_improved_soc;
    let by_cause = |counts: [u64; 5]| {
        qfleet_common::planner::REPLAN_CAUSES
            .iter()
            .zip(counts)
            .map(|(cause, n)| (cause.to_string(), n))
            .collect()
    };
    s.replans = by_cause(l.replans);
    s.living_repairs = by_cause(l.repairs);
    s.living_repaired_robots = l.repaired_robots;
    s.living_repair_qubo_soc = l.repair_qubo_soc;
}
