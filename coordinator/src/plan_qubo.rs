//! The QUBO planners of `qfleet-coordinator plan`: `--solver qubo` / `--solver lacam` (LaCAM's
//! first solution refined by QUBO large-neighbourhood search until the budget) and
//! `--solver window` (the receding-horizon windowed planner with its per-window QUBO export),
//! and their flags.

use crate::outcome::SolverOutcome;
use clap::builder::{PossibleValuesParser, TypedValueParser};
use qfleet_common::grid::Grid;
use qfleet_common::lns::path_select::SelectSolver;
use qfleet_common::lns::{Encoding, LnsConfig, Refiner, Rules};
use qfleet_common::mapf::encode::VarKind;
use qfleet_common::planner::config::PlannerOverrides;
use qfleet_common::planner::{
    Annealer, DetailedWindowPlan, PenaltyPreset, PlannerConfig, ScenarioRobot, WindowRobot,
    plan_scenario_with,
};
use qfleet_common::planner::{AnytimeConfig, plan_anytime};
use qfleet_common::qubo::coo;
use qfleet_common::scenario::{MapfSolver, Scenario};
use serde_json::{Map, Value, json};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Flags of the refinement after LaCAM's first solution (`--solver lacam` and `--solver qubo`).
#[derive(clap::Args, Debug, Default)]
pub struct LnsArgs {
    /// Refinement after LaCAM's first solution (lacam: default none; qubo: default qubo).
    #[arg(long, value_enum)]
    pub refine: Option<Refiner>,
    /// The QUBO of the refinement (qubo refinement only; default path).
    #[arg(long, value_enum)]
    pub lns_encoding: Option<Encoding>,
    /// The rules the plan keeps (lacam and qubo): standard MAPF rules, or the fleet's (no robot
    /// enters a cell another stood on at the tick before, no rotations), which a fleet carries
    /// out tick for tick (default standard).
    #[arg(long, value_enum)]
    pub rules: Option<Rules>,
}

/// Flags of the QUBO planners (`--solver qubo`: --annealer, --reads, --sweeps; the rest
/// are for `--solver window`).
#[derive(clap::Args, Debug, Default)]
pub struct QuboArgs {
    /// QUBO solver for components too large for exact enumeration.
    #[arg(long, value_parser = PossibleValuesParser::new(Annealer::NAMES).try_map(|s| s.parse::<Annealer>()))]
    pub annealer: Option<Annealer>,
    /// Window length W (steps per window).
    #[arg(long, value_name = "W")]
    pub window: Option<usize>,
    /// Steps E committed per window (E <= W).
    #[arg(long, value_name = "E")]
    pub commit: Option<usize>,
    /// Detour slack K of the pruning.
    #[arg(long, value_name = "K")]
    pub slack: Option<usize>,
    /// Annealing reads per component.
    #[arg(long, value_name = "R")]
    pub reads: Option<usize>,
    /// Annealing sweeps per read.
    #[arg(long, value_name = "S")]
    pub sweeps: Option<usize>,
    /// Windows without progress of the summed goal distance before windows are handed to the
    /// backbone (LaCAM's plan, followed until the sum falls again).
    #[arg(long, value_name = "N")]
    pub livelock_windows: Option<usize>,
    /// Penalty set: qfleet (derived weights, sum of costs) or paper (the paper's weights).
    #[arg(long, value_parser = PossibleValuesParser::new(PenaltyPreset::NAMES).try_map(|s| s.parse::<PenaltyPreset>()))]
    pub penalties: Option<PenaltyPreset>,
    /// Do not start the solver from the classical window plan (implies --no-focus).
    #[arg(long)]
    pub no_warm_start: bool,
    /// Put every robot into the QUBO, also those whose classical window path is already as
    /// short as it can be.
    #[arg(long)]
    pub no_focus: bool,
    /// Write every window's QUBO components as dimod COO plus a JSON variable map here.
    #[arg(long, value_name = "DIR")]
    pub export_qubo: Option<PathBuf>,
}

/// The planner settings: defaults, then the scenario's `[planner]`, then the flags
/// (resolved by `PlannerConfig::resolve`, the same as `serve` and the agent).
pub fn config(
    args: &QuboArgs,
    seed: Option<u64>,
    scenario: &Scenario,
    time_limit_ms: Option<u64>,
) -> Result<PlannerConfig, String> {
    let overrides = PlannerOverrides {
        window: args.window,
        commit: args.commit,
        slack: args.slack,
        reads: args.reads,
        sweeps: args.sweeps,
        seed,
        annealer: args.annealer,
        penalties: args.penalties,
        time_limit_ms,
        livelock_windows: args.livelock_windows,
        warm_start: Some(!args.no_warm_start),
        focus: Some(!args.no_focus),
    };
    PlannerConfig::resolve(&scenario.planner, &overrides).map_err(|e| e.to_string())
}

