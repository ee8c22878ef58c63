//! The `qfleet-agent` command line: reads the robot (or the robots of `--robots`), opens one
//! Zenoh session and runs each robot's machine under its own driver task.

use crate::epoch_file::{self, EpochFile};
use crate::robots::{self, RobotList};
use crate::{batch, driver, io, machine, stats};
use clap::Parser;
use qfleet_common::fleet::FleetName;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::mapfile::load_map;
use qfleet_common::planner::PlannerConfig;
use qfleet_common::planner::config::PlannerOverrides;
use qfleet_common::protocol::{FleetTiming, TimingFlags};
use qfleet_common::scenario::{Scenario, ScenarioSource};
use qfleet_common::wire::Encoding;
use qfleet_net::regions::{DEFAULT_SIZE, RegionGrid};
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// The agent's command line.
#[derive(Parser, Debug)]
#[command(
    name = "qfleet-agent",
    version,
    about = "qfleet agent: one simulated robot of a fleet over Zenoh (or several, with --robots)"
)]
pub struct Args {
    /// Scenario file (TOML) holding this robot. Alternatively --map/--scen/--agents, or --start/--goal.
    scenario: Option<PathBuf>,
    /// MovingAI map file: with --scen and --agents the robots' source, with --start/--goal the
    /// map (without it the map is fetched from the coordinator).
    #[arg(long, alias = "map-file", conflicts_with = "scenario")]
    map: Option<PathBuf>,
    /// MovingAI scenario file (with --map and --agents).
    #[arg(long, requires_all = ["map", "agents"])]
    scen: Option<PathBuf>,
    /// Number of agents taken from the .scen file.
    #[arg(long, requires = "scen")]
    agents: Option<usize>,
    /// Start cell `x,y` (with --goal; the map comes from --map or the coordinator).
    #[arg(long, value_parser = parse_pos, requires = "goal", conflicts_with_all = ["scenario", "scen"])]
    start: Option<Pos>,
    /// Goal cell `x,y`.
    #[arg(long, value_parser = parse_pos, requires = "start")]
    goal: Option<Pos>,
    /// This robot's id (one robot per process: the default).
    #[arg(long, required_unless_present = "robots", conflicts_with = "robots")]
    robot: Option<u32>,
    /// Run several robots in this one process, sharing one Zenoh session: `A..B` (B excluded),
    /// `A..=B`, or ids `0,3,7` (mixable: `0..4,9`). Each robot keeps its own machine, keys and
    /// liveliness token. The robots come from the scenario (not --start/--goal), and
    /// --stats-out and --trajectory-out must then contain `{id}`.
    #[arg(long, value_name = "IDS", value_parser = robots::parse, conflicts_with_all = ["start", "goal"])]
    robots: Option<RobotList>,
    /// Restart the scenario's robot from cell `x,y` (where it stopped) instead of its start.
    /// The rest of the fleet is still known from the scenario, so the robot keeps clear of peers
    /// it has not heard from yet. With --robots: `ID:X,Y`, once per resumed robot.
    #[arg(long, value_name = "[ID:]X,Y", value_parser = robots::parse_resume, conflicts_with = "start")]
    resume_at: Vec<robots::Resume>,
    /// Fleet name: key expressions live under qfleet/{fleet}/.
    #[arg(long, default_value = "default")]
    fleet: FleetName,
    #[command(flatten)]
    zenoh: ZenohArgs,
    #[command(flatten)]
    impair: qfleet_net::impair::ImpairArgs,
    #[command(flatten)]
    priority: qfleet_net::process::PriorityArgs,
    /// Annealing reads of the robot's own single-robot QUBO in fallback (the scenario's
    /// `[planner] reads` are the coordinator's). The annealer is warm-started from the exact
    /// space-time A* path, which the plan keeps unless annealing beats it, so fewer reads never
    /// make a plan worse than that path; more cost CPU when it is scarcest: a fleet falls back
    /// all at once, and a hundred agents sharing a host then all plan at the same time.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_FALLBACK_READS, value_parser = clap::value_parser!(u64).range(1..))]
    fallback_reads: u64,
    /// Tick length in milliseconds (default: the scenario's [run] tick_ms, else 100).
    #[arg(long)]
    tick_ms: Option<u64>,
    /// Coordinator silence before falling back, in milliseconds (default: the scenario's [run]
    /// silence_ms, else three ticks); with the coordinator's token still up it falls back after
    /// the silence plus a grace of three silences (at most 2 s). Fleet-wide: give the
    /// coordinator the same.
    #[arg(long)]
    silence_ms: Option<u64>,
    /// Seed of the local planner (default: the scenario's [planner] seed, else 1) and of the
    /// injected network impairment (default: 1).
    #[arg(long)]
    seed: Option<u64>,
    /// Side in cells of the fleet's regions: states go on region keys and the agent hears only
    /// the regions around it, and the rest of the fleet through the coordinator's state relay
    /// (or every robot's beacon when no relay comes; 0: off, every agent hears every state;
    /// default: the scenario's [run] region_size, else 4). Fleet-wide: give every agent the same.
    #[arg(long)]
    region_size: Option<u32>,
    /// The agent hears the regions within this many cells of its robot (default: the region
    /// size, at least 3).
    #[arg(long, requires = "region_size")]
    region_radius: Option<u32>,
    /// Ticks between a robot's beacons on the plain key (default: radius - 2; keep it below
    /// radius - 1 or robots wait for far peers).
    #[arg(long, requires = "region_size")]
    beacon_ticks: Option<u64>,
    /// Payload encoding of what this agent publishes.
    #[arg(long, default_value = "bincode")]
    encoding: Encoding,
    /// Wall-clock time (unix ms) of tick 0, for runs without a coordinator.
    #[arg(long)]
    clock_origin_ms: Option<u64>,
    /// Write counters as JSON here when stopping (`{id}` is replaced by the robot id: one file
    /// per robot, required with several robots).
    #[arg(long)]
    stats_out: Option<PathBuf>,
    /// Append every state this robot takes (tick, cell, mode: one JSON line each, written as it
    /// happens) to this file: the ground truth of a run, independent of the network. Appended
    /// to, so a restarted agent continues its robot's file. `{id}` is replaced by the robot id
    /// (required with several robots).
    #[arg(long, value_name = "FILE")]
    trajectory_out: Option<PathBuf>,
    /// Keep the robot's epoch floor in this file: the newest coordinator epoch it took, read at
    /// start (no file: no floor) and rewritten whenever it rises, so a restarted agent never
    /// follows a coordinator older than one it followed before (its peers refuse that one for
    /// good). One floor per robot, not per process: a hosted robot that never took a newer
    /// epoch may still follow an older coordinator; `{id}` is replaced by the robot id
    /// (required with several robots). Give a restarted agent the same path.
    #[arg(long, value_name = "FILE")]
    epoch_file: Option<PathBuf>,
}

