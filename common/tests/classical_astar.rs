//! Space-time A* as the windowed planner uses it: repair one robot inside a window against the
//! other robots' window paths, and plan a late robot around parked ones.

mod classical_util;

use classical_util::*;
use qfleet_common::checker;
use qfleet_common::classical::{
    CbsLimits, ReservationTable, SearchLimits, Time, cbs, space_time_astar, space_time_astar_window,
};
use qfleet_common::distance::DistanceCache;
use qfleet_common::{Grid, Pos};

const WINDOW: usize = 8;

/// The first `WINDOW + 1` cells of a padded path.
fn window_of(path: &[Pos]) -> Vec<Pos> {
    (0..=WINDOW).map(|t| path[t.min(path.len() - 1)]).collect()
}

#[test]
fn window_repair_against_the_others_keeps_the_window_valid() {
    // Take the optimal CBS plan of each 10x10 case, throw away one robot's window and re-plan it
    // with the window A* against the other three: the window must stay conflict-free and the
    // repaired robot must lose nothing against its optimal window (cost-to-go included).
    let (starts, goals) = four_robots_10();
    for obstacles in [EASY_10, MEDIUM_10, HARD_10] {
        let grid = paper_grid(10, obstacles);
        let distances = DistanceCache::new();
        let plan = cbs(&grid, &distances, &starts, &goals, &CbsLimits::default());
        let plan = plan.solution().expect("the paper's cases are solvable");
        for repaired in 0..starts.len() {
            let mut table = ReservationTable::new(&grid);
            let mut window: Vec<Vec<Pos>> = plan.paths.iter().map(|p| window_of(p)).collect();
            for (r, path) in window.iter().enumerate().filter(|(r, _)| *r != repaired) {
                assert_ne!(r, repaired);
                table.add_path(0, path);
            }
            let dist = distances.to_goal(&grid, goals[repaired]);
            let path = space_time_astar_window(
                &grid,
                &dist,
                starts[repaired],
                0,
                WINDOW as Time,
                &table,
                &SearchLimits::default(),
            )
            .expect("the robot's own optimal window is still available");
            assert_eq!(path.len(), WINDOW + 1);
            let cost_to_go = |p: &[Pos]| dist.get(grid.index(p[WINDOW]));
            assert!(cost_to_go(&path) <= cost_to_go(&window[repaired]));
            window[repaired] = path;
            let report = checker::check_window(&grid, &window);
            assert!(report.feasible, "repair of robot {repaired}: {}", report.summary(5));
        }
    }
}

#[test]
fn window_robot_waits_when_the_corridor_is_taken() {
    // A 1-wide corridor: inside the window the other robot walks towards us and stops on (3,0).
    // We can only advance to the cell before it, and must not swap with it on the way.
    let grid = Grid::open(6, 1);
    let mut table = ReservationTable::new(&grid);
    let other: Vec<Pos> = [5, 4, 3, 3, 3].iter().map(|&x| Pos::new(x, 0)).collect();
    table.add_path(0, &other);
    let distances = DistanceCache::new();
    let dist = distances.to_goal(&grid, Pos::new(5, 0));
    let path = space_time_astar_window(&grid, &dist, Pos::new(0, 0), 0, 4, &table, &SearchLimits::default())
        .expect("waiting is always possible here");
    assert_eq!(path.len(), 5);
    assert!(path.iter().all(|p| p.x < 3));
    assert_eq!(path[4], Pos::new(2, 0), "the best window ends as close as the corridor allows");
}

#[test]
fn late_robot_routes_around_parked_robots() {
    // Robots parked across a 5x5 room except for one gap; a robot starting at tick 3 must go
    // through the gap (its path is indexed from tick 3).
    let grid = Grid::open(5, 5);
    let mut table = ReservationTable::new(&grid);
    for x in [0, 1, 2, 4] {
        table.add_parked_path(0, &[Pos::new(x, 2)]);
    }
    let distances = DistanceCache::new();
    let (start, goal) = (Pos::new(0, 0), Pos::new(0, 4));
    let dist = distances.to_goal(&grid, goal);
    let path = space_time_astar(&grid, &dist, start, goal, 3, &table, &SearchLimits::default())
        .expect("the gap at (3,2) is open");
    assert!(path.contains(&Pos::new(3, 2)));
    assert_eq!(path.len(), 3 + 4 + 3 + 1, "down the gap: 3 right, 4 down, 3 left");
}
