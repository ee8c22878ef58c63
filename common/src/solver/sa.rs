//! Simulated annealing: single-flip Metropolis sweeps over a flattened copy of the CSR.
//!
//! Each read keeps the local field `h_i + sum_j J_ij x_j` of every variable, so a flip test costs
//! one multiply and a flip costs one pass over the variable's neighbours. The inverse temperature
//! follows a geometric schedule; its default range is the one dwave-samplers derives from the
//! biases (hot: the largest flip is accepted with probability 1/2; cold: the smallest non-zero
//! flip with about 1%). Reads run in parallel with rayon, each with its own generator seeded by
//! `(seed, read index)`, so a seed gives the same samples whatever the thread count.

use super::{
    Sample, SolveError, SolveOptions, Solver, check_initial_states, read_rng, sort_samples, with_threads,
};
use crate::qubo::Qubo;
use rand::RngCore;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::time::Instant;

/// `beta * delta` above this cannot be accepted: `exp(-44.37) < 2^-64`, the resolution of the
/// 64-bit uniform draw, so such flips are skipped without drawing.
const HOPELESS: f64 = 44.361_419_555_836_5;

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
        let mut samples = with_threads(options.threads, || {
            (0..options.reads)
                .into_par_iter()
                .map(|read| {
                    let state = anneal_read(&kernel, model, options, read, &schedule, deadline);
                    Sample { energy: model.energy(&state), state }
                })
                .collect::<Vec<_>>()
        })?;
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

/// One read: start state, the schedule, and a greedy finish if the deadline cut it short.
fn anneal_read(
    kernel: &SweepKernel,
    model: &Qubo,
    options: &SolveOptions,
    read: usize,
    schedule: &[f64],
    deadline: Option<Instant>,
) -> Vec<u8> {
    let mut rng = read_rng(options.seed, read as u64);
    let start = if options.initial_states.is_empty() {
        random_state(model.num_vars(), &mut rng)
    } else {
        options.initial_states[read % options.initial_states.len()].clone()
    };
    let mut state = kernel.state(&start);
    let mut finished = true;
    for &beta in schedule {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            finished = false;
            break;
        }
        kernel.sweep(&mut state, beta, &mut rng);
    }
    if !finished {
        kernel.quench(&mut state, QUENCH_SWEEPS);
    }
    state.assignment()
}

fn random_state(n: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let mut x = Vec::with_capacity(n);
    while x.len() < n {
        let bits = rng.next_u64();
        x.extend((0..64.min(n - x.len())).map(|b| ((bits >> b) & 1) as u8));
    }
    x
}

/// `sweeps` inverse temperatures from `hot` to `cold`, evenly spaced on a log scale.
pub fn geometric_schedule(hot: f64, cold: f64, sweeps: usize) -> Vec<f64> {
    match sweeps {
        0 => Vec::new(),
        1 => vec![hot],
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

/// The model flattened for the sweep loop: linear terms, and for each variable a contiguous
/// run of `(neighbour, coupling)` pairs.
#[derive(Clone, Debug)]
pub struct SweepKernel {
    linear: Vec<f64>,
    starts: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
}

/// One read's working state: the spin `1 - 2 x_i` (so the flip cost is `spin * field`) and the
/// local field of every variable.
#[derive(Clone, Debug)]
pub struct AnnealState {
    spin: Vec<f64>,
    field: Vec<f64>,
}

impl AnnealState {
    /// The 0/1 assignment.
    pub fn assignment(&self) -> Vec<u8> {
        self.spin.iter().map(|&s| u8::from(s < 0.0)).collect()
    }
}

impl SweepKernel {
    pub fn new(model: &Qubo) -> Self {
        let n = model.num_vars();
        let mut starts = Vec::with_capacity(n + 1);
        let mut cols = Vec::new();
        let mut vals = Vec::new();
        starts.push(0);
        for i in 0..n {
            for (j, v) in model.neighbors(i) {
                cols.push(j as u32);
                vals.push(v);
            }
            starts.push(cols.len());
        }
        SweepKernel { linear: model.linear().to_vec(), starts, cols, vals }
    }

    pub fn num_vars(&self) -> usize {
        self.linear.len()
    }

    /// The working state for assignment `x` (one entry per variable).
    pub fn state(&self, x: &[u8]) -> AnnealState {
        let spin: Vec<f64> = x.iter().map(|&b| if b != 0 { -1.0 } else { 1.0 }).collect();
        let mut field = self.linear.clone();
        for (i, &b) in x.iter().enumerate() {
            if b != 0 {
                self.add_to_neighbors(&mut field, i, 1.0);
            }
        }
        AnnealState { spin, field }
    }

    #[inline(always)]
    fn add_to_neighbors(&self, field: &mut [f64], i: usize, sign: f64) {
        let (a, b) = (self.starts[i], self.starts[i + 1]);
        for (&j, &v) in self.cols[a..b].iter().zip(&self.vals[a..b]) {
            field[j as usize] += sign * v;
        }
    }

    /// One Metropolis sweep over the variables in order at inverse temperature `beta`.
    /// Returns the number of flips.
    pub fn sweep(&self, st: &mut AnnealState, beta: f64, rng: &mut Xoshiro256PlusPlus) -> usize {
        let threshold = HOPELESS / beta;
        let n = self.linear.len();
        let mut flips = 0;
        for i in 0..n {
            let s = st.spin[i];
            let delta = s * st.field[i];
            if delta >= threshold {
                continue;
            }
            if delta > 0.0 {
                let u = rng.next_u64() as f64 * (1.0 / 18_446_744_073_709_551_616.0);
                if (-beta * delta).exp() <= u {
                    continue;
                }
            }
            st.spin[i] = -s;
            self.add_to_neighbors(&mut st.field, i, s);
            flips += 1;
        }
        flips
    }

    /// Greedy descent: flip every variable whose flip lowers the energy, until none does or
    /// `max_sweeps` have run.
    pub fn quench(&self, st: &mut AnnealState, max_sweeps: usize) {
        for _ in 0..max_sweeps {
            let mut flipped = false;
            for i in 0..self.linear.len() {
                let s = st.spin[i];
                if s * st.field[i] < 0.0 {
                    st.spin[i] = -s;
                    self.add_to_neighbors(&mut st.field, i, s);
                    flipped = true;
                }
            }
            if !flipped {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qubo::QuboBuilder;

    #[test]
    fn schedule_is_geometric_from_hot_to_cold() {
        let s = geometric_schedule(0.1, 10.0, 3);
        assert!((s[0] - 0.1).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12 && (s[2] - 10.0).abs() < 1e-9);
    }

    #[test]
    fn fields_stay_exact_after_sweeps() {
        let mut b = QuboBuilder::new(4);
        b.add_quadratic(0, 1, 2.0);
        b.add_quadratic(1, 2, -3.0);
        b.add_quadratic(2, 3, 1.5);
        b.add_linear(0, -1.0);
        let q = b.build();
        let kernel = SweepKernel::new(&q);
        let mut st = kernel.state(&[1, 0, 1, 1]);
        let mut rng = read_rng(7, 0);
        for _ in 0..50 {
            kernel.sweep(&mut st, 0.5, &mut rng);
        }
        let x = st.assignment();
        for i in 0..4 {
            assert!((st.field[i] - q.local_field(&x, i)).abs() < 1e-12);
        }
    }
}