fn parse_pos(s: &str) -> Result<Pos, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("`{s}` is not a cell `x,y`"))?;
    let x = x.trim().parse::<u32>().map_err(|e| format!("`{s}`: bad x: {e}"))?;
    let y = y.trim().parse::<u32>().map_err(|e| format!("`{s}`: bad y: {e}"))?;
    Ok(Pos::new(x, y))
}

/// Where one robot starts and must go.
struct RobotPlace {
    id: u32,
    start: Pos,
    goal: Pos,
    start_time: u64,
}

/// The robots this process runs, on which map (if known locally).
struct RobotSource {
    grid: Option<Grid>,
    robots: Vec<RobotPlace>,
    scenario: Option<Scenario>,
}

/// Default of `--fallback-reads`.
pub const DEFAULT_FALLBACK_READS: u64 = 1;

/// A process of one robot plans on one thread: it plans one local window at a time, and the
/// idle workers of a default pool (one per core, in each of a hundred processes on one host)
/// only add threads for the scheduler to wake. The solver's result does not depend on it.
fn one_planning_thread() -> Result<(), String> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .map_err(|e| format!("cannot set up the planning thread: {e}"))
}

/// The ids this process runs: `--robot ID` or `--robots IDS`.
fn robot_ids(args: &Args) -> Result<Vec<u32>, String> {
    match (&args.robots, args.robot) {
        (Some(list), _) => Ok(list.0.clone()),
        (None, Some(id)) => Ok(vec![id]),
        (None, None) => Err("give --robot ID or --robots IDS".into()),
    }
}

