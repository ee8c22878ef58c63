//! The `qfleet-scenario` command line: run scripted multi-process fleet scenarios, studies and
//! simulated seeds, parsed once here and handed to the [`crate::runner`], [`crate::study`] and
//! the `qfleet_sim` simulator.

use crate::runner::{self, INTERRUPTED, RunOptions};
use crate::study::{self, StudyOptions};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand};
use qfleet_common::fleet::FleetName;
use qfleet_common::render::{RunDrawing, save_run};
use qfleet_common::scenario::run::{FAULT_ACTIONS, FaultSection};
use qfleet_common::scenario::{FleetPlanner, ScenarioArgs, Topology};
use qfleet_common::wire::Mode;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

#[derive(Parser)]
#[command(
    name = "qfleet-scenario",
    version,
    about = "Run a fleet scenario with real coordinator and agent processes, inject faults, measure"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and report.
    Run(Box<RunArgs>),
    /// Run scenarios x modes x seeds and write a Markdown table, a CSV and an SVG plot.
    Study(StudyArgs),
    /// Create a secured fleet's credentials: a CA, one folder per member, the access policy.
    Credentials(CredentialsArgs),
    /// Deterministic simulation of the fleet protocol over many seeds (no processes, no Zenoh).
    Simulate(SimulateArgs),
}

#[derive(Args)]
struct CredentialsArgs {
    /// Fleet name the access policy is written for.
    #[arg(long)]
    fleet: String,
    /// Robot ids: a comma-separated list of ids and inclusive ranges, e.g. 0-9,12.
    #[arg(long)]
    robots: String,
    /// Output folder (ca/, coordinator/, robot-{id}/, observer/).
    #[arg(long = "out-dir", alias = "out", value_name = "DIR")]
    out: PathBuf,
    /// Subject alternative name of every member certificate (repeatable; default: localhost,
    /// 127.0.0.1 and ::1). Give the host names or addresses the members are reached at.
    #[arg(long = "name", value_name = "HOST")]
    names: Vec<String>,
}

#[derive(Args)]
struct SimulateArgs {
    /// Instead of random seeds: replay this scenario file's map, robots and faults under
    /// simulated timing, once per seed, each seed drawing only the network (latency, jitter,
    /// loss, duplication) and the planner's delays.
    #[arg(value_name = "SCENARIO.toml", conflicts_with = "map")]
    scenario: Option<PathBuf>,
    /// Number of seeds to run.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Threads (the result does not depend on it; default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Instead of random seeds: simulate this MovingAI map's fleet (with --scen and --agents)
    /// once, without faults, and print what the agents received (a traffic measurement).
    #[arg(long, requires_all = ["scen", "agents"])]
    map: Option<PathBuf>,
    /// MovingAI scenario file of --map.
    #[arg(long, requires = "map")]
    scen: Option<PathBuf>,
    /// Robots taken from --scen.
    #[arg(long, requires = "map")]
    agents: Option<usize>,
    /// Region side in cells for --map (0: regions off).
    #[arg(long, default_value_t = qfleet_net::regions::DEFAULT_SIZE, requires = "map")]
    region_size: u32,
    /// With --map: kill the coordinator at this tick, for good, so the fleet finishes in
    /// fallback (what the fallback's traffic is).
    #[arg(long, requires = "map")]
    kill_coordinator_at: Option<u64>,
    /// With --map: start a new coordinator at this tick (after --kill-coordinator-at); the
    /// summary's `rejoins` say how long its robots in fallback took to follow it again.
    #[arg(long, requires = "kill_coordinator_at")]
    restart_coordinator_at: Option<u64>,
    /// With --map: the coordinator's window planner: classical (prioritised A* windows, the
    /// protocol simulator's) or qubo (the fleet's default settings, with no time budget).
    #[arg(long, value_enum, default_value = "classical", requires = "map")]
    window_planner: FleetPlanner,
    /// With --map: ticks after the last fault within which every robot must arrive (default:
    /// 400, or four times the longest of the robots' shortest routes when that is longer).
    #[arg(long, requires = "map")]
    max_ticks: Option<u64>,
    /// With --map: print the coordinator's log lines to stderr.
    #[arg(long, requires = "map")]
    log: bool,
}

