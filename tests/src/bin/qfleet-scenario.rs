//! `qfleet-scenario`: run scripted multi-process fleet scenarios and studies.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand};
use qfleet_common::fleet::FleetName;
use qfleet_common::render::{RunDrawing, save_run};
use qfleet_common::scenario::run::{FAULT_ACTIONS, FaultSection};
use qfleet_common::scenario::{FleetPlanner, ScenarioArgs};
use qfleet_common::wire::Mode;
use qfleet_tests::runner::{self, INTERRUPTED, RunOptions};
use qfleet_tests::study::{self, StudyOptions};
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
    Run(RunArgs),
    /// Run scenarios x modes x seeds and write a Markdown table, a CSV and an SVG plot.
    Study(StudyArgs),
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
    /// Coordinator planner.
    #[arg(long, value_parser = PossibleValuesParser::new(FleetPlanner::NAMES).try_map(|s| s.parse::<FleetPlanner>()))]
    planner: Option<FleetPlanner>,
    /// Seed for the coordinator and agents.
    #[arg(long)]
    seed: Option<u64>,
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
    #[arg(long)]
    fleet_name: Option<FleetName>,
    /// Write the report as JSON here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the executed run in the solution format here.
    #[arg(long)]
    solution_out: Option<PathBuf>,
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
    qfleet_net::process::init_logging();
    install_interrupt_handler();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run(args),
        Command::Study(args) => study_cmd(args),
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
