//! Criterion benchmark of the annealer's sweep kernel on a random 2000-variable QUBO with about
//! ten couplings per variable (the dwave-samplers comparison problem, see BENCHMARKS.md).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use qfleet_common::qubo::{Qubo, QuboBuilder};
use qfleet_common::solver::read_rng;
use qfleet_common::solver::sa::{SweepKernel, default_beta_range, geometric_schedule};
use qfleet_common::solver::sweep::LANES;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;

const VARIABLES: usize = 2000;
const SWEEPS: usize = 100;

fn random_model() -> Qubo {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let mut b = QuboBuilder::new(VARIABLES);
    for i in 0..VARIABLES {
        b.add_linear(i, rng.random_range(-1.0..1.0));
    }
    for _ in 0..VARIABLES * 5 {
        let (i, j) = (rng.random_range(0..VARIABLES), rng.random_range(0..VARIABLES));
        b.add_quadratic(i, j, rng.random_range(-1.0..1.0));
    }
    b.build()
}

/// `SWEEPS` sweeps over the full default schedule (hot, mixing and frozen phases): one read with
/// the scalar kernel, and `LANES` reads with the lane kernel the solver uses.
fn sweep_kernel(c: &mut Criterion) {
    let model = random_model();
    let kernel = SweepKernel::new(&model);
    let (hot, cold) = default_beta_range(&model);
    let schedule = geometric_schedule(hot, cold, SWEEPS);
    let start = vec![0u8; VARIABLES];
    let mut group = c.benchmark_group("sa");
    group.throughput(Throughput::Elements((VARIABLES * SWEEPS) as u64));
    group.bench_function("scalar_one_read", |b| {
        let mut read = 0;
        b.iter(|| {
            read += 1;
            let mut rng = read_rng(0, read);
            let mut state = kernel.state(&start);
            for &beta in &schedule {
                kernel.sweep(&mut state, beta, &mut rng);
            }
            black_box(state)
        })
    });
    group.throughput(Throughput::Elements((VARIABLES * SWEEPS * LANES) as u64));
    group.bench_function("lanes", |b| {
        let mut read = 0;
        b.iter(|| {
            read += 1;
            let mut rngs: [_; LANES] = std::array::from_fn(|l| read_rng(read, l as u64));
            let mut state = kernel.lane_state([start.as_slice(); LANES], rngs.each_mut());
            for &beta in &schedule {
                kernel.sweep_lanes(&mut state, beta);
            }
            black_box(state)
        })
    });
    group.finish();
}

criterion_group!(benches, sweep_kernel);
criterion_main!(benches);
