//! Solver behaviour: exact ground states against brute force, the annealer against the exact
//! solver, determinism across thread counts, warm starts, time budgets and option errors.

use qfleet_common::qubo::{Qubo, QuboBuilder};
use qfleet_common::solver::{ExactSolver, SimulatedAnnealing, SolveError, SolveOptions, Solver};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Duration;

/// A random QUBO with `n` variables, every pair coupled with probability `density`,
/// coefficients uniform in [-1, 1] and a random offset.
fn random_qubo(n: usize, density: f64, seed: u64) -> Qubo {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut b = QuboBuilder::new(n);
    for i in 0..n {
        b.add_linear(i, rng.random_range(-1.0..1.0));
        for j in i + 1..n {
            if rng.random_bool(density) {
                b.add_quadratic(i, j, rng.random_range(-1.0..1.0));
            }
        }
    }
    b.add_offset(rng.random_range(-5.0..5.0));
    b.build()
}

fn brute_force_min(q: &Qubo) -> f64 {
    let n = q.num_vars();
    (0..1u32 << n)
        .map(|m| {
            let x: Vec<u8> = (0..n).map(|i| (m >> i & 1) as u8).collect();
            q.energy(&x)
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn exact_matches_brute_force_up_to_20_variables() {
    for (k, n) in [1usize, 2, 5, 9, 12, 16, 18, 20].into_iter().enumerate() {
        let q = random_qubo(n, 0.3, 100 + k as u64);
        let samples = ExactSolver::default().solve(&q, &SolveOptions::default()).unwrap();
        let best = brute_force_min(&q);
        assert!((samples[0].energy - best).abs() < 1e-9, "n={n}: {} vs {best}", samples[0].energy);
        assert!((q.energy(&samples[0].state) - samples[0].energy).abs() < 1e-12);
        assert!(samples.windows(2).all(|w| w[0].energy <= w[1].energy));
    }
}

#[test]
fn exact_returns_the_lowest_distinct_states() {
    let q = random_qubo(10, 0.5, 5);
    let opts = SolveOptions { reads: 1024, ..SolveOptions::default() };
    let all = ExactSolver::default().solve(&q, &opts).unwrap();
    assert_eq!(all.len(), 1024);
    let mut states: Vec<_> = all.iter().map(|s| s.state.clone()).collect();
    states.sort();
    states.dedup();
    assert_eq!(states.len(), 1024);
    let opts = SolveOptions { reads: 5, ..SolveOptions::default() };
    let top = ExactSolver::default().solve(&q, &opts).unwrap();
    for (a, b) in top.iter().zip(&all) {
        assert_eq!(a.energy, b.energy);
    }
}

#[test]
fn exact_refuses_more_than_30_variables() {
    let q = random_qubo(31, 0.05, 1);
    let err = ExactSolver::default().solve(&q, &SolveOptions::default()).unwrap_err();
    assert!(matches!(err, SolveError::TooLarge { limit: 30, variables: 31, .. }));
    assert!(err.to_string().contains("31 variables"), "{err}");
}

#[test]
fn annealer_with_defaults_finds_the_ground_state_of_95_of_100_instances() {
    let mut hits = 0;
    for k in 0..100u64 {
        let n = 8 + (k as usize % 13);
        let q = random_qubo(n, 0.4, 1000 + k);
        let exact = ExactSolver::default().solve(&q, &SolveOptions::default()).unwrap()[0].energy;
        let opts = SolveOptions { seed: k, ..SolveOptions::default() };
        let sa = SimulatedAnnealing::default().solve(&q, &opts).unwrap();
        assert!(sa[0].energy >= exact - 1e-9);
        if (sa[0].energy - exact).abs() < 1e-9 {
            hits += 1;
        }
    }
    assert!(hits >= 95, "annealer reached the ground state on {hits} of 100 instances");
}

#[test]
fn annealer_is_identical_on_one_and_two_threads() {
    let q = random_qubo(60, 0.1, 42);
    let opts = SolveOptions { seed: 9, reads: 16, sweeps: 200, ..SolveOptions::default() };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| SimulatedAnnealing::default().solve(&q, &opts).unwrap())
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one, two);
    let via_option =
        SimulatedAnnealing::default().solve(&q, &SolveOptions { threads: Some(2), ..opts.clone() }).unwrap();
    assert_eq!(one, via_option);
    let other_seed = SimulatedAnnealing::default().solve(&q, &SolveOptions { seed: 10, ..opts }).unwrap();
    assert_ne!(one, other_seed);
}

#[test]
fn annealer_samples_are_sorted_and_energies_exact() {
    let q = random_qubo(40, 0.2, 3);
    let opts = SolveOptions { reads: 10, sweeps: 100, ..SolveOptions::default() };
    let samples = SimulatedAnnealing::default().solve(&q, &opts).unwrap();
    assert_eq!(samples.len(), 10);
    assert!(samples.windows(2).all(|w| w[0].energy <= w[1].energy));
    for s in &samples {
        assert_eq!(s.energy, q.energy(&s.state));
    }
}

#[test]
fn warm_start_with_zero_sweeps_returns_the_start() {
    let q = random_qubo(12, 0.3, 8);
    let start = vec![1, 0, 1, 1, 0, 0, 1, 0, 1, 0, 1, 1];
    let opts =
        SolveOptions { reads: 3, sweeps: 0, initial_states: vec![start.clone()], ..SolveOptions::default() };
    let samples = SimulatedAnnealing::default().solve(&q, &opts).unwrap();
    assert!(samples.iter().all(|s| s.state == start));
}

#[test]
fn warm_start_of_the_wrong_length_is_refused() {
    let q = random_qubo(12, 0.3, 8);
    let opts = SolveOptions { initial_states: vec![vec![0; 5]], ..SolveOptions::default() };
    let err = SimulatedAnnealing::default().solve(&q, &opts).unwrap_err();
    assert!(matches!(err, SolveError::BadInitialState { expected: 12, got: 5 }));
}

#[test]
fn exhausted_time_budget_still_returns_local_minima() {
    let q = random_qubo(200, 0.05, 11);
    let opts = SolveOptions {
        reads: 4,
        sweeps: 1_000_000,
        time_budget: Some(Duration::ZERO),
        ..SolveOptions::default()
    };
    let samples = SimulatedAnnealing::default().solve(&q, &opts).unwrap();
    assert_eq!(samples.len(), 4);
    for s in &samples {
        for i in 0..q.num_vars() {
            assert!(q.delta(&s.state, i) >= 0.0, "variable {i} could still improve");
        }
    }
}

#[test]
fn zero_reads_and_threads_are_refused() {
    let q = random_qubo(5, 0.3, 1);
    let sa = SimulatedAnnealing::default();
    let zero_reads = SolveOptions { reads: 0, ..SolveOptions::default() };
    assert!(matches!(sa.solve(&q, &zero_reads), Err(SolveError::InvalidOption { option: "reads", .. })));
    let zero_threads = SolveOptions { threads: Some(0), ..SolveOptions::default() };
    assert!(matches!(sa.solve(&q, &zero_threads), Err(SolveError::InvalidOption { option: "threads", .. })));
}
