//! Simulated QAOA: a state-vector simulator of the paper's second solver.
//!
//! The state starts in the uniform superposition (Hadamard on every qubit), then each of `p`
//! layers applies the cost phase `exp(-i gamma E(z))` from the precomputed diagonal of energies
//! and the X mixer `exp(-i beta X)` on every qubit. The `2p` angles start from a linear ramp
//! (the best of a few total times) and are refined by Nelder-Mead on the Gibbs objective
//! `-ln E[exp(-eta e)]`, which favours weight on the lowest states more than the plain mean; the
//! reads are then drawn from the final distribution with the seed. Amplitude loops run in
//! parallel with rayon over fixed blocks, so sums and results never depend on the thread count.
//! Memory is `2^n` complex amplitudes plus `2^n` energies, hence the qubit limit.

use super::{Sample, SolveError, SolveOptions, Solver, read_rng, sort_samples, with_threads};
use crate::qubo::Qubo;
use rand::RngCore;
use rayon::prelude::*;
use std::time::Instant;

/// Largest model simulated by default: 2^24 amplitudes take 256 MiB plus 128 MiB of energies.
pub const DEFAULT_MAX_QUBITS: usize = 24;

/// Amplitudes per parallel block; block sums are added in order, so results are reproducible.
const BLOCK: usize = 1 << 12;

/// Total annealing times tried for the linear-ramp start, per layer.
const RAMP_TIMES: [f64; 6] = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0];

/// The simulated QAOA solver.
#[derive(Clone, Debug)]
pub struct Qaoa {
    /// Number of layers `p`.
    pub layers: usize,
    /// Refuse models with more variables than this.
    pub max_qubits: usize,
    /// Objective evaluations allowed to the Nelder-Mead refinement.
    pub max_evaluations: usize,
    /// Sharpness of the Gibbs objective `-ln E[exp(-eta e)]` on energies in standard deviations:
    /// 0 would be the plain expected energy; larger values reward weight on the lowest states.
    pub gibbs_eta: f64,
}

impl Default for Qaoa {
    fn default() -> Self {
        Qaoa { layers: 6, max_qubits: DEFAULT_MAX_QUBITS, max_evaluations: 500, gibbs_eta: 3.0 }
    }
}

/// Tuned angles and the final distribution over the `2^n` basis states.
#[derive(Clone, Debug)]
pub struct QaoaRun {
    pub gammas: Vec<f64>,
    pub betas: Vec<f64>,
    /// Expected energy (offset included) of the final state.
    pub expected_energy: f64,
    /// Probability of each basis state; bit `i` of the index is variable `i`.
    pub probabilities: Vec<f64>,
}

impl Solver for Qaoa {
    fn name(&self) -> &'static str {
        "qaoa"
    }

    fn solve(&self, model: &Qubo, options: &SolveOptions) -> Result<Vec<Sample>, SolveError> {
        if options.reads == 0 {
            return Err(SolveError::InvalidOption { option: "reads", reason: "must be at least 1".into() });
        }
        let run = self.run(model, options)?;
        let n = model.num_vars();
        let cumulative = cumulative(&run.probabilities);
        let mut samples: Vec<Sample> = (0..options.reads)
            .map(|read| {
                let u = read_rng(options.seed, read as u64).next_u64() as f64 / 2f64.powi(64);
                let index = pick(&cumulative, u);
                let state: Vec<u8> = (0..n).map(|i| (index >> i & 1) as u8).collect();
                Sample { energy: model.energy(&state), state }
            })
            .collect();
        sort_samples(&mut samples);
        Ok(samples)
    }
}

impl Qaoa {
    /// Simulate and tune the angles; returns the final distribution.
    pub fn run(&self, model: &Qubo, options: &SolveOptions) -> Result<QaoaRun, SolveError> {
        let n = model.num_vars();
        if n > self.max_qubits {
            return Err(SolveError::TooLarge { solver: "qaoa", limit: self.max_qubits, variables: n });
        }
        if self.layers == 0 {
            return Err(SolveError::InvalidOption { option: "layers", reason: "must be at least 1".into() });
        }
        let deadline = options.time_budget.map(|b| Instant::now() + b);
        with_threads(options.threads, || self.tune(model, deadline))
    }

