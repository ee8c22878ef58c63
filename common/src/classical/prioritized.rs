//! Prioritised planning: robots planned one after another with space-time A*.
//!
//! Each robot is planned against the reservations of every robot planned before it (their cells,
//! their moves, and their goals from arrival on), then its own path is added to the table. Fast
//! and usually good, but incomplete: an early robot can wall in a later one, which is then
//! reported as the failed robot. The order is the input order or longest BFS distance first.
//! Among equally short paths, each robot takes the one crossing the fewest goals of robots
//! still to be planned, which spares those robots long waits for a free goal.

use crate::classical::astar::{SearchLimits, SoftCost, goal_search_input, search};
use crate::classical::reservation::ReservationTable;
use crate::classical::{Time, pad_paths, sum_of_costs};
use crate::distance::DistanceCache;
use crate::grid::{CellId, Grid, Pos};

/// Which robot is planned first (`plan --order`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum PriorityOrder {
    /// Robots in the order given.
    #[default]
    #[cfg_attr(feature = "cli", value(help = "In the order the scenario lists the robots"))]
    Input,
    /// Longest BFS distance from start to goal first (ties keep the input order).
    #[cfg_attr(feature = "cli", value(name = "longest", help = "Longest BFS distance first"))]
    LongestFirst,
}

/// The outcome of prioritised planning.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlanResult {
    /// `paths[r][t]` for robot `r` in input order. When solved, all are padded to one length by
    /// staying on the last cell. When not, robots planned before the failure keep their paths
    /// and the others are empty.
    pub paths: Vec<Vec<Pos>>,
    pub solved: bool,
    /// The robot (input index) for which no path was found.
    pub failed_robot: Option<usize>,
    /// The order the robots were planned in (input indices).
    pub order: Vec<usize>,
    /// Sum over robots of the tick after which each stays at its goal (0 when not solved).
    pub soc: u64,
    /// Latest such tick (0 when not solved).
    pub makespan: u64,
    /// States expanded by all searches together.
    pub expansions: u64,
}

/// Plan every robot from `starts[r]` to `goals[r]` in priority order, each with space-time A*
/// against the robots before it. `limits` bounds each single search.
pub fn prioritized(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    order: PriorityOrder,
    limits: &SearchLimits,
) -> PlanResult {
    prioritized_with_start_times(grid, distances, starts, goals, &[], order, limits)
}

/// [`prioritized`] for robots that start moving late: robot `r` stands on its start until tick
/// `start_times[r]` (missing entries are 0) and only then moves. Its path still begins at tick 0
/// (the waits included) and its cost counts from tick 0, as the checker reads padded plans.
pub fn prioritized_with_start_times(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    start_times: &[Time],
    order: PriorityOrder,
    limits: &SearchLimits,
) -> PlanResult {
    let n = starts.len().min(goals.len());
    let order = planning_order(grid, distances, &starts[..n], &goals[..n], order);
    let start_time = |r: usize| start_times.get(r).copied().unwrap_or(0);
    let mut table = ReservationTable::new(grid);
    for (r, &start) in starts[..n].iter().enumerate() {
        reserve_waiting_start(grid, &mut table, start, start_time(r));
    }
    let mut paths = vec![Vec::new(); n];
    let mut expansions = 0u64;
    let mut later_goals = LaterGoals::new(grid, &goals[..n]);
    for &r in &order {
        let dist = distances.to_goal(grid, goals[r]);
        let t0 = start_time(r);
        later_goals.remove(grid, goals[r]);
        let found =
            goal_search_input(grid, &dist, starts[r], goals[r], t0, &table, Some(&later_goals), limits)
                .map(|input| search(&input));
        expansions += found.as_ref().map_or(0, |out| out.expansions as u64);
        let Some(cells) = found.and_then(|out| out.path) else {
            return PlanResult {
                paths,
                solved: false,
                failed_robot: Some(r),
                order,
                soc: 0,
                makespan: 0,
                expansions,
            };
        };
        let moving: Vec<Pos> = cells.into_iter().map(|c| grid.pos(c)).collect();
        table.add_parked_path(t0, &moving);
        let mut path = vec![starts[r]; t0 as usize];
        path.extend(moving);
        paths[r] = path;
    }
    let (soc, makespan) = sum_of_costs(&paths, &goals[..n]);
    pad_paths(&mut paths);
    PlanResult { paths, solved: true, failed_robot: None, order, soc, makespan, expansions }
}

/// The goals of robots not planned yet, as soft costs: among its shortest paths a robot prefers
/// the ones that keep off them, so fewer later robots must wait for it to pass their goal
/// before they can settle there. A count per cell, lowered as each robot's turn comes.
struct LaterGoals {
    count: Vec<u32>,
}

impl LaterGoals {
    fn new(grid: &Grid, goals: &[Pos]) -> Self {
        let mut count = vec![0; grid.cell_count()];
        for &g in goals.iter().filter(|&&g| grid.is_free(g)) {
            count[grid.index(g)] += 1;
        }
        LaterGoals { count }
    }

    /// `goal`'s robot is being planned now: it no longer counts as later.
    fn remove(&mut self, grid: &Grid, goal: Pos) {
        if grid.is_free(goal) {
            let c = &mut self.count[grid.index(goal)];
            *c = c.saturating_sub(1);
        }
    }
}

impl SoftCost for LaterGoals {
    fn hits(&self, _t: Time, _from: CellId, to: CellId) -> u32 {
        self.count[to]
    }

