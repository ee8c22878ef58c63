//! Single-robot mode: one robot's window QUBO among known space-time obstacles (agent fallback).
//!
//! The same encoder as the multi-robot window, for one robot: cells other robots take are pruned
//! from the domain (hard exclusions), their moves are forbidden as swaps, and the classical
//! window path around the same obstacles is the warm start and the safety net.

use super::config::PlannerConfig;
use super::obstacles::SpaceTimeObstacles;
use super::request::PlanError;
use crate::classical::{SearchLimits, Time, space_time_astar_window};
use crate::distance::{DistanceCache, UNREACHABLE};
use crate::grid::{CellId, Grid, Pos};
use crate::mapf::{DomainLimits, EncodeRobot, Penalties, decode_paths, encode_window, robot_domain};
use crate::solver::SolveOptions;

/// Plan `cfg.window` steps for one robot from `pos` towards `goal`, clear of `obstacles`;
/// `path[0] == pos` and the path has `cfg.window + 1` cells.
pub fn plan_single(
    grid: &Grid,
    distances: &DistanceCache,
    pos: Pos,
    goal: Pos,
    obstacles: &SpaceTimeObstacles,
    cfg: &PlannerConfig,
) -> Result<Vec<Pos>, PlanError> {
    if !grid.is_free(pos) {
        return Err(PlanError::BadStart { id: 0, pos });
    }
    if !grid.is_free(goal) {
        return Err(PlanError::BadGoal { id: 0, pos: goal });
    }
    let w = cfg.window.max(1);
    let to_goal = distances.to_goal(grid, goal);
    if to_goal.get(grid.index(pos)) == UNREACHABLE {
        return Err(PlanError::Unreachable { id: 0, pos, goal });
    }
    let table = obstacles.to_reservations(grid);
    let limits = SearchLimits { max_time: Some(w as Time), max_expansions: 200_000 };
    let classical = space_time_astar_window(grid, &to_goal, pos, 0, w as Time, &table, &limits)
        .filter(|p| p.len() == w + 1 && obstacles.path_is_clear(p));
    let start = grid.index(pos);
    let blocked = |t: usize, c: CellId| {
        let p = grid.pos(c);
        obstacles.blocks_cell(t as u32, p) || (t == 1 && obstacles.blocks_move(0, pos, p))
    };
    let forbidden =
        |t: usize, a: CellId, b: CellId| obstacles.blocks_move(t as u32, grid.pos(a), grid.pos(b));
    let warm: Option<Vec<CellId>> = classical.as_ref().map(|p| p.iter().map(|&q| grid.index(q)).collect());
    let mut slack = cfg.slack;
    for _ in 0..2 {
        let mut domain = robot_domain(grid, &to_goal, start, DomainLimits { window: w, slack }, blocked);
        if let Some(path) = &warm {
            for (t, &c) in path.iter().enumerate().skip(1) {
                if let Err(i) = domain.layers[t].binary_search(&c) {
                    domain.layers[t].insert(i, c);
                }
            }
        }
        if domain.is_feasible() {
            let robots =
                [EncodeRobot { domain: &domain, to_goal: &to_goal, history: &[], off_goal_cost: 0.0 }];
            let warm_paths: Vec<Vec<CellId>> = warm.iter().cloned().collect();
            let encoded = encode_window(
                grid,
                &robots,
                &Penalties::qfleet(),
                &forbidden,
                (!warm_paths.is_empty()).then_some(&warm_paths[..]),
            );
            let solver = super::solver_for(encoded.qubo.num_vars(), cfg, None);
            let options = SolveOptions {
                seed: cfg.seed,
                reads: cfg.reads.max(1),
                sweeps: cfg.sweeps.max(1),
                initial_states: encoded.warm_state.iter().cloned().collect(),
                time_budget: cfg.time_budget,
                threads: None,
            };
            let mut best: Option<(f64, Vec<Pos>)> = None;
            let samples = solver.solve(&encoded.qubo, &options).unwrap_or_default();
            for sample in samples.iter().map(|s| &s.state).chain(encoded.warm_state.iter()) {
                let cells = decode_paths(&encoded, grid, &[start], sample).remove(0);
                let path: Vec<Pos> = cells.iter().map(|&c| grid.pos(c)).collect();
                if !single_path_ok(grid, &path, obstacles) {
                    continue;
                }
                let Some(x) = encoded.state_of(&[cells]) else { continue };
                let e = encoded.qubo.energy(&x);
                if best.as_ref().is_none_or(|b| e < b.0 - 1e-9) {
                    best = Some((e, path));
                }
            }
            if let Some((_, path)) = best {
                return Ok(path);
            }
        }
        slack += w;
    }
    classical
        .ok_or_else(|| PlanError::NoPlan(format!("robot at {pos} has no path clear of the known obstacles")))
}

/// A single path is valid: `pos` steps on free cells, clear of every obstacle.
fn single_path_ok(grid: &Grid, path: &[Pos], obstacles: &SpaceTimeObstacles) -> bool {
    path.iter().all(|&p| grid.is_free(p))
        && path.windows(2).all(|s| s[0].is_step_to(s[1]))
        && obstacles.path_is_clear(path)
}