#[derive(Args)]
struct FleetArgs {
    /// Tick length in milliseconds (default: the scenario's [run] tick_ms, else 100).
    #[arg(long)]
    tick_ms: Option<u64>,
    /// Stop after this many ticks (default: [run] max_ticks, else the instance's: 400, or four
    /// times the longest of the robots' shortest routes when that is longer, after the last
    /// fault; the simulator's settle bound).
    #[arg(long)]
    max_ticks: Option<u64>,
    /// Coordinator silence after which agents give up on it, in ms, given to the coordinator and
    /// every agent alike (default: the scenario's [run] silence_ms, else three ticks).
    #[arg(long)]
    silence_ms: Option<u64>,
    /// Coordinator's plan lead time in ms.
    #[arg(long)]
    lead_ms: Option<u64>,
    /// How the coordinator plans its windows (`[run] window_planner`; default: the coordinator's,
    /// living, and rolling with --lifelong): living (the kept plan of the whole fleet, refined
    /// continuously), rolling (each window PIBT steps under the fleet's rules, for lifelong
    /// fleets), qubo (the windowed QUBO planner, classical on a missed deadline) or classical.
    #[arg(long = "window-planner", alias = "planner", value_parser = PossibleValuesParser::new(FleetPlanner::NAMES).try_map(|s| s.parse::<FleetPlanner>()))]
    planner: Option<FleetPlanner>,
    /// Seed for the coordinator and agents (default: the scenario's [run] seed, else 1).
    #[arg(long)]
    seed: Option<u64>,
    /// Robots per agent process (`[run] agents_per_process`): ceil(n / K) `qfleet-agent
    /// --robots` processes of K robots each, one Zenoh session per process. kill-agent:ID and
    /// restart-agent:ID then act on the whole process hosting robot ID.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..))]
    agents_per_process: Option<u64>,
    /// Side in cells of the regions robots' states are partitioned by, so an agent hears only
    /// the robots around it directly and the rest through the coordinator's state relay
    /// (`[run] region_size`; 0: off; default 4).
    #[arg(long)]
    region_size: Option<u32>,
    /// CPU priority of the agents below this runner's, as `nice -n N` (0-19; 0: the same;
    /// default 10). The runner hosts the router of the router topology and the recorder that
    /// measures the run: with a hundred fleet processes on a few cores, a router at the same
    /// priority is starved and holds up every message of the fleet.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(0..=19))]
    fleet_nice: Option<i32>,
    /// CPU priority of the coordinator below this runner's, as `nice -n N` (0-19; default 0).
    /// Above the agents' it stands in for a coordinator on a host of its own, which a real
    /// deployment gives the one process the whole fleet waits for.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(0..=19))]
    coordinator_nice: Option<i32>,
    /// A lifelong run of T ticks (`[run] lifelong`): each robot gets its next errand when it
    /// finishes one, and the run ends at tick T; the report gains errands_done, throughput
    /// against the free-flow bound and idle ticks.
    #[arg(long, value_name = "T")]
    lifelong: Option<u64>,
    /// Errands from this MovingAI .scen file's goal column, in order (default: the scenario's
    /// [tasks], else random free cells seeded by --seed).
    #[arg(long, value_name = "FILE")]
    tasks: Option<PathBuf>,
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    source: ScenarioArgs,
    #[command(flatten)]
    fleet: FleetArgs,
    /// ACTION@TICK, repeatable; replaces the scenario's [[faults]].
    #[arg(long = "fault", value_name = "ACTION@TICK", long_help = format!("ACTION@TICK, repeatable; replaces the scenario's [[faults]]. Actions: {FAULT_ACTIONS}"))]
    faults: Vec<String>,
    /// Name of the Zenoh fleet (default: unique per run); no * $ / # ? or spaces.
    #[arg(long = "fleet", alias = "fleet-name", value_name = "FLEET")]
    fleet_name: Option<FleetName>,
    /// Write the report as JSON here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the executed run in the solution format here.
    #[arg(long)]
    solution_out: Option<PathBuf>,
    /// Write every errand of a lifelong run as a JSON line (id, robot, cell, assigned_tick,
    /// done_tick).
    #[arg(long, value_name = "FILE")]
    errands_out: Option<PathBuf>,
    /// Copy the JSONL trace here.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Draw the executed run here as an animated SVG: the map, every robot's path and its
    /// fallback periods (in magenta), robots moving tick by tick.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
    /// Directory for logs, statistics and the trace (default: a new one in the temp dir).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// No live progress bar.
    #[arg(long)]
    quiet: bool,
    /// Secured mode: create credentials for this run, and run every member over mutual TLS
    /// with the fleet's access-control policy.
    #[arg(long)]
    secure: bool,
    /// How the fleet's processes reach each other (`[run] topology`; default auto): auto, mesh,
    /// router or routers:K.
    #[arg(long, value_name = "auto|mesh|router|routers:K", long_help = format!(
        "How the fleet's processes reach each other (`[run] topology`; default auto): auto (a mesh \
         up to {} agent processes and {} robots, the router beyond; the report says which and why), mesh (Zenoh \
         peers linked by gossip), router (Zenoh clients of a router this runner keeps up; scales \
         to large fleets) or routers:K (K routers linked to each other, a router per host, the \
         agent processes spread over them and the coordinator on the first)",
        crate::topology::MESH_MAX_AGENT_PROCESSES,
        crate::topology::MESH_MAX_ROBOTS
    ))]
    topology: Option<Topology>,
    /// With --topology router or routers:K: run this `zenohd` as each router instead of the
    /// runner's own.
    #[arg(long, value_name = "ZENOHD")]
    router_bin: Option<PathBuf>,
    /// Delay every sample each fleet process receives by MEAN ms ± JITTER ms (uniform, so samples
    /// are reordered; `[run] net_delay_ms`, `net_jitter_ms`), seeded from --seed and the robot id.
    #[arg(long = "net-delay-ms", value_name = "MEAN[,JITTER]", value_parser = qfleet_common::scenario::run::Impairment::parse_delay)]
    net_delay: Option<(u64, u64)>,
    /// Drop every sample each fleet process receives with probability P (`[run] net_loss`).
    #[arg(long = "net-loss", value_name = "P", value_parser = qfleet_common::scenario::run::Impairment::parse_loss)]
    net_loss: Option<f64>,
}

