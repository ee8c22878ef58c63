//! Exact solver: Gray-code enumeration of every assignment, for up to 30 variables.
//!
//! Consecutive Gray codes differ in one bit, so each step is one flip with an incremental local
//! field update. The top bits split the space into chunks that run in parallel; each chunk keeps
//! its `reads` best states, and the merge re-evaluates them exactly, so the answer is the same on
//! any number of threads. Used to check the annealer and to solve tiny windows outright.

use super::{Sample, SolveError, SolveOptions, Solver, with_threads};
use crate::qubo::Qubo;
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::time::Instant;

/// Largest model the exact solver accepts by default.
pub const DEFAULT_LIMIT: usize = 30;

/// Bits fixed per chunk: `2^CHUNK_BITS` chunks at most.
const CHUNK_BITS: usize = 6;

/// Enumerates all `2^n` assignments; returns the `reads` lowest (at least one), best first.
/// A time budget stops the enumeration early, and then the result is only the best seen.
#[derive(Clone, Debug)]
pub struct ExactSolver {
    pub limit: usize,
}

impl Default for ExactSolver {
    fn default() -> Self {
        ExactSolver { limit: DEFAULT_LIMIT }
    }
}

impl Solver for ExactSolver {
    fn name(&self) -> &'static str {
        "exact"
    }

    fn solve(&self, model: &Qubo, options: &SolveOptions) -> Result<Vec<Sample>, SolveError> {
        let n = model.num_vars();
        let limit = self.limit.min(62);
        if n > limit {
            return Err(SolveError::TooLarge { solver: "exact", limit, variables: n });
        }
        let keep = options.reads.max(1);
        let top = n.saturating_sub(16).min(CHUNK_BITS);
        let deadline = options.time_budget.map(|b| Instant::now() + b);
        let candidates: Vec<(f64, u64)> = with_threads(options.threads, || {
            (0..1u64 << top)
                .into_par_iter()
                .flat_map_iter(|chunk| enumerate_chunk(model, chunk, n - top, keep, deadline))
                .collect()
        })?;
        let mut samples: Vec<(f64, u64, Vec<u8>)> = candidates
            .into_iter()
            .map(|(_, mask)| {
                let state = unpack(mask, n);
                (model.energy(&state), mask, state)
            })
            .collect();
        samples.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        samples.dedup_by_key(|s| s.1);
        samples.truncate(keep);
        Ok(samples.into_iter().map(|(energy, _, state)| Sample { state, energy }).collect())
    }
}

/// A candidate ordered by energy then mask, so the heap's worst is well defined.
#[derive(PartialEq)]
struct Candidate(f64, u64);

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

/// Enumerate the `2^low` assignments whose high bits are `chunk`; keep the `keep` best.
fn enumerate_chunk(
    model: &Qubo,
    chunk: u64,
    low: usize,
    keep: usize,
    deadline: Option<Instant>,
) -> Vec<(f64, u64)> {
    let n = model.num_vars();
    let mut mask = chunk << low;
    let x = unpack(mask, n);
    let mut field: Vec<f64> = (0..n).map(|i| model.local_field(&x, i)).collect();
    let mut energy = model.energy(&x);
    let mut best = BinaryHeap::with_capacity(keep + 1);
    best.push(Candidate(energy, mask));
    for step in 1..(1u64 << low) {
        if step & 0xffff == 0 && deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        let bit = step.trailing_zeros() as usize;
        let on = mask >> bit & 1 == 1;
        let sign = if on { -1.0 } else { 1.0 };
        energy += sign * field[bit];
        mask ^= 1 << bit;
        for (j, v) in model.neighbors(bit) {
            field[j] += sign * v;
        }
        if best.len() < keep {
            best.push(Candidate(energy, mask));
        } else if best.peek().is_some_and(|w| Candidate(energy, mask) < *w) {
            best.pop();
            best.push(Candidate(energy, mask));
        }
    }
    best.into_iter().map(|c| (c.0, c.1)).collect()
}

fn unpack(mask: u64, n: usize) -> Vec<u8> {
    (0..n).map(|i| (mask >> i & 1) as u8).collect()
}
