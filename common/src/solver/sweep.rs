//! Metropolis sweep kernels of the annealer: the model flattened once into per-variable runs of
//! `(neighbour, coupling)` pairs, a scalar kernel for one read and a lane kernel that advances
//! [`LANES`] reads in lockstep.
//!
//! Both keep the local field `h_i + sum_j J_ij x_j` of every variable and the spin `1 - 2 x_i`,
//! so a flip test is one multiply and an accepted flip is one pass over the neighbours. The lane
//! kernel is the fast path: the lanes share each neighbour list load, the acceptance test has no
//! data-dependent branch per read (a lane that rejects adds `0 * J`, which changes nothing), and
//! a variable that no lane could flip is skipped without drawing random numbers. Each lane has
//! its own xoshiro256++ stream seeded from its read's generator, so a read's result depends only
//! on `(seed, read index)`, never on threads or on the CPU features used.

use rand::RngCore;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::qubo::Qubo;

/// `beta * delta` at or above this cannot be accepted: `exp(-44.37) < 2^-64`, below the
/// resolution of the uniform draw, so such flips are skipped without drawing (as dwave-samplers
/// does).
pub const HOPELESS: f64 = 44.361_419_555_836_5;

/// Reads advanced together by the lane kernel (four `f64` fill one 256-bit vector).
pub const LANES: usize = 4;

type Lanes = [f64; LANES];

/// `exp(-x)` for `0 <= x <= HOPELESS` to about 1e-7 relative error, several times faster than
/// the library call and free of branches, so it vectorises across lanes: `2^(-x log2 e)` split
/// into a rounded exponent written straight into the bits and a fraction in `[-1/2, 1/2]` from a
/// degree-6 polynomial. Acceptance only compares it with a uniform draw, so this precision is
/// far below the sampling noise.
#[inline(always)]
pub fn exp_neg(x: f64) -> f64 {
    // Adding 1.5 * 2^52 rounds to an integer held in the low mantissa bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let y = -x * std::f64::consts::LOG2_E;
    let t = y + ROUND;
    let k = t - ROUND;
    let f = y - k;
    // Taylor coefficients of 2^f: ln(2)^n / n!
    let p = 1.0
        + f * (std::f64::consts::LN_2
            + f * (0.240_226_506_959_100_7
                + f * (0.055_504_108_664_821_58
                    + f * (0.009_618_129_107_628_477
                        + f * (0.001_333_355_814_642_844 + f * 0.000_154_035_303_933_816_1)))));
    // Low 12 bits of t's pattern are (k mod 4096); k + 1023 in [959, 1023] is the biased exponent.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// The model flattened for the sweep loops.
#[derive(Clone, Debug)]
pub struct SweepKernel {
    linear: Vec<f64>,
    starts: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
}

/// One read's working state for [`SweepKernel::sweep`].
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

    /// Local field of variable `i`.
    pub fn field(&self, i: usize) -> f64 {
        self.field[i]
    }
}

/// [`LANES`] reads' working state for [`SweepKernel::sweep_lanes`], variable-major so one
/// variable's lanes sit in one vector.
#[derive(Clone, Debug)]
pub struct LaneState {
    spin: Vec<Lanes>,
    field: Vec<Lanes>,
    rng: LaneRng,
}

impl LaneState {
    /// Lane `lane`'s assignment.
    pub fn assignment(&self, lane: usize) -> Vec<u8> {
        self.spin.iter().map(|s| u8::from(s[lane] < 0.0)).collect()
    }
}

impl SweepKernel {
    pub fn new(model: &Qubo) -> Self {
        let n = model.num_vars();
        assert!(n <= u32::MAX as usize, "more variables than a u32 index can name");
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

    fn neighbors(&self, i: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.starts[i], self.starts[i + 1]);
        (&self.cols[a..b], &self.vals[a..b])
    }

    /// The working state for assignment `x` (one entry per variable).
    pub fn state(&self, x: &[u8]) -> AnnealState {
        let spin: Vec<f64> = x.iter().map(|&b| if b != 0 { -1.0 } else { 1.0 }).collect();
        let mut field = self.linear.clone();
        for (i, _) in x.iter().enumerate().filter(|(_, b)| **b != 0) {
            let (cols, vals) = self.neighbors(i);
            for (&j, &v) in cols.iter().zip(vals) {
                field[j as usize] += v;
            }
        }
        AnnealState { spin, field }
    }