#[derive(Args)]
struct StudyArgs {
    /// Scenario files (TOML).
    #[arg(required = true)]
    scenarios: Vec<PathBuf>,
    /// Comma-separated modes: centralized, no-coordinator, kill@K, freeze@K, restart@K, or
    /// faults joined by '+', e.g. kill@10+restart@30.
    #[arg(long, default_value = "centralized,kill@10,no-coordinator")]
    modes: String,
    /// Seeds per scenario and mode: N seeds from --seed on (default from 1).
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    #[command(flatten)]
    fleet: FleetArgs,
    /// Output directory for results.md, results.csv, results.svg and the run reports (and,
    /// with --lifelong, lifelong.md, lifelong.csv and errands.svg: throughput per mode and the
    /// errands done over time).
    #[arg(long = "out-dir", alias = "out", value_name = "DIR", default_value = "study-out")]
    out: PathBuf,
}

pub fn main() -> ExitCode {
    qfleet_net::process::init_logging();
    install_interrupt_handler();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run(*args),
        Command::Study(args) => study_cmd(args),
        Command::Credentials(args) => credentials_cmd(args),
        Command::Simulate(args) => simulate_cmd(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("qfleet-scenario: {err}");
            ExitCode::from(2)
        }
    }
}

/// Ctrl-C and SIGTERM (the shutdown signal every qfleet binary uses) stop the run loop; the
/// process guards then kill every child.
fn install_interrupt_handler() {
    std::thread::spawn(|| {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
            return;
        };
        rt.block_on(qfleet_net::process::shutdown_signal());
        INTERRUPTED.store(true, Ordering::Relaxed);
    });
}

fn options(fleet: FleetArgs) -> RunOptions {
    RunOptions {
        tick_ms: fleet.tick_ms,
        max_ticks: fleet.max_ticks,
        silence_ms: fleet.silence_ms,
        lead_ms: fleet.lead_ms,
        planner: fleet.planner,
        seed: fleet.seed,
        agents_per_process: fleet.agents_per_process.and_then(|k| usize::try_from(k).ok()),
        region_size: fleet.region_size,
        fleet_nice: fleet.fleet_nice,
        coordinator_nice: fleet.coordinator_nice,
        lifelong: fleet.lifelong,
        tasks: fleet.tasks,
        ..RunOptions::default()
    }
}

