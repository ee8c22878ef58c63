//! `qfleet-coordinator plan`: plan a whole scenario offline with one solver, check the plan,
//! write it in the lacam3/pibt2 solution format and print one JSON line of results.
//!
//! Exit codes: 0 solved with a valid plan, 1 not solved (or, never expected, a plan the
//! checker rejects: it is then not written), 2 unreadable input.

pub use crate::outcome::SolverOutcome;
pub use crate::plan_args::PlanArgs;
use qfleet_common::checker::{self, CheckReport};
use qfleet_common::classical::{self, CbsLimits, CbsResult, OrderedPlan, SearchLimits};
use qfleet_common::distance::DistanceCache;
use qfleet_common::lns::Refiner;
use qfleet_common::planner::PlannerConfig;
use qfleet_common::scenario::{MapfSolver, Scenario};
use qfleet_common::solution::Solution;
use serde_json::{Map, json};
use std::process::ExitCode;
use std::time::{Duration, Instant};

pub fn run(args: PlanArgs) -> ExitCode {
    if let Some(steps) = args.lifelong.lifelong {
        return crate::lifelong::run(&args, steps);
    }
    let scenario = match args.source.load() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // `--solver`, else the scenario's `[planner] solver`, else pp.
    let solver = args.solver.or(scenario.planner.solver).unwrap_or_default();
    if let Some(message) = inapplicable_flag(solver, &args) {
        eprintln!("error: {message}");
        return ExitCode::from(2);
    }
    // Every solver's settings come from the one resolution (a bad [planner] value fails any).
    let cfg = match crate::plan_qubo::config(&args.qubo, args.seed, &scenario, args.time_limit_ms) {
        Ok(cfg) => cfg,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::from(2);
        }
    };
    let seed = cfg.seed;
    let qubo_cfg = (solver == MapfSolver::Window).then_some(&cfg);
    let started = Instant::now();
    let outcome = match qubo_cfg {
        Some(cfg) => crate::plan_qubo::solve(&args.qubo, cfg, &scenario),
        None => solve(solver, &args, &cfg, &scenario),
    };
    let planning_ms = started.elapsed().as_secs_f64() * 1000.0;
    finish(&args, &scenario, solver, seed, outcome, planning_ms)
}

/// A flag given that the chosen solver would ignore: an error, so a script never believes a
/// setting took effect when it did not.
fn inapplicable_flag(solver: MapfSolver, args: &PlanArgs) -> Option<String> {
    let q = &args.qubo;
    let refines_by_qubo = match solver {
        MapfSolver::Qubo => args.lns.refine.is_none_or(|r| r == Refiner::Qubo),
        MapfSolver::Lacam => args.lns.refine == Some(Refiner::Qubo),
        _ => false,
    };
    let window = solver == MapfSolver::Window;
    let given = [
        ("--order", args.order.is_some(), solver == MapfSolver::Pp, "pp"),
        (
            "--time-limit-ms",
            args.time_limit_ms.is_some(),
            solver != MapfSolver::Pp,
            "cbs, lacam, qubo and window",
        ),
        (
            "--refine",
            args.lns.refine.is_some(),
            matches!(solver, MapfSolver::Lacam | MapfSolver::Qubo),
            "lacam and qubo",
        ),
        ("--lns-encoding", args.lns.lns_encoding.is_some(), refines_by_qubo, "qubo refinement"),
        (
            "--rules",
            args.lns.rules.is_some(),
            matches!(solver, MapfSolver::Lacam | MapfSolver::Qubo),
            "lacam and qubo",
        ),
        ("--annealer", q.annealer.is_some(), window || refines_by_qubo, "window, and qubo refinement"),
        ("--reads", q.reads.is_some(), window || refines_by_qubo, "window, and qubo refinement"),
        ("--sweeps", q.sweeps.is_some(), window || refines_by_qubo, "window, and qubo refinement"),
        ("--window", q.window.is_some(), window, "window"),
        ("--commit", q.commit.is_some(), window, "window"),
        ("--slack", q.slack.is_some(), window, "window"),
        ("--livelock-windows", q.livelock_windows.is_some(), window, "window"),
        ("--penalties", q.penalties.is_some(), window, "window"),
        ("--no-warm-start", q.no_warm_start, window, "window"),
        ("--no-focus", q.no_focus, window, "window"),
        ("--export-qubo", q.export_qubo.is_some(), window, "window"),
    ];
    given.iter().find(|(_, set, applies, _)| *set && !applies).map(|(flag, _, _, to)| {
        format!("{flag} does nothing with --solver {}: it applies to {to}", solver.name())
    })
}

/// Run the chosen planner on the scenario.
fn solve(solver: MapfSolver, args: &PlanArgs, cfg: &PlannerConfig, scenario: &Scenario) -> SolverOutcome {
    let distances = DistanceCache::new();
    let (starts, goals) = (scenario.starts(), scenario.goals());
    let start_times: Vec<u32> =
        scenario.robots.iter().map(|r| u32::try_from(r.start_time).unwrap_or(u32::MAX)).collect();
    let grid = &scenario.grid;
    match solver {
        MapfSolver::Pp => {
            let order = args.order.unwrap_or_default();
            let limits = SearchLimits::default();
            let r = classical::prioritized_with_start_times(
                grid,
                &distances,
                &starts,
                &goals,
                &start_times,
                order,
                &limits,
            );
            let mut extra = Map::new();
            extra.insert("expansions".into(), json!(r.expansions));
            let reason = r.failed_robot.map(|i| format!("no path found for robot {}", scenario.robots[i].id));
            SolverOutcome {
                paths: if r.solved { r.paths } else { Vec::new() },
                solved: r.solved,
                reason,
                extra,
            }
        }
        MapfSolver::Lacam | MapfSolver::Qubo => {
            crate::plan_qubo::solve_anytime(solver, &args.lns, &args.qubo, cfg, scenario)
        }
        MapfSolver::Window => unreachable_qubo(),
        MapfSolver::Cbs => {
            let limit = cfg.time_budget.unwrap_or(Duration::from_secs(60));
            let limits = CbsLimits { time_limit: Some(limit), ..CbsLimits::default() };
            let result =
                classical::cbs_with_start_times(grid, &distances, &starts, &goals, &start_times, &limits);
            cbs_outcome(result, scenario)
        }
    }
}

