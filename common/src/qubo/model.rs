//! QUBO builder and the immutable model stored for fast neighbour iteration.
//!
//! The builder sums duplicate terms, folds `(i, j)` and `(j, i)`, and treats `(i, i)` as linear.
//! [`Qubo`] keeps the diagonal apart as a linear vector and the couplings as a symmetric CSR
//! matrix (both directions stored), so a solver can walk a variable's neighbours in one slice.

use sprs::{CsMat, TriMat};
use std::collections::HashMap;

/// Accumulates linear and quadratic terms by variable index.
#[derive(Clone, Debug, Default)]
pub struct QuboBuilder {
    linear: Vec<f64>,
    quadratic: HashMap<(u32, u32), f64>,
    offset: f64,
}

impl QuboBuilder {
    /// A builder for `num_vars` variables (more are added on demand by the term methods).
    pub fn new(num_vars: usize) -> Self {
        QuboBuilder { linear: vec![0.0; num_vars], ..Self::default() }
    }

    pub fn num_vars(&self) -> usize {
        self.linear.len()
    }

    fn grow(&mut self, i: usize) {
        if i >= self.linear.len() {
            self.linear.resize(i + 1, 0.0);
        }
    }

    /// Add `value * x_i`.
    pub fn add_linear(&mut self, i: usize, value: f64) {
        self.grow(i);
        self.linear[i] += value;
    }

    /// Add `value * x_i * x_j`; `i == j` is linear because `x_i^2 = x_i`.
    pub fn add_quadratic(&mut self, i: usize, j: usize, value: f64) {
        if i == j {
            self.add_linear(i, value);
            return;
        }
        let (a, b) = if i < j { (i, j) } else { (j, i) };
        self.grow(b);
        *self.quadratic.entry((a as u32, b as u32)).or_insert(0.0) += value;
    }

    /// Add a constant to the energy.
    pub fn add_offset(&mut self, value: f64) {
        self.offset += value;
    }

    /// Freeze into an immutable model. Couplings that summed to exactly zero are dropped.
    pub fn build(self) -> Qubo {
        let n = self.linear.len();
        let mut tri = TriMat::new((n, n));
        let mut terms: Vec<_> = self.quadratic.into_iter().filter(|(_, v)| *v != 0.0).collect();
        terms.sort_unstable_by_key(|(k, _)| *k);
        for &((i, j), v) in &terms {
            tri.add_triplet(i as usize, j as usize, v);
            tri.add_triplet(j as usize, i as usize, v);
        }
        Qubo { linear: self.linear, couplings: tri.to_csr(), offset: self.offset }
    }
}

/// An immutable QUBO: linear vector, symmetric CSR couplings, constant offset.
#[derive(Clone, Debug)]
pub struct Qubo {
    linear: Vec<f64>,
    couplings: CsMat<f64>,
    offset: f64,
}

/// Size statistics of a model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct QuboStats {
    pub variables: usize,
    /// Non-zero linear terms plus couplings (each pair counted once).
    pub terms: usize,
    pub couplings: usize,
    /// Couplings divided by the `n (n - 1) / 2` possible pairs.
    pub density: f64,
}

impl Qubo {
    pub fn num_vars(&self) -> usize {
        self.linear.len()
    }

    pub fn offset(&self) -> f64 {
        self.offset
    }

    pub fn linear(&self) -> &[f64] {
        &self.linear
    }

    /// The symmetric coupling matrix (each pair stored at `(i, j)` and `(j, i)`).
    pub fn couplings(&self) -> &CsMat<f64> {
        &self.couplings
    }

    /// Neighbours of `i` and their coupling values.
    pub fn neighbors(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let row = self.couplings.outer_view(i);
        row.into_iter().flat_map(|r| r.iter().map(|(j, &v)| (j, v)).collect::<Vec<_>>())
    }

    /// Each coupling once, as `(i, j, value)` with `i < j`.
    pub fn upper_terms(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.couplings.iter().filter(|(_, (i, j))| i < j).map(|(&v, (i, j))| (i, j, v))
    }

    /// Energy of a 0/1 assignment, offset included.
    pub fn energy(&self, x: &[u8]) -> f64 {
        let mut e = self.offset;
        for (i, &xi) in x.iter().enumerate() {
            if xi != 0 {
                e += self.linear[i];
                for (j, v) in self.neighbors(i) {
                    if j > i && x[j] != 0 {
                        e += v;
                    }
                }
            }
        }
        e
    }

    /// Energy change of flipping variable `i` in `x`.
    pub fn delta(&self, x: &[u8], i: usize) -> f64 {
        let field: f64 =
            self.linear[i] + self.neighbors(i).filter(|&(j, _)| x[j] != 0).map(|(_, v)| v).sum::<f64>();
        if x[i] != 0 { -field } else { field }
    }

    pub fn stats(&self) -> QuboStats {
        let n = self.num_vars();
        let couplings = self.couplings.nnz() / 2;
        let linear = self.linear.iter().filter(|v| **v != 0.0).count();
        let pairs = if n > 1 { n * (n - 1) / 2 } else { 1 };
        QuboStats {
            variables: n,
            terms: linear + couplings,
            couplings,
            density: couplings as f64 / pairs as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builder_folds_and_sums() {
        let mut b = QuboBuilder::new(3);
        b.add_quadratic(0, 1, 1.0);
        b.add_quadratic(1, 0, 2.0);
        b.add_quadratic(2, 2, -1.5);
        b.add_offset(0.5);
        let q = b.build();
        assert_eq!(q.energy(&[1, 1, 0]), 3.5);
        assert_eq!(q.energy(&[0, 0, 1]), -1.0);
        assert_eq!(q.delta(&[1, 0, 0], 1), 3.0);
        assert_eq!(q.stats().couplings, 1);
    }
}
