//! Shared helpers of the classical planner tests: paper maps built from obstacle lists and a
//! plan validator.
#![allow(dead_code)]

use qfleet_common::classical::path_cost;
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

/// The shared MovingAI folder, next to the workspace root.
pub fn shared_mapf(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("..").join("shared").join("mapf").join(file)
}

/// Every violation of a plan (empty when valid): wrong start, goal not held at the end, off the
/// map or on an obstacle, jumps, vertex and swap conflicts. Paths may differ in length; robots
/// stay on their last cell.
pub fn violations(grid: &Grid, starts: &[Pos], goals: &[Pos], paths: &[Vec<Pos>]) -> Vec<String> {
    let mut found = Vec::new();
    if paths.len() != starts.len() {
        found.push(format!("{} paths for {} robots", paths.len(), starts.len()));
        return found;
    }
    let horizon = paths.iter().map(Vec::len).max().unwrap_or(0);
    let at = |r: usize, t: usize| paths[r][t.min(paths[r].len() - 1)];
    for (r, path) in paths.iter().enumerate() {
        if path.is_empty() {
            found.push(format!("robot {r}: empty path"));
            return found;
        }
        if path[0] != starts[r] {
            found.push(format!("robot {r}: starts at {} not {}", path[0], starts[r]));
        }
        if path.last() != Some(&goals[r]) {
            found.push(format!("robot {r}: ends off its goal"));
        }
        for (t, &p) in path.iter().enumerate() {
            if !grid.is_free(p) {
                found.push(format!("robot {r}: on blocked {p} at {t}"));
            }
        }
        for (t, w) in path.windows(2).enumerate() {
            if !w[0].is_step_to(w[1]) {
                found.push(format!("robot {r}: jump {} -> {} at {t}", w[0], w[1]));
            }
        }
    }
    for t in 0..horizon {
        for a in 0..paths.len() {
            for b in a + 1..paths.len() {
                if at(a, t) == at(b, t) {
                    found.push(format!("vertex conflict {a}/{b} on {} at {t}", at(a, t)));
                }
                if t + 1 < horizon
                    && at(a, t) == at(b, t + 1)
                    && at(b, t) == at(a, t + 1)
                    && at(a, t) != at(a, t + 1)
                {
                    found.push(format!("swap conflict {a}/{b} at {t}"));
                }
            }
        }
    }
    found
}

/// Sum of lacam3 costs of a plan.
pub fn soc(paths: &[Vec<Pos>], goals: &[Pos]) -> u64 {
    paths.iter().zip(goals).map(|(p, &g)| path_cost(p, g)).sum()
}

/// Sum of BFS distances: the lower bound of the sum of costs.
pub fn soc_lower_bound(grid: &Grid, starts: &[Pos], goals: &[Pos]) -> u64 {
    starts
        .iter()
        .zip(goals)
        .map(|(&s, &g)| {
            let table = qfleet_common::distance::DistanceTable::from_target(grid, grid.index(g));
            u64::from(table.get(grid.index(s)))
        })
        .sum()
}

/// A MovingAI map and the first `n` rows of a scenario (columns: bucket, map, width, height,
/// start x, start y, goal x, goal y, distance).
pub fn movingai(map: &str, scen: &str, n: usize) -> (Grid, Vec<Pos>, Vec<Pos>) {
    let map_text = std::fs::read_to_string(shared_mapf(map)).expect("map file");
    let mut lines = map_text.lines().skip(1);
    let mut header = |key: &str| -> u32 {
        let line = lines.next().expect("header line");
        line.strip_prefix(key).expect("header key").trim().parse().expect("header number")
    };
    let height = header("height");
    let width = header("width");
    assert_eq!(lines.next(), Some("map"));
    let free: Vec<bool> =
        lines.take(height as usize).flat_map(|row| row.chars().map(|c| c == '.' || c == 'G')).collect();
    let grid = Grid::from_free(width, height, free);
    let scen_text = std::fs::read_to_string(shared_mapf(scen)).expect("scen file");
    let (mut starts, mut goals) = (Vec::new(), Vec::new());
    for row in scen_text.lines().skip(1).take(n) {
        let cols: Vec<u32> =
            row.split('\t').skip(4).take(4).map(|c| c.parse().expect("scen number")).collect();
        starts.push(Pos::new(cols[0], cols[1]));
        goals.push(Pos::new(cols[2], cols[3]));
    }
    (grid, starts, goals)
}
