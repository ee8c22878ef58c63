//! The classical window planner: prioritised space-time A* over exactly W steps.
//!
//! It is the planner's warm start (a valid joint plan the annealer can start from), the
//! yardstick of each window, and the safety net when the QUBO answer cannot be repaired. Robots
//! are planned longest-remaining-distance first against the others' window paths (vertex and
//! move reservations). A robot that cannot be planned is moved to the front and the window
//! re-planned; if that keeps failing, the failing robot stands still (its cell blocked for the
//! whole window) and the rest plan around it. Standing still is always valid, so this never
//! fails for a request whose robots stand on distinct free cells.

use super::config::PlannerConfig;
use super::request::{PlanError, WindowPlan, WindowRequest, WindowStats, checked, validate_request};
use crate::classical::{ReservationTable, SearchLimits, Time, space_time_astar_window};
use crate::grid::Pos;
use std::time::Instant;

/// Reorder attempts before failing robots are made to stand still.
const REORDER_ATTEMPTS: usize = 3;

/// Plan one window with prioritised space-time A* (the classical safety net); validated.
pub fn plan_window_classical(req: &WindowRequest, cfg: &PlannerConfig) -> Result<WindowPlan, PlanError> {
    let started = Instant::now();
    validate_request(req)?;
    let paths = classical_paths(req, cfg.window);
    let stats = WindowStats {
        classical: true,
        total_ms: started.elapsed().as_secs_f64() * 1e3,
        ..WindowStats::default()
    };
    checked(req, cfg, WindowPlan { paths, stats })
}

/// Prioritised window paths for every robot (`horizon + 1` cells each).
pub(crate) fn classical_paths(req: &WindowRequest, horizon: usize) -> Vec<Vec<Pos>> {
    let mut order = initial_order(req);
    let mut standing: Vec<usize> = Vec::new();
    let mut attempts = 0;
    loop {
        match try_order(req, horizon, &order, &standing) {
            Ok(paths) => return paths,
            Err(failed) => {
                attempts += 1;
                order.retain(|&r| r != failed);
                if attempts < REORDER_ATTEMPTS {
                    order.insert(0, failed);
                } else {
                    standing.push(failed);
                }
            }
        }
    }
}

/// Robots already on their goals first (they stay parked and the others route around them, as
/// in full prioritised planning), then the farthest from their goals (ties by input order).
fn initial_order(req: &WindowRequest) -> Vec<usize> {
    let remaining: Vec<u32> = req
        .robots
        .iter()
        .map(|r| req.distances.to_goal(req.grid, r.goal).get(req.grid.index(r.pos)))
        .collect();
    let mut order: Vec<usize> = (0..req.robots.len()).collect();
    order.sort_by_key(|&r| (remaining[r] != 0, std::cmp::Reverse(remaining[r])));
    order
}

/// Plan in `order` with the `standing` robots fixed on their cells; `Err(robot)` on failure.
fn try_order(
    req: &WindowRequest,
    horizon: usize,
    order: &[usize],
    standing: &[usize],
) -> Result<Vec<Vec<Pos>>, usize> {
    let mut table = ReservationTable::new(req.grid);
    for &p in req.static_obstacles {
        table.block(p);
    }
    let mut paths = vec![Vec::new(); req.robots.len()];
    for &r in standing {
        let pos = req.robots[r].pos;
        table.block(pos);
        paths[r] = vec![pos; horizon + 1];
    }
    let limits = SearchLimits { max_time: Some(horizon as Time), max_expansions: 200_000 };
    for &r in order {
        let robot = &req.robots[r];
        let dist = req.distances.to_goal(req.grid, robot.goal);
        let path = space_time_astar_window(req.grid, &dist, robot.pos, 0, horizon as Time, &table, &limits)
            .filter(|p| p.len() == horizon + 1)
            .ok_or(r)?;
        table.add_path(0, &path);
        paths[r] = path;
    }
    Ok(paths)
}
