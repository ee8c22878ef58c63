//! Solvers for [`crate::qubo::Qubo`] models behind one trait.
//!
//! Every solver takes a seed, a number of reads, optional warm-start states and an optional time
//! budget, and returns samples sorted by energy, best first.

use crate::qubo::Qubo;
use std::time::Duration;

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
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions { seed: 0, reads: 32, sweeps: 1000, initial_states: Vec::new(), time_budget: None }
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
    #[error("{solver} solver handles at most {limit} variables, but this model has {variables}")]
    TooLarge { solver: &'static str, limit: usize, variables: usize },
    #[error("warm-start state has {got} entries, the model has {expected} variables")]
    BadInitialState { expected: usize, got: usize },
}

/// A QUBO solver.
pub trait Solver: Send + Sync {
    /// Short name used in reports (`sa`, `exact`, `qaoa`).
    fn name(&self) -> &'static str;
    /// Solve `model`; samples sorted by energy, best first.
    fn solve(&self, model: &Qubo, options: &SolveOptions) -> Result<Vec<Sample>, SolveError>;
}
