//! The checker on hand-made plans: one test per kind of violation, a correct plan in which a
//! robot follows another into the cell it leaves, and lacam3's metrics.

use qfleet_common::checker::{ViolationKind, check, check_window, check_window_with_static};
use qfleet_common::error::Location;
use qfleet_common::mapfile::grid_from_rows;
use qfleet_common::{Grid, Pos};

fn p(x: u32, y: u32) -> Pos {
    Pos::new(x, y)
}

/// ```text
/// .....
/// .@...
/// .....
/// ```
fn grid() -> Grid {
    grid_from_rows(&[".....", ".@...", "....."], None, |_| Location::file("test")).unwrap()
}

fn kinds(report: &qfleet_common::checker::CheckReport) -> Vec<ViolationKind> {
    report.violations.iter().map(|v| v.kind).collect()
}

#[test]
fn correct_plan_with_following_is_feasible_with_lacam_metrics() {
    let g = grid();
    // Robot 0 moves right along row 0; robot 1 follows one cell behind, into each cell robot 0
    // has just left. Robot 2 waits one step, then goes down.
    let paths = vec![
        vec![p(1, 0), p(2, 0), p(3, 0), p(4, 0)],
        vec![p(0, 0), p(1, 0), p(2, 0), p(3, 0)],
        vec![p(0, 1), p(0, 1), p(0, 2)],
    ];
    let starts = vec![p(1, 0), p(0, 0), p(0, 1)];
    let goals = vec![p(4, 0), p(3, 0), p(0, 2)];
    let report = check(&g, &starts, &goals, &paths);
    assert!(report.feasible, "{}", report.summary(10));
    assert_eq!(report.conflicts(), 0);
    let m = report.metrics.unwrap();
    assert_eq!(m.soc, 3 + 3 + 2);
    assert_eq!(m.makespan, 3);
    assert_eq!(m.soc_lb, 3 + 3 + 1);
    assert_eq!(m.makespan_lb, 3);
    assert_eq!(m.sum_of_loss, 3 + 3 + 2);
}

#[test]
fn wrong_start_and_goal_not_reached() {
    let g = grid();
    let paths = vec![vec![p(0, 0), p(1, 0)]];
    let report = check(&g, &[p(2, 0)], &[p(4, 2)], &paths);
    assert_eq!(kinds(&report), vec![ViolationKind::WrongStart, ViolationKind::GoalNotReached]);
    assert!(!report.feasible);
    assert_eq!(report.counts.wrong_start, 1);
    assert_eq!(report.counts.goal_not_reached, 1);
}

#[test]
fn goal_reached_but_left_again_is_not_held() {
    let g = grid();
    let paths = vec![vec![p(0, 0), p(1, 0), p(2, 0)]];
    let report = check(&g, &[p(0, 0)], &[p(1, 0)], &paths);
    assert_eq!(kinds(&report), vec![ViolationKind::GoalNotReached]);
    assert_eq!(report.violations[0].time, Some(2));
}

#[test]
fn out_of_map_obstacle_and_jump() {
    let g = grid();
    let paths = vec![
        vec![p(0, 1), p(1, 1), p(0, 1)], // onto the obstacle and back
        vec![p(4, 2), p(5, 2), p(4, 2)], // off the east edge and back
        vec![p(2, 2), p(4, 2)],          // a two-cell jump ... then a vertex clash at t=2
    ];
    let report = check_window(&g, &paths);
    assert_eq!(report.counts.obstacle, 1, "{}", report.summary(10));
    assert_eq!(report.counts.out_of_map, 1);
    assert_eq!(report.counts.jump, 1);
    let jump = report.violations.iter().find(|v| v.kind == ViolationKind::Jump).unwrap();
    assert_eq!((jump.robots.clone(), jump.time), (vec![2], Some(1)));
    let obstacle = report.violations.iter().find(|v| v.kind == ViolationKind::Obstacle).unwrap();
    assert_eq!(
        (obstacle.robots.clone(), obstacle.time, obstacle.cells.clone()),
        (vec![0], Some(1), vec![p(1, 1)])
    );
    // Robot 2 parks on (4,2) from t=1 (padding); robot 1 comes back there at t=2.
    assert_eq!(report.counts.vertex, 1);
}