/// Plan the scenario with the QUBO planner.
pub fn solve(args: &QuboArgs, cfg: &PlannerConfig, scenario: &Scenario) -> SolverOutcome {
    let robots: Vec<ScenarioRobot> = scenario
        .robots
        .iter()
        .map(|r| ScenarioRobot { id: r.id, start: r.start, goal: r.goal, start_time: r.start_time })
        .collect();
    let mut export_error: Option<String> = None;
    if let Some(dir) = &args.export_qubo
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        return failed(format!("cannot create {}: {e}", dir.display()));
    }
    let mut exported = 0usize;
    let mut on_window = |index: u64, window_robots: &[WindowRobot], plan: &DetailedWindowPlan| {
        if let (Some(dir), None) = (&args.export_qubo, &export_error) {
            match export_window(dir, &scenario.grid, index, window_robots, plan) {
                Ok(n) => exported += n,
                Err(e) => export_error = Some(e),
            }
        }
    };
    let result = plan_scenario_with(&scenario.grid, &robots, cfg, args.export_qubo.is_some(), &mut on_window);
    if let Some(e) = export_error {
        return failed(e);
    }
    let plan = match result {
        Ok(p) => p,
        Err(e) => return failed(e.to_string()),
    };
    let s = &plan.stats;
    let mut extra = Map::new();
    let window_ms = percentiles(&s.window_ms);
    for (k, v) in [
        ("windows", json!(s.windows)),
        ("retries", json!(s.retries)),
        ("widenings", json!(s.widenings)),
        ("repairs", json!(s.repairs)),
        ("escalations", json!(s.escalations)),
        ("classical_windows", json!(s.classical_windows)),
        ("qubo_windows", json!(s.qubo_windows)),
        ("backbone_windows", json!(s.backbone_windows)),
        ("forced_backbone_windows", json!(s.forced_backbone_windows)),
        ("lacam_runs", json!(s.lacam_runs)),
        ("pibt_windows", json!(s.pibt_windows)),
        ("components", json!(s.components)),
        ("solver_improved", json!(s.solver_improved)),
        ("variables_full", json!(s.variables_full)),
        ("variables_kept", json!(s.variables_kept)),
        ("variables_in_qubo", json!(s.variables_in_qubo)),
        ("robots_fixed", json!(s.robots_fixed)),
        ("variables_aux", json!(s.variables_aux)),
        ("reduction_pct", json!((s.reduction_pct() * 1000.0).round() / 1000.0)),
        ("qubo_terms", json!(s.qubo_terms)),
        ("solver_ms", json!((s.solver_ms * 1000.0).round() / 1000.0)),
        ("window_ms_p50", json!(window_ms.0)),
        ("window_ms_p99", json!(window_ms.1)),
        ("window", json!(cfg.window)),
        ("commit", json!(cfg.commit)),
        ("slack", json!(cfg.slack)),
        ("penalties", json!(if cfg.penalties == PenaltyPreset::Paper { "paper" } else { "qfleet" })),
    ] {
        extra.insert(k.into(), v);
    }
    if args.export_qubo.is_some() {
        extra.insert("exported_qubos".into(), json!(exported));
    }
    let reason = (!plan.solved).then(|| plan.reason.clone().unwrap_or_else(|| "not solved".into()));
    SolverOutcome {
        paths: if plan.solved { plan.paths } else { Vec::new() },
        solved: plan.solved,
        reason,
        extra,
    }
}

