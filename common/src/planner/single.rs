//! Single-robot mode: one robot's window QUBO among known space-time obstacles (agent fallback).

use super::config::PlannerConfig;
use super::obstacles::SpaceTimeObstacles;
use super::request::PlanError;
use crate::distance::DistanceCache;
use crate::grid::{Grid, Pos};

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
    let _ = (grid, distances, pos, goal, obstacles, cfg);
    Err(PlanError::NoPlan("single-robot mode is being built".into()))
}