    /// The lane state for `starts[l]` in lane `l`, lane `l` drawing from `rngs[l]`.
    pub fn lane_state(&self, starts: [&[u8]; LANES], rngs: [&mut Xoshiro256PlusPlus; LANES]) -> LaneState {
        let lanes: Vec<AnnealState> = starts.iter().map(|x| self.state(x)).collect();
        let n = self.num_vars();
        LaneState {
            spin: (0..n).map(|i| std::array::from_fn(|l| lanes[l].spin[i])).collect(),
            field: (0..n).map(|i| std::array::from_fn(|l| lanes[l].field[i])).collect(),
            rng: LaneRng::new(rngs),
        }
    }

    /// Lane `lane` as a scalar state (for the greedy finish).
    pub fn lane(&self, st: &LaneState, lane: usize) -> AnnealState {
        AnnealState {
            spin: st.spin.iter().map(|s| s[lane]).collect(),
            field: st.field.iter().map(|f| f[lane]).collect(),
        }
    }

    #[inline(always)]
    fn add_to_neighbors(&self, field: &mut [f64], i: usize, sign: f64) {
        let (cols, vals) = self.neighbors(i);
        assert!(field.len() == self.linear.len());
        for (&j, &v) in cols.iter().zip(vals) {
            // SAFETY: `new` builds `cols` from the model's CSR, so every entry is below
            // `num_vars()`, and `field` has exactly `num_vars()` entries (asserted above).
            unsafe { *field.get_unchecked_mut(j as usize) += sign * v };
        }
    }

    /// One Metropolis sweep of one read over the variables in order at inverse temperature
    /// `beta`. Returns the number of flips. The reference for [`Self::sweep_lanes`].
    pub fn sweep(&self, st: &mut AnnealState, beta: f64, rng: &mut Xoshiro256PlusPlus) -> usize {
        let threshold = HOPELESS / beta;
        let mut flips = 0;
        for i in 0..self.linear.len() {
            let s = st.spin[i];
            let delta = s * st.field[i];
            if delta >= threshold {
                continue;
            }
            if delta > 0.0 {
                let u = rng.next_u64() as f64 * (1.0 / 18_446_744_073_709_551_616.0);
                if exp_neg(beta * delta) <= u {
                    continue;
                }
            }
            st.spin[i] = -s;
            self.add_to_neighbors(&mut st.field, i, s);
            flips += 1;
        }
        flips
    }

    /// One Metropolis sweep of every lane at inverse temperature `beta`; returns the flips.
    /// Uses AVX2 when the CPU has it; the arithmetic is the same either way (no fused
    /// multiply-add), so the result does not depend on the CPU.
    pub fn sweep_lanes(&self, st: &mut LaneState, beta: f64) -> usize {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { self.sweep_lanes_avx2(st, beta) };
        }
        self.sweep_lanes_body(st, beta)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sweep_lanes_avx2(&self, st: &mut LaneState, beta: f64) -> usize {
        self.sweep_lanes_body(st, beta)
    }

