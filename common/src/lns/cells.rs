//! The space-time-cell LNS move: free a group's paths over a time window and re-plan that
//! window as one QUBO of the windowed planner's encoding.
//!
//! For a window `[t0, t0 + W]` the group's cells at `t0` are the starts; every other robot is an
//! obstacle in time (its cells at each tick are pruned from the domains, its moves forbid the
//! swaps). The joint window is encoded by [`crate::mapf::encode_window`] (one-hot, adjacency,
//! vertex and swap penalties, steps off the goal and the cost-to-go at the window's end, hard
//! weight derived from the old window paths, which are a valid state of the model and the
//! annealer's warm start), solved exactly when small and by simulated annealing above, and the
//! samples are decoded ([`crate::mapf::decode_paths`]) and checked against each other and the
//! other robots. When the best valid window costs less than the old one, each robot's path after
//! the window is re-planned by SIPP from its window end (the repair step: the old tails no longer
//! start where the robots are); the move is kept by the caller when the group's sum of costs
//! drops.

use super::State;
use super::path_select::conflict;
use crate::classical::pibt::NONE;
use crate::grid::CellId;
use crate::mapf::{DomainLimits, EncodeRobot, Penalties, decode_paths, encode_window, robot_domain};
use crate::solver::{ExactSolver, SimulatedAnnealing, SolveOptions, Solver};
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Settings of the cell move.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CellsConfig {
    /// Window length W (steps re-planned per robot).
    pub window: usize,
    /// Detour slack K of the domains (as the windowed planner's pruning rule).
    pub slack: usize,
    /// Models with at most this many variables are solved by exact enumeration.
    pub exact_limit: usize,
    /// Annealing reads and sweeps.
    pub reads: usize,
    pub sweeps: usize,
    /// Group sizes the adaptive choice draws from (in place of [`super::LnsConfig::group_sizes`]:
    /// a window's model grows with robots x steps x cells, so its groups are smaller).
    pub group_sizes: Vec<usize>,
    /// Start the reads from the old window (else from random states).
    pub warm: bool,
}

impl Default for CellsConfig {
    fn default() -> Self {
        CellsConfig {
            window: 4,
            slack: 3,
            exact_limit: 20,
            reads: 8,
            sweeps: 500,
            group_sizes: vec![2, 3, 4],
            warm: false,
        }
    }
}

/// What one cell move did, for the statistics.
#[derive(Clone, Debug, Default)]
pub struct CellsOutcome {
    /// Variables of the encoded window (0 when nothing was encoded).
    pub vars: usize,
    /// The solver used (`None`: nothing to solve).
    pub solver: Option<&'static str>,
    /// A solver sample beat the old window.
    pub window_improved: bool,
}

/// Cell of `p` at tick `t`, staying on the last cell after its end.
fn at(p: &[u32], t: usize) -> u32 {
    p[t.min(p.len() - 1)]
}

/// Drop trailing repeats of the last cell (a robot that waits on its goal has arrived earlier).
fn trim(mut p: Vec<u32>) -> Vec<u32> {
    while p.len() >= 2 && p[p.len() - 1] == p[p.len() - 2] {
        p.pop();
    }
    p
}

/// Re-plan `group` (out of the table, pinned) over a window with the cell QUBO. Returns the
/// group's new full paths (group order) when the window improved and every tail was re-planned;
/// the table is left as it was.
pub(super) fn cells_step(
    state: &mut State,
    group: &[usize],
    old: &[Vec<u32>],
    cfg: &CellsConfig,
    rng: &mut Xoshiro256PlusPlus,
) -> (Option<Vec<Vec<u32>>>, CellsOutcome) {
    let mut outcome = CellsOutcome::default();
    let w = cfg.window.max(1);
    let arrival = old.iter().map(|p| p.len() - 1).max().unwrap_or(0);
    let earliest = group.iter().map(|&r| state.pinned[r] as usize).max().unwrap_or(0);
    if arrival <= earliest {
        return (None, outcome);
    }
    // centre the window on a tick where a robot of the group makes no progress towards its
    // goal (a wait or a detour): the delays a window can remove; any tick when there is none
    let delays: Vec<usize> = group
        .iter()
        .zip(old)
        .flat_map(|(&r, p)| {
            let d = &state.dist[r];
            (earliest..p.len() - 1).filter(move |&t| d.get(p[t + 1] as usize) >= d.get(p[t] as usize))
        })
        .collect();
    let t0 = if delays.is_empty() {
        rng.random_range(earliest..arrival)
    } else {
        delays[rng.random_range(0..delays.len())].saturating_sub(w / 2).max(earliest)
    };
    let seed: u64 = rng.random();
    for &r in group {
        state.unpin(r);
    }
    let result = solve_window(state, group, old, cfg, t0, w, seed, &mut outcome);
    for &r in group {
        state.pin(r);
    }
    (result, outcome)
}

