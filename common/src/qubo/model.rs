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

    /// Variables so far: the highest index seen plus one, or the size given to [`Self::new`].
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
        let mut terms: Vec<_> = self.quadratic.into_iter().filter(|(_, v)| *v != 0.0).collect();
        terms.sort_unstable_by_key(|(k, _)| *k);
        let mut tri = TriMat::with_capacity((n, n), 2 * terms.len());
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
    /// Largest number of neighbours of one variable.
    pub max_degree: usize,
    /// Largest absolute linear or quadratic coefficient (0 for an empty model).
    pub max_abs_coefficient: f64,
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

    /// Neighbours of `i` and their coupling values, in increasing index order.
    pub fn neighbors(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.couplings.indptr().outer_inds_sz(i);
        let cols = &self.couplings.indices()[range.clone()];
        let vals = &self.couplings.data()[range];
        cols.iter().copied().zip(vals.iter().copied())
    }

    /// Number of neighbours of `i`.
    pub fn degree(&self, i: usize) -> usize {
        self.couplings.indptr().outer_inds_sz(i).len()
    }

    /// Each coupling once, as `(i, j, value)` with `i < j`, rows in increasing order.
    pub fn upper_terms(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.num_vars())
            .flat_map(move |i| self.neighbors(i).filter(move |&(j, _)| j > i).map(move |(j, v)| (i, j, v)))
    }

    /// Energy of a 0/1 assignment, offset included. `x` must have one entry per variable;
    /// any non-zero entry counts as 1.
    pub fn energy(&self, x: &[u8]) -> f64 {
        debug_assert_eq!(x.len(), self.num_vars());
        let mut e = self.offset;
        for (i, &xi) in x.iter().enumerate() {
            if xi != 0 {
                e += self.linear[i];
                e += self.neighbors(i).filter(|&(j, _)| j > i && x[j] != 0).map(|(_, v)| v).sum::<f64>();
            }
        }
        e
    }

    /// The local field of `i`: `h_i + sum_j J_ij x_j`, the energy gained by setting `x_i = 1`.
    pub fn local_field(&self, x: &[u8], i: usize) -> f64 {
        self.linear[i] + self.neighbors(i).filter(|&(j, _)| x[j] != 0).map(|(_, v)| v).sum::<f64>()
    }

    /// Energy change of flipping variable `i` in `x`.
    pub fn delta(&self, x: &[u8], i: usize) -> f64 {
        let field = self.local_field(x, i);
        if x[i] != 0 { -field } else { field }
    }

    /// Largest absolute linear or quadratic coefficient (the offset does not count).
    pub fn max_abs_coefficient(&self) -> f64 {
        let lin = self.linear.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        self.couplings.data().iter().fold(lin, |m, v| m.max(v.abs()))
    }

    /// The same model with every coefficient and the offset multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> Qubo {
        let mut couplings = self.couplings.clone();
        couplings.data_mut().iter_mut().for_each(|v| *v *= factor);
        Qubo {
            linear: self.linear.iter().map(|v| v * factor).collect(),
            couplings,
            offset: self.offset * factor,
        }
    }

    /// The model rescaled so that the largest absolute coefficient equals `scale` (the paper's
    /// normalisation scale). Minimisers do not change; energies scale by the same factor.
    /// A model with no non-zero coefficient is returned unchanged.
    pub fn normalized(&self, scale: f64) -> Qubo {
        let max = self.max_abs_coefficient();
        if max == 0.0 || !max.is_finite() { self.clone() } else { self.scaled(scale / max) }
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
            max_degree: (0..n).map(|i| self.degree(i)).max().unwrap_or(0),
            max_abs_coefficient: self.max_abs_coefficient(),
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
        assert_eq!(q.upper_terms().collect::<Vec<_>>(), vec![(0, 1, 3.0)]);
        assert_eq!(q.neighbors(1).collect::<Vec<_>>(), vec![(0, 3.0)]);
    }

    #[test]
    fn cancelled_couplings_are_dropped() {
        let mut b = QuboBuilder::new(2);
        b.add_quadratic(0, 1, 1.0);
        b.add_quadratic(1, 0, -1.0);
        let q = b.build();
        assert_eq!(q.stats().couplings, 0);
        assert_eq!(q.stats().terms, 0);
    }

    #[test]
    fn normalisation_sets_the_largest_coefficient() {
        let mut b = QuboBuilder::new(3);
        b.add_linear(0, -8.0);
        b.add_quadratic(1, 2, 4.0);
        b.add_offset(2.0);
        let q = b.build().normalized(1.0);
        assert_eq!(q.max_abs_coefficient(), 1.0);
        assert_eq!(q.linear()[0], -1.0);
        assert_eq!(q.offset(), 0.25);
        assert_eq!(q.energy(&[1, 1, 1]), -1.0 + 0.5 + 0.25);
    }
}
