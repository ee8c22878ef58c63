//! Scenario checks shared by every way of building a scenario: robots inside the map, on free
//! cells, with distinct ids, starts and goals, and every goal reachable from its start.

use crate::distance::DistanceTable;
use crate::error::{InputError, Location};
use crate::grid::{Grid, Pos};
use crate::scenario::RobotSpec;
use std::collections::HashMap;

/// Latest accepted `start_time`: planners keep one cell per tick from tick 0, so a start time
/// is memory and work, and a typo like `1e12` must be an error, not an allocation failure.
pub const MAX_START_TIME: u64 = 100_000;

/// Check a robot list against its grid. `origin` names the whole input (for "no robots"),
/// `locate(i, field)` the field (`id`, `start`, `goal`) of robot `i` (0-based list position).
pub fn robots(
    grid: &Grid,
    robots: &[RobotSpec],
    origin: &Location,
    locate: &dyn Fn(usize, &str) -> Location,
) -> Result<(), InputError> {
    if robots.is_empty() {
        return Err(InputError::NoRobots { at: origin.clone() });
    }
    let mut ids: HashMap<u32, usize> = HashMap::new();
    let mut starts: HashMap<Pos, u32> = HashMap::new();
    let mut goals: HashMap<Pos, u32> = HashMap::new();
    for (i, robot) in robots.iter().enumerate() {
        if ids.insert(robot.id, i).is_some() {
            return Err(InputError::DuplicateId { at: locate(i, "id"), robot: robot.id });
        }
        if robot.start_time > MAX_START_TIME {
            return Err(InputError::StartTooLate {
                at: locate(i, "start_time"),
                robot: robot.id,
                start_time: robot.start_time,
                limit: MAX_START_TIME,
            });
        }
        cell(grid, robot.id, "start", robot.start, locate(i, "start"))?;
        cell(grid, robot.id, "goal", robot.goal, locate(i, "goal"))?;
        claim(&mut starts, robot, "start", robot.start, locate(i, "start"))?;
        claim(&mut goals, robot, "goal", robot.goal, locate(i, "goal"))?;
    }
    reachable(grid, robots, locate)
}

/// Take `pos` as this robot's `what` cell, or report the robot that already has it.
fn claim(
    taken: &mut HashMap<Pos, u32>,
    robot: &RobotSpec,
    what: &'static str,
    pos: Pos,
    at: Location,
) -> Result<(), InputError> {
    if let Some(&other) = taken.get(&pos) {
        return Err(InputError::DuplicateCell { at, robot: robot.id, other, what, pos });
    }
    taken.insert(pos, robot.id);
    Ok(())
}

/// One start or goal cell: inside the map and free.
fn cell(grid: &Grid, robot: u32, what: &'static str, pos: Pos, at: Location) -> Result<(), InputError> {
    if !grid.in_bounds(pos) {
        return Err(InputError::OutOfBounds {
            at,
            robot,
            what,
            pos,
            width: grid.width(),
            height: grid.height(),
        });
    }
    if !grid.is_free(pos) {
        return Err(InputError::OnObstacle { at, robot, what, pos });
    }
    Ok(())
}

/// Every goal reachable from its start (one BFS per distinct goal).
fn reachable(
    grid: &Grid,
    robots: &[RobotSpec],
    locate: &dyn Fn(usize, &str) -> Location,
) -> Result<(), InputError> {
    for (i, robot) in robots.iter().enumerate() {
        let table = DistanceTable::from_target(grid, grid.index(robot.goal));
        if table.distance(grid.index(robot.start)).is_none() {
            return Err(InputError::Unreachable {
                at: locate(i, "goal"),
                robot: robot.id,
                start: robot.start,
                goal: robot.goal,
            });
        }
    }
    Ok(())
}