    #[inline(always)]
    fn sweep_lanes_body(&self, st: &mut LaneState, beta: f64) -> usize {
        let threshold = HOPELESS / beta;
        let n = self.linear.len();
        assert!(st.field.len() == n && st.spin.len() == n);
        let mut flips = 0;
        for i in 0..n {
            let s = st.spin[i];
            let f = st.field[i];
            let delta: Lanes = std::array::from_fn(|l| s[l] * f[l]);
            if delta.iter().fold(true, |hopeless, &d| hopeless & (d >= threshold)) {
                continue;
            }
            let u = st.rng.uniform();
            let mut flip = [0.0; LANES];
            let mut accepted = 0;
            for l in 0..LANES {
                let p = exp_neg((beta * delta[l]).clamp(0.0, HOPELESS));
                let accept = (p > u[l]) & (delta[l] < threshold);
                flip[l] = if accept { s[l] } else { 0.0 };
                accepted += usize::from(accept);
            }
            if accepted == 0 {
                continue;
            }
            flips += accepted;
            st.spin[i] = std::array::from_fn(|l| s[l] - 2.0 * flip[l]);
            let (cols, vals) = self.neighbors(i);
            for (&j, &v) in cols.iter().zip(vals) {
                // SAFETY: every entry of `cols` is below `num_vars()` (built from the model's
                // CSR in `new`) and `st.field` has `num_vars()` entries (asserted above).
                let fj = unsafe { st.field.get_unchecked_mut(j as usize) };
                for l in 0..LANES {
                    fj[l] += flip[l] * v;
                }
            }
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

/// xoshiro256++ on [`LANES`] independent streams, stored by word so the lanes vectorise (the
/// `rand_xoshiro` generator is one stream). Each stream is seeded from its read's generator.
#[derive(Clone, Debug)]
struct LaneRng {
    s: [[u64; LANES]; 4],
}

impl LaneRng {
    fn new(rngs: [&mut Xoshiro256PlusPlus; LANES]) -> Self {
        let mut s = [[0u64; LANES]; 4];
        for (l, rng) in rngs.into_iter().enumerate() {
            for word in s.iter_mut() {
                word[l] = rng.next_u64();
            }
            if s.iter().all(|w| w[l] == 0) {
                s[0][l] = 1; // the all-zero state is the one fixed point of xoshiro
            }
        }
        LaneRng { s }
    }

    /// One uniform draw in `[0, 1)` per lane (52 random bits each). Written one operation
    /// across all lanes at a time, which the compiler turns into vector instructions.
    #[inline(always)]
    fn uniform(&mut self) -> Lanes {
        let [s0, s1, s2, s3] = &mut self.s;
        let sum: [u64; LANES] = std::array::from_fn(|l| s0[l].wrapping_add(s3[l]));
        let rot: [u64; LANES] = std::array::from_fn(|l| sum[l].rotate_left(23));
        let result: [u64; LANES] = std::array::from_fn(|l| rot[l].wrapping_add(s0[l]));
        let t: [u64; LANES] = std::array::from_fn(|l| s1[l] << 17);
        *s2 = std::array::from_fn(|l| s2[l] ^ s0[l]);
        *s3 = std::array::from_fn(|l| s3[l] ^ s1[l]);
        *s1 = std::array::from_fn(|l| s1[l] ^ s2[l]);
        *s0 = std::array::from_fn(|l| s0[l] ^ s3[l]);
        *s2 = std::array::from_fn(|l| s2[l] ^ t[l]);
        *s3 = std::array::from_fn(|l| s3[l].rotate_left(45));
        std::array::from_fn(|l| f64::from_bits((result[l] >> 12) | 0x3ff0_0000_0000_0000) - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qubo::QuboBuilder;
    use crate::solver::read_rng;

    fn chain() -> Qubo {
        let mut b = QuboBuilder::new(5);
        b.add_quadratic(0, 1, 2.0);
        b.add_quadratic(1, 2, -3.0);
        b.add_quadratic(2, 3, 1.5);
        b.add_quadratic(0, 4, -0.25);
        b.add_linear(0, -1.0);
        b.build()
    }

    #[test]
    fn fast_exponential_is_accurate() {
        let mut x = 0.0;
        while x <= HOPELESS {
            let exact = (-x).exp();
            assert!(((exp_neg(x) - exact) / exact).abs() < 1e-6, "x={x}");
            x += 0.001;
        }
        assert_eq!(exp_neg(0.0), 1.0);
    }

    #[test]
    fn scalar_fields_stay_exact_after_sweeps() {
        let q = chain();
        let kernel = SweepKernel::new(&q);
        let mut st = kernel.state(&[1, 0, 1, 1, 0]);
        let mut rng = read_rng(7, 0);
        for _ in 0..50 {
            kernel.sweep(&mut st, 0.5, &mut rng);
        }
        let x = st.assignment();
        for i in 0..5 {
            assert!((st.field(i) - q.local_field(&x, i)).abs() < 1e-12);
        }
    }

    #[test]
    fn lane_fields_stay_exact_and_lanes_differ() {
        let q = chain();
        let kernel = SweepKernel::new(&q);
        let mut rngs: [_; LANES] = std::array::from_fn(|k| read_rng(3, k as u64));
        let zero = [0u8; 5];
        let mut st = kernel.lane_state([&zero; LANES], rngs.each_mut());
        let mut flips = 0;
        for _ in 0..40 {
            flips += kernel.sweep_lanes(&mut st, 0.3);
        }
        assert!(flips > 0);
        for l in 0..LANES {
            let lane = kernel.lane(&st, l);
            let x = lane.assignment();
            assert_eq!(x, st.assignment(l));
            for i in 0..5 {
                assert!((lane.field(i) - q.local_field(&x, i)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn lane_uniforms_are_in_range_and_independent() {
        let mut rngs: [_; LANES] = std::array::from_fn(|k| read_rng(1, k as u64));
        let mut rng = LaneRng::new(rngs.each_mut());
        let mut mean = [0.0; LANES];
        for _ in 0..10_000 {
            let u = rng.uniform();
            assert!(u.iter().all(|v| (0.0..1.0).contains(v)));
            assert!(u[0] != u[1]);
            for l in 0..LANES {
                mean[l] += u[l] / 10_000.0;
            }
        }
        assert!(mean.iter().all(|m| (m - 0.5).abs() < 0.02), "{mean:?}");
    }
}
