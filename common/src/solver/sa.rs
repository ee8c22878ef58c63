//! Simulated annealing: single-flip Metropolis sweeps in variable order over a flattened copy
//! of the CSR (the kernels are in [`super::sweep`]).
//!
//! Each read keeps the local field `h_i + sum_j J_ij x_j` of every variable, so a flip test costs
//! one multiply and a flip costs one pass over the variable's neighbours. The inverse temperature
//! follows a geometric schedule; its default range is the one dwave-samplers derives from the
//! biases (hot: the largest flip is accepted with probability 1/2; cold: the smallest non-zero
//! flip with about 1%). Reads run four at a time in lockstep and the groups run in parallel with
//! rayon; each read has its own generator seeded by `(seed, read index)`, so a seed gives the
//! same samples whatever the thread count.

use super::sweep::LANES;
pub use super::sweep::{AnnealState, LaneState, SweepKernel, exp_neg};
use super::{
    Sample, SolveError, SolveOptions, Solver, check_initial_states, read_rng, sort_samples, with_threads,
};
use crate::qubo::Qubo;
use rand::RngCore;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::time::Instant;

/// Greedy sweeps run at most this often after a time budget stops a read early.
const QUENCH_SWEEPS: usize = 64;

/// The simulated annealing solver. `SimulatedAnnealing::default()` derives the temperature range
/// from the model.
#[derive(Clone, Debug, Default)]
pub struct SimulatedAnnealing {
    /// Inverse temperatures `(hot, cold)`; `None` derives them from the biases.
    pub beta_range: Option<(f64, f64)>,
}

impl Solver for SimulatedAnnealing {
    fn name(&self) -> &'static str {
        "sa"
    }

    fn solve(&self, model: &Qubo, options: &SolveOptions) -> Result<Vec<Sample>, SolveError> {
        check_initial_states(model, options)?;
        if options.reads == 0 {
            return Err(SolveError::InvalidOption { option: "reads", reason: "must be at least 1".into() });
        }
        let (hot, cold) = match self.beta_range {
            Some(range) => check_beta_range(range)?,
            None => default_beta_range(model),
        };
        let schedule = geometric_schedule(hot, cold, options.sweeps);
        let kernel = SweepKernel::new(model);
        let deadline = options.time_budget.map(|b| Instant::now() + b);
        let batches = options.reads.div_ceil(LANES);
        let states = with_threads(options.threads, || {
            (0..batches)
                .into_par_iter()
                .flat_map_iter(|batch| anneal_batch(&kernel, options, batch, &schedule, deadline))
                .collect::<Vec<_>>()
        })?;
        let mut samples: Vec<Sample> = states
            .into_iter()
            .take(options.reads)
            .map(|state| Sample { energy: model.energy(&state), state })
            .collect();
        sort_samples(&mut samples);
        Ok(samples)
    }
}

fn check_beta_range((hot, cold): (f64, f64)) -> Result<(f64, f64), SolveError> {
    if hot.is_finite() && cold.is_finite() && hot > 0.0 && cold > 0.0 {
        Ok((hot, cold))
    } else {
        Err(SolveError::InvalidOption {
            option: "beta_range",
            reason: format!("both inverse temperatures must be finite and positive, got ({hot}, {cold})"),
        })
    }
}

/// Reads `LANES * batch ..` advanced together: start states, the schedule, and a greedy finish
/// if the deadline cut it short. Lanes past the last read run too and are dropped by the caller,
/// so a read's result never depends on how many reads share its batch.
fn anneal_batch(
    kernel: &SweepKernel,
    options: &SolveOptions,
    batch: usize,
    schedule: &[f64],
    deadline: Option<Instant>,
) -> Vec<Vec<u8>> {
    let reads: [usize; LANES] = std::array::from_fn(|l| batch * LANES + l);
    let mut rngs = reads.map(|read| read_rng(options.seed, read as u64));
    let starts: Vec<Vec<u8>> = reads
        .iter()
        .zip(rngs.iter_mut())
        .map(|(&read, rng)| {
            if options.initial_states.is_empty() {
                random_state(kernel.num_vars(), rng)
            } else {
                options.initial_states[read % options.initial_states.len()].clone()
            }
        })
        .collect();
    let mut state = kernel.lane_state(std::array::from_fn(|l| starts[l].as_slice()), rngs.each_mut());
    let mut finished = true;
    for &beta in schedule {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            finished = false;
            break;
        }
        kernel.sweep_lanes(&mut state, beta);
    }
    (0..LANES)
        .map(|l| {
            if finished {
                state.assignment(l)
            } else {
                let mut lane = kernel.lane(&state, l);
                kernel.quench(&mut lane, QUENCH_SWEEPS);
                lane.assignment()
            }
        })
        .collect()
}

fn random_state(n: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let mut x = Vec::with_capacity(n);
    while x.len() < n {
        let bits = rng.next_u64();
        x.extend((0..64.min(n - x.len())).map(|b| ((bits >> b) & 1) as u8));
    }
    x
}

/// `sweeps` inverse temperatures from `hot` to `cold`, evenly spaced on a log scale; a single
/// sweep runs at `cold`, as dwave-samplers does.
pub fn geometric_schedule(hot: f64, cold: f64, sweeps: usize) -> Vec<f64> {
    match sweeps {
        0 => Vec::new(),
        1 => vec![cold],
        _ => {
            let ratio = (cold / hot).ln() / (sweeps - 1) as f64;
            (0..sweeps).map(|k| hot * (ratio * k as f64).exp()).collect()
        }
    }
}

/// dwave-samplers' default `(hot, cold)` inverse temperatures, computed on the Ising form of the
/// model (`x = (1 + s) / 2`) exactly as its `_default_ising_beta_range` does: hot accepts the
/// largest possible flip with probability 1/2, cold accepts the smallest non-zero flip with
/// probability 1% (scaled by how many variables share that smallest gap).
pub fn default_beta_range(model: &Qubo) -> (f64, f64) {
    let n = model.num_vars();
    let mut h: Vec<f64> = model.linear().iter().map(|q| q / 2.0).collect();
    for (i, j, q) in model.upper_terms() {
        h[i] += q / 4.0;
        h[j] += q / 4.0;
    }
    let mut sum_abs: Vec<f64> = h.iter().map(|v| v.abs()).collect();
    let mut min_abs: Vec<f64> = h.iter().map(|v| if *v != 0.0 { v.abs() } else { f64::INFINITY }).collect();
    for (i, j, q) in model.upper_terms() {
        let j_abs = (q / 4.0).abs();
        for k in [i, j] {
            sum_abs[k] += j_abs;
            if j_abs != 0.0 {
                min_abs[k] = min_abs[k].min(j_abs);
            }
        }
    }
    let max_field = sum_abs.iter().copied().fold(0.0_f64, f64::max);
    let min_field = min_abs.iter().copied().fold(f64::INFINITY, f64::min);
    if n == 0 || max_field == 0.0 || !min_field.is_finite() {
        return (0.1, 1.0);
    }
    let hot = 2.0_f64.ln() / (2.0 * max_field);
    let gaps = min_abs.iter().filter(|v| **v == min_field).count() as f64;
    let cold = (gaps / 0.01).ln() / (2.0 * min_field);
    (hot, cold)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_is_geometric_from_hot_to_cold() {
        let s = geometric_schedule(0.1, 10.0, 3);
        assert!((s[0] - 0.1).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12 && (s[2] - 10.0).abs() < 1e-9);
    }
}
