//! Prioritised planning: small known answers and a 100-robot MovingAI instance.

mod classical_util;

use classical_util::*;
use qfleet_common::classical::{PriorityOrder, SearchLimits, prioritized};
use qfleet_common::distance::DistanceCache;
use qfleet_common::{Grid, Pos};

#[test]
fn corridor_robots_follow_each_other() {
    // Three robots in a row all move right by two: following is legal, so nobody waits.
    let grid = Grid::open(6, 1);
    let starts = [Pos::new(2, 0), Pos::new(1, 0), Pos::new(0, 0)];
    let goals = [Pos::new(4, 0), Pos::new(3, 0), Pos::new(2, 0)];
    let result = prioritized(
        &grid,
        &DistanceCache::new(),
        &starts,
        &goals,
        PriorityOrder::Input,
        &SearchLimits::default(),
    );
    assert!(result.solved);
    assert_eq!(violations(&grid, &starts, &goals, &result.paths), Vec::<String>::new());
    assert_eq!(result.soc, 6);
}

/// A corridor along row 0 with one pocket below `pocket_x`.
fn corridor_with_pocket(pocket_x: u32) -> Grid {
    let mut grid = Grid::open(5, 2);
    for x in (0..5).filter(|&x| x != pocket_x) {
        grid.set_free(Pos::new(x, 1), false);
    }
    grid
}

#[test]
fn side_pocket_lets_the_second_robot_pass() {
    // . . . . .
    // @ @ @ . @
    let grid = corridor_with_pocket(3);
    let starts = [Pos::new(0, 0), Pos::new(4, 0)];
    let goals = [Pos::new(4, 0), Pos::new(0, 0)];
    let result = prioritized(
        &grid,
        &DistanceCache::new(),
        &starts,
        &goals,
        PriorityOrder::Input,
        &SearchLimits::default(),
    );
    assert!(result.solved, "the second robot can wait in the pocket");
    assert_eq!(violations(&grid, &starts, &goals, &result.paths), Vec::<String>::new());
    // Robot 0 goes straight (4); robot 1 ducks into the pocket at tick 2, follows robot 0 out
    // of it at tick 4 and walks home by tick 7.
    assert!(result.paths[1].contains(&Pos::new(3, 1)));
    assert_eq!(result.soc, 4 + 7);
}

#[test]
fn a_pocket_out_of_reach_defeats_prioritised_planning() {
    // . . . . .
    // @ @ . @ @
    // Robot 1 cannot reach the middle pocket before robot 0 passes it, and robot 0 plans as if
    // robot 1 were not there: prioritised planning is incomplete and must say who failed.
    let grid = corridor_with_pocket(2);
    let starts = [Pos::new(0, 0), Pos::new(4, 0)];
    let goals = [Pos::new(4, 0), Pos::new(0, 0)];
    for order in [PriorityOrder::Input, PriorityOrder::LongestFirst] {
        let result =
            prioritized(&grid, &DistanceCache::new(), &starts, &goals, order, &SearchLimits::default());
        assert!(!result.solved);
        assert_eq!(result.failed_robot, Some(1));
        assert_eq!(result.paths[0].len(), 5);
        assert!(result.paths[1].is_empty());
    }
}

/// Starts and goals.
type Robots = (Vec<Pos>, Vec<Pos>);

#[test]
fn paper_scenarios_are_solved_validly() {
    let cases: Vec<(Grid, Robots)> = vec![
        (paper_grid(5, EASY_5), two_robots_5()),
        (paper_grid(5, MEDIUM_5), two_robots_5()),
        (paper_grid(5, HARD_5), two_robots_5()),
        (paper_grid(10, EASY_10), four_robots_10()),
        (paper_grid(10, MEDIUM_10), four_robots_10()),
        (paper_grid(10, HARD_10), four_robots_10()),
    ];
    for (grid, (starts, goals)) in cases {
        for order in [PriorityOrder::Input, PriorityOrder::LongestFirst] {
            let result =
                prioritized(&grid, &DistanceCache::new(), &starts, &goals, order, &SearchLimits::default());
            assert!(result.solved, "{order:?} on {:?}", grid.to_rows());
            assert_eq!(violations(&grid, &starts, &goals, &result.paths), Vec::<String>::new());
            assert_eq!(soc(&grid, &starts, &goals, &result.paths), result.soc);
            assert!(result.soc >= soc_lower_bound(&grid, &starts, &goals));
        }
    }
}

#[test]
fn random_32_32_10_with_100_agents() {
    let (grid, starts, goals) = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 100);
    assert_eq!(starts.len(), 100);
    let result = prioritized(
        &grid,
        &DistanceCache::new(),
        &starts,
        &goals,
        PriorityOrder::LongestFirst,
        &SearchLimits::default(),
    );
    assert!(result.solved, "robot {:?} failed", result.failed_robot);
    assert_eq!(violations(&grid, &starts, &goals, &result.paths), Vec::<String>::new());
    let lb = soc_lower_bound(&grid, &starts, &goals);
    assert!(result.soc >= lb);
    assert_eq!(soc(&grid, &starts, &goals, &result.paths), result.soc);
}
