//! The planner suite: LaCAM's first solution and the anytime planner with QUBO, prioritised
//! and no refinement, on MovingAI maps from `data/mapf/` at three agent counts each, every plan
//! checked by the checker. Prints one Markdown row per instance and a summary.
//!
//! `cargo bench -p qfleet-common --bench planner_suite -- [--budget-ms 3000] [--seed 0] [--quick]`
//!
//! "vanilla" is LaCAM without PIBT's swap technique (the paper's LaCAM), "lacam" with it; both
//! are first solutions. "pp" and "qubo" refine LaCAM's first solution by large-neighbourhood
//! search for the whole budget (first solution included), re-planning each freed group by
//! prioritised planning or by the path-selection QUBO. `random-32-32-20` is not in the repo:
//! it is generated here (20% obstacles, seeded), with random starts and goals in its largest
//! connected part.
//!
//! "cells" is the same anytime planner with the space-time-cell QUBO move instead of path
//! selection (`--lns-encoding cells`); `--no-cells` skips it.
//!
//! Environment: `PLANNER_SUITE_ITERS=N` stops the LNS after N iterations instead of at the
//! budget, `PLANNER_SUITE_STATS=1` prints each anytime run's statistics to stderr,
//! `PLANNER_SUITE_SIZES=4,8,16` and `PLANNER_SUITE_BATCH=K` set the LNS group sizes and batch.

use qfleet_common::checker;
use qfleet_common::classical::{LacamLimits, LacamResult, lacam};
use qfleet_common::distance::{DistanceCache, DistanceTable};
use qfleet_common::lns::{Encoding, LnsConfig, Refiner};
use qfleet_common::planner::{AnytimeConfig, plan_anytime};
use qfleet_common::scenario::Scenario;
use qfleet_common::{Grid, Pos};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join("mapf").join(file)
}

/// LaCAM3's figures from `bench/reference/lacam3.md`: (scen, N) -> (3 s SoC, vanilla SoC).
const REFERENCE: &[(&str, usize, u64, Option<u64>)] = &[
    ("random-32-32-10", 100, 2386, Some(3243)),
    ("random-32-32-10", 200, 4976, Some(6894)),
    ("random-32-32-10", 300, 8017, Some(11551)),
    ("random-32-32-10", 400, 13795, Some(19248)),
    ("warehouse-10-20-10-2-1", 200, 20151, None),
    ("warehouse-10-20-10-2-1", 450, 49607, None),
    ("maze-32-32-4", 100, 5068, None),
    ("random-64-64-10", 200, 8422, Some(11152)),
    ("room-64-64-16", 200, 16660, Some(21417)),
    ("den520d", 200, 35081, Some(39045)),
    ("empty-32-32", 200, 4379, Some(6527)),
];

struct Instance {
    map: String,
    n: usize,
    grid: Grid,
    starts: Vec<Pos>,
    goals: Vec<Pos>,
}

fn movingai(map: &str, scen: &str, n: usize) -> Instance {
    let s = Scenario::from_movingai(&data(&format!("{map}.map")), &data(&format!("{scen}.scen")), n)
        .unwrap_or_else(|e| panic!("{e}"));
    Instance { map: map.into(), n, starts: s.starts(), goals: s.goals(), grid: s.grid }
}

/// A 32x32 map with 20% random obstacles and `n` random start/goal pairs in its largest
/// connected part (fixed seed).
fn random20(n: usize) -> Instance {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(20);
    let free: Vec<bool> = (0..32 * 32).map(|_| rng.random::<f64>() >= 0.2).collect();
    let grid = Grid::from_free(32, 32, free);
    let mut best: Vec<usize> = Vec::new();
    let mut seen = vec![false; grid.cell_count()];
    for c in 0..grid.cell_count() {
        if grid.is_free_id(c) && !seen[c] {
            let t = DistanceTable::from_target(&grid, c);
            let part: Vec<usize> = (0..grid.cell_count()).filter(|&x| t.distance(x).is_some()).collect();
            for &x in &part {
                seen[x] = true;
            }
            if part.len() > best.len() {
                best = part;
            }
        }
    }
    let mut a = best.clone();
    let mut b = best;
    a.shuffle(&mut rng);
    b.shuffle(&mut rng);
    let starts = a[..n].iter().map(|&c| grid.pos(c)).collect();
    let goals = b[..n].iter().map(|&c| grid.pos(c)).collect();
    Instance { map: "random-32-32-20".into(), n, grid, starts, goals }
}

