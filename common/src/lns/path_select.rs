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
//!
//! [`select`] presolves before it builds the QUBO: a candidate that collides with the only
//! candidate left to another robot can never be chosen and is dropped (repeatedly), and a robot
//! whose remaining candidates collide with nobody else's takes its cheapest. The QUBO is built
//! and solved over what is left: the robots whose choices interact.

use super::Rules;
use crate::qubo::{Qubo, QuboBuilder};
use crate::solver::{ExactSolver, Qaoa, SimulatedAnnealing, SolveOptions, Solver};

/// A path-selection instance, encoded.
pub struct Encoded {
    pub qubo: Qubo,
    /// `(robot in group, candidate)` of each variable.
    pub vars: Vec<(usize, usize)>,
    pub penalty: f64,
    /// The rules its conflicts were encoded by.
    pub rules: Rules,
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

/// One path enters a cell the other stood on at the tick before (either way round), the
/// shorter one staying on its last cell: what the fleet's rules forbid beyond [`conflict`].
pub fn follows(p: &[u32], q: &[u32]) -> bool {
    let len = p.len().max(q.len());
    (0..len.saturating_sub(1)).any(|t| at(p, t) == at(q, t + 1) || at(q, t) == at(p, t + 1))
}

impl Rules {
    /// The two paths collide under these rules.
    pub fn conflict(self, p: &[u32], q: &[u32]) -> bool {
        conflict(p, q) || (self == Rules::NoFollowing && follows(p, q))
    }
}

fn cost(p: &[u32]) -> f64 {
    (p.len() - 1) as f64
}

/// Encode the choice among `candidates[r]` for every robot `r` of the group.
pub fn encode(candidates: &[Vec<Vec<u32>>]) -> Encoded {
    encode_with(candidates, Rules::Standard)
}

/// [`encode`] with the conflicts of `rules`.
pub fn encode_with(candidates: &[Vec<Vec<u32>>], rules: Rules) -> Encoded {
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
            } else if rules.conflict(&candidates[r][k], &candidates[s][l]) {
                b.add_quadratic(i, j, penalty);
            }
        }
    }
    Encoded { qubo: b.build(), vars, penalty, rules }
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
            if enc.rules.conflict(&candidates[r][choice[r]], &candidates[s][choice[s]]) {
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

/// Solve the selection; `starts` (valid choices, at least one) are the warm starts of the
/// annealer and the fallback. Returns the best valid choice found and the solver's name.
pub fn solve(
    enc: &Encoded,
    candidates: &[Vec<Vec<u32>>],
    starts: &[Vec<usize>],
    which: SelectSolver,
    seed: u64,
    reads: usize,
    sweeps: usize,
) -> (Vec<usize>, &'static str) {
    let n = enc.vars.len();
    let warm: Vec<Vec<u8>> = starts
        .iter()
        .map(|choice| enc.vars.iter().map(|&(r, k)| u8::from(choice[r] == k)).collect())
        .collect();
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
        initial_states: if n > EXACT_LIMIT { warm } else { Vec::new() },
        time_budget: None,
        threads: None,
    };
    let total =
        |choice: &[usize]| -> usize { choice.iter().enumerate().map(|(r, &k)| candidates[r][k].len()).sum() };
    let mut best = starts.iter().min_by_key(|c| total(c)).cloned().unwrap_or_default();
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

/// The outcome of [`select`].
pub struct Selection {
    /// Candidate index per robot: a conflict-free choice, never costlier than `current`.
    pub choice: Vec<usize>,
    /// Variables of the QUBO that was solved (0 when presolve decided everything).
    pub vars: usize,
    /// The solver that solved it, `None` when presolve decided everything.
    pub solver: Option<&'static str>,
}

/// Choose one candidate per robot: presolve, then the selection QUBO over the interacting
/// rest. `starts` are conflict-free choices (at least one; the first is the current plan):
/// the annealer's warm starts, and the fallback. Conflicts are those of `rules`.
#[allow(clippy::too_many_arguments)]
pub fn select(
    candidates: &[Vec<Vec<u32>>],
    starts: &[Vec<usize>],
    rules: Rules,
    which: SelectSolver,
    seed: u64,
    reads: usize,
    sweeps: usize,
) -> Selection {
    let robots = candidates.len();
    // flat candidate list and the conflict pairs between robots
    let mut flat: Vec<(usize, usize)> = Vec::new();
    for (r, cands) in candidates.iter().enumerate() {
        for k in 0..cands.len() {
            flat.push((r, k));
        }
    }
    let m = flat.len();
    let mut clash = vec![Vec::<usize>::new(); m];
    for i in 0..m {
        for j in i + 1..m {
            let ((r, k), (s, l)) = (flat[i], flat[j]);
            if r != s && rules.conflict(&candidates[r][k], &candidates[s][l]) {
                clash[i].push(j);
                clash[j].push(i);
            }
        }
    }
    let first: Vec<usize> = {
        let mut v = vec![0; robots + 1];
        for &(r, _) in &flat {
            v[r + 1] += 1;
        }
        for r in 0..robots {
            v[r + 1] += v[r];
        }
        v
    };
    let mut alive = vec![true; m];
    let live = |alive: &[bool], r: usize| (first[r]..first[r + 1]).filter(|&i| alive[i]).count();
    // drop candidates that collide with a robot's only remaining candidate
    let mut changed = true;
    while changed {
        changed = false;
        for r in 0..robots {
            if live(&alive, r) != 1 {
                continue;
            }
            let Some(only) = (first[r]..first[r + 1]).find(|&i| alive[i]) else { continue };
            for &j in &clash[only] {
                let s = flat[j].0;
                // never empty a robot: its current candidate is always compatible
                if alive[j] && live(&alive, s) > 1 {
                    alive[j] = false;
                    changed = true;
                }
            }
        }
    }
    let mut choice = vec![usize::MAX; robots];
    let mut core: Vec<usize> = Vec::new();
    for r in 0..robots {
        let ids: Vec<usize> = (first[r]..first[r + 1]).filter(|&i| alive[i]).collect();
        let interacts = ids.iter().any(|&i| clash[i].iter().any(|&j| alive[j]));
        if interacts {
            core.push(r);
        } else if let Some(&best) = ids.iter().min_by_key(|&&i| candidates[r][flat[i].1].len()) {
            choice[r] = flat[best].1;
        } else {
            choice[r] = starts.first().map_or(0, |c| c[r]);
        }
    }
    if core.is_empty() {
        return Selection { choice, vars: 0, solver: None };
    }
    // the QUBO over the core: its robots' live candidates
    let sub: Vec<Vec<Vec<u32>>> = core
        .iter()
        .map(|&r| {
            (first[r]..first[r + 1]).filter(|&i| alive[i]).map(|i| candidates[r][flat[i].1].clone()).collect()
        })
        .collect();
    let map: Vec<Vec<usize>> = core
        .iter()
        .map(|&r| (first[r]..first[r + 1]).filter(|&i| alive[i]).map(|i| flat[i].1).collect())
        .collect();
    let sub_starts: Vec<Vec<usize>> = starts
        .iter()
        .map(|start| {
            core.iter()
                .enumerate()
                .map(|(q, &r)| map[q].iter().position(|&k| k == start[r]).unwrap_or(0))
                .collect()
        })
        .collect();
    let enc = encode_with(&sub, rules);
    let (sub_choice, name) = solve(&enc, &sub, &sub_starts, which, seed, reads, sweeps);
    for (q, &r) in core.iter().enumerate() {
        choice[r] = map[q][sub_choice[q]];
    }
    Selection { choice, vars: enc.vars.len(), solver: Some(name) }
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
        let (choice, _) = solve(&enc, &candidates, &[vec![1, 0]], SelectSolver::Auto, 1, 8, 100);
        assert_eq!(choice, vec![1, 0]);
        assert!(conflict(&candidates[0][0], &candidates[1][0]));
        assert!(!conflict(&candidates[0][1], &candidates[1][0]));
        // swap
        assert!(conflict(&[1, 2], &[2, 1]));
        // passing a parked robot
        assert!(conflict(&[3], &[1, 3, 2]));
    }

    #[test]
    fn select_combines_two_sets_better_than_either() {
        // Three robots, old paths (candidate 0) and a re-planned set (candidate 1). Taking the
        // new path of robots 0 and 2 and the old one of robot 1 is cheapest; the new path of
        // robot 1 collides with robot 2's new path, so the all-new set is not even valid.
        let candidates = vec![
            vec![vec![0, 0, 0, 1], vec![0, 1]],
            vec![vec![10, 11, 14, 12], vec![10, 13, 12]],
            vec![vec![20, 20, 20, 13], vec![20, 13]],
        ];
        let sel = select(&candidates, &[vec![0, 0, 0]], Rules::Standard, SelectSolver::Auto, 3, 8, 100);
        assert_eq!(sel.choice, vec![1, 0, 1]);
        // robot 0 interacts with nobody: presolve decides it, the QUBO sees robots 1 and 2 only
        assert_eq!(sel.vars, 4);
        assert_eq!(sel.solver, Some("exact"));
    }

    #[test]
    fn select_never_leaves_the_current_choice_for_a_costlier_one() {
        let candidates = vec![vec![vec![1, 2, 3]], vec![vec![5, 2, 6], vec![5, 7, 8, 9, 6]]];
        // robot 1's first candidate collides with robot 0's only one: presolve drops it
        let sel = select(&candidates, &[vec![0, 1]], Rules::Standard, SelectSolver::Auto, 1, 8, 100);
        assert_eq!(sel.choice, vec![0, 1]);
        assert_eq!(sel.solver, None, "decided by presolve");
    }
}
