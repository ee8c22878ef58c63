//! Solving one component: encode, pick a solver by size, decode candidates, keep the best valid.
//!
//! Components with at most `exact_limit` variables are enumerated exactly; larger ones are
//! annealed (QAOA may be chosen for tiny ones). Reads start from the warm-start states when given.
//! Every sample and every warm start is decoded and checked; the valid candidate of lowest QUBO
//! energy wins, so the result is never worse (in window cost) than the warm start.

use super::config::PlannerConfig;
use crate::checker::check_window_with_static;
use crate::grid::{CellId, Grid, Pos};
use crate::mapf::{EncodeRobot, EncodedWindow, Penalties, decode_paths, encode_window};
use crate::solver::SolveOptions;
use std::time::{Duration, Instant};

/// Largest component simulated QAOA is asked to solve.
pub const QAOA_LIMIT: usize = 12;

/// What one component solve produced.
#[derive(Clone, Debug)]
pub struct ComponentResult {
    /// Paths (cells per step) of the component's robots, in component order.
    pub paths: Vec<Vec<CellId>>,
    /// The paths passed the window check.
    pub valid: bool,
    /// A solver sample (not a warm start) was the winner.
    pub solver_won: bool,
    pub energy: f64,
    pub position_vars: usize,
    pub aux_vars: usize,
    pub terms: usize,
    pub solver_ms: f64,
    pub solver: &'static str,
    /// The encoded window, kept when the caller wants to export it.
    pub encoded: Option<EncodedWindow>,
}

/// Inputs of one component solve.
pub struct ComponentInput<'a> {
    pub grid: &'a Grid,
    pub robots: &'a [EncodeRobot<'a>],
    pub starts: &'a [CellId],
    pub warm: &'a [Vec<Vec<CellId>>],
    pub static_obstacles: &'a [Pos],
    pub penalties: Penalties,
    pub seed: u64,
    pub keep_encoding: bool,
    /// Moves the component's robots may not make (swaps with fixed robots).
    pub forbidden: &'a (dyn Fn(usize, CellId, CellId) -> bool + Sync),
    /// `(step, cell)` taken by fixed robots.
    pub fixed_cells: &'a std::collections::HashSet<(usize, CellId)>,
}

/// Encode and solve one component.
pub fn solve_component(
    input: &ComponentInput,
    cfg: &PlannerConfig,
    deadline: Option<Instant>,
) -> ComponentResult {
    // only a valid warm start may bound the hard weight
    let warm_for_weight = input
        .warm
        .iter()
        .find(|w| paths_valid(input.grid, w, input.static_obstacles) && clear_of_fixed(input, w))
        .map(Vec::as_slice);
    let encoded = encode_window(input.grid, input.robots, &input.penalties, input.forbidden, warm_for_weight);
    let warm_states: Vec<Vec<u8>> = input.warm.iter().filter_map(|w| encoded.state_of(w)).collect();
    let started = Instant::now();
    let (solver, samples) = run_solver(&encoded, &warm_states, input.seed, cfg, deadline);
    let solver_ms = started.elapsed().as_secs_f64() * 1e3;
    let mut best: Option<(f64, Vec<Vec<CellId>>, bool)> = None;
    let mut fallback: Option<Vec<Vec<CellId>>> = None;
    // warm starts first: a solver sample only wins with a strictly lower energy
    let candidates =
        warm_states.iter().map(|s| (s.as_slice(), false)).chain(samples.iter().map(|s| (s.as_slice(), true)));
    for (state, from_solver) in candidates {
        let paths = decode_paths(&encoded, input.grid, input.starts, state);
        if fallback.is_none() {
            fallback = Some(paths.clone());
        }
        if !paths_valid(input.grid, &paths, input.static_obstacles) || !clear_of_fixed(input, &paths) {
            continue;
        }
        let Some(x) = encoded.state_of(&paths) else { continue };
        let energy = encoded.qubo.energy(&x);
        if best.as_ref().is_none_or(|b| energy < b.0 - 1e-9) {
            best = Some((energy, paths, from_solver));
        }
    }
    let stats = encoded.qubo.stats();
    let (position_vars, aux_vars) = (encoded.position_vars, encoded.aux_vars);
    let keep = input.keep_encoding.then_some(encoded);
    let (energy, paths, valid, solver_won) = match best {
        Some((e, p, s)) => (e, p, true, s),
        None => (f64::INFINITY, fallback.unwrap_or_default(), false, false),
    };
    ComponentResult {
        paths,
        valid,
        solver_won,
        energy,
        position_vars,
        aux_vars,
        terms: stats.terms,
        solver_ms,
        solver,
        encoded: keep,
    }
}

/// Run the solver chosen for this size; samples best first (empty on a solver error).
fn run_solver(
    encoded: &EncodedWindow,
    warm: &[Vec<u8>],
    seed: u64,
    cfg: &PlannerConfig,
    deadline: Option<Instant>,
) -> (&'static str, Vec<Vec<u8>>) {
    let n = encoded.qubo.num_vars();
    if n == 0 {
        return ("none", vec![Vec::new()]);
    }
    let time_budget =
        deadline.map(|d| d.saturating_duration_since(Instant::now()).max(Duration::from_micros(1)));
    let options = SolveOptions {
        seed,
        reads: cfg.reads.max(1),
        sweeps: cfg.sweeps.max(1),
        initial_states: warm.to_vec(),
        time_budget,
        threads: None,
    };
    let solver = super::solver_for(n, cfg, None);
    let name = solver.name();
    match solver.solve(&encoded.qubo, &options) {
        Ok(samples) => (name, samples.into_iter().map(|s| s.state).collect()),
        Err(err) => {
            tracing::warn!("{name} solver failed on a {n}-variable window: {err}");
            (name, Vec::new())
        }
    }
}

/// True when no path enters a cell or makes a move that a fixed robot's path rules out.
fn clear_of_fixed(input: &ComponentInput, paths: &[Vec<CellId>]) -> bool {
    paths.iter().all(|p| {
        p.iter().enumerate().skip(1).all(|(t, &c)| !input.fixed_cells.contains(&(t, c)))
            && p.windows(2).enumerate().all(|(t, m)| !(input.forbidden)(t, m[0], m[1]))
    })
}

/// True when cell paths are a valid window (no jumps, obstacles, vertex or swap conflicts).
pub fn paths_valid(grid: &Grid, paths: &[Vec<CellId>], static_obstacles: &[Pos]) -> bool {
    let pos: Vec<Vec<Pos>> = paths.iter().map(|p| p.iter().map(|&c| grid.pos(c)).collect()).collect();
    window_report_ok(grid, &pos, static_obstacles)
}

/// The checker's verdict on a window, static obstacles excluded from step 1 on.
pub fn window_report_ok(grid: &Grid, paths: &[Vec<Pos>], static_obstacles: &[Pos]) -> bool {
    check_window_with_static(grid, paths, static_obstacles).feasible
}
