//! `qfleet-coordinator plan --lifelong T`: the fleet runs T ticks offline and every robot gets
//! its next errand on arrival (see `qfleet_common::lifelong`), with its flags.
//!
//! The robots start where the scenario puts them; its goals are not used. Errands come from
//! `--tasks FILE` (a `.scen` file's goal columns, in order), else the scenario's `[tasks]`,
//! else a stream of uniformly random free cells seeded by `--seed`. `--rules fleet` steps under
//! the fleet's rules (no robot enters a cell occupied at the tick before), as the coordinator's
//! rolling window planner does, so offline prices those rules. The executed trajectories
//! are checked before anything is written; a run that fails the check exits 1.
//!
//! Exit codes: 0 a checked run, 1 a run that failed its check, 2 bad input.

use crate::plan_args::PlanArgs;
use qfleet_common::lifelong::tasks::TaskStream;
use qfleet_common::lifelong::{self, LifelongConfig, LifelongRun, Measures};
use qfleet_common::scenario::Scenario;
use qfleet_common::scenario::tasks::TaskSource;
use qfleet_common::solution::Solution;
use serde_json::{Value, json};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Default step budget: the League of Robot Runners' and the fleet's tick.
pub const DEFAULT_STEP_BUDGET_MS: u64 = 100;

/// A `plan` flag that means nothing with `--lifelong`.
fn inapplicable(args: &PlanArgs) -> Option<&'static str> {
    let given = [
        ("--solver", args.solver.is_some()),
        ("--order", args.order.is_some()),
        ("--time-limit-ms", args.time_limit_ms.is_some()),
        ("--refine", args.lns.refine.is_some()),
        ("--lns-encoding", args.lns.lns_encoding.is_some()),
        ("--svg", args.svg.is_some()),
    ];
    given.iter().find(|(_, set)| *set).map(|(flag, _)| *flag)
}

/// Run `plan --lifelong`.
pub fn run(args: &PlanArgs, steps: u32) -> ExitCode {
    if let Some(flag) = inapplicable(args) {
        eprintln!(
            "error: {flag} does nothing with --lifelong (the lifelong planner is PIBT, one step a tick; --rules picks its rules)"
        );
        return ExitCode::from(2);
    }
    let scenario = match args.source.load() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let seed = args.seed.or(scenario.planner.seed).unwrap_or(0);
    let starts = scenario.starts();
    let region = match lifelong::region(&scenario.grid, &starts) {
        Ok(r) => r,
        Err(message) => {
            eprintln!("error: {}: {message}", scenario.source.display());
            return ExitCode::from(2);
        }
    };
    let source = match (&args.lifelong.tasks, &scenario.tasks) {
        (Some(file), _) => TaskSource::Scen(file.clone()),
        (None, Some(section)) => section.source.clone(),
        (None, None) => TaskSource::Random { seed: None },
    };
    let mut stream = match TaskStream::from_source(&source, &scenario.grid, &region, seed) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let budget = args.lifelong.step_budget_ms.unwrap_or(DEFAULT_STEP_BUDGET_MS);
    let rules = args.lns.rules.unwrap_or_default();
    let cfg = LifelongConfig { steps, step_budget: Duration::from_millis(budget), seed, rules };
    let began = Instant::now();
    let executed = lifelong::run(&scenario.grid, &starts, &mut stream, &cfg);
    let run_ms = began.elapsed().as_secs_f64() * 1e3;
    if let Err(message) = lifelong::verify(&scenario.grid, &starts, &executed) {
        eprintln!("error: the lifelong run failed its check, nothing written:\n{message}");
        return ExitCode::from(1);
    }
    let measures = lifelong::report(&executed, &cfg);
    match write_outputs(args, &scenario, &executed, &measures, seed, run_ms, stream.label()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
    }
}

/// The JSON summary line, and the files asked for.
fn write_outputs(
    args: &PlanArgs,
    scenario: &Scenario,
    executed: &LifelongRun,
    measures: &Measures,
    seed: u64,
    run_ms: f64,
    tasks: &str,
) -> Result<(), String> {
    let mut line = json!({
        "scenario": scenario.name,
        "solver": solver_name(measures),
        "tasks": tasks,
        "seed": seed,
        "run_ms": (run_ms * 1e3).round() / 1e3,
    });
    let summary = serde_json::to_value(measures).map_err(|e| e.to_string())?;
    if let (Some(obj), Value::Object(m)) = (line.as_object_mut(), summary) {
        obj.extend(m);
    }
    if let Some(path) = &args.lifelong.errands_out {
        write_errands(path, executed)?;
    }
    if let Some(path) = &args.out {
        let finals: Vec<_> = executed.paths.iter().filter_map(|p| p.last().copied()).collect();
        let mut solution = Solution::new(
            &scenario.map_label(),
            solver_name(measures),
            scenario.starts(),
            finals,
            executed.paths.clone(),
        );
        solution.comp_time_ms = run_ms.round();
        solution.seed = Some(seed);
        solution.write(path, &scenario.grid).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &args.lifelong.report {
        let mut full = line.clone();
        if let Some(obj) = full.as_object_mut() {
            obj.insert("idle_ticks".into(), json!(executed.idle_ticks));
            obj.insert("wait_ticks".into(), json!(executed.wait_ticks));
        }
        let text = serde_json::to_string_pretty(&full).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    println!("{line}");
    Ok(())
}

/// The planner's name in the outputs: PIBT steps under the standard rules or the fleet's.
fn solver_name(measures: &Measures) -> &'static str {
    if measures.rules == "fleet" { "lifelong-pibt-fleet" } else { "lifelong-pibt" }
}

fn write_errands(path: &Path, executed: &LifelongRun) -> Result<(), String> {
    let fail = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
    let file = std::fs::File::create(path).map_err(fail)?;
    let mut out = std::io::BufWriter::new(file);
    for e in &executed.errands {
        let line = serde_json::to_string(e).map_err(|e| e.to_string())?;
        writeln!(out, "{line}").map_err(fail)?;
    }
    out.flush().map_err(fail)
}
