//! Shared helpers of the classical planner tests: the paper's maps built from their obstacle
//! lists, MovingAI instances, and the checker's verdict and metrics in a handy shape.
#![allow(dead_code)]

use qfleet_common::checker;
use qfleet_common::scenario::Scenario;
use qfleet_common::solution::metrics;
use qfleet_common::{Grid, Pos};
use std::path::PathBuf;

/// A `size` x `size` grid with obstacles given as (row, col), as in the paper's code.
pub fn paper_grid(size: u32, obstacles_row_col: &[(u32, u32)]) -> Grid {
    let mut grid = Grid::open(size, size);
    for &(row, col) in obstacles_row_col {
        grid.set_free(Pos::new(col, row), false);
    }
    grid
}

/// Convert (row, col) pairs into positions.
pub fn rc(pairs: &[(u32, u32)]) -> Vec<Pos> {
    pairs.iter().map(|&(row, col)| Pos::new(col, row)).collect()
}

pub const EASY_5: &[(u32, u32)] = &[(2, 1), (2, 3)];
pub const MEDIUM_5: &[(u32, u32)] = &[(1, 1), (2, 2), (3, 3)];
pub const HARD_5: &[(u32, u32)] = &[(4, 2), (3, 3), (2, 3), (1, 3)];
pub const EASY_10: &[(u32, u32)] = &[(3, 3), (3, 6), (6, 3), (6, 6), (5, 5)];
pub const MEDIUM_10: &[(u32, u32)] =
    &[(2, 2), (2, 3), (2, 4), (4, 2), (4, 4), (6, 5), (6, 6), (6, 7), (7, 5), (7, 7)];
pub const HARD_10: &[(u32, u32)] = &[
    (1, 4),
    (1, 5),
    (2, 3),
    (2, 6),
    (3, 2),
    (3, 4),
    (3, 5),
    (3, 7),
    (4, 1),
    (4, 8),
    (5, 1),
    (5, 8),
    (6, 2),
    (6, 4),
    (6, 5),
    (6, 7),
    (7, 3),
    (7, 6),
    (8, 4),
    (8, 5),
];

/// The paper's 5x5 one-robot, 5x5 two-robot and 10x10 four-robot starts and goals.
pub fn one_robot_5() -> (Vec<Pos>, Vec<Pos>) {
    (rc(&[(0, 0)]), rc(&[(4, 4)]))
}

pub fn two_robots_5() -> (Vec<Pos>, Vec<Pos>) {
    (rc(&[(0, 0), (4, 0)]), rc(&[(4, 4), (0, 4)]))
}

pub fn four_robots_10() -> (Vec<Pos>, Vec<Pos>) {
    (rc(&[(0, 0), (9, 0), (0, 9), (9, 9)]), rc(&[(9, 9), (0, 9), (9, 0), (0, 0)]))
}

/// The repo's MovingAI folder, `data/mapf/`.
pub fn mapf_data(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join("mapf").join(file)
}

/// Every violation the checker finds in a plan, as messages (empty when valid).
pub fn violations(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> Vec<String> {
    checker::check(grid, starts, goals, paths).violations.into_iter().map(|v| v.message).collect()
}

/// Sum of lacam3 costs of a plan, as the checker computes it.
pub fn soc(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> u64 {
    metrics(grid, starts, goals, paths).soc
}

/// Sum of BFS distances: the lower bound of the sum of costs.
pub fn soc_lower_bound(grid: &Grid, starts: &[Pos], goals: &[Pos]) -> u64 {
    metrics(grid, starts, goals, &[]).soc_lb
}

/// A MovingAI map and the first `n` usable rows of one of its scenarios, from `data/mapf/`.
pub fn movingai(map: &str, scen: &str, n: usize) -> (Grid, Vec<Pos>, Vec<Pos>) {
    let scenario =
        Scenario::from_movingai(&mapf_data(map), &mapf_data(scen), n).unwrap_or_else(|e| panic!("{e}"));
    let (starts, goals) = (scenario.starts(), scenario.goals());
    (scenario.grid, starts, goals)
}