    fn tune(&self, model: &Qubo, deadline: Option<Instant>) -> QaoaRun {
        let energies = diagonal_energies(model);
        let (min, max) = energies
            .par_iter()
            .fold(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), &e| (a.min(e), b.max(e)))
            .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), (c, d)| (a.min(c), b.max(d)));
        // The phase uses energies shifted to start at 0 and divided by their standard deviation
        // over all states, so one set of angle ranges fits models of any scale.
        let mean = mean(&energies);
        let var = mean_of(&energies, |e| (e - mean) * (e - mean));
        let spread = if var > 0.0 && max > min { var.sqrt() } else { 1.0 };
        let scaled: Vec<f64> = energies.par_iter().map(|e| (e - min) / spread).collect();
        drop(energies); // 2^n values no longer needed: free them before the simulation
        let p = self.layers;
        let mut sim = Simulator::new(model.num_vars());
        let weights: Vec<f64> = scaled.par_iter().map(|e| (-self.gibbs_eta * e).exp()).collect();
        let mut objective = |angles: &[f64]| {
            sim.evolve(&scaled, &angles[..p], &angles[p..]);
            -sim.expectation(&weights).ln()
        };
        let start = RAMP_TIMES
            .iter()
            .map(|t| ramp(p, t * p as f64))
            .map(|a| (objective(&a), a))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, a)| a)
            .unwrap_or_else(|| ramp(p, p as f64));
        let angles = nelder_mead(&mut objective, start, self.max_evaluations, deadline);
        objective(&angles);
        let scaled_expectation = sim.expectation(&scaled);
        let probabilities = sim.probabilities();
        QaoaRun {
            gammas: angles[..p].to_vec(),
            betas: angles[p..].to_vec(),
            expected_energy: min + spread * scaled_expectation,
            probabilities,
        }
    }
}

/// Linear-ramp angles for total time `t`: gamma grows and beta shrinks layer by layer.
fn ramp(p: usize, t: f64) -> Vec<f64> {
    let dt = t / p as f64;
    let frac = |k: usize| (k as f64 + 0.5) / p as f64;
    let gammas = (0..p).map(|k| frac(k) * dt);
    let betas = (0..p).map(|k| (1.0 - frac(k)) * dt);
    gammas.chain(betas).collect()
}

/// Energy of every basis state, bit `i` of the index being variable `i`: Gray-code walks over
/// fixed blocks, one flip and one neighbour pass per state.
pub fn diagonal_energies(model: &Qubo) -> Vec<f64> {
    let n = model.num_vars();
    let size = 1usize << n;
    let block = size.min(BLOCK);
    let low = block.trailing_zeros() as usize;
    let mut energies = vec![0.0; size];
    energies.par_chunks_mut(block).enumerate().for_each(|(chunk, out)| {
        let base = chunk << low;
        let x: Vec<u8> = (0..n).map(|i| (base >> i & 1) as u8).collect();
        let mut field: Vec<f64> = (0..n).map(|i| model.local_field(&x, i)).collect();
        let mut energy = model.energy(&x);
        let mut mask = 0usize;
        out[0] = energy;
        for step in 1..block {
            let bit = step.trailing_zeros() as usize;
            let sign = if mask >> bit & 1 == 1 { -1.0 } else { 1.0 };
            energy += sign * field[bit];
            mask ^= 1 << bit;
            for (j, v) in model.neighbors(bit) {
                field[j] += sign * v;
            }
            out[mask] = energy;
        }
    });
    energies
}

/// The state vector as `(re, im)` pairs.
struct Simulator {
    n: usize,
    amps: Vec<[f64; 2]>,
}

impl Simulator {
    fn new(n: usize) -> Self {
        Simulator { n, amps: vec![[0.0, 0.0]; 1 << n] }
    }

    fn evolve(&mut self, energies: &[f64], gammas: &[f64], betas: &[f64]) {
        let uniform = (1.0 / (self.amps.len() as f64)).sqrt();
        self.amps.par_iter_mut().for_each(|a| *a = [uniform, 0.0]);
        for (&gamma, &beta) in gammas.iter().zip(betas) {
            self.phase(energies, gamma);
            for q in 0..self.n {
                self.mix(q, beta);
            }
        }
    }

    /// `psi_z *= exp(-i gamma E_z)`.
    fn phase(&mut self, energies: &[f64], gamma: f64) {
        self.amps.par_chunks_mut(BLOCK).zip(energies.par_chunks(BLOCK)).for_each(|(amps, es)| {
            for (a, &e) in amps.iter_mut().zip(es) {
                let (s, c) = (gamma * e).sin_cos();
                *a = [a[0] * c + a[1] * s, a[1] * c - a[0] * s];
            }
        });
    }

