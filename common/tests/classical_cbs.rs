//! CBS: known optimal sums of costs on small maps and on the paper's scenarios.

mod classical_util;

use classical_util::*;
use qfleet_common::classical::{
    CbsLimits, CbsResult, CbsSolution, GiveUpReason, PriorityOrder, SearchLimits, cbs, cbs_with_start_times,
    prioritized_with_start_times,
};
use qfleet_common::distance::DistanceCache;
use qfleet_common::{Grid, Pos};

fn solve(grid: &Grid, starts: &[Pos], goals: &[Pos]) -> CbsSolution {
    let limits = CbsLimits { time_limit: None, ..CbsLimits::default() };
    match cbs(grid, &DistanceCache::new(), starts, goals, &limits) {
        CbsResult::Solved(solution) => {
            let problems = violations(grid, starts, goals, &solution.paths);
            assert!(problems.is_empty(), "invalid CBS plan: {problems:?}");
            assert_eq!(
                soc(grid, starts, goals, &solution.paths),
                solution.soc,
                "reported SOC differs from the paths"
            );
            solution
        }
        other => panic!("CBS did not solve: {other:?}"),
    }
}

#[test]
fn corridor_with_side_pocket_forces_a_detour() {
    // Row 0 is a corridor, (2,1) a pocket below it. Two robots swap ends: one must duck into
    // the pocket and let the other pass.
    // . . . . .
    // @ @ . @ @
    let grid = Grid::from_free(5, 2, vec![true, true, true, true, true, false, false, true, false, false]);
    let starts = [Pos::new(0, 0), Pos::new(4, 0)];
    let goals = [Pos::new(4, 0), Pos::new(0, 0)];
    let solution = solve(&grid, &starts, &goals);
    // Lower bound 4 + 4. The robot that ducks reaches the pocket at tick 3 at the earliest and
    // leaves it at tick 4, costing 4 + 2; the other can cross (2,0) only at tick 3, between the
    // two visits of the ducking robot, so it needs one wait: 4 + 1. The optimum is 6 + 5.
    assert_eq!(soc_lower_bound(&grid, &starts, &goals), 8);
    assert_eq!(solution.soc, 11);
    let pocket = Pos::new(2, 1);
    assert!(solution.paths.iter().any(|p| p.contains(&pocket)), "someone must use the pocket");
}

#[test]
fn pure_corridor_swap_is_infeasible_or_gives_up() {
    let grid = Grid::open(3, 1);
    let starts = [Pos::new(0, 0), Pos::new(2, 0)];
    let goals = [Pos::new(2, 0), Pos::new(0, 0)];
    let limits = CbsLimits { max_nodes: 200, time_limit: None, ..CbsLimits::default() };
    match cbs(&grid, &DistanceCache::new(), &starts, &goals, &limits) {
        CbsResult::GaveUp { reason: GiveUpReason::NodeLimit, nodes } => assert_eq!(nodes, 200),
        CbsResult::Infeasible { .. } => {}
        other => panic!("a swap in a corridor cannot be solved: {other:?}"),
    }
}

#[test]
fn unreachable_goal_is_infeasible() {
    let mut grid = Grid::open(3, 3);
    grid.set_free(Pos::new(1, 0), false);
    grid.set_free(Pos::new(0, 1), false);
    let result =
        cbs(&grid, &DistanceCache::new(), &[Pos::new(2, 2)], &[Pos::new(0, 0)], &CbsLimits::default());
    assert_eq!(result, CbsResult::Infeasible { robot: Some(0), nodes: 0 });
}

#[test]
fn paper_5x5_one_robot_costs_8() {
    let (starts, goals) = one_robot_5();
    for obstacles in [EASY_5, MEDIUM_5, HARD_5] {
        let grid = paper_grid(5, obstacles);
        assert_eq!(solve(&grid, &starts, &goals).soc, 8, "obstacles {obstacles:?}");
    }
}

#[test]
fn paper_5x5_two_robots_reach_the_lower_bound() {
    let (starts, goals) = two_robots_5();
    for obstacles in [EASY_5, MEDIUM_5, HARD_5] {
        let grid = paper_grid(5, obstacles);
        let lb = soc_lower_bound(&grid, &starts, &goals);
        assert_eq!(lb, 16);
        assert_eq!(solve(&grid, &starts, &goals).soc, lb, "obstacles {obstacles:?}");
    }
}

#[test]
fn paper_10x10_four_robots_cost_72() {
    let (starts, goals) = four_robots_10();
    for obstacles in [EASY_10, MEDIUM_10, HARD_10] {
        let grid = paper_grid(10, obstacles);
        assert_eq!(soc_lower_bound(&grid, &starts, &goals), 72);
        let solution = solve(&grid, &starts, &goals);
        assert_eq!(solution.soc, 72, "obstacles {obstacles:?}");
        assert_eq!(solution.makespan, 18);
    }
}

#[test]
fn paper_10x10_hard_with_two_late_robots() {
    // The seed's variant: robots 3 and 4 appear at tick 2 and wait on their starts until then.
    let (starts, goals) = four_robots_10();
    let grid = paper_grid(10, HARD_10);
    let start_times = [0, 0, 2, 2];
    let limits = CbsLimits { time_limit: None, ..CbsLimits::default() };
    let result = cbs_with_start_times(&grid, &DistanceCache::new(), &starts, &goals, &start_times, &limits);
    let solution = result.solution().expect("solvable");
    assert_eq!(violations(&grid, &starts, &goals, &solution.paths), Vec::<String>::new());
    for r in [2, 3] {
        assert_eq!(solution.paths[r][..3], [starts[r]; 3], "robot {r} must not move before tick 2");
    }
    // The lower bound adds the two ticks of waiting for each late robot: 72 + 4.
    assert_eq!(solution.soc, 76);
    let pp = prioritized_with_start_times(
        &grid,
        &DistanceCache::new(),
        &starts,
        &goals,
        &start_times,
        PriorityOrder::Input,
        &SearchLimits::default(),
    );
    assert!(pp.solved);
    assert_eq!(violations(&grid, &starts, &goals, &pp.paths), Vec::<String>::new());
    assert!(pp.soc >= solution.soc);
}

#[test]
fn an_exhausted_time_budget_is_reported() {
    // The pocket corridor needs at least one split; with no time at all CBS must stop at once
    // and say so, instead of returning a conflicting plan.
    let grid = Grid::from_free(5, 2, vec![true, true, true, true, true, false, false, true, false, false]);
    let starts = [Pos::new(0, 0), Pos::new(4, 0)];
    let goals = [Pos::new(4, 0), Pos::new(0, 0)];
    let limits = CbsLimits { time_limit: Some(std::time::Duration::ZERO), ..CbsLimits::default() };
    let result = cbs(&grid, &DistanceCache::new(), &starts, &goals, &limits);
    assert_eq!(result, CbsResult::GaveUp { reason: GiveUpReason::TimeLimit, nodes: 0 });
    let limits = CbsLimits { max_nodes: 0, time_limit: None, ..CbsLimits::default() };
    let result = cbs(&grid, &DistanceCache::new(), &starts, &goals, &limits);
    assert_eq!(result, CbsResult::GaveUp { reason: GiveUpReason::NodeLimit, nodes: 0 });
}