/// `run` sends `--solver window` to [`crate::plan_qubo::solve`] before [`solve`] is reached.
fn unreachable_qubo() -> SolverOutcome {
    SolverOutcome {
        paths: Vec::new(),
        solved: false,
        reason: Some("the windowed planner is run through plan_qubo".into()),
        extra: Map::new(),
    }
}

fn cbs_outcome(result: CbsResult, scenario: &Scenario) -> SolverOutcome {
    let mut extra = Map::new();
    match result {
        CbsResult::Solved(s) => {
            extra.insert("nodes_expanded".into(), json!(s.nodes_expanded));
            extra.insert("nodes_generated".into(), json!(s.nodes_generated));
            SolverOutcome { paths: s.paths, solved: true, reason: None, extra }
        }
        CbsResult::GaveUp { reason, nodes } => {
            extra.insert("nodes_expanded".into(), json!(nodes));
            SolverOutcome {
                paths: Vec::new(),
                solved: false,
                reason: Some(format!("CBS gave up: {reason}")),
                extra,
            }
        }
        CbsResult::Infeasible { robot, nodes } => {
            extra.insert("nodes_expanded".into(), json!(nodes));
            let who = robot.map_or_else(String::new, |i| format!(" for robot {}", scenario.robots[i].id));
            SolverOutcome {
                paths: Vec::new(),
                solved: false,
                reason: Some(format!("no plan exists{who}")),
                extra,
            }
        }
    }
}

/// Check the plan, write the solution file, print the JSON line, pick the exit code.
fn finish(
    args: &PlanArgs,
    scenario: &Scenario,
    solver: MapfSolver,
    seed: u64,
    outcome: SolverOutcome,
    planning_ms: f64,
) -> ExitCode {
    let (starts, goals) = (scenario.starts(), scenario.goals());
    let report: Option<CheckReport> =
        outcome.solved.then(|| checker::check(&scenario.grid, &starts, &goals, &outcome.paths));
    let valid = report.as_ref().is_some_and(|r| r.feasible);
    let paths = if valid { outcome.paths } else { vec![Vec::new(); starts.len()] };
    let mut solution = Solution::new(&scenario.map_label(), solver.name(), starts, goals, paths);
    solution.solved = valid;
    solution.comp_time_ms = planning_ms.round();
    solution.seed = Some(seed);
    let metrics = solution.metrics(&scenario.grid);
    if let (Some(path), true) = (&args.svg, valid) {
        let labels: Vec<String> = scenario.robots.iter().map(|r| format!("robot {}", r.id)).collect();
        let drawing = qfleet_common::render::RunDrawing {
            grid: &scenario.grid,
            paths: &solution.paths,
            fallback: &[],
            labels: &labels,
            seconds_per_tick: 0.25,
            title: format!(
                "{}: {} plan, {} robots, SoC {}",
                scenario.name,
                solver.name(),
                labels.len(),
                metrics.soc
            ),
        };
        if let Err(e) = qfleet_common::render::save_run(path, &drawing) {
            eprintln!("error: cannot write {}: {e}", path.display());
            return ExitCode::from(2);
        }
    }
    let mut line = json!({
        "scenario": scenario.name,
        "solver": solver.name(),
        "solved": valid,
        "agents": scenario.robots.len(),
        "soc": if valid { metrics.soc } else { 0 },
        "soc_lb": metrics.soc_lb,
        "makespan": if valid { metrics.makespan } else { 0 },
        "makespan_lb": metrics.makespan_lb,
        "sum_of_loss": if valid { metrics.sum_of_loss } else { 0 },
        "planning_ms": (planning_ms * 1000.0).round() / 1000.0,
        "conflicts": report.as_ref().map_or(0, CheckReport::conflicts),
        "seed": seed,
    });
    if valid && let Some(obj) = line.as_object_mut() {
        // what the fleet's rules make of this plan: moves into a cell occupied at the tick
        // before, and the sum of costs when carried out in its order without them (none when
        // a rotation stops it)
        let following = checker::following(&solution.paths).len();
        let ordered = OrderedPlan::new(solution.paths.clone());
        let goals = scenario.goals();
        let fleet_soc = ordered.executed_costs(&vec![0; goals.len()], &goals).map(|c| c.iter().sum::<u64>());
        obj.insert("following".into(), json!(following));
        obj.insert("fleet_executed_soc".into(), json!(fleet_soc));
    }
    if let Some(obj) = line.as_object_mut() {
        obj.extend(outcome.extra);
        if let Some(reason) = &outcome.reason {
            obj.insert("reason".into(), json!(reason));
        }
    }
    if let Some(r) = report.as_ref().filter(|r| !r.feasible) {
        eprintln!("error: the {} plan failed the checker, not writing it:\n{}", solver.name(), r.summary(10));
    }
    if let Some(out) = &args.out {
        if let Err(e) = solution.write(out, &scenario.grid) {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        if let Some(obj) = line.as_object_mut() {
            obj.insert("out".into(), json!(out.display().to_string()));
        }
    }
    println!("{line}");
    if valid { ExitCode::SUCCESS } else { ExitCode::from(1) }
}
