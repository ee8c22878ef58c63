//! The flags of `qfleet-coordinator plan`, parsed once here and read by the one-shot planner
//! ([`crate::plan`]) and the lifelong run ([`crate::lifelong`]).

use crate::plan_qubo::{LnsArgs, QuboArgs};
use crate::source::ScenarioSource;
use qfleet_common::classical::PriorityOrder;
use qfleet_common::scenario::MapfSolver;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    pub source: ScenarioSource,
    /// Planner to use (default: the scenario's [planner] solver, else pp).
    #[arg(long, value_enum)]
    pub solver: Option<MapfSolver>,
    /// Robot order for --solver pp (default: input).
    #[arg(long, value_enum)]
    pub order: Option<PriorityOrder>,
    /// Random seed (default: the scenario's [planner] seed, else 1); recorded in the solution.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the solution file here (lacam3 format, as `run --solution-out`).
    #[arg(long = "solution-out", alias = "out", value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Planning budget in milliseconds. CBS and the windowed planner give up after it (CBS:
    /// default 60000); for lacam and qubo it is the whole plan's anytime budget: the first
    /// solution as soon as it is found, refinement until the budget (qubo: default 3000; lacam
    /// without --refine: the limit of the search, default 60000).
    #[arg(long, value_name = "MS")]
    pub time_limit_ms: Option<u64>,
    #[command(flatten)]
    pub lns: LnsArgs,
    /// Draw the checked plan as an animated SVG: the map, every robot's path, robots moving
    /// tick by tick (any solver).
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    #[command(flatten)]
    pub qubo: QuboArgs,
    #[command(flatten)]
    pub lifelong: LifelongArgs,
}

/// Flags of lifelong runs.
#[derive(clap::Args, Debug, Default)]
pub struct LifelongArgs {
    /// Run the fleet for T ticks, each robot getting its next errand when it arrives (the
    /// scenario's goals are not used).
    #[arg(long, value_name = "T")]
    pub lifelong: Option<u32>,
    /// Errands from this MovingAI .scen file's goal columns, in order (default: the scenario's
    /// [tasks], else uniformly random free cells seeded by --seed).
    #[arg(long, value_name = "FILE", requires = "lifelong")]
    pub tasks: Option<PathBuf>,
    /// Wall-clock budget of one step in milliseconds; steps over it are counted.
    #[arg(long, value_name = "MS", requires = "lifelong")]
    pub step_budget_ms: Option<u64>,
    /// Write every errand as a JSON line (id, robot, cell, assigned_tick, done_tick).
    #[arg(long, value_name = "FILE", requires = "lifelong")]
    pub errands_out: Option<PathBuf>,
    /// Write the run's measures, per-robot idle and wait ticks included, as JSON.
    #[arg(long, value_name = "FILE", requires = "lifelong")]
    pub report: Option<PathBuf>,
}
