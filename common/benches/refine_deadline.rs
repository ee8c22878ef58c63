//! How closely the LNS refinement keeps to its deadline: the coordinator's backbone refines a
//! new LaCAM plan until the window's deadline, and every millisecond past it is a millisecond
//! of the window's latency. From several configurations along a LaCAM plan of the first N
//! robots of a MovingAI scenario (the configurations a fleet re-plans from mid-run), LaCAM
//! plans again without rotations (as for the fleet's cautious robots), then the refinement
//! runs with a deadline `--budget-ms` after it starts. Prints, per configuration, LaCAM's
//! time, the refinement's time past its deadline and its iterations, then the median and
//! maximum overshoot.
//!
//! `cargo bench -p qfleet-common --bench refine_deadline -- [--agents 100] [--budget-ms 30]
//! [--map random-32-32-10] [--seeds 5]`

use qfleet_common::Pos;
use qfleet_common::classical::{LacamLimits, LacamResult, lacam};
use qfleet_common::distance::DistanceCache;
use qfleet_common::lns::{Instance, LnsConfig, refine};
use qfleet_common::scenario::Scenario;
use std::path::Path;
use std::time::{Duration, Instant};

struct Options {
    agents: usize,
    budget: Duration,
    map: String,
    seeds: u64,
}

fn options() -> Options {
    let mut o =
        Options { agents: 100, budget: Duration::from_millis(30), map: "random-32-32-10".into(), seeds: 5 };
    let args: Vec<String> = std::env::args().collect();
    let value = |i: usize| args.get(i + 1).cloned().unwrap_or_default();
    for (i, a) in args.iter().enumerate() {
        match a.as_str() {
            "--agents" => o.agents = value(i).parse().unwrap_or(o.agents),
            "--budget-ms" => o.budget = Duration::from_millis(value(i).parse().unwrap_or(30)),
            "--map" => o.map = value(i),
            "--seeds" => o.seeds = value(i).parse().unwrap_or(o.seeds),
            _ => {}
        }
    }
    o
}

fn limits(seed: u64) -> LacamLimits {
    LacamLimits {
        time_limit: Some(Duration::from_secs(5)),
        max_nodes: None,
        seed,
        swap: true,
        rotations: false,
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    let o = options();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/mapf");
    let map = root.join(format!("{}.map", o.map));
    let scen = root.join(format!("{}-random-1.scen", o.map));
    let scenario = Scenario::from_movingai(&map, &scen, o.agents).unwrap_or_else(|e| panic!("{e}"));
    let grid = &scenario.grid;
    let starts: Vec<Pos> = scenario.robots.iter().map(|r| r.start).collect();
    let goals: Vec<Pos> = scenario.robots.iter().map(|r| r.goal).collect();
    let distances = DistanceCache::new();
    let LacamResult::Solved(whole) = lacam(grid, &distances, &starts, &goals, &limits(1)) else {
        panic!("LaCAM found no plan for {} agents on {}", o.agents, o.map);
    };
    let length = whole.paths.iter().map(Vec::len).max().unwrap_or(1);
    println!("| step | seed | LaCAM ms | refinement past its deadline ms | iterations |");
    println!("|---|---|---|---|---|");
    let mut overshoots = Vec::new();
    for step in (0..length).step_by((length / 4).max(1)).take(4) {
        let here: Vec<Pos> = whole.paths.iter().map(|p| p[step.min(p.len() - 1)]).collect();
        for seed in 0..o.seeds {
            let searched = Instant::now();
            let LacamResult::Solved(plan) = lacam(grid, &distances, &here, &goals, &limits(seed + 7)) else {
                continue;
            };
            let started = Instant::now();
            let deadline = started + o.budget;
            let inst =
                Instance { grid, distances: &distances, starts: &here, goals: &goals, start_times: &[] };
            let lns = LnsConfig { seed, max_iterations: None, ..LnsConfig::default() };
            let (_, stats) = refine(&inst, &plan.paths, &lns, deadline);
            let past = Instant::now().saturating_duration_since(deadline);
            overshoots.push(ms(past));
            println!(
                "| {step} | {seed} | {:.1} | {:.2} | {} |",
                ms(started - searched),
                ms(past),
                stats.iterations
            );
        }
    }
    overshoots.sort_by(f64::total_cmp);
    let median = overshoots.get(overshoots.len() / 2).copied().unwrap_or(0.0);
    let max = overshoots.last().copied().unwrap_or(0.0);
    println!(
        "\n{} agents on {}, budget {} ms: overshoot median {median:.2} ms, max {max:.2} ms over {} runs",
        o.agents,
        o.map,
        o.budget.as_millis(),
        overshoots.len()
    );
}