/// `--solver lacam` and `--solver qubo`: LaCAM, then refinement until the budget.
pub fn solve_anytime(
    solver: MapfSolver,
    lns: &LnsArgs,
    qubo: &QuboArgs,
    cfg: &PlannerConfig,
    scenario: &Scenario,
) -> SolverOutcome {
    let seed = cfg.seed;
    let refiner =
        lns.refine.unwrap_or(if solver == MapfSolver::Qubo { Refiner::Qubo } else { Refiner::None });
    let default_ms = if refiner == Refiner::None { 60_000 } else { 3_000 };
    let budget = cfg.time_budget.map_or(default_ms, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX));
    let encoding = lns.lns_encoding.unwrap_or_default();
    let rules = lns.rules.unwrap_or_default();
    if rules == Rules::NoFollowing && encoding == Encoding::Cells {
        return failed("--rules fleet keeps to the path encoding: drop --lns-encoding cells".into());
    }
    let mut lns = LnsConfig { refiner, seed, encoding, rules, ..LnsConfig::default() };
    if qubo.annealer == Some(Annealer::Qaoa) {
        lns.solver = SelectSolver::Qaoa;
    }
    if let Some(r) = qubo.reads {
        lns.reads = r.max(1);
    }
    if let Some(s) = qubo.sweeps {
        lns.sweeps = s.max(1);
    }
    let anytime = AnytimeConfig { time_limit: Duration::from_millis(budget), seed, lns, swap: true };
    let start_times: Vec<u32> =
        scenario.robots.iter().map(|r| u32::try_from(r.start_time).unwrap_or(u32::MAX)).collect();
    let plan = plan_anytime(&scenario.grid, &scenario.starts(), &scenario.goals(), &start_times, &anytime);
    let s = &plan.stats;
    let round = |x: f64| (x * 1000.0).round() / 1000.0;
    let mut extra = Map::new();
    for (k, v) in [
        ("refine", json!(refiner.name())),
        ("rules", json!(rules.name())),
        ("lns_encoding", json!(encoding.name())),
        ("time_limit_ms", json!(budget)),
        ("first_solution_ms", json!(round(plan.first_solution_ms))),
        ("soc_first", json!(plan.soc_first)),
        ("lacam_nodes", json!(plan.lacam_nodes)),
        ("lns_iterations", json!(s.iterations)),
        ("lns_accepted", json!(s.accepted)),
        ("qubo_improved_soc", json!(s.qubo_improved_soc)),
        ("qubo_beyond_pp_soc", json!(s.qubo_beyond_pp_soc)),
        ("qubo_beat_pp", json!(s.qubo_beat_pp)),
        ("qubo_vars_max", json!(s.qubo_vars_max)),
        ("qubo_solves_exact_sa_qaoa", json!(s.qubo_solves)),
        ("pp_improved_soc", json!(s.pp_improved_soc)),
    ] {
        extra.insert(k.into(), v);
    }
    SolverOutcome { paths: plan.paths, solved: plan.solved, reason: plan.reason, extra }
}

fn failed(reason: String) -> SolverOutcome {
    SolverOutcome { paths: Vec::new(), solved: false, reason: Some(reason), extra: Map::new() }
}

/// Median and 99th percentile (nearest rank), rounded to microseconds.
fn percentiles(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    let round = |x: f64| (x * 1000.0).round() / 1000.0;
    (round(rank(0.5)), round(rank(0.99)))
}

/// Write each component of a window as `window_NNNN_cKK.coo` plus `window_NNNN_cKK.vars.json`.
fn export_window(
    dir: &Path,
    grid: &Grid,
    index: u64,
    robots: &[WindowRobot],
    plan: &DetailedWindowPlan,
) -> Result<usize, String> {
    for (k, (group, encoded)) in plan.encodings.iter().enumerate() {
        let stem = format!("window_{index:04}_c{k:03}");
        let coo_path = dir.join(format!("{stem}.coo"));
        coo::write(&coo_path, &encoded.qubo)
            .map_err(|e| format!("cannot write {}: {e}", coo_path.display()))?;
        let vars: Vec<Value> = encoded
            .vars
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let p = grid.pos(v.cell);
                let robot = robots[group[v.robot]].id;
                match v.kind {
                    VarKind::Position => json!({"index": i, "robot": robot, "t": v.t, "x": p.x, "y": p.y}),
                    VarKind::Move { to } => {
                        let q = grid.pos(to);
                        json!({"index": i, "robot": robot, "t": v.t, "x": p.x, "y": p.y, "move_to": [q.x, q.y]})
                    }
                }
            })
            .collect();
        let starts: Vec<Value> = group
            .iter()
            .map(|&r| json!({"robot": robots[r].id, "x": robots[r].pos.x, "y": robots[r].pos.y}))
            .collect();
        let doc = json!({"window": index, "hard_weight": encoded.hard_weight, "scale": encoded.scale, "starts": starts, "variables": vars});
        let json_path = dir.join(format!("{stem}.vars.json"));
        std::fs::write(&json_path, doc.to_string())
            .map_err(|e| format!("cannot write {}: {e}", json_path.display()))?;
    }
    Ok(plan.encodings.len())
}