fn suite(quick: bool) -> Vec<Instance> {
    let maps: &[(&str, &str, [usize; 3])] = &[
        ("empty-32-32", "empty-32-32-random-1", [50, 100, 200]),
        ("random-32-32-10", "random-32-32-10-random-1", [200, 300, 400]),
        ("random-64-64-10", "random-64-64-10-random-1", [50, 100, 200]),
        ("maze-32-32-4", "maze-32-32-4-random-1", [30, 60, 100]),
        ("room-64-64-16", "room-64-64-16-random-1", [50, 100, 200]),
        ("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1", [100, 200, 450]),
        ("den520d", "den520d-random-1", [50, 100, 200]),
    ];
    let mut out = Vec::new();
    for &(map, scen, counts) in maps {
        for &n in if quick { &counts[..1] } else { &counts[..] } {
            out.push(movingai(map, scen, n));
        }
    }
    for n in if quick { vec![50] } else { vec![50, 100, 150] } {
        out.push(random20(n));
    }
    out
}

fn lb(inst: &Instance) -> u64 {
    qfleet_common::solution::metrics(&inst.grid, &inst.starts, &inst.goals, &[]).soc_lb
}

fn checked_soc(inst: &Instance, paths: &[Vec<Pos>]) -> u64 {
    let report = checker::check(&inst.grid, &inst.starts, &inst.goals, paths);
    assert!(report.feasible, "{} n={}: plan failed the checker: {}", inst.map, inst.n, report.summary(3));
    report.metrics.map_or(0, |m| m.soc)
}

struct FirstRun {
    ms: f64,
    soc: Option<u64>,
}

fn first(inst: &Instance, swap: bool, seed: u64, budget: Duration) -> FirstRun {
    let t = Instant::now();
    let limits = LacamLimits { time_limit: Some(budget), max_nodes: None, seed, swap, rotations: true };
    let r = lacam(&inst.grid, &DistanceCache::new(), &inst.starts, &inst.goals, &limits);
    let ms = t.elapsed().as_secs_f64() * 1000.0;
    match r {
        LacamResult::Solved(s) => FirstRun { ms, soc: Some(checked_soc(inst, &s.paths)) },
        _ => FirstRun { ms, soc: None },
    }
}

struct AnytimeRun {
    soc: Option<u64>,
    first_ms: f64,
    iterations: u64,
    qubo_gain: u64,
    beyond_pp: u64,
    accepted: u64,
}

/// CPU time of this process in ms, all threads (Linux `/proc/self/stat`, 10 ms ticks; 0
/// elsewhere): a measure of work that other load on the machine disturbs less than wall-clock
/// time.
fn cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let after = s.rsplit_once(')')?.1;
            let f: Vec<&str> = after.split_whitespace().collect();
            // fields 14 and 15 of the file (utime, stime) are 12 and 13 after the name
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks * 10.0)
        })
        .unwrap_or(0.0)
}

fn anytime(inst: &Instance, refiner: Refiner, encoding: Encoding, seed: u64, budget: Duration) -> AnytimeRun {
    // PLANNER_SUITE_ITERS=N: stop after N iterations instead of at the budget (for comparing
    // variants by work on a loaded machine)
    let max_iterations = std::env::var("PLANNER_SUITE_ITERS").ok().and_then(|v| v.parse().ok());
    let cfg = AnytimeConfig {
        time_limit: if max_iterations.is_some() { Duration::from_secs(600) } else { budget },
        seed,
        lns: {
            let mut l = LnsConfig { refiner, encoding, max_iterations, ..LnsConfig::default() };
            if let Some(b) = std::env::var("PLANNER_SUITE_BATCH").ok().and_then(|v| v.parse().ok()) {
                l.batch = b;
            }
            if let Ok(v) = std::env::var("PLANNER_SUITE_SIZES") {
                l.group_sizes = v.split(',').filter_map(|x| x.parse().ok()).collect();
            }
            l
        },
        swap: true,
    };
    let cpu = cpu_ms();
    let p = plan_anytime(&inst.grid, &inst.starts, &inst.goals, &[], &cfg);
    if std::env::var_os("PLANNER_SUITE_STATS").is_some() {
        eprintln!(
            "{} {} {} {}: cpu {:.0} ms, soc/lb {:.3}, {:?}",
            inst.map,
            inst.n,
            refiner.name(),
            encoding.name(),
            cpu_ms() - cpu,
            p.stats.soc_final as f64 / lb(inst) as f64,
            p.stats
        );
    }
    AnytimeRun {
        soc: p.solved.then(|| checked_soc(inst, &p.paths)),
        first_ms: p.first_solution_ms,
        iterations: p.stats.iterations,
        qubo_gain: p.stats.qubo_improved_soc,
        beyond_pp: p.stats.qubo_beyond_pp_soc,
        accepted: p.stats.accepted,
    }
}

/// The median of a list of `Option`s, `None` counting as worse than any value (so the median
/// is `None` when at least half the runs failed).
fn median_opt<T: Copy + PartialOrd>(mut v: Vec<Option<T>>) -> Option<T> {
    v.sort_by(|a, b| match (a, b) {
        (Some(x), Some(y)) => x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => std::cmp::Ordering::Equal,
    });
    v.get(v.len() / 2).copied().flatten()
}

