//! The QUBO model: a builder that accumulates terms and an immutable sparse model for solvers.
//!
//! Energy of a 0/1 assignment `x` is `offset + sum_i h_i x_i + sum_{i<j} J_ij x_i x_j`.
//! Solvers live in [`crate::solver`]; file formats in [`coo`]; pictures in [`spy`].

pub mod coo;
pub mod model;
pub mod spy;

pub use model::{Qubo, QuboBuilder, QuboStats};