fn robot_source(args: &Args, ids: &[u32]) -> Result<RobotSource, String> {
    if let (Some(start), Some(goal), [id]) = (args.start, args.goal, ids) {
        let grid = match &args.map {
            Some(path) => Some(load_map(path).map_err(|e| e.to_string())?),
            None => None,
        };
        let robots = vec![RobotPlace { id: *id, start, goal, start_time: 0 }];
        return Ok(RobotSource { grid, robots, scenario: None });
    }
    let source =
        ScenarioSource::from_parts(args.scenario.clone(), args.map.clone(), args.scen.clone(), args.agents)
            .map_err(|e| format!("{e} (or --start and --goal)"))?;
    let sc = source.load().map_err(|e| e.to_string())?;
    let resume = robots::resume_cells(&args.resume_at, ids)?;
    let missing: Vec<String> =
        ids.iter().filter(|&&id| sc.robot(id).is_none()).map(ToString::to_string).collect();
    match missing.as_slice() {
        [] => {}
        [one] => return Err(format!("robot {one} is not in scenario {}", sc.source.display())),
        many => {
            let shown =
                if many.len() > 10 { format!("{}, ...", many[..10].join(", ")) } else { many.join(", ") };
            return Err(format!(
                "robots {shown} ({} of {}) are not in scenario {} (it has {} robots)",
                many.len(),
                ids.len(),
                sc.source.display(),
                sc.robots.len()
            ));
        }
    }
    let robots = ids
        .iter()
        .filter_map(|&id| sc.robot(id))
        .map(|spec| {
            // A resumed robot has been in the fleet since before: it is where it stopped, now.
            let (start, start_time) = match resume.get(&spec.id) {
                Some(&cell) => (cell, 0),
                None => (spec.start, spec.start_time),
            };
            RobotPlace { id: spec.id, start, goal: spec.goal, start_time }
        })
        .collect();
    Ok(RobotSource { grid: Some(sc.grid.clone()), robots, scenario: Some(sc) })
}

/// The scenario's robots at their start cells and ticks (none without a scenario).
fn fleet_sightings(source: &RobotSource) -> Vec<machine::Sighting> {
    let robots = source.scenario.iter().flat_map(|sc| sc.robots.iter());
    robots.map(|r| machine::Sighting { robot: r.id, cell: r.start, tick: r.start_time }).collect()
}

fn check_cells(grid: &Grid, robots: &[RobotPlace]) -> Result<(), String> {
    for robot in robots {
        for (what, p) in [("start", robot.start), ("goal", robot.goal)] {
            if !grid.is_free(p) {
                return Err(format!("robot {}: {what} {p} is outside the map or blocked", robot.id));
            }
        }
    }
    Ok(())
}

/// The local planner's settings: the same resolution as `plan` and `serve`
/// (`PlannerConfig::resolve`), from the scenario's `[planner]` section when there is one.
fn planner_config(source: &RobotSource, seed: Option<u64>) -> Result<PlannerConfig, String> {
    let overrides = PlannerOverrides { seed, ..PlannerOverrides::default() };
    let section = source.scenario.as_ref().map(|s| s.planner.clone()).unwrap_or_default();
    PlannerConfig::resolve(&section, &overrides).map_err(|e| e.to_string())
}

/// Parse the command line and run the agent.
pub fn main() -> ExitCode {
    let args = Args::parse();
    qfleet_net::process::init_logging();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("qfleet-agent: {e}");
            ExitCode::from(2)
        }
    }
}

/// The fleet's region grid from the command line and the scenario's `[run]` section.
fn region_grid(args: &Args, source: &RobotSource) -> Result<RegionGrid, String> {
    let size = args
        .region_size
        .or_else(|| source.scenario.as_ref().and_then(|s| s.run.region_size))
        .unwrap_or(DEFAULT_SIZE);
    let default = RegionGrid::with_size(size);
    let radius = args.region_radius.unwrap_or(default.radius);
    let beacon = args.beacon_ticks.unwrap_or_else(|| u64::from(radius.saturating_sub(2).max(1)));
    RegionGrid::new(size, radius, beacon).map_err(|e| format!("--region-radius/--beacon-ticks: {e}"))
}

/// One robot's outputs, resolved before the network comes up.
struct RobotFiles {
    trajectory: Option<std::fs::File>,
    stats: Option<PathBuf>,
    epoch: Option<EpochFile>,
}

