//! The `qfleet-agent` command line: reads the robot, opens the Zenoh session and runs the
//! machine under its driver.

use crate::{driver, io, machine};
use clap::Parser;
use qfleet_common::fleet::FleetName;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::mapfile::load_map;
use qfleet_common::planner::PlannerConfig;
use qfleet_common::planner::config::PlannerOverrides;
use qfleet_common::scenario::{Scenario, ScenarioSource};
use qfleet_common::wire::Encoding;
use qfleet_net::regions::RegionGrid;
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// The agent's command line.
#[derive(Parser, Debug)]
#[command(name = "qfleet-agent", version, about = "qfleet agent: one simulated robot of a fleet over Zenoh")]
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
    /// Restart the scenario's robot from cell `x,y` (where it stopped) instead of its start.
    /// The rest of the fleet is still known from the scenario, so the robot keeps clear of peers
    /// it has not heard from yet.
    #[arg(long, value_name = "X,Y", value_parser = parse_pos, conflicts_with = "start")]
    resume_at: Option<Pos>,
    /// This robot's id.
    #[arg(long)]
    robot: u32,
    /// Fleet name: key expressions live under qfleet/{fleet}/.
    #[arg(long, default_value = "default")]
    fleet: FleetName,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Tick length in milliseconds (default: the scenario's [run] tick_ms, else 100).
    #[arg(long)]
    tick_ms: Option<u64>,
    /// Coordinator silence before falling back, in milliseconds (default: three ticks).
    #[arg(long)]
    silence_ms: Option<u64>,
    /// Seed of the local planner.
    #[arg(long)]
    seed: Option<u64>,
    /// Side in cells of the fleet's regions: states go on region keys and the agent hears only
    /// the regions around it, plus every robot's beacon (0: off, every agent hears every state;
    /// default: the scenario's [run] region_size, else 0). Fleet-wide: give every agent the same.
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
    /// Write counters as JSON here when stopping.
    #[arg(long)]
    stats_out: Option<PathBuf>,
    /// Append every state this robot takes (tick, cell, mode: one JSON line each, written as it
    /// happens) to this file: the ground truth of a run, independent of the network. Appended
    /// to, so a restarted agent continues its robot's file.
    #[arg(long, value_name = "FILE")]
    trajectory_out: Option<PathBuf>,
}

fn parse_pos(s: &str) -> Result<Pos, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("`{s}` is not a cell `x,y`"))?;
    let x = x.trim().parse::<u32>().map_err(|e| format!("`{s}`: bad x: {e}"))?;
    let y = y.trim().parse::<u32>().map_err(|e| format!("`{s}`: bad y: {e}"))?;
    Ok(Pos::new(x, y))
}

/// Where the robot starts and must go, on which map (if known locally).
struct RobotSource {
    grid: Option<Grid>,
    start: Pos,
    goal: Pos,
    start_time: u64,
    scenario: Option<Scenario>,
}

fn robot_source(args: &Args) -> Result<RobotSource, String> {
    if let (Some(start), Some(goal)) = (args.start, args.goal) {
        let grid = match &args.map {
            Some(path) => Some(load_map(path).map_err(|e| e.to_string())?),
            None => None,
        };
        return Ok(RobotSource { grid, start, goal, start_time: 0, scenario: None });
    }
    let source =
        ScenarioSource::from_parts(args.scenario.clone(), args.map.clone(), args.scen.clone(), args.agents)
            .map_err(|e| format!("{e} (or --start and --goal)"))?;
    let sc = source.load().map_err(|e| e.to_string())?;
    let spec = sc
        .robot(args.robot)
        .ok_or_else(|| format!("robot {} is not in scenario {}", args.robot, sc.source.display()))?
        .clone();
    // A resumed robot has been in the fleet since before: it is where it stopped, now.
    let (start, start_time) = match args.resume_at {
        Some(cell) => (cell, 0),
        None => (spec.start, spec.start_time),
    };
    Ok(RobotSource { grid: Some(sc.grid.clone()), start, goal: spec.goal, start_time, scenario: Some(sc) })
}

