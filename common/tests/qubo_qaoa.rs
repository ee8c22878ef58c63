//! Simulated QAOA: probability concentrates on the ground state of small models, sampling is
//! reproducible, and models above the qubit limit are refused with a clear message.

use qfleet_common::qubo::{Qubo, QuboBuilder};
use qfleet_common::solver::{ExactSolver, Qaoa, SolveError, SolveOptions, Solver};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn random_qubo(n: usize, seed: u64) -> Qubo {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut b = QuboBuilder::new(n);
    for i in 0..n {
        b.add_linear(i, rng.random_range(-1.0..1.0));
        for j in i + 1..n {
            if rng.random_bool(0.5) {
                b.add_quadratic(i, j, rng.random_range(-1.0..1.0));
            }
        }
    }
    b.build()
}

/// Probability the tuned QAOA state gives the exact ground state of `q`.
fn ground_state_probability(q: &Qubo) -> f64 {
    let ground = &ExactSolver::default().solve(q, &SolveOptions::default()).unwrap()[0].state;
    let index: usize = ground.iter().enumerate().map(|(i, &b)| (b as usize) << i).sum();
    let run = Qaoa::default().run(q, &SolveOptions::default()).unwrap();
    let total: f64 = run.probabilities.iter().sum();
    assert!((total - 1.0).abs() < 1e-9);
    run.probabilities[index]
}

#[test]
fn two_variables_put_most_probability_on_the_ground_state() {
    // Ground state 01: x1 alone is rewarded, both together are penalised.
    let mut b = QuboBuilder::new(2);
    b.add_linear(0, 0.5);
    b.add_linear(1, -1.0);
    b.add_quadratic(0, 1, 2.0);
    let p = ground_state_probability(&b.build());
    assert!(p > 0.5, "ground state probability {p}");
}

/// Six variables in a chain: even ones rewarded, odd ones penalised, neighbours coupled, so
/// the ground state 101010 is separated from the rest by a clear gap.
fn six_variable_chain() -> Qubo {
    let mut b = QuboBuilder::new(6);
    for i in 0..6 {
        b.add_linear(i, if i % 2 == 0 { -1.0 } else { 0.8 });
        if i + 1 < 6 {
            b.add_quadratic(i, i + 1, 0.5);
        }
    }
    b.build()
}

#[test]
fn six_variables_put_most_probability_on_the_ground_state() {
    let p = ground_state_probability(&six_variable_chain());
    assert!(p > 0.5, "ground state probability {p}");
}

#[test]
fn samples_are_reproducible_and_mostly_the_ground_state() {
    let q = six_variable_chain();
    let exact = ExactSolver::default().solve(&q, &SolveOptions::default()).unwrap()[0].energy;
    let opts = SolveOptions { reads: 200, seed: 3, ..SolveOptions::default() };
    let a = Qaoa::default().solve(&q, &opts).unwrap();
    let b = Qaoa::default().solve(&q, &SolveOptions { threads: Some(1), ..opts.clone() }).unwrap();
    assert_eq!(a, b);
    let hits = a.iter().filter(|s| (s.energy - exact).abs() < 1e-12).count();
    assert!(hits > 100, "{hits} of 200 reads were the ground state");
    assert!(a.windows(2).all(|w| w[0].energy <= w[1].energy));
}

#[test]
fn random_six_variable_models_favour_the_ground_state() {
    // Random instances can have near-degenerate low states; the ground state must still get
    // ten times the uniform 1/64.
    for seed in 1..=4 {
        let p = ground_state_probability(&random_qubo(6, seed));
        assert!(p > 10.0 / 64.0, "seed {seed}: ground state probability {p}");
    }
}

#[test]
fn too_many_qubits_are_refused_with_the_variable_count() {
    let q = random_qubo(25, 1);
    let err = Qaoa::default().solve(&q, &SolveOptions::default()).unwrap_err();
    assert!(matches!(err, SolveError::TooLarge { limit: 24, variables: 25, .. }));
    let msg = err.to_string();
    assert!(msg.contains("25 variables") && msg.contains("24"), "{msg}");
}