/// Every robot's stats path and opened trajectory file (so a bad path fails like any other bad
/// input, before the network).
fn robot_files(args: &Args, robots: &[RobotPlace]) -> Result<Vec<RobotFiles>, String> {
    let several = robots.len() > 1;
    robots
        .iter()
        .map(|robot| {
            let stats = match &args.stats_out {
                Some(t) => Some(robots::output_path("--stats-out", t, robot.id, several)?),
                None => None,
            };
            let trajectory = match &args.trajectory_out {
                Some(t) => {
                    let path = robots::output_path("--trajectory-out", t, robot.id, several)?;
                    Some(
                        std::fs::OpenOptions::new()
                            .create(true)
                            .append(true)
                            .open(&path)
                            .map_err(|e| format!("cannot open {}: {e}", path.display()))?,
                    )
                }
                None => None,
            };
            let epoch = match &args.epoch_file {
                Some(t) => {
                    let path = robots::output_path("--epoch-file", t, robot.id, several)?;
                    let floor = epoch_file::read(&path)?;
                    Some(EpochFile::new(path, floor))
                }
                None => None,
            };
            Ok(RobotFiles { trajectory, stats, epoch })
        })
        .collect()
}

/// One robot an agent process hosts: where it starts, its goal, and where its outputs go.
pub struct HostedRobot {
    pub id: u32,
    pub start: Pos,
    pub goal: Pos,
    /// The robot appears (publishes states) from this tick on.
    pub start_time: u64,
    /// Where each executed tick is appended as a JSON line, if anywhere.
    pub trajectory: Option<std::fs::File>,
    /// Where its statistics go when it stops, if anywhere.
    pub stats_out: Option<PathBuf>,
    /// Where its epoch floor is kept (`--epoch-file`), with the floor read at start.
    pub epoch_file: Option<EpochFile>,
}

/// Everything an agent process runs with, resolved once from its flags and its scenario (the
/// network session aside, which the caller opens).
pub struct AgentConfig {
    pub robots: Vec<HostedRobot>,
    /// The map; `None`: fetched from the coordinator's map queryable.
    pub grid: Option<Grid>,
    pub fleet: FleetName,
    pub timing: FleetTiming,
    pub regions: RegionGrid,
    /// The fallback's planner settings.
    pub planner: PlannerConfig,
    /// Where every robot of the fleet was at some tick (see [`machine::AgentSettings::fleet`]).
    pub sightings: Vec<machine::Sighting>,
    /// Unix ms of tick 0, for a fleet without a coordinator.
    pub clock_origin_ms: Option<u64>,
    pub encoding: Encoding,
    pub impairment: qfleet_common::scenario::run::Impairment,
    /// The seed of the impairment's draws.
    pub seed: u64,
}

impl AgentConfig {
    /// Resolve the agent's flags against the scenario or map they name; output files are
    /// opened here, so a bad path fails like any other bad input, before the network.
    pub fn from_args(args: &Args) -> Result<Self, String> {
        let ids = robot_ids(args)?;
        let source = robot_source(args, &ids)?;
        let regions = region_grid(args, &source)?;
        let flags = TimingFlags { tick_ms: args.tick_ms, lead_ms: None, silence_ms: args.silence_ms };
        let timing = FleetTiming::resolve(source.scenario.as_ref(), &flags).map_err(|e| e.to_string())?;
        let mut planner = planner_config(&source, args.seed)?;
        planner.reads = usize::try_from(args.fallback_reads).unwrap_or(usize::MAX);
        if let Some(grid) = &source.grid {
            check_cells(grid, &source.robots)?;
        }
        let files = robot_files(args, &source.robots)?;
        let sightings = fleet_sightings(&source);
        let robots = source
            .robots
            .iter()
            .zip(files)
            .map(|(r, f)| HostedRobot {
                id: r.id,
                start: r.start,
                goal: r.goal,
                start_time: r.start_time,
                trajectory: f.trajectory,
                stats_out: f.stats,
                epoch_file: f.epoch,
            })
            .collect();
        Ok(AgentConfig {
            robots,
            grid: source.grid,
            fleet: args.fleet.clone(),
            timing,
            regions,
            planner,
            sightings,
            clock_origin_ms: args.clock_origin_ms,
            encoding: args.encoding,
            impairment: args.impair.impairment(),
            seed: args.seed.unwrap_or(1),
        })
    }
}

