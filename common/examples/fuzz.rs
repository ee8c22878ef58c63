//! The fuzz driver: runs each decoder target (wire messages in bincode and JSON, scenario TOML,
//! MovingAI `.map` and `.scen`, COO, lacam3 solutions) for a given time or number of inputs,
//! with a seeded mutator over the seed corpus (the files in `data/mapf/` and `scenarios/`),
//! and prints one JSON line per target: inputs, accepted, rejected, kinds of rejection, panics,
//! over-budget allocations, peak bytes held by one input. Exits 1 when any input panicked or
//! allocated beyond its budget, after writing each such input to `--out`.
//!
//! ```text
//! cargo run --release -p qfleet-common --example fuzz -- --seconds 60 [--seed 1] [--target coo] [--out fuzz-failures]
//! cargo run --release -p qfleet-common --example fuzz -- --inputs 100000
//! ```

#[path = "../tests/fuzz_targets/mod.rs"]
mod fuzz_targets;

use fuzz_targets::{Limit, Report, targets};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[global_allocator]
static METER: fuzz_targets::meter::Meter = fuzz_targets::meter::Meter;

struct Args {
    limit: Limit,
    seed: u64,
    only: Vec<String>,
    out: PathBuf,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        limit: Limit::Time(Duration::from_secs(10)),
        seed: 1,
        only: Vec::new(),
        out: PathBuf::from("fuzz-failures"),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match flag.as_str() {
            "--seconds" => {
                let s: f64 = value("--seconds")?.parse().map_err(|e| format!("--seconds: {e}"))?;
                if !(s.is_finite() && s > 0.0) {
                    return Err("--seconds must be a positive number".into());
                }
                args.limit = Limit::Time(Duration::from_secs_f64(s));
            }
            "--inputs" => {
                args.limit = Limit::Inputs(value("--inputs")?.parse().map_err(|e| format!("--inputs: {e}"))?)
            }
            "--seed" => args.seed = value("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--target" => args.only.push(value("--target")?),
            "--out" => args.out = PathBuf::from(value("--out")?),
            "--help" | "-h" => {
                return Err(
                    "usage: fuzz [--seconds S | --inputs N] [--seed N] [--target NAME]... [--out DIR]".into(),
                );
            }
            other => return Err(format!("unknown argument `{other}` (try --help)")),
        }
    }
    Ok(args)
}

fn json_line(r: &Report) -> String {
    format!(
        "{{\"target\":\"{}\",\"seed\":{},\"seconds\":{:.1},\"inputs\":{},\"inputs_per_s\":{:.0},\"accepted\":{},\"rejected\":{},\"rejection_kinds\":{},\"panics\":{},\"over_budget\":{},\"max_peak_bytes\":{},\"corpus\":{}}}",
        r.target,
        r.seed,
        r.elapsed.as_secs_f64(),
        r.inputs,
        r.inputs as f64 / r.elapsed.as_secs_f64().max(1e-9),
        r.accepted,
        r.rejected,
        r.rejection_kinds,
        r.panics.len(),
        r.over_budget.len(),
        r.max_peak,
        r.corpus
    )
}

fn save(out: &std::path::Path, r: &Report) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    for (kind, failures) in [("panic", &r.panics), ("alloc", &r.over_budget)] {
        for (i, f) in failures.iter().enumerate().take(20) {
            let path = out.join(format!("{}-{kind}-{i}.bin", r.target));
            std::fs::write(&path, &f.input).map_err(|e| format!("{}: {e}", path.display()))?;
            eprintln!("{}: {kind}: {} (input saved as {})", r.target, f.reason, path.display());
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let all = targets::all();
    let known: Vec<&str> = all.iter().map(|t| t.name).collect();
    if let Some(bad) = args.only.iter().find(|n| !known.contains(&n.as_str())) {
        eprintln!("error: unknown target `{bad}`; targets: {}", known.join(", "));
        return ExitCode::from(2);
    }
    let mut failed = 0;
    for target in all.iter().filter(|t| args.only.is_empty() || args.only.iter().any(|n| n == t.name)) {
        let report = fuzz_targets::fuzz(target, args.seed, args.limit);
        println!("{}", json_line(&report));
        if report.failures() > 0 {
            failed += report.failures();
            if let Err(e) = save(&args.out, &report) {
                eprintln!("error: {e}");
            }
        }
    }
    if failed > 0 {
        eprintln!("{failed} failing inputs");
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}