#[test]
fn vertex_conflict_names_every_robot_on_the_cell() {
    let g = grid();
    let paths = vec![vec![p(2, 0), p(2, 1)], vec![p(3, 1), p(2, 1)], vec![p(2, 2), p(2, 1)]];
    let report = check_window(&g, &paths);
    assert_eq!(kinds(&report), vec![ViolationKind::Vertex]);
    let v = &report.violations[0];
    assert_eq!((v.robots.clone(), v.time, v.cells.clone()), (vec![0, 1, 2], Some(1), vec![p(2, 1)]));
}

#[test]
fn swap_conflict_is_reported_once_per_pair_and_step() {
    let g = grid();
    let paths = vec![vec![p(2, 0), p(3, 0), p(2, 0)], vec![p(3, 0), p(2, 0), p(3, 0)]];
    let report = check_window(&g, &paths);
    assert_eq!(kinds(&report), vec![ViolationKind::Swap, ViolationKind::Swap]);
    assert_eq!(report.violations[0].robots, vec![0, 1]);
    assert_eq!(report.violations[0].time, Some(1));
    assert_eq!(report.violations[1].time, Some(2));
}

#[test]
fn rotation_of_three_is_legal_but_cycle_of_two_is_a_swap() {
    // 2x2 open block: three robots rotate around it, each following the next.
    let g = Grid::open(2, 2);
    let rotate = vec![vec![p(0, 0), p(1, 0)], vec![p(1, 0), p(1, 1)], vec![p(1, 1), p(0, 1)]];
    assert!(check_window(&g, &rotate).feasible);
    // All four cells rotating at once is a cycle of four: legal too.
    let rotate4 =
        vec![vec![p(0, 0), p(1, 0)], vec![p(1, 0), p(1, 1)], vec![p(1, 1), p(0, 1)], vec![p(0, 1), p(0, 0)]];
    assert!(check_window(&g, &rotate4).feasible, "{:?}", check_window(&g, &rotate4).violations);
    // Two robots on the same block trading cells is a cycle of two: one swap, at time 1.
    let trade = vec![vec![p(0, 0), p(1, 0)], vec![p(1, 0), p(0, 0)]];
    let report = check_window(&g, &trade);
    assert_eq!(kinds(&report), vec![ViolationKind::Swap]);
    assert_eq!((report.violations[0].robots.clone(), report.violations[0].time), (vec![0, 1], Some(1)));
    // The cycle of two inside a rotation: the third robot does not hide the swap.
    let mixed = vec![vec![p(0, 0), p(1, 0)], vec![p(1, 0), p(0, 0)], vec![p(1, 1), p(0, 1)]];
    assert_eq!(kinds(&check_window(&g, &mixed)), vec![ViolationKind::Swap]);
}

#[test]
fn static_obstacles_and_count_mismatch() {
    let g = grid();
    let paths = vec![vec![p(0, 0), p(1, 0)]];
    let report = check_window_with_static(&g, &paths, &[p(1, 0)]);
    assert_eq!(kinds(&report), vec![ViolationKind::Obstacle]);
    let report = check(&g, &[p(0, 0), p(4, 0)], &[p(1, 0), p(4, 1)], &paths);
    assert_eq!(kinds(&report), vec![ViolationKind::AgentCount]);
    let report = check_window(&g, &[vec![]]);
    assert_eq!(kinds(&report), vec![ViolationKind::AgentCount]);
}

#[test]
fn report_serialises_to_json_with_snake_case_kinds() {
    let g = grid();
    let paths = vec![vec![p(2, 0), p(3, 0)], vec![p(3, 0), p(2, 0)]];
    let report = check(&g, &[p(2, 0), p(3, 0)], &[p(3, 0), p(2, 0)], &paths);
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["feasible"], false);
    assert_eq!(json["violations"][0]["kind"], "swap");
    assert_eq!(json["counts"]["swap"], 1);
    assert_eq!(json["metrics"]["soc"], 2);
}