fn run(args: Args) -> Result<(), String> {
    args.priority.apply()?;
    let cfg = AgentConfig::from_args(&args)?;
    if cfg.robots.len() == 1 {
        one_planning_thread()?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    let stats = runtime.block_on(async {
        let session = qfleet_net::config::open(&args.zenoh, Role::Agent).await.map_err(|e| e.to_string())?;
        run_with(cfg, session, qfleet_net::process::shutdown_signal()).await
    })?;
    write_stats(&stats)
}

/// Run an agent process's robots on `session` until `shutdown` completes; returns each
/// robot's statistics with its `stats_out` path. The session is closed at the end.
pub async fn run_with(
    cfg: AgentConfig,
    session: zenoh::Session,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<Vec<(stats::AgentStats, Option<PathBuf>)>, String> {
    let AgentConfig {
        robots,
        grid,
        fleet: fleet_name,
        timing,
        regions,
        planner: cfg,
        sightings: fleet,
        clock_origin_ms,
        encoding,
        impairment,
        seed: impair_seed,
    } = cfg;
    let keys = FleetKeys::new(&fleet_name);
    let time = qfleet_net::clock::Timebase::new();
    // Loss never applies to liveliness changes (see qfleet_net::impair).
    let droppable = |i: &machine::Input| {
        !matches!(i, machine::Input::CoordinatorToken { .. } | machine::Input::PeerToken { .. })
    };
    let mut net = Vec::new();
    // Every robot's subscriptions and token first, so none misses the others' tokens.
    let mut subs = Vec::with_capacity(robots.len());
    let mut inboxes = Vec::with_capacity(robots.len());
    for robot in &robots {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let seed = qfleet_net::impair::process_seed(impair_seed, u64::from(robot.id));
        let counters = Arc::new(qfleet_net::impair::Counters::default());
        // Every subscription, the region ones declared later included, sends through the
        // relay: with regions on, the neighbours' states are what the safety rule reads.
        let impaired = qfleet_net::impair::relay(impairment, seed, time, tx, droppable, counters.clone());
        net.push(counters);
        subs.push(
            io::declare(&session, &keys, robot.id, time, impaired.clone())
                .await
                .map_err(|e| format!("robot {}: cannot declare: {e}", robot.id))?,
        );
        inboxes.push((impaired, rx));
    }
    let everyone = robots.iter().zip(&inboxes).map(|(r, (impaired, _))| (r.id, impaired.clone())).collect();
    let region_hub = io::RegionHub::new(&session, &keys, time, robots.len());
    let shared = io::declare_shared(&session, &keys, regions, time, everyone, region_hub.listeners())
        .await
        .map_err(|e| format!("cannot subscribe to the coordinator and the peers: {e}"))?;
    let places: Vec<RobotPlace> = robots
        .iter()
        .map(|r| RobotPlace { id: r.id, start: r.start, goal: r.goal, start_time: r.start_time })
        .collect();
    let grid = match grid {
        Some(g) => g,
        None => {
            let g = io::fetch_map(&session, &keys, Duration::from_secs(30)).await?;
            check_cells(&g, &places)?;
            g
        }
    };
    let grid = Arc::new(grid);
    let zid = session.zid().to_string();
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let mut tasks = Vec::with_capacity(robots.len());
    let outbox = (robots.len() >= io::WHOLE_TRAFFIC_FROM_ROBOTS).then(|| Arc::new(batch::Outbox::default()));
    // The sender stops after the robots, so their last states go out too.
    let (robots_done, done) = tokio::sync::oneshot::channel::<()>();
    let sender = outbox.clone().map(|outbox| {
        let (publishers, key) = (qfleet_net::payload::Publishers::new(session.clone()), keys.traffic(&zid));
        let agent = zid.clone();
        tokio::spawn(async move {
            let shutdown = async move {
                let _ = done.await;
            };
            outbox.run(&publishers, &key, &agent, encoding, shutdown).await;
        })
    });
    for (robot, (impaired, events)) in robots.into_iter().zip(inboxes) {
        let settings = machine::AgentSettings {
            id: robot.id,
            start: robot.start,
            goal: robot.goal,
            start_time: robot.start_time,
            timing,
            clock_origin_ms,
            zid: zid.clone(),
            regions,
            fleet: fleet.clone(),
            epoch_floor: robot.epoch_file.as_ref().and_then(EpochFile::floor),
        };
        tracing::info!(robot = robot.id, start = %robot.start, goal = %robot.goal, tick_ms = timing.tick.as_millis(), silence_ms = timing.silence.as_millis(), encoding = %encoding, zid = %settings.zid, "agent up");
        let mut agent = machine::Agent::new(settings, grid.clone(), cfg.clone());
        let driver = driver::AgentDriver {
            trajectory: std::sync::Mutex::new(robot.trajectory),
            publishers: qfleet_net::payload::Publishers::new(session.clone()),
            keys: keys.clone(),
            encoding,
            time,
            area: tokio::sync::Mutex::new(io::AreaSubscriptions::new(
                region_hub.clone(),
                robot.id,
                impaired.clone(),
            )),
            outbox: outbox.clone(),
            session: session.clone(),
            events: impaired,
            query_timeout: timing.token_ask_interval(),
            epoch_file: std::sync::Mutex::new(robot.epoch_file),
        };
        let mut stopped = stopped.clone();
        let robot_shutdown = async move {
            let _ = stopped.wait_for(|&s| s).await;
        };
        let stats_path = robot.stats_out;
        tasks.push(tokio::spawn(async move {
            driver.run(&mut agent, events, robot_shutdown).await;
            (agent.stats(), stats_path)
        }));
    }
    shutdown.await;
    let _ = stop.send(true);
    let mut stats = Vec::with_capacity(tasks.len());
    for task in tasks {
        stats.push(task.await.map_err(|e| format!("a robot's task failed: {e}"))?);
    }
    // The robots' last states are in the outbox by now; its task sends them and ends.
    drop(robots_done);
    if let Some(sender) = sender {
        sender.await.map_err(|e| format!("the batch sender failed: {e}"))?;
    }
    drop(subs);
    drop(shared);
    drop(region_hub);
    let _ = session.close().await;
    for ((stats, _), counters) in stats.iter_mut().zip(&net) {
        stats.net_samples_dropped = counters.dropped.load(std::sync::atomic::Ordering::Relaxed);
        stats.net_samples_delayed = counters.delayed.load(std::sync::atomic::Ordering::Relaxed);
    }
    Ok(stats)
}

/// Logs how each robot fared and writes its `--stats-out` file; every robot's file is
/// attempted, the first failure is returned.
fn write_stats(all: &[(stats::AgentStats, Option<PathBuf>)]) -> Result<(), String> {
    let mut first_error = None;
    for (stats, path) in all {
        tracing::info!(
            robot = stats.robot,
            stalls = stats.stalls,
            late = stats.late_ticks,
            fallback_ticks = stats.ticks_in_fallback,
            "agent stopped"
        );
        if let Some(path) = path
            && let Err(e) = stats.write(path)
        {
            first_error.get_or_insert(e);
        }
    }
    first_error.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(extra: &[&str]) -> Result<AgentConfig, String> {
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/10x10-hard-4-restart.toml");
        let args = Args::try_parse_from(["qfleet-agent", scenario].iter().chain(extra))
            .map_err(|e| e.to_string())?;
        AgentConfig::from_args(&args)
    }

    fn floors(cfg: &AgentConfig) -> Vec<Option<u64>> {
        cfg.robots.iter().map(|r| r.epoch_file.as_ref().and_then(EpochFile::floor)).collect()
    }

    #[test]
    fn the_epoch_file_is_read_at_start_one_per_robot() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let one = dir.path().join("agent-1.epoch");
        let path = one.display().to_string();
        let cfg = config(&["--robot", "1", "--epoch-file", &path]).expect("no file yet: no floor");
        assert_eq!(floors(&cfg), [None]);
        epoch_file::write(&one, 1_700_000_000_123).expect("written");
        let cfg = config(&["--robot", "1", "--epoch-file", &path]).expect("a floor");
        assert_eq!(floors(&cfg), [Some(1_700_000_000_123)]);
        let template = dir.path().join("agent-{id}.epoch").display().to_string();
        let cfg = config(&["--robots", "1,2", "--epoch-file", &template]).expect("one file per robot");
        assert_eq!(floors(&cfg), [Some(1_700_000_000_123), None]);
        let e = config(&["--robots", "1,2", "--epoch-file", &path]).err().expect("one file for two");
        assert!(e.contains("{id}"), "{e}");
    }

    #[test]
    fn a_garbled_epoch_file_stops_the_agent_naming_the_file() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().join("agent-1.epoch");
        std::fs::write(&path, "half a numb").expect("written");
        let shown = path.display().to_string();
        let e = config(&["--robot", "1", "--epoch-file", &shown]).err().expect("garbage refused");
        assert!(e.contains(&shown) && e.contains("not an epoch"), "{e}");
    }
}