    /// `exp(-i beta X_q)` on every pair of states that differ in bit `q`.
    fn mix(&mut self, q: usize, beta: f64) {
        let (s, c) = beta.sin_cos();
        let stride = 1usize << q;
        let rotate = |a: &mut [f64; 2], b: &mut [f64; 2]| {
            let (ar, ai, br, bi) = (a[0], a[1], b[0], b[1]);
            *a = [c * ar + s * bi, c * ai - s * br];
            *b = [c * br + s * ai, c * bi - s * ar];
        };
        self.amps.par_chunks_mut(2 * stride).for_each(|pair| {
            let (lo, hi) = pair.split_at_mut(stride);
            if stride >= BLOCK {
                lo.par_chunks_mut(BLOCK)
                    .zip(hi.par_chunks_mut(BLOCK))
                    .for_each(|(l, h)| l.iter_mut().zip(h).for_each(|(a, b)| rotate(a, b)));
            } else {
                lo.iter_mut().zip(hi).for_each(|(a, b)| rotate(a, b));
            }
        });
    }

    fn expectation(&self, energies: &[f64]) -> f64 {
        let blocks: Vec<f64> = self
            .amps
            .par_chunks(BLOCK)
            .zip(energies.par_chunks(BLOCK))
            .map(|(amps, es)| amps.iter().zip(es).map(|(a, e)| (a[0] * a[0] + a[1] * a[1]) * e).sum())
            .collect();
        blocks.iter().sum()
    }

    fn probabilities(&self) -> Vec<f64> {
        self.amps.par_iter().map(|a| a[0] * a[0] + a[1] * a[1]).collect()
    }
}

fn mean(values: &[f64]) -> f64 {
    mean_of(values, |v| v)
}

/// Mean of `f` over `values`, summed in fixed blocks so the result is reproducible.
fn mean_of(values: &[f64], f: impl Fn(f64) -> f64 + Sync) -> f64 {
    let blocks: Vec<f64> = values.par_chunks(BLOCK).map(|b| b.iter().map(|&v| f(v)).sum()).collect();
    blocks.iter().sum::<f64>() / values.len().max(1) as f64
}

fn cumulative(probabilities: &[f64]) -> Vec<f64> {
    let mut total = 0.0;
    probabilities
        .iter()
        .map(|p| {
            total += p;
            total
        })
        .collect()
}

/// The first index whose cumulative probability exceeds `u` (scaled to the total).
fn pick(cumulative: &[f64], u: f64) -> usize {
    let total = cumulative.last().copied().unwrap_or(1.0);
    cumulative.partition_point(|&c| c <= u * total).min(cumulative.len().saturating_sub(1))
}

