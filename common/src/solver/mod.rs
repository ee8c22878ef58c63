//! Solvers for [`crate::qubo::Qubo`] models behind one trait.
//!
//! Every solver takes a seed, a number of reads, optional warm-start states and an optional time
//! budget, and returns samples sorted by energy, best first. Results for a seed never depend on
//! the number of threads: each read draws from its own generator seeded by `(seed, read index)`.

use crate::qubo::Qubo;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Duration;

pub mod exact;
pub mod qaoa;
pub mod sa;
pub mod sweep;

pub use exact::ExactSolver;
pub use qaoa::Qaoa;
pub use sa::SimulatedAnnealing;

/// What a solve call may use.
#[derive(Clone, Debug)]
pub struct SolveOptions {
    pub seed: u64,
    /// Independent reads (restarts); each yields one sample.
    pub reads: usize,
    /// Sweeps per read for annealing-type solvers.
    pub sweeps: usize,
    /// Warm-start states; read `k` starts from `initial_states[k % len]` when non-empty.
    pub initial_states: Vec<Vec<u8>>,
    /// Stop early and return the best so far when this runs out.
    pub time_budget: Option<Duration>,
    /// Worker threads; `None` uses the current rayon pool. Never changes the result.
    pub threads: Option<usize>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            seed: 0,
            reads: 32,
            sweeps: 1000,
            initial_states: Vec::new(),
            time_budget: None,
            threads: None,
        }
    }
}

/// One solution: a 0/1 state and its energy (offset included).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub state: Vec<u8>,
    pub energy: f64,
}

/// Why a solver refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error("{solver} solver handles at most {limit} variables, but this model has {variables} variables")]
    TooLarge { solver: &'static str, limit: usize, variables: usize },
    #[error("warm-start state has {got} entries, the model has {expected} variables")]
    BadInitialState { expected: usize, got: usize },
    #[error("invalid solver option {option}: {reason}")]
    InvalidOption { option: &'static str, reason: String },
    #[error("could not start {threads} worker threads: {reason}")]
    ThreadPool { threads: usize, reason: String },
}

/// A QUBO solver.
pub trait Solver: Send + Sync {
    /// Short name used in reports (`sa`, `exact`, `qaoa`).
    fn name(&self) -> &'static str;
    /// Solve `model`; samples sorted by energy, best first.
    fn solve(&self, model: &Qubo, options: &SolveOptions) -> Result<Vec<Sample>, SolveError>;
}

/// The generator of read `read` for `seed`: independent streams, the same on any thread.
pub fn read_rng(seed: u64, read: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(splitmix64(seed ^ splitmix64(read.wrapping_add(0x51_7c_c1_b7))))
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Run `work` on a pool of `threads` workers, or on the current pool when `None`.
pub fn with_threads<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> Result<T, SolveError> {
    match threads {
        None => Ok(work()),
        Some(0) => Err(SolveError::InvalidOption { option: "threads", reason: "must be at least 1".into() }),
        Some(t) => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map(|pool| pool.install(work))
            .map_err(|e| SolveError::ThreadPool { threads: t, reason: e.to_string() }),
    }
}

/// Check that every warm-start state has one entry per variable.
pub fn check_initial_states(model: &Qubo, options: &SolveOptions) -> Result<(), SolveError> {
    let expected = model.num_vars();
    match options.initial_states.iter().find(|s| s.len() != expected) {
        Some(s) => Err(SolveError::BadInitialState { expected, got: s.len() }),
        None => Ok(()),
    }
}

/// Sort samples best first; ties keep their read order, so the order is deterministic.
pub fn sort_samples(samples: &mut [Sample]) {
    samples.sort_by(|a, b| a.energy.total_cmp(&b.energy));
}