fn run(args: RunArgs) -> Result<ExitCode, String> {
    let source = args.source.source().map_err(|e| e.to_string())?;
    let faults = if args.faults.is_empty() {
        None
    } else {
        let parsed: Result<Vec<FaultSection>, _> =
            args.faults.iter().map(|f| FaultSection::parse_cli(f)).collect();
        Some(parsed.map_err(|e| format!("--fault: {e}"))?)
    };
    let opts = RunOptions {
        faults,
        fleet: args.fleet_name.map(String::from),
        work_dir: args.work_dir,
        progress: !args.quiet,
        secure: args.secure,
        topology: args.topology,
        router_bin: args.router_bin,
        net_delay: args.net_delay,
        net_loss: args.net_loss,
        ..options(args.fleet)
    };
    let outcome = runner::run(&source, &opts)?;
    let faults_label = if args.faults.is_empty() {
        outcome
            .scenario
            .faults
            .iter()
            .map(|f| format!("{}@{}", f.action, f.tick))
            .collect::<Vec<_>>()
            .join(" ")
    } else {
        args.faults.join(" ")
    };
    print!("{}", outcome.report.table());
    println!("run directory   {}", outcome.work_dir.display());
    if let Some(path) = &args.report {
        let json = serde_json::to_string_pretty(&outcome.report).map_err(|e| e.to_string())?;
        std::fs::write(path, json + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &args.solution_out {
        outcome.solution.write(path, &outcome.scenario.grid).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &args.errands_out {
        if outcome.settings.lifelong.is_none() {
            return Err("--errands-out needs a lifelong run (--lifelong T or [run] lifelong)".into());
        }
        let ids: Vec<u32> = outcome.scenario.robots.iter().map(|r| r.id).collect();
        crate::errands::write_jsonl(path, &ids, &outcome.errands)?;
    }
    if let Some(path) = &args.trace {
        std::fs::copy(outcome.work_dir.join("trace.jsonl"), path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &args.svg {
        draw_run(path, &outcome, &faults_label)?;
    }
    if !outcome.check.feasible {
        eprintln!("executed run has violations:\n{}", outcome.check.summary(10));
    }
    Ok(if outcome.report.success { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// The executed run as an animated SVG (a quarter second per tick).
fn draw_run(path: &Path, outcome: &runner::RunOutcome, faults: &str) -> Result<(), String> {
    let fallback: Vec<Vec<bool>> = outcome
        .executed
        .modes
        .iter()
        .map(|modes| modes.iter().map(|m| *m == Mode::Fallback).collect())
        .collect();
    let labels: Vec<String> = outcome.scenario.robots.iter().map(|r| format!("robot {}", r.id)).collect();
    let faults = if faults.is_empty() { "no faults".to_string() } else { format!("faults: {faults}") };
    let drawing = RunDrawing {
        grid: &outcome.scenario.grid,
        paths: &outcome.executed.paths,
        fallback: &fallback,
        labels: &labels,
        seconds_per_tick: 0.25,
        title: format!("{}: {} robots, {faults}", outcome.scenario.name, labels.len()),
    };
    save_run(path, &drawing).map_err(|e| format!("{}: {e}", path.display()))
}

fn study_cmd(args: StudyArgs) -> Result<ExitCode, String> {
    let modes = crate::faults::parse_modes(&args.modes).map_err(|e| format!("--modes: {e}"))?;
    let opts = StudyOptions {
        scenarios: args.scenarios,
        modes,
        seeds: args.seeds.max(1),
        base: options(args.fleet),
        out: args.out,
    };
    let summary = study::run(&opts)?;
    print!("{summary}");
    Ok(ExitCode::SUCCESS)
}

fn credentials_cmd(args: CredentialsArgs) -> Result<ExitCode, String> {
    let robots = parse_robot_ids(&args.robots).map_err(|e| format!("--robots: {e}"))?;
    let names = if args.names.is_empty() { qfleet_net::credentials::default_names() } else { args.names };
    let policy = qfleet_net::secure::FleetPolicy { fleet: args.fleet, robots };
    let members = qfleet_net::credentials::create(&args.out, &policy, &names).map_err(|e| e.to_string())?;
    for (member, dir) in &members {
        println!("{:<14} {}", member.common_name(), dir.display());
    }
    println!("fleet CA key    {} (keep it off the robots)", args.out.join("ca").join("ca.key").display());
    Ok(ExitCode::SUCCESS)
}

/// `0-9,12` -> 0..=9 and 12, sorted, without repeats.
fn parse_robot_ids(text: &str) -> Result<Vec<u32>, String> {
    let mut ids = std::collections::BTreeSet::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let number = |s: &str| s.trim().parse::<u32>().map_err(|_| format!("{s:?} is not a robot id"));
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (number(a)?, number(b)?);
                if a > b || b - a >= 100_000 {
                    return Err(format!("bad range {part:?}"));
                }
                ids.extend(a..=b);
            }
            None => {
                ids.insert(number(part)?);
            }
        }
    }
    if ids.is_empty() {
        return Err("no robot ids given".into());
    }
    Ok(ids.into_iter().collect())
}

/// Simulate seeds on a few threads; every failing seed is printed with its violations, and the
/// last line is the JSON summary.
fn simulate_cmd(args: SimulateArgs) -> Result<ExitCode, String> {
    use qfleet_sim as sim;
    if let Some(map) = args.map {
        if let (Some(kill), Some(restart)) = (args.kill_coordinator_at, args.restart_coordinator_at)
            && restart <= kill
        {
            return Err(format!(
                "--restart-coordinator-at {restart} must come after --kill-coordinator-at {kill}"
            ));
        }
        let source =
            qfleet_common::scenario::ScenarioSource::from_parts(None, Some(map), args.scen, args.agents)
                .map_err(|e| e.to_string())?;
        let sc = source.load().map_err(|e| e.to_string())?;
        let regions = qfleet_net::regions::RegionGrid::with_size(args.region_size);
        let settle = args.max_ticks.unwrap_or_else(|| sim::settle_ticks_for(&sc.grid, &sc.robots));
        let run = sim::FleetRun {
            kill_at: args.kill_coordinator_at,
            restart_at: args.restart_coordinator_at,
            planner: args.window_planner,
            settle_ticks: settle,
            log_coordinator: args.log,
            ..sim::FleetRun::new(args.first, regions)
        };
        let o = sim::run_fleet(sc.grid, sc.robots, &run);
        let soc: u64 = o.costs.iter().sum();
        let makespan = o.costs.iter().copied().max().unwrap_or(0);
        let per_tick = |n: u64| if o.ticks == 0 { 0.0 } else { n as f64 / o.ticks as f64 };
        let summary = serde_json::json!({
            "robots": o.robots,
            "region_size": regions.size,
            "region_radius": regions.radius,
            "beacon_ticks": regions.beacon,
            "kill_coordinator_at": args.kill_coordinator_at,
            "restart_coordinator_at": args.restart_coordinator_at,
            "rejoins": o.rejoins,
            "settle_ticks": settle,
            "ticks": o.ticks,
            "arrived": o.arrived,
            "at_goal": o.at_goal,
            "soc": soc,
            "makespan": makespan,
            "window_planner": args.window_planner.name(),
            "windows": o.windows,
            "violations": o.violations.len(),
            "peer_deliveries": o.peer_deliveries,
            "peer_deliveries_per_tick": per_tick(o.peer_deliveries),
            "region_deliveries": o.region_deliveries,
        });
        for v in o.violations.iter().take(5) {
            eprintln!("  tick {}: {}: {}", v.tick, v.kind, v.message);
        }
        println!("{summary}");
        return Ok(if o.violations.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) });
    }
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let seeds: Vec<u64> = (args.first..args.first.saturating_add(args.seeds)).collect();
    let interrupted = || INTERRUPTED.load(Ordering::Relaxed);
    let (outcomes, replay) = match &args.scenario {
        Some(path) => {
            let sc = qfleet_common::scenario::Scenario::load(path).map_err(|e| e.to_string())?;
            // A scenario the simulator cannot run fails once, before any seed.
            sim::scripted::world(&sc, args.first)?;
            let run = |seed| {
                sim::scripted::run(&sc, seed).unwrap_or_else(|message| sim::SimOutcome {
                    seed,
                    violations: vec![sim::check::Violation { tick: 0, kind: "scenario", message }],
                    ..sim::SimOutcome::default()
                })
            };
            (sim::run_seeds_on_threads(&seeds, threads, interrupted, run), format!("{} ", path.display()))
        }
        None => (sim::run_seeds_on_threads(&seeds, threads, interrupted, sim::run_seed), String::new()),
    };
    let mut summary = sim::Summary::default();
    for o in outcomes {
        if !o.ok() {
            eprintln!(
                "seed {} ({} robots) failed; replay with `qfleet-scenario simulate {replay}--first {} --seeds 1`:",
                o.seed, o.robots, o.seed
            );
            for v in o.violations.iter().take(5) {
                eprintln!("  tick {}: {}: {}", v.tick, v.kind, v.message);
            }
        }
        summary.add(o);
    }
    println!("{}", summary.json());
    Ok(if summary.violations == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