#[allow(clippy::too_many_arguments)]
fn solve_window(
    state: &mut State,
    group: &[usize],
    old: &[Vec<u32>],
    cfg: &CellsConfig,
    t0: usize,
    w: usize,
    seed: u64,
    outcome: &mut CellsOutcome,
) -> Option<Vec<Vec<u32>>> {
    let grid = state.grid;
    let table = &state.table;
    let old_window: Vec<Vec<CellId>> =
        old.iter().map(|p| (t0..=t0 + w).map(|t| at(p, t) as CellId).collect()).collect();
    let limits = DomainLimits { window: w, slack: cfg.slack };
    let domains: Vec<_> = group
        .iter()
        .zip(&old_window)
        .map(|(&r, win)| {
            let mut d = robot_domain(grid, &state.dist[r], win[0], limits, |t, c| {
                table.at(c as u32, (t0 + t) as u32) != NONE
            });
            d.include_path(win);
            d
        })
        .collect();
    let robots: Vec<EncodeRobot> = group
        .iter()
        .zip(&domains)
        .map(|(&r, d)| EncodeRobot { domain: d, to_goal: &state.dist[r], history: &[], off_goal_cost: 0.0 })
        .collect();
    // an outside robot moving b -> a at this step forbids a -> b (a swap)
    let forbidden = |t: usize, a: CellId, b: CellId| {
        let other = table.at(b as u32, (t0 + t) as u32);
        a != b && other != NONE && table.at(a as u32, (t0 + t + 1) as u32) == other
    };
    let enc = encode_window(grid, &robots, &Penalties::qfleet(), &forbidden, Some(&old_window));
    let n = enc.qubo.num_vars();
    outcome.vars = n;
    let warm = enc.warm_state.clone()?;
    let old_energy = enc.qubo.energy(&warm);
    let solver: Box<dyn Solver> = if n <= cfg.exact_limit {
        Box::new(ExactSolver { limit: cfg.exact_limit })
    } else {
        Box::new(SimulatedAnnealing::default())
    };
    outcome.solver = Some(solver.name());
    let options = SolveOptions {
        seed,
        reads: cfg.reads.max(1),
        sweeps: cfg.sweeps.max(1),
        initial_states: if n > cfg.exact_limit && cfg.warm { vec![warm] } else { Vec::new() },
        time_budget: None,
        threads: None,
    };
    let samples = solver.solve(&enc.qubo, &options).ok()?;
    let starts: Vec<CellId> = old_window.iter().map(|p| p[0]).collect();
    let mut best: Option<(f64, Vec<Vec<CellId>>)> = None;
    for s in &samples {
        let paths = decode_paths(&enc, grid, &starts, &s.state);
        if !window_valid(state, &paths, t0) {
            continue;
        }
        let Some(x) = enc.state_of(&paths) else { continue };
        let e = enc.qubo.energy(&x);
        if e < old_energy - 1e-9 && best.as_ref().is_none_or(|b| e < b.0 - 1e-9) {
            best = Some((e, paths));
        }
    }
    let (_, window) = best?;
    outcome.window_improved = true;
    tails(state, group, old, &window, t0)
}

/// The decoded window paths are moves between kept cells, clear of the other robots and of
/// each other.
fn window_valid(state: &State, paths: &[Vec<CellId>], t0: usize) -> bool {
    let cells: Vec<Vec<u32>> = paths.iter().map(|p| p.iter().map(|&c| c as u32).collect()).collect();
    let moves_ok = cells.iter().all(|p| {
        p.windows(2).enumerate().all(|(t, m)| {
            (m[0] == m[1] || state.adj.of(m[0]).contains(&m[1]))
                && !state.table.blocked(m[0], m[1], (t0 + t) as u32)
        })
    });
    moves_ok && (0..cells.len()).all(|i| (i + 1..cells.len()).all(|j| !conflict(&cells[i], &cells[j])))
}

/// Full paths: old prefix, new window, then a SIPP tail from each window end (robots in group
/// order, each against everyone placed so far and the others' windows). `None` when a tail is
/// not found; the table is left as it was.
fn tails(
    state: &mut State,
    group: &[usize],
    old: &[Vec<u32>],
    window: &[Vec<CellId>],
    t0: usize,
) -> Option<Vec<Vec<u32>>> {
    let heads: Vec<Vec<u32>> = old
        .iter()
        .zip(window)
        .map(|(p, win)| {
            let mut h: Vec<u32> = (0..t0).map(|t| at(p, t)).collect();
            h.extend(win.iter().map(|&c| c as u32));
            h
        })
        .collect();
    for (&r, h) in group.iter().zip(&heads) {
        state.table.add(r as u32, h, false);
    }
    let te = (heads.first().map_or(1, Vec::len) - 1) as u32;
    let mut placed: Vec<Option<Vec<u32>>> = vec![None; group.len()];
    let mut ok = true;
    for (i, &r) in group.iter().enumerate() {
        state.table.remove(r as u32, &heads[i]);
        let end = *heads[i].last().unwrap_or(&state.starts[r]);
        let found = state.searcher.plan_sipp(&super::astar::Query {
            table: &state.table,
            adj: &state.adj,
            dist: &state.dist[r],
            start: end,
            goal: state.goals[r],
            t0: te,
            max_expansions: state.max_expansions,
            deadline: state.deadline,
        });
        state.searches += 1;
        state.expansions += state.searcher.expansions as u64;
        state.searches_failed += u64::from(found.is_none());
        let Some(tail) = found else {
            state.table.add(r as u32, &heads[i], false);
            ok = false;
            break;
        };
        let mut full = heads[i].clone();
        full.extend(tail.into_iter().skip(1));
        let full = trim(full);
        state.table.add(r as u32, &full, true);
        placed[i] = Some(full);
    }
    for (i, &r) in group.iter().enumerate() {
        match &placed[i] {
            Some(p) => state.table.remove(r as u32, p),
            None if ok => {}
            None => {
                // not reached yet (still its head) or the one that failed (head put back)
                state.table.remove(r as u32, &heads[i]);
            }
        }
    }
    ok.then(|| placed.into_iter().flatten().collect())
}
