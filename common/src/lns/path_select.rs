//! The path-selection QUBO: each freed robot picks one of its candidate paths.
//!
//! Variable `x[r][k]` = robot `r` takes its `k`-th candidate. Energy:
//! - linear: the candidate's cost (arrival tick) above the robot's cheapest candidate;
//! - one-hot: `A (1 - sum_k x[r][k])^2` per robot, i.e. `-A` on each variable and `+2A` on each
//!   pair of one robot's variables (constant `A` as offset);
//! - conflicts: `+A` on every pair of candidates of two robots that collide (same cell at a tick,
//!   a swap, or one passing the other's goal after it parked).
//!
//! `A` exceeds the largest possible cost saving, so every minimum is a valid, conflict-free
//! choice, and its energy is the group's sum of costs minus a constant. All candidates avoid the
//! robots outside the group, so the choice is a valid plan for everyone.

use crate::qubo::{Qubo, QuboBuilder};
use crate::solver::{ExactSolver, Qaoa, SimulatedAnnealing, SolveOptions, Solver};

/// A path-selection instance, encoded.
pub struct Encoded {
    pub qubo: Qubo,
    /// `(robot in group, candidate)` of each variable.
    pub vars: Vec<(usize, usize)>,
    pub penalty: f64,
}

/// Which solver solves the selection QUBO.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum SelectSolver {
    /// Exact enumeration when small enough, annealing above.
    Auto,
    /// Simulated QAOA when it fits (12 variables), else as `Auto`.
    Qaoa,
}

/// Cell of a path at tick `t`, staying on the last cell after its end.
fn at(p: &[u32], t: usize) -> u32 {
    p[t.min(p.len() - 1)]
}

/// The two paths collide (vertex or swap), the shorter one staying on its last cell.
pub fn conflict(p: &[u32], q: &[u32]) -> bool {
    let len = p.len().max(q.len());
    for t in 0..len {
        if at(p, t) == at(q, t) {
            return true;
        }
        if t + 1 < len && at(p, t) == at(q, t + 1) && at(p, t + 1) == at(q, t) && at(p, t) != at(p, t + 1) {
            return true;
        }
    }
    false
}

fn cost(p: &[u32]) -> f64 {
    (p.len() - 1) as f64
}

/// Encode the choice among `candidates[r]` for every robot `r` of the group.
pub fn encode(candidates: &[Vec<Vec<u32>>]) -> Encoded {
    let mut vars = Vec::new();
    let mut spread = 0.0;
    let mut base = Vec::new();
    for (r, cands) in candidates.iter().enumerate() {
        let lo = cands.iter().map(|p| cost(p)).fold(f64::INFINITY, f64::min);
        let hi = cands.iter().map(|p| cost(p)).fold(0.0, f64::max);
        spread += hi - lo;
        base.push(lo);
        for k in 0..cands.len() {
            vars.push((r, k));
        }
    }
    let penalty = spread + 1.0;
    let mut b = QuboBuilder::new(vars.len());
    b.add_offset(penalty * candidates.len() as f64);
    for (i, &(r, k)) in vars.iter().enumerate() {
        b.add_linear(i, cost(&candidates[r][k]) - base[r] - penalty);
        for (j, &(s, l)) in vars.iter().enumerate().skip(i + 1) {
            if s == r {
                b.add_quadratic(i, j, 2.0 * penalty);
            } else if conflict(&candidates[r][k], &candidates[s][l]) {
                b.add_quadratic(i, j, penalty);
            }
        }
    }
    Encoded { qubo: b.build(), vars, penalty }
}

/// The candidate index per robot a state selects, when it is one-hot and conflict-free.
pub fn decode(enc: &Encoded, candidates: &[Vec<Vec<u32>>], state: &[u8]) -> Option<Vec<usize>> {
    let mut choice = vec![usize::MAX; candidates.len()];
    for (i, &(r, k)) in enc.vars.iter().enumerate() {
        if state[i] == 1 {
            if choice[r] != usize::MAX {
                return None;
            }
            choice[r] = k;
        }
    }
    if choice.contains(&usize::MAX) {
        return None;
    }
    for r in 0..candidates.len() {
        for s in r + 1..candidates.len() {
            if conflict(&candidates[r][choice[r]], &candidates[s][choice[s]]) {
                return None;
            }
        }
    }
    Some(choice)
}

/// Largest model solved by exact enumeration.
pub const EXACT_LIMIT: usize = 12;
/// Largest model given to simulated QAOA.
pub const QAOA_LIMIT: usize = 12;

/// Solve the selection; `current` (a valid choice) is the warm start and the fallback. Returns
/// the best valid choice found and the solver's name.
pub fn solve(
    enc: &Encoded,
    candidates: &[Vec<Vec<u32>>],
    current: &[usize],
    which: SelectSolver,
    seed: u64,
    reads: usize,
    sweeps: usize,
) -> (Vec<usize>, &'static str) {
    let n = enc.vars.len();
    let mut warm = vec![0u8; n];
    for (i, &(r, k)) in enc.vars.iter().enumerate() {
        warm[i] = u8::from(current[r] == k);
    }
    let solver: Box<dyn Solver> = if which == SelectSolver::Qaoa && n <= QAOA_LIMIT {
        Box::new(Qaoa::default())
    } else if n <= EXACT_LIMIT {
        Box::new(ExactSolver { limit: EXACT_LIMIT })
    } else {
        Box::new(SimulatedAnnealing::default())
    };
    let options = SolveOptions {
        seed,
        reads,
        sweeps,
        initial_states: if n > EXACT_LIMIT { vec![warm] } else { Vec::new() },
        time_budget: None,
        threads: None,
    };
    let total =
        |choice: &[usize]| -> usize { choice.iter().enumerate().map(|(r, &k)| candidates[r][k].len()).sum() };
    let mut best = current.to_vec();
    if let Ok(samples) = solver.solve(&enc.qubo, &options) {
        for s in &samples {
            if let Some(choice) = decode(enc, candidates, &s.state)
                && total(&choice) < total(&best)
            {
                best = choice;
            }
        }
    }
    (best, solver.name())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_minimum_is_the_cheapest_conflict_free_choice() {
        // Robot 0: cheap path through cell 5 at tick 1, or a longer one. Robot 1: only a path
        // through cell 5 at tick 1. The QUBO must give robot 0 its longer path.
        let candidates = vec![vec![vec![4, 5, 6], vec![4, 7, 8, 6]], vec![vec![1, 5, 2]]];
        let enc = encode(&candidates);
        let (choice, _) = solve(&enc, &candidates, &[1, 0], SelectSolver::Auto, 1, 8, 100);
        assert_eq!(choice, vec![1, 0]);
        assert!(conflict(&candidates[0][0], &candidates[1][0]));
        assert!(!conflict(&candidates[0][1], &candidates[1][0]));
        // swap
        assert!(conflict(&[1, 2], &[2, 1]));
        // passing a parked robot
        assert!(conflict(&[3], &[1, 3, 2]));
    }
}