#[test]
fn many_robots_are_checked_quickly_and_correctly() {
    // 200 robots each walking down its own column of a 200x50 open grid: no conflicts;
    // then shift one robot into its neighbour's column for a vertex conflict.
    let g = Grid::open(200, 50);
    let mut paths: Vec<Vec<Pos>> = (0..200).map(|x| (0..50).map(|y| p(x, y)).collect()).collect();
    assert!(check_window(&g, &paths).feasible);
    // Robot 1 cuts diagonally into robot 0's column for two steps and back.
    paths[1][9] = p(0, 9);
    paths[1][10] = p(0, 10);
    let report = check_window(&g, &paths);
    assert_eq!(report.counts.vertex, 2, "{}", report.summary(5));
    assert_eq!(report.counts.jump, 2);
    assert_eq!(report.violations.len(), 4);
}

mod against_a_pairwise_checker {
    //! The fast checker finds exactly the conflicts a plain pairwise comparison finds, on random
    //! plans crowded enough to have many of them.
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeSet;

    fn at(path: &[Pos], t: usize) -> Pos {
        path[t.min(path.len() - 1)]
    }

    /// (time, cell, robots) of a crowded cell.
    type VertexSet = BTreeSet<(usize, Pos, Vec<usize>)>;
    /// (time, a, b) of a swapping pair.
    type SwapSet = BTreeSet<(usize, usize, usize)>;

    /// Every crowded cell and every swapping pair, by comparing all pairs.
    fn naive(paths: &[Vec<Pos>]) -> (VertexSet, SwapSet) {
        let t_max = paths.iter().map(Vec::len).max().unwrap_or(0);
        let (mut vertex, mut swap) = (BTreeSet::new(), BTreeSet::new());
        for t in 0..t_max {
            for i in 0..paths.len() {
                let on: Vec<usize> =
                    (0..paths.len()).filter(|&j| at(&paths[j], t) == at(&paths[i], t)).collect();
                if on.len() > 1 {
                    vertex.insert((t, at(&paths[i], t), on));
                }
                for j in i + 1..paths.len() {
                    let (a0, a1, b0, b1) = (
                        at(&paths[i], t.saturating_sub(1)),
                        at(&paths[i], t),
                        at(&paths[j], t.saturating_sub(1)),
                        at(&paths[j], t),
                    );
                    if t > 0 && a0 != a1 && a0 == b1 && a1 == b0 {
                        swap.insert((t, i, j));
                    }
                }
            }
        }
        (vertex, swap)
    }

    fn plan() -> impl Strategy<Value = Vec<Vec<Pos>>> {
        let step = (0u32..4, 0u32..3).prop_map(|(x, y)| Pos::new(x, y));
        prop::collection::vec(prop::collection::vec(step, 1..7), 1..8)
    }

    proptest! {
        #[test]
        fn same_vertex_and_swap_conflicts(paths in plan()) {
            let report = check_window(&Grid::open(4, 3), &paths);
            let (vertex, swap) = naive(&paths);
            let got_vertex: VertexSet = report.violations.iter()
                .filter(|v| v.kind == ViolationKind::Vertex)
                .map(|v| (v.time.unwrap(), v.cells[0], v.robots.clone()))
                .collect();
            let got_swap: SwapSet = report.violations.iter()
                .filter(|v| v.kind == ViolationKind::Swap)
                .map(|v| (v.time.unwrap(), v.robots[0], v.robots[1]))
                .collect();
            prop_assert_eq!(report.counts.vertex, vertex.len());
            prop_assert_eq!(report.counts.swap, swap.len());
            prop_assert_eq!(got_vertex, vertex);
            prop_assert_eq!(got_swap, swap);
        }
    }
}
