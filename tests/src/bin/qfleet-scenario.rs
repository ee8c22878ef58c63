//! `qfleet-scenario`: run scripted multi-process fleet scenarios and studies.

use clap::{Args, Parser, Subcommand};
use qfleet_common::scenario::run::{FAULT_ACTIONS, FaultSection};
use qfleet_tests::runner::{self, INTERRUPTED, RunOptions, Source};
use qfleet_tests::study::{self, StudyOptions};
use std::path::PathBuf;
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
    Run(RunArgs),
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
    #[arg(long)]
    out: PathBuf,
    /// Subject alternative name of every member certificate (repeatable; default: localhost,
    /// 127.0.0.1 and ::1). Give the host names or addresses the members are reached at.
    #[arg(long = "name", value_name = "HOST")]
    names: Vec<String>,
}

#[derive(Args)]
struct SimulateArgs {
    /// Number of seeds to run.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Threads (the result does not depend on it; default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Args)]
struct SourceArgs {
    /// Scenario file (TOML). Alternatively --map, --scen and --agents.
    #[arg(required_unless_present = "map", conflicts_with = "map")]
    scenario: Option<PathBuf>,
    /// MovingAI map file.
    #[arg(long, requires_all = ["scen", "agents"])]
    map: Option<PathBuf>,
    /// MovingAI scenario file.
    #[arg(long)]
    scen: Option<PathBuf>,
    /// Number of agents taken from the .scen file.
    #[arg(long)]
    agents: Option<usize>,
}

#[derive(Args)]
struct FleetArgs {
    /// Tick length in milliseconds (default: the scenario's [run] tick_ms, else 100).
    #[arg(long)]
    tick_ms: Option<u64>,
    /// Stop after this many ticks (default: [run] max_ticks, else 400).
    #[arg(long)]
    max_ticks: Option<u64>,
    /// Agents' coordinator-silence threshold in ms (default: theirs, three ticks).
    #[arg(long)]
    silence_ms: Option<u64>,
    /// Coordinator's plan lead time in ms.
    #[arg(long)]
    lead_ms: Option<u64>,
    /// Coordinator planner: qubo or classical.
    #[arg(long)]
    planner: Option<String>,
    /// Seed for the coordinator and agents.
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    source: SourceArgs,
    #[command(flatten)]
    fleet: FleetArgs,
    /// ACTION@TICK, repeatable; replaces the scenario's [[faults]].
    #[arg(long = "fault", value_name = "ACTION@TICK", long_help = format!("ACTION@TICK, repeatable; replaces the scenario's [[faults]]. Actions: {FAULT_ACTIONS}"))]
    faults: Vec<String>,
    /// Name of the Zenoh fleet (default: unique per run).
    #[arg(long)]
    fleet_name: Option<String>,
    /// Write the report as JSON here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the executed run in the solution format here.
    #[arg(long)]
    solution_out: Option<PathBuf>,
    /// Copy the JSONL trace here.
    #[arg(long)]
    trace: Option<PathBuf>,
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
    /// Seeds per scenario and mode (1..=N).
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    #[command(flatten)]
    fleet: FleetArgs,
    /// Output directory for results.md, results.csv, results.svg and the run reports.
    #[arg(long, default_value = "study-out")]
    out: PathBuf,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .init();
    install_interrupt_handler();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run(args),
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

/// Ctrl-C and SIGTERM stop the run loop; the process guards then kill every child.
fn install_interrupt_handler() {
    std::thread::spawn(|| {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
            return;
        };
        rt.block_on(async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            let term = async {
                match term.as_mut() {
                    Some(t) => {
                        t.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term => {}
            }
        });
        INTERRUPTED.store(true, Ordering::Relaxed);
    });
}

fn source(args: SourceArgs) -> Result<Source, String> {
    match (args.scenario, args.map, args.scen, args.agents) {
        (Some(path), ..) => Ok(Source::Toml(path)),
        (None, Some(map), Some(scen), Some(agents)) => Ok(Source::MovingAi { map, scen, agents }),
        _ => Err("give a scenario file or --map, --scen and --agents".into()),
    }
}

fn options(fleet: FleetArgs) -> RunOptions {
    RunOptions {
        tick_ms: fleet.tick_ms,
        max_ticks: fleet.max_ticks,
        silence_ms: fleet.silence_ms,
        lead_ms: fleet.lead_ms,
        planner: fleet.planner,
        seed: fleet.seed,
        ..RunOptions::default()
    }
}

fn run(args: RunArgs) -> Result<ExitCode, String> {
    let source = source(args.source)?;
    let faults = if args.faults.is_empty() {
        None
    } else {
        let parsed: Result<Vec<FaultSection>, _> =
            args.faults.iter().map(|f| FaultSection::parse_cli(f)).collect();
        Some(parsed.map_err(|e| format!("--fault: {e}"))?)
    };
    let opts = RunOptions {
        faults,
        fleet: args.fleet_name,
        work_dir: args.work_dir,
        progress: !args.quiet,
        secure: args.secure,
        ..options(args.fleet)
    };
    let outcome = runner::run(&source, &opts)?;
    print!("{}", outcome.report.table());
    println!("run directory   {}", outcome.work_dir.display());
    if let Some(path) = &args.report {
        let json = serde_json::to_string_pretty(&outcome.report).map_err(|e| e.to_string())?;
        std::fs::write(path, json + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &args.solution_out {
        outcome.solution.write(path, &outcome.scenario.grid).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &args.trace {
        std::fs::copy(outcome.work_dir.join("trace.jsonl"), path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if !outcome.check.feasible {
        eprintln!("executed run has violations:\n{}", outcome.check.summary(10));
    }
    Ok(if outcome.report.success { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn study_cmd(args: StudyArgs) -> Result<ExitCode, String> {
    let modes = qfleet_tests::faults::parse_modes(&args.modes).map_err(|e| format!("--modes: {e}"))?;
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
    use qfleet_tests::sim;
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let next = std::sync::atomic::AtomicU64::new(args.first);
    let end = args.first.saturating_add(args.seeds);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let seed = next.fetch_add(1, Ordering::Relaxed);
                    if seed >= end || INTERRUPTED.load(Ordering::Relaxed) {
                        break;
                    }
                    let outcome = sim::run_seed(seed);
                    results.lock().unwrap_or_else(|p| p.into_inner()).push(outcome);
                }
            });
        }
    });
    let mut outcomes = results.into_inner().unwrap_or_else(|p| p.into_inner());
    outcomes.sort_by_key(|o| o.seed);
    let mut summary = sim::Summary::default();
    for o in outcomes {
        if !o.ok() {
            eprintln!(
                "seed {} ({} robots) failed; replay with `qfleet-scenario simulate --first {} --seeds 1`:",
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