fn median_first(runs: Vec<FirstRun>) -> FirstRun {
    FirstRun {
        ms: median(runs.iter().map(|r| r.ms).collect()),
        soc: median_opt(runs.iter().map(|r| r.soc).collect()),
    }
}

fn median_anytime(runs: Vec<AnytimeRun>) -> AnytimeRun {
    let med =
        |f: &dyn Fn(&AnytimeRun) -> u64| median_opt(runs.iter().map(|r| Some(f(r))).collect()).unwrap_or(0);
    AnytimeRun {
        soc: median_opt(runs.iter().map(|r| r.soc).collect()),
        first_ms: median(runs.iter().map(|r| r.first_ms).collect()),
        iterations: med(&|r| r.iterations),
        qubo_gain: med(&|r| r.qubo_gain),
        beyond_pp: med(&|r| r.beyond_pp),
        accepted: med(&|r| r.accepted),
    }
}

fn ratio(soc: Option<u64>, lb: u64) -> String {
    soc.map_or("-".into(), |s| format!("{:.3}", s as f64 / lb as f64))
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn geomean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x.ln()).sum::<f64>() / v.len() as f64).exp()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).and_then(|v| v.parse::<u64>().ok())
    };
    let budget = Duration::from_millis(value("--budget-ms").unwrap_or(3000));
    let seed = value("--seed").unwrap_or(0);
    // `--seeds K`: run every instance with seeds `seed .. seed + K` and print medians
    let seeds = value("--seeds").unwrap_or(1).max(1);
    let quick = args.iter().any(|a| a == "--quick");
    // `--only MAP` or `--only MAP:N`: run the matching instances only
    // `--no-vanilla`: skip the vanilla LaCAM column (it spends the whole budget where it fails)
    let no_vanilla = args.iter().any(|a| a == "--no-vanilla");
    // `--no-cells`: skip the space-time-cell encoding's column
    let no_cells = args.iter().any(|a| a == "--no-cells");
    let mut r_cells: Vec<f64> = Vec::new();
    let mut path_wins = (0u64, 0u64);
    let mut enc_totals = (0u64, 0u64, 0u64, 0u64);
    let only = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).cloned();
    println!("budget {} ms, seed {seed}, rayon threads {}", budget.as_millis(), rayon::current_num_threads());
    println!();
    println!(
        "| map | N | LB | vanilla: ms, SoC/LB | lacam (= none): ms, SoC/LB | pp | qubo | qubo first ms | pp / qubo iters | QUBO gain (beyond PP) | LaCAM3 3 s / vanilla | qubo SoC ÷ LaCAM3 3 s | qubo SoC ÷ our vanilla | cells: SoC/LB, accepted, gain | path: accepted |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let (mut r_none, mut r_pp, mut r_qubo, mut r_ref, mut r_qubo_ref) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut first_ms, mut vanilla_ms, mut qubo_first_ms) = (vec![], vec![], vec![]);
    let (mut solved, mut total) = (0, 0);
    let mut vs_ref: Vec<f64> = Vec::new();
    let (mut qubo_wins, mut pp_wins, mut ties) = (0, 0, 0);
    for inst in suite(quick) {
        if let Some(o) = &only {
            let (m, n) = o.split_once(':').map_or((o.as_str(), None), |(m, n)| (m, n.parse::<usize>().ok()));
            if inst.map != m || n.is_some_and(|n| n != inst.n) {
                continue;
            }
        }
        let lb = lb(&inst);
        let seed_list: Vec<u64> = (seed..seed + seeds).collect();
        let vanilla = median_first(
            seed_list
                .iter()
                .map(|&s| {
                    if no_vanilla { FirstRun { ms: 0.0, soc: None } } else { first(&inst, false, s, budget) }
                })
                .collect(),
        );
        let lacam_run = median_first(seed_list.iter().map(|&s| first(&inst, true, s, budget)).collect());
        let pp = median_anytime(
            seed_list.iter().map(|&s| anytime(&inst, Refiner::Pp, Encoding::Path, s, budget)).collect(),
        );
        let qubo = median_anytime(
            seed_list.iter().map(|&s| anytime(&inst, Refiner::Qubo, Encoding::Path, s, budget)).collect(),
        );
        let cells = if no_cells {
            None
        } else {
            Some(median_anytime(
                seed_list
                    .iter()
                    .map(|&s| anytime(&inst, Refiner::Qubo, Encoding::Cells, s, budget))
                    .collect(),
            ))
        };
        if let Some(c) = &cells {
            r_cells.extend(c.soc.map(|s| s as f64 / lb as f64));
            path_wins.0 += u64::from(qubo.soc.is_some() && (c.soc.is_none() || qubo.soc < c.soc));
            path_wins.1 += u64::from(c.soc.is_some() && (qubo.soc.is_none() || c.soc < qubo.soc));
            enc_totals.0 += qubo.accepted;
            enc_totals.1 += qubo.qubo_gain;
            enc_totals.2 += c.accepted;
            enc_totals.3 += c.qubo_gain;
        }
        total += 1;
        solved += usize::from(qubo.soc.is_some());
        let reference = REFERENCE.iter().find(|r| r.0 == inst.map && r.1 == inst.n);
        if let (Some(a), Some(b)) = (pp.soc, qubo.soc) {
            match b.cmp(&a) {
                std::cmp::Ordering::Less => qubo_wins += 1,
                std::cmp::Ordering::Greater => pp_wins += 1,
                std::cmp::Ordering::Equal => ties += 1,
            }
        }
        let f = |x: Option<u64>| x.map(|s| s as f64 / lb as f64);
        r_none.extend(f(lacam_run.soc));
        r_pp.extend(f(pp.soc));
        r_qubo.extend(f(qubo.soc));
        if let (Some(r), Some(q)) = (reference, qubo.soc) {
            r_ref.push(r.2 as f64 / lb as f64);
            r_qubo_ref.push(q as f64 / lb as f64);
            vs_ref.push(q as f64 / r.2 as f64);
        }
        if lacam_run.soc.is_some() {
            first_ms.push(lacam_run.ms);
        }
        if vanilla.soc.is_some() {
            vanilla_ms.push(vanilla.ms);
        }
        qubo_first_ms.push(qubo.first_ms);
        let refcell = reference.map_or("".into(), |r| {
            format!("{} / {}", ratio(Some(r.2), lb), r.3.map_or("not solved".into(), |v| ratio(Some(v), lb)))
        });
        println!(
            "| {} | {} | {lb} | {} | {:.1}, {} | {} | {} | {:.1} | {} / {} | {} ({}) | {refcell} | {} | {} | {} | {} |",
            inst.map,
            inst.n,
            if vanilla.soc.is_some() {
                format!("{:.1}, {}", vanilla.ms, ratio(vanilla.soc, lb))
            } else {
                "not solved".into()
            },
            lacam_run.ms,
            ratio(lacam_run.soc, lb),
            ratio(pp.soc, lb),
            ratio(qubo.soc, lb),
            qubo.first_ms,
            pp.iterations,
            qubo.iterations,
            qubo.qubo_gain,
            qubo.beyond_pp,
            match (qubo.soc, reference) {
                (Some(q), Some(r)) => format!("{:.3}", q as f64 / r.2 as f64),
                _ => String::new(),
            },
            match (qubo.soc, vanilla.soc) {
                (Some(q), Some(v)) => format!("{:.3}", q as f64 / v as f64),
                _ => "-".into(),
            },
            cells.as_ref().map_or("-".into(), |c| format!(
                "{}, {}, {}",
                ratio(c.soc, lb),
                c.accepted,
                c.qubo_gain
            )),
            qubo.accepted,
        );
    }
    println!();
    println!("solved (qubo, every plan checked): {solved}/{total}");
    println!(
        "geometric mean SoC/LB: none {:.3}, pp {:.3}, qubo {:.3}; qubo better than pp on {qubo_wins}, worse on {pp_wins}, tied on {ties}",
        geomean(&r_none),
        geomean(&r_pp),
        geomean(&r_qubo)
    );
    println!(
        "on the {} instances with LaCAM3 figures: LaCAM3 3 s {:.3}, qubo {:.3} (geometric mean SoC/LB)",
        r_ref.len(),
        geomean(&r_ref),
        geomean(&r_qubo_ref)
    );
    println!(
        "qubo SoC within 5% of LaCAM3's on {} of {}; largest ratio {:.3}",
        vs_ref.iter().filter(|&&x| x <= 1.05).count(),
        vs_ref.len(),
        vs_ref.iter().copied().fold(0.0, f64::max)
    );
    if !no_cells {
        println!(
            "encodings at the same budget: path (default) SoC/LB {:.3}, {} accepted, {} SoC removed; cells {:.3}, {} accepted, {} SoC removed; path better on {}, cells on {}",
            geomean(&r_qubo),
            enc_totals.0,
            enc_totals.1,
            geomean(&r_cells),
            enc_totals.2,
            enc_totals.3,
            path_wins.0,
            path_wins.1
        );
    }
    println!(
        "median first-solution ms: lacam {:.1}, vanilla {:.1} (solved {} of {total}), qubo's first {:.1}",
        median(first_ms),
        median(vanilla_ms.clone()),
        vanilla_ms.len(),
        median(qubo_first_ms)
    );
}