/// Nelder-Mead minimisation from `start` with at most `max_evaluations` objective calls.
fn nelder_mead(
    f: &mut impl FnMut(&[f64]) -> f64,
    start: Vec<f64>,
    max_evaluations: usize,
    deadline: Option<Instant>,
) -> Vec<f64> {
    let dim = start.len();
    let mut simplex: Vec<(f64, Vec<f64>)> = vec![(f(&start), start.clone())];
    for k in 0..dim {
        let mut v = start.clone();
        v[k] += 0.1 + 0.2 * v[k].abs();
        simplex.push((f(&v), v));
    }
    let mut evaluations = dim + 1;
    let point =
        |c: &[f64], w: &[f64], t: f64| c.iter().zip(w).map(|(c, w)| c + t * (w - c)).collect::<Vec<_>>();
    while evaluations < max_evaluations && deadline.is_none_or(|d| Instant::now() < d) {
        simplex.sort_by(|a, b| a.0.total_cmp(&b.0));
        if simplex[dim].0 - simplex[0].0 < 1e-10 {
            break;
        }
        let centroid: Vec<f64> =
            (0..dim).map(|k| simplex[..dim].iter().map(|s| s.1[k]).sum::<f64>() / dim as f64).collect();
        let worst = simplex[dim].1.clone();
        let reflected = point(&centroid, &worst, -1.0);
        let fr = f(&reflected);
        evaluations += 1;
        if fr < simplex[0].0 {
            let expanded = point(&centroid, &worst, -2.0);
            let fe = f(&expanded);
            evaluations += 1;
            simplex[dim] = if fe < fr { (fe, expanded) } else { (fr, reflected) };
        } else if fr < simplex[dim - 1].0 {
            simplex[dim] = (fr, reflected);
        } else {
            let contracted = point(&centroid, &worst, 0.5);
            let fc = f(&contracted);
            evaluations += 1;
            if fc < simplex[dim].0 {
                simplex[dim] = (fc, contracted);
            } else {
                let best = simplex[0].1.clone();
                for s in simplex.iter_mut().skip(1) {
                    s.1 = point(&best, &s.1, 0.5);
                    s.0 = f(&s.1);
                }
                evaluations += dim;
            }
        }
    }
    simplex.into_iter().min_by(|a, b| a.0.total_cmp(&b.0)).map(|s| s.1).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qubo::QuboBuilder;

    #[test]
    fn diagonal_matches_direct_energies() {
        let mut b = QuboBuilder::new(5);
        b.add_linear(0, 1.0);
        b.add_quadratic(0, 3, -2.5);
        b.add_quadratic(1, 4, 0.75);
        b.add_offset(3.0);
        let q = b.build();
        let diag = diagonal_energies(&q);
        for (z, e) in diag.iter().enumerate() {
            let x: Vec<u8> = (0..5).map(|i| (z >> i & 1) as u8).collect();
            assert!((q.energy(&x) - e).abs() < 1e-12);
        }
    }

    #[test]
    fn evolution_keeps_the_norm() {
        let mut sim = Simulator::new(3);
        let energies: Vec<f64> = (0..8).map(|z| z as f64 / 7.0).collect();
        sim.evolve(&energies, &[0.7, 1.3], &[0.4, 0.2]);
        let total: f64 = sim.probabilities().iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    /// One qubit, energies (0, 1), one layer from |+>: after `exp(-i beta X) exp(-i gamma E)`
    /// the probability of |1> is (1 + sin(2 beta) sin(gamma)) / 2.
    #[test]
    fn one_qubit_layer_matches_the_closed_form() {
        for (gamma, beta) in [(0.3, 0.2), (1.1, -0.7), (2.5, 0.4), (-0.9, 1.3)] {
            let mut sim = Simulator::new(1);
            sim.evolve(&[0.0, 1.0], &[gamma], &[beta]);
            let p1 = sim.probabilities()[1];
            let expected = (1.0 + (2.0 * beta).sin() * f64::sin(gamma)) / 2.0;
            assert!((p1 - expected).abs() < 1e-12, "gamma {gamma} beta {beta}: {p1} vs {expected}");
        }
    }

    type C = (f64, f64);
    fn mul(a: C, b: C) -> C {
        (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0)
    }

    /// The dense 2^n x 2^n mixer `exp(-i beta X)` on every qubit, as a Kronecker product.
    fn dense_mixer(n: usize, beta: f64) -> Vec<Vec<C>> {
        let single = [[(beta.cos(), 0.0), (0.0, -beta.sin())], [(0.0, -beta.sin()), (beta.cos(), 0.0)]];
        let dim = 1 << n;
        let mut m = vec![vec![(0.0, 0.0); dim]; dim];
        for (row, m_row) in m.iter_mut().enumerate() {
            for (col, entry) in m_row.iter_mut().enumerate() {
                *entry = (0..n).fold((1.0, 0.0), |acc, q| mul(acc, single[row >> q & 1][col >> q & 1]));
            }
        }
        m
    }

    /// Three qubits, two layers, against a reference that multiplies dense matrices.
    #[test]
    fn three_qubits_match_a_dense_matrix_reference() {
        let energies: [f64; 8] = [0.0, 2.0, -1.0, 0.5, 3.0, -2.5, 1.5, 0.25];
        let (gammas, betas): ([f64; 2], [f64; 2]) = ([0.7, 1.3], [0.4, -0.2]);
        let mut state: Vec<C> = vec![((1.0f64 / 8.0).sqrt(), 0.0); 8];
        for (&gamma, &beta) in gammas.iter().zip(&betas) {
            for (a, &e) in state.iter_mut().zip(&energies) {
                *a = mul(*a, ((gamma * e).cos(), -(gamma * e).sin()));
            }
            let m = dense_mixer(3, beta);
            state = (0..8)
                .map(|r| {
                    (0..8).fold((0.0, 0.0), |acc, c| {
                        let t = mul(m[r][c], state[c]);
                        (acc.0 + t.0, acc.1 + t.1)
                    })
                })
                .collect();
        }
        let mut sim = Simulator::new(3);
        sim.evolve(&energies, &gammas, &betas);
        let probs = sim.probabilities();
        let mut spread = 0.0f64;
        for (z, a) in state.iter().enumerate() {
            let expected = a.0 * a.0 + a.1 * a.1;
            assert!((probs[z] - expected).abs() < 1e-12, "state {z}: {} vs {expected}", probs[z]);
            spread = spread.max((expected - 1.0 / 8.0).abs());
        }
        // The reference itself moved away from uniform, so the comparison says something.
        assert!(spread > 0.01);
    }
}
