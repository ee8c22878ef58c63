//! Repair: re-plan the robots of a rejected window with space-time A* around the others.
//!
//! The robots named in the checker's violations are removed, everyone else keeps their window
//! path (reserved as vertices and moves), and the offenders are planned one by one, each added
//! to the reservations before the next.

use super::request::WindowRequest;
use crate::classical::{ReservationTable, SearchLimits, Time, space_time_astar_window};
use crate::grid::Pos;

/// Repaired paths and how many robots were re-planned, or `None` when one cannot be placed.
pub fn repair_offenders(
    req: &WindowRequest,
    paths: &[Vec<Pos>],
    offenders: &[usize],
    horizon: usize,
) -> Option<(Vec<Vec<Pos>>, usize)> {
    let mut bad: Vec<usize> = offenders.iter().copied().filter(|&r| r < paths.len()).collect();
    bad.sort_unstable();
    bad.dedup();
    let mut table = ReservationTable::new(req.grid);
    for &p in req.static_obstacles {
        table.block(p);
    }
    for (r, path) in paths.iter().enumerate() {
        if bad.binary_search(&r).is_err() {
            table.add_path(0, path);
        }
    }
    let limits = SearchLimits { max_time: Some(horizon as Time), max_expansions: 200_000 };
    let mut out = paths.to_vec();
    for &r in &bad {
        let robot = &req.robots[r];
        let dist = req.distances.to_goal(req.grid, robot.goal);
        let path = space_time_astar_window(req.grid, &dist, robot.pos, 0, horizon as Time, &table, &limits)
            .filter(|p| p.len() == horizon + 1)?;
        table.add_path(0, &path);
        out[r] = path;
    }
    Some((out, bad.len()))
}