    fn static_from(&self) -> Time {
        0
    }
}

/// A robot that starts at tick `t0` holds its start cell for everyone else up to and including
/// `t0`: the ticks before as vertex reservations, and tick `t0` by forbidding every move into
/// the cell just before it (nobody can stand there at `t0 - 1` either), which leaves the robot's
/// own search free to start there.
fn reserve_waiting_start(grid: &Grid, table: &mut ReservationTable, start: Pos, t0: Time) {
    if t0 == 0 || !grid.is_free(start) {
        return;
    }
    for t in 0..t0 {
        table.reserve_vertex(t, start);
    }
    let cell = grid.index(start);
    for neighbour in grid.neighbors(cell) {
        table.forbid_move(t0 - 1, grid.pos(neighbour), start);
    }
}

/// Input indices in planning order.
fn planning_order(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    order: PriorityOrder,
) -> Vec<usize> {
    let mut indices: Vec<usize> = (0..starts.len()).collect();
    if order == PriorityOrder::LongestFirst {
        let length = |r: usize| -> Time {
            if !grid.is_free(starts[r]) || !grid.is_free(goals[r]) {
                return Time::MAX;
            }
            distances.to_goal(grid, goals[r]).get(grid.index(starts[r]))
        };
        let lengths: Vec<Time> = indices.iter().map(|&r| length(r)).collect();
        indices.sort_by_key(|&r| std::cmp::Reverse(lengths[r]));
    }
    indices
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn longest_first_orders_by_distance() {
        let g = Grid::open(6, 1);
        let cache = DistanceCache::new();
        let starts = [Pos::new(4, 0), Pos::new(0, 0), Pos::new(3, 0)];
        let goals = [Pos::new(5, 0), Pos::new(2, 0), Pos::new(1, 0)];
        assert_eq!(planning_order(&g, &cache, &starts, &goals, PriorityOrder::LongestFirst), vec![1, 2, 0]);
        assert_eq!(planning_order(&g, &cache, &starts, &goals, PriorityOrder::Input), vec![0, 1, 2]);
    }

    #[test]
    fn later_robot_waits_for_an_earlier_one() {
        // Two robots cross at (1,1) on a plus-shaped map; the second must wait one tick.
        let mut g = Grid::open(3, 3);
        for p in [Pos::new(0, 0), Pos::new(2, 0), Pos::new(0, 2), Pos::new(2, 2)] {
            g.set_free(p, false);
        }
        let cache = DistanceCache::new();
        let starts = [Pos::new(0, 1), Pos::new(1, 0)];
        let goals = [Pos::new(2, 1), Pos::new(1, 2)];
        let result = prioritized(&g, &cache, &starts, &goals, PriorityOrder::Input, &SearchLimits::default());
        assert!(result.solved);
        assert_eq!(result.soc, 2 + 3);
        assert_eq!(result.makespan, 3);
        assert!(result.paths.iter().all(|p| p.len() == 4));
    }

    #[test]
    fn a_late_robot_blocks_its_start_until_it_moves() {
        // Robot 1 stands on (1,0) until tick 3; robot 0 must wait behind it although robot 0 is
        // planned first, then both move right.
        let g = Grid::open(5, 1);
        let cache = DistanceCache::new();
        let starts = [Pos::new(0, 0), Pos::new(1, 0)];
        let goals = [Pos::new(3, 0), Pos::new(4, 0)];
        let limits = SearchLimits::default();
        let result =
            prioritized_with_start_times(&g, &cache, &starts, &goals, &[0, 3], PriorityOrder::Input, &limits);
        assert!(result.solved);
        assert_eq!(result.paths[1][..4], [Pos::new(1, 0); 4]);
        assert_eq!(result.paths[0][..3], [Pos::new(0, 0); 3], "robot 0 may only follow robot 1");
        assert_eq!(result.soc, (3 + 3) + (3 + 3));
    }

    #[test]
    fn shortest_paths_keep_off_later_goals() {
        // Robot 0 crosses a 3x3 room corner to corner; robot 1, planned later, steps up to
        // (1,0). A shortest path of robot 0 over (1,0) would make robot 1 wait; keeping off it
        // costs robot 0 nothing.
        let g = Grid::open(3, 3);
        let cache = DistanceCache::new();
        let starts = [Pos::new(0, 0), Pos::new(1, 1)];
        let goals = [Pos::new(2, 2), Pos::new(1, 0)];
        let result = prioritized(&g, &cache, &starts, &goals, PriorityOrder::Input, &SearchLimits::default());
        assert!(result.solved);
        assert!(!result.paths[0].contains(&Pos::new(1, 0)), "robot 0 went over robot 1's goal");
        assert_eq!(result.soc, 4 + 1);
    }

    #[test]
    fn walled_in_robot_is_reported() {
        // Robot 0 parks in the middle of a corridor that robot 1 must cross.
        let g = Grid::open(4, 1);
        let cache = DistanceCache::new();
        let starts = [Pos::new(1, 0), Pos::new(0, 0)];
        let goals = [Pos::new(2, 0), Pos::new(3, 0)];
        let result = prioritized(&g, &cache, &starts, &goals, PriorityOrder::Input, &SearchLimits::default());
        assert!(!result.solved);
        assert_eq!(result.failed_robot, Some(1));
        assert_eq!(result.paths[0], vec![Pos::new(1, 0), Pos::new(2, 0)]);
        assert!(result.paths[1].is_empty());
    }
}