/// The scenario's robots at their start cells and ticks (none without a scenario).
fn fleet_sightings(source: &RobotSource) -> Vec<machine::Sighting> {
    let robots = source.scenario.iter().flat_map(|sc| sc.robots.iter());
    robots.map(|r| machine::Sighting { robot: r.id, cell: r.start, tick: r.start_time }).collect()
}

fn check_cells(grid: &Grid, start: Pos, goal: Pos) -> Result<(), String> {
    for (what, p) in [("start", start), ("goal", goal)] {
        if !grid.is_free(p) {
            return Err(format!("{what} {p} is outside the map or blocked"));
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
    let size =
        args.region_size.or_else(|| source.scenario.as_ref().and_then(|s| s.run.region_size)).unwrap_or(0);
    let default = RegionGrid::with_size(size);
    let radius = args.region_radius.unwrap_or(default.radius);
    let beacon = args.beacon_ticks.unwrap_or_else(|| u64::from(radius.saturating_sub(2).max(1)));
    RegionGrid::new(size, radius, beacon).map_err(|e| format!("--region-radius/--beacon-ticks: {e}"))
}

fn run(args: Args) -> Result<(), String> {
    let source = robot_source(&args)?;
    let regions = region_grid(&args, &source)?;
    let tick_ms =
        args.tick_ms.or_else(|| source.scenario.as_ref().and_then(|s| s.run.tick_ms)).unwrap_or(100);
    if tick_ms == 0 {
        return Err("--tick-ms must be at least 1".into());
    }
    let cfg = planner_config(&source, args.seed)?;
    if let Some(grid) = &source.grid {
        check_cells(grid, source.start, source.goal)?;
    }
    // Opened before the network, so a bad path fails like any other bad input.
    let trajectory = match &args.trajectory_out {
        Some(path) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|e| format!("cannot open {}: {e}", path.display()))?,
        ),
        None => None,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    let keys = FleetKeys::new(&args.fleet);
    let time = qfleet_net::clock::Timebase::new();
    let stats = runtime.block_on(async {
        let session = qfleet_net::config::open(&args.zenoh, Role::Agent).await.map_err(|e| e.to_string())?;
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let subs =
            io::declare(&session, &keys, args.robot, regions, time, tx.clone())
                .await
                .map_err(|e| format!("cannot declare: {e}"))?;
        let fleet = fleet_sightings(&source);
        let grid = match source.grid {
            Some(g) => g,
            None => {
                let g = io::fetch_map(&session, &keys, Duration::from_secs(30)).await?;
                check_cells(&g, source.start, source.goal)?;
                g
            }
        };
        let settings = machine::Settings {
            id: args.robot,
            start: source.start,
            goal: source.goal,
            start_time: source.start_time,
            tick: Duration::from_millis(tick_ms),
            silence: Duration::from_millis(args.silence_ms.unwrap_or(3 * tick_ms)),
            clock_origin_ms: args.clock_origin_ms,
            zid: session.zid().to_string(),
            regions,
            fleet,
        };
        tracing::info!(robot = args.robot, start = %source.start, goal = %source.goal, tick_ms, encoding = %args.encoding, zid = %settings.zid, "agent up");
        let mut agent = machine::Agent::new(settings, Arc::new(grid), cfg);
        let driver = driver::Driver {
            trajectory: std::sync::Mutex::new(trajectory),
            publishers: qfleet_net::payload::Publishers::new(session.clone()),
            keys: keys.clone(),
            encoding: args.encoding,
            time,
            area: tokio::sync::Mutex::new(io::AreaSubscriptions::new(&session, &keys, time, tx)),
        };
        driver.run(&mut agent, rx, qfleet_net::process::shutdown_signal()).await;
        drop(subs);
        let _ = session.close().await;
        Ok::<_, String>(agent.stats())
    })?;
    tracing::info!(
        stalls = stats.stalls,
        late = stats.late_ticks,
        fallback_ticks = stats.ticks_in_fallback,
        "agent stopped"
    );
    if let Some(path) = &args.stats_out {
        stats.write(path)?;
    }
    Ok(())
}
