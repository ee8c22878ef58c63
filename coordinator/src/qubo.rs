//! `qfleet-coordinator qubo`: solve, evaluate, draw and generate QUBO files (dimod COO text).

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Subcommand};
use qfleet_common::qubo::{Qubo, QuboBuilder, coo, spy};
use qfleet_common::scenario::Annealer;
use qfleet_common::solver::{ExactSolver, Qaoa, Sample, SimulatedAnnealing, SolveOptions, Solver};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Subcommand)]
pub enum QuboCommand {
    /// Solve a COO file and print one JSON line of results.
    Solve(SolveArgs),
    /// Print the energy (offset included) of a 0/1 string, one character per variable.
    Energy { file: PathBuf, sample: String },
    /// Draw the sparsity pattern of a COO file as SVG.
    Spy {
        file: PathBuf,
        #[arg(long)]
        svg: PathBuf,
    },
    /// Write a random sparse QUBO as COO (for benchmarks): couplings uniform in [-1, 1].
    Random(RandomArgs),
}

#[derive(Args)]
pub struct SolveArgs {
    file: PathBuf,
    /// QUBO solver (the same word as `plan --annealer`).
    #[arg(long, alias = "solver", default_value = "sa",
        value_parser = PossibleValuesParser::new(Annealer::NAMES).try_map(|s| s.parse::<Annealer>()))]
    annealer: Annealer,
    #[arg(long, default_value_t = 100)]
    reads: usize,
    #[arg(long, default_value_t = 1000)]
    sweeps: usize,
    /// Sampler seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores). Never changes the result.
    #[arg(long)]
    threads: Option<usize>,
    /// QAOA layers p.
    #[arg(long)]
    layers: Option<usize>,
    /// Also write every sample as `energy 0101...` lines to this file.
    #[arg(long)]
    samples_out: Option<PathBuf>,
}

#[derive(Args)]
pub struct RandomArgs {
    #[arg(long)]
    variables: usize,
    /// Couplings per variable on average.
    #[arg(long, default_value_t = 10)]
    degree: usize,
    /// Seed of the random couplings.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the QUBO here (dimod COO).
    #[arg(long = "qubo-out", alias = "out", value_name = "FILE")]
    out: PathBuf,
}

pub fn run(cmd: QuboCommand) -> ExitCode {
    let result = match cmd {
        QuboCommand::Solve(args) => solve(&args),
        QuboCommand::Energy { file, sample } => energy(&file, &sample),
        QuboCommand::Spy { file, svg } => draw(&file, &svg),
        QuboCommand::Random(args) => random(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
    }
}

fn load(file: &Path) -> Result<Qubo, String> {
    coo::read(file).map_err(|e| e.to_string())
}

fn solve(args: &SolveArgs) -> Result<(), String> {
    let model = load(&args.file)?;
    let options = SolveOptions {
        seed: args.seed,
        reads: args.reads,
        sweeps: args.sweeps,
        threads: args.threads,
        ..SolveOptions::default()
    };
    let solver: Box<dyn Solver> = match args.annealer {
        Annealer::Sa => Box::new(SimulatedAnnealing::default()),
        Annealer::Exact => Box::new(ExactSolver::default()),
        Annealer::Qaoa => {
            let defaults = Qaoa::default();
            Box::new(Qaoa { layers: args.layers.unwrap_or(defaults.layers), ..defaults })
        }
    };
    let started = Instant::now();
    let samples = solver.solve(&model, &options).map_err(|e| format!("{}: {e}", args.file.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    if let Some(path) = &args.samples_out {
        write_samples(path, &samples)?;
    }
    let stats = model.stats();
    let best = samples.first().ok_or("the solver returned no sample")?;
    let mean = samples.iter().map(|s| s.energy).sum::<f64>() / samples.len() as f64;
    let updates = (stats.variables * args.sweeps * args.reads) as f64;
    let ns_per_update = (args.annealer == Annealer::Sa).then(|| seconds * 1e9 / updates.max(1.0));
    let line = serde_json::json!({
        "file": args.file.display().to_string(),
        "solver": solver.name(),
        "variables": stats.variables,
        "terms": stats.terms,
        "reads": args.reads,
        "sweeps": args.sweeps,
        "seed": args.seed,
        "threads": args.threads.unwrap_or_else(rayon::current_num_threads),
        "best_energy": best.energy,
        "mean_energy": mean,
        "seconds": seconds,
        "ns_per_update": ns_per_update,
        "best_sample": bits(&best.state),
    });
    println!("{line}");
    Ok(())
}

fn bits(state: &[u8]) -> String {
    state.iter().map(|&b| if b != 0 { '1' } else { '0' }).collect()
}

fn write_samples(path: &Path, samples: &[Sample]) -> Result<(), String> {
    let text: String = samples.iter().map(|s| format!("{} {}\n", s.energy, bits(&s.state))).collect();
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

fn energy(file: &Path, sample: &str) -> Result<(), String> {
    let model = load(file)?;
    let state = parse_sample(sample, model.num_vars())?;
    println!("{}", model.energy(&state));
    Ok(())
}

fn parse_sample(sample: &str, variables: usize) -> Result<Vec<u8>, String> {
    let state: Vec<u8> = sample
        .chars()
        .enumerate()
        .map(|(i, c)| match c {
            '0' => Ok(0),
            '1' => Ok(1),
            other => Err(format!("sample character {} is {other:?}, expected 0 or 1", i + 1)),
        })
        .collect::<Result<_, _>>()?;
    if state.len() != variables {
        return Err(format!("sample has {} values, the model has {variables} variables", state.len()));
    }
    Ok(state)
}

fn draw(file: &Path, svg: &Path) -> Result<(), String> {
    let model = load(file)?;
    spy::write_spy(svg, &model).map_err(|e| format!("{}: {e}", svg.display()))
}

fn random(args: &RandomArgs) -> Result<(), String> {
    let n = args.variables;
    if n < 2 {
        return Err("--variables must be at least 2".into());
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let mut builder = QuboBuilder::new(n);
    for i in 0..n {
        builder.add_linear(i, rng.random_range(-1.0..1.0));
    }
    for _ in 0..n * args.degree / 2 {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        builder.add_quadratic(i, j, rng.random_range(-1.0..1.0));
    }
    coo::write(&args.out, &builder.build()).map_err(|e| e.to_string())
}
