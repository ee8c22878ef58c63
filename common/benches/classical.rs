//! Benchmarks of the classical baselines: prioritised planning and CBS on the paper's scenarios
//! (`scenarios/paper/*.toml`) and on random-32-32-10 with 25, 50 and 100 agents.
//!
//! Before timing, every case is planned once and a summary line is printed to stderr with the
//! sums of costs, the lower bound and CBS's node count (or why it gave up); CBS is timed only
//! on the cases it solves within its one-shot budget. Run with
//! `cargo bench -p qfleet-common --bench classical`.

use criterion::{Criterion, criterion_group, criterion_main};
use qfleet_common::checker;
use qfleet_common::classical::{
    CbsLimits, CbsResult, PriorityOrder, SearchLimits, Time, cbs_with_start_times,
    prioritized_with_start_times,
};
use qfleet_common::distance::DistanceCache;
use qfleet_common::scenario::Scenario;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Budget of the one-shot CBS attempt that decides whether a case is timed.
const CBS_BUDGET: Duration = Duration::from_secs(10);

struct Case {
    name: String,
    scenario: Scenario,
    start_times: Vec<Time>,
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn cases() -> Vec<Case> {
    let root = workspace_root();
    let paper = [
        "5x5-easy-1",
        "5x5-medium-1",
        "5x5-hard-1",
        "5x5-easy-2",
        "5x5-medium-2",
        "5x5-hard-2",
        "10x10-easy-4",
        "10x10-medium-4",
        "10x10-hard-4",
        "10x10-hard-4-delayed",
    ];
    let mut scenarios: Vec<(String, Scenario)> = paper
        .iter()
        .map(|name| {
            let path = root.join("scenarios/paper").join(format!("{name}.toml"));
            let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
            (name.to_string(), scenario)
        })
        .collect();
    let map = root.join("data/mapf/random-32-32-10.map");
    let scen = root.join("data/mapf/random-32-32-10-random-1.scen");
    for n in [25, 50, 100] {
        let scenario = Scenario::from_movingai(&map, &scen, n).unwrap_or_else(|e| panic!("{e}"));
        scenarios.push((format!("random-32-32-10-{n}"), scenario));
    }
    scenarios
        .into_iter()
        .map(|(name, scenario)| {
            let start_times = scenario.robots.iter().map(|r| r.start_time as Time).collect();
            Case { name, scenario, start_times }
        })
        .collect()
}

fn run_pp(case: &Case, order: PriorityOrder) -> qfleet_common::classical::PlanResult {
    let s = &case.scenario;
    let distances = DistanceCache::new();
    let limits = SearchLimits::default();
    prioritized_with_start_times(
        &s.grid,
        &distances,
        &s.starts(),
        &s.goals(),
        &case.start_times,
        order,
        &limits,
    )
}

fn run_cbs(case: &Case, time_limit: Option<Duration>) -> CbsResult {
    let s = &case.scenario;
    let limits = CbsLimits { time_limit, max_nodes: 1_000_000, ..CbsLimits::default() };
    cbs_with_start_times(&s.grid, &DistanceCache::new(), &s.starts(), &s.goals(), &case.start_times, &limits)
}

/// Plan once with both planners, check both plans, print one summary line; true when CBS
/// solved the case within its budget.
fn summarise(case: &Case) -> bool {
    let s = &case.scenario;
    let (starts, goals) = (s.starts(), s.goals());
    let pp = run_pp(case, PriorityOrder::LongestFirst);
    let pp_input = run_pp(case, PriorityOrder::Input);
    let input_report = checker::check(&s.grid, &starts, &goals, &pp_input.paths);
    assert!(
        !pp_input.solved || input_report.feasible,
        "{}: PP plan rejected: {}",
        case.name,
        input_report.summary(5)
    );
    let pp_report = checker::check(&s.grid, &starts, &goals, &pp.paths);
    let lb = pp_report.metrics.as_ref().map_or(0, |m| m.soc_lb);
    let started = Instant::now();
    let cbs = run_cbs(case, Some(CBS_BUDGET));
    let cbs_ms = started.elapsed().as_secs_f64() * 1e3;
    let cbs_text = match &cbs {
        CbsResult::Solved(sol) => {
            let report = checker::check(&s.grid, &starts, &goals, &sol.paths);
            assert!(report.feasible, "{}: CBS plan rejected: {}", case.name, report.summary(5));
            format!("cbs_soc={} cbs_nodes={} cbs_once_ms={cbs_ms:.1}", sol.soc, sol.nodes_expanded)
        }
        other => format!("cbs={other:?} after {cbs_ms:.0} ms"),
    };
    assert!(!pp.solved || pp_report.feasible, "{}: PP plan rejected: {}", case.name, pp_report.summary(5));
    eprintln!(
        "SUMMARY {} agents={} soc_lb={lb} pp_solved={} pp_soc={} pp_ratio={:.3} pp_input_solved={} \
         pp_input_soc={} pp_input_ratio={:.3} {cbs_text}",
        case.name,
        starts.len(),
        pp.solved,
        pp.soc,
        pp.soc as f64 / lb.max(1) as f64,
        pp_input.solved,
        pp_input.soc,
        pp_input.soc as f64 / lb.max(1) as f64,
    );
    matches!(cbs, CbsResult::Solved(_))
}

fn classical(c: &mut Criterion) {
    let cases = cases();
    let cbs_solves: Vec<bool> = cases.iter().map(summarise).collect();
    let mut group = c.benchmark_group("classical");
    group.sample_size(10).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(1));
    for (case, &solvable) in cases.iter().zip(&cbs_solves) {
        group.bench_function(format!("pp/{}", case.name), |b| {
            b.iter(|| black_box(run_pp(case, PriorityOrder::LongestFirst)))
        });
        group.bench_function(format!("pp_input/{}", case.name), |b| {
            b.iter(|| black_box(run_pp(case, PriorityOrder::Input)))
        });
        if solvable {
            group.bench_function(format!("cbs/{}", case.name), |b| b.iter(|| black_box(run_cbs(case, None))));
        }
    }
    group.finish();
}

criterion_group!(benches, classical);
criterion_main!(benches);
