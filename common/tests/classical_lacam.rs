//! LaCAM: the classic hard small instances, unsolvable instances, determinism, late starters.

mod classical_util;

use classical_util::*;
use qfleet_common::classical::{LacamLimits, LacamResult, lacam, lacam_with_start_times};
use qfleet_common::distance::DistanceCache;
use qfleet_common::{Grid, Pos};

fn limits(seed: u64) -> LacamLimits {
    LacamLimits { time_limit: None, max_nodes: Some(2_000_000), seed, swap: true, rotations: true }
}

/// Solve, check the plan with the checker and the reported cost against the paths.
fn solve_checked(grid: &Grid, starts: &[Pos], goals: &[Pos], seed: u64) -> u64 {
    match lacam(grid, &DistanceCache::new(), starts, goals, &limits(seed)) {
        LacamResult::Solved(s) => {
            assert_eq!(violations(grid, starts, goals, &s.paths), Vec::<String>::new());
            assert_eq!(soc(grid, starts, goals, &s.paths), s.soc, "reported SoC differs from the paths");
            s.soc
        }
        other => panic!("LaCAM did not solve: {other:?}"),
    }
}

#[test]
fn every_tiny_hard_map_is_solved() {
    for (name, agents) in
        [("tunnel", 3), ("string", 3), ("corners", 4), ("loop-chain", 3), ("connector", 4), ("tree", 3)]
    {
        let (grid, starts, goals) =
            movingai(&format!("{name}.map"), &format!("{name}-random-1.scen"), agents);
        assert_eq!(starts.len(), agents, "{name}");
        for seed in 0..5 {
            let cost = solve_checked(&grid, &starts, &goals, seed);
            assert!(cost >= soc_lower_bound(&grid, &starts, &goals), "{name}");
        }
        // vanilla LaCAM (no swap) is complete too, only slower
        let vanilla = LacamLimits { swap: false, ..limits(0) };
        let r = lacam(&grid, &DistanceCache::new(), &starts, &goals, &vanilla);
        let s = r.solution().unwrap_or_else(|| panic!("{name} without swap: {r:?}"));
        assert_eq!(violations(&grid, &starts, &goals, &s.paths), Vec::<String>::new(), "{name}");
    }
}

#[test]
fn same_seed_same_plan() {
    let (grid, starts, goals) = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 60);
    let a = lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits(7));
    let b = lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits(7));
    assert!(a.solution().is_some());
    assert_eq!(a, b);
}

#[test]
fn exhausted_search_is_reported_unsolvable() {
    // Three robots rotate on a 2x2 ring with one free cell... but on a 1x3 corridor with two
    // robots swapping, no plan exists.
    let corridor = Grid::open(4, 1);
    let r = lacam(
        &corridor,
        &DistanceCache::new(),
        &[Pos::new(0, 0), Pos::new(3, 0)],
        &[Pos::new(3, 0), Pos::new(0, 0)],
        &limits(0),
    );
    assert!(matches!(r, LacamResult::Unsolvable { .. }), "{r:?}");
    // an unreachable goal is found without search
    let mut walled = Grid::open(3, 1);
    walled.set_free(Pos::new(1, 0), false);
    let r = lacam(&walled, &DistanceCache::new(), &[Pos::new(0, 0)], &[Pos::new(2, 0)], &limits(0));
    assert!(matches!(r, LacamResult::Unsolvable { nodes: 0, .. }), "{r:?}");
    // shared goals are not an instance
    let open = Grid::open(3, 3);
    let r = lacam(
        &open,
        &DistanceCache::new(),
        &[Pos::new(0, 0), Pos::new(2, 2)],
        &[Pos::new(1, 1); 2],
        &limits(0),
    );
    assert!(matches!(r, LacamResult::Unsolvable { nodes: 0, .. }), "{r:?}");
}

#[test]
fn a_full_ring_rotates() {
    // Four robots on a 2x2 block, each to the next cell clockwise: only a joint rotation works.
    let grid = Grid::open(2, 2);
    let ring = [Pos::new(0, 0), Pos::new(1, 0), Pos::new(1, 1), Pos::new(0, 1)];
    let goals = [ring[1], ring[2], ring[3], ring[0]];
    assert_eq!(solve_checked(&grid, &ring, &goals, 0), 4);
}

#[test]
fn paper_scenarios_are_solved() {
    let (starts, goals) = four_robots_10();
    for obstacles in [EASY_10, MEDIUM_10, HARD_10] {
        let grid = paper_grid(10, obstacles);
        let cost = solve_checked(&grid, &starts, &goals, 1);
        assert!(cost >= 72);
    }
}

#[test]
fn late_starters_stay_put_until_their_tick() {
    let (starts, goals) = four_robots_10();
    let grid = paper_grid(10, HARD_10);
    let r = lacam_with_start_times(&grid, &DistanceCache::new(), &starts, &goals, &[0, 2, 0, 2], &limits(1));
    let s = r.solution().unwrap_or_else(|| panic!("{r:?}"));
    assert_eq!(violations(&grid, &starts, &goals, &s.paths), Vec::<String>::new());
    for r in [1, 3] {
        assert_eq!(s.paths[r][..3], [starts[r]; 3]);
    }
}

#[test]
fn a_rotation_free_search_finds_plans_with_no_rotation() {
    use qfleet_common::classical::ordered::has_rotation;
    let (grid, starts, goals) = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 150);
    let free = LacamLimits { rotations: false, ..limits(2) };
    let r = lacam(&grid, &DistanceCache::new(), &starts, &goals, &free);
    let s = r.solution().unwrap_or_else(|| panic!("not solved: {r:?}"));
    assert_eq!(violations(&grid, &starts, &goals, &s.paths), Vec::<String>::new());
    assert!(!has_rotation(&grid, &s.paths));
    // A ring of four cells with three robots that must each move one cell along: they can,
    // one after another, through the free cell, but not all at once.
    let ring = Grid::open(2, 2);
    let (a, b, c, d) = (Pos::new(0, 0), Pos::new(1, 0), Pos::new(1, 1), Pos::new(0, 1));
    let r = lacam(&ring, &DistanceCache::new(), &[a, b, c], &[b, c, d], &free);
    let s = r.solution().unwrap_or_else(|| panic!("ring not solved: {r:?}"));
    assert!(!has_rotation(&ring, &s.paths));
    assert_eq!(violations(&ring, &[a, b, c], &[b, c, d], &s.paths), Vec::<String>::new());
    // Four robots on the full ring can only rotate: no plan without rotations.
    let r = lacam(&ring, &DistanceCache::new(), &[a, b, c, d], &[b, c, d, a], &free);
    assert!(matches!(r, LacamResult::Unsolvable { .. }), "{r:?}");
}
