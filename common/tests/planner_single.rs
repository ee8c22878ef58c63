//! Single-robot mode keeps clear of given space-time obstacles.

use qfleet_common::distance::DistanceCache;
use qfleet_common::planner::{PlannerConfig, SpaceTimeObstacles, plan_single};
use qfleet_common::{Grid, Pos};

fn assert_clear(grid: &Grid, path: &[Pos], obstacles: &SpaceTimeObstacles, start: Pos, window: usize) {
    assert_eq!(path.len(), window + 1);
    assert_eq!(path[0], start);
    for (t, step) in path.windows(2).enumerate() {
        assert!(step[0].is_step_to(step[1]), "jump at {t}");
        assert!(grid.is_free(step[1]));
        assert!(!obstacles.blocks_cell(t as u32 + 1, step[1]), "enters a taken cell at {}", t + 1);
        assert!(!obstacles.blocks_move(t as u32, step[0], step[1]), "swap or taken cell at {t}");
    }
}

#[test]
fn crossing_robot_and_static_cell_are_avoided() {
    let grid = Grid::open(8, 8);
    let distances = DistanceCache::new();
    let mut obstacles = SpaceTimeObstacles::new();
    // a peer walks down column 3 through the robot's straight line, another stands at (5,3)
    let peer: Vec<Pos> = (0..8).map(|y| Pos::new(3, y)).collect();
    obstacles.add_path(0, &peer).add_static(Pos::new(5, 3));
    let cfg = PlannerConfig { window: 8, ..PlannerConfig::default() };
    for seed in 0..4 {
        let cfg = PlannerConfig { seed, ..cfg.clone() };
        let path =
            plan_single(&grid, &distances, Pos::new(0, 3), Pos::new(7, 3), &obstacles, &cfg).expect("a path");
        assert_clear(&grid, &path, &obstacles, Pos::new(0, 3), 8);
        assert!(!path.contains(&Pos::new(5, 3)));
        let end = *path.last().expect("non-empty");
        assert!(end.manhattan(Pos::new(7, 3)) <= 3, "made progress, ended at {end}");
    }
}

#[test]
fn robot_steps_aside_when_a_peer_comes_through_its_cell() {
    // corridor with a pocket: the peer runs through the robot's goal cell
    let mut grid = Grid::open(5, 2);
    for x in [0, 1, 3, 4] {
        grid.set_free(Pos::new(x, 1), false);
    }
    let distances = DistanceCache::new();
    let mut obstacles = SpaceTimeObstacles::new();
    let peer = [Pos::new(4, 0), Pos::new(3, 0), Pos::new(2, 0), Pos::new(1, 0), Pos::new(0, 0)];
    obstacles.add_path(0, &peer);
    let cfg = PlannerConfig { window: 6, ..PlannerConfig::default() };
    let path =
        plan_single(&grid, &distances, Pos::new(2, 0), Pos::new(2, 0), &obstacles, &cfg).expect("a path");
    assert_clear(&grid, &path, &obstacles, Pos::new(2, 0), 6);
    assert!(path.contains(&Pos::new(2, 1)), "steps into the pocket");
    assert_eq!(*path.last().expect("non-empty"), Pos::new(2, 0), "and returns to its goal");
}

#[test]
fn boxed_in_robot_gets_an_error_not_a_bad_path() {
    let grid = Grid::open(3, 1);
    let distances = DistanceCache::new();
    let mut obstacles = SpaceTimeObstacles::new();
    obstacles.add_path(0, &[Pos::new(0, 0), Pos::new(1, 0)]).add_path(0, &[Pos::new(2, 0), Pos::new(1, 0)]);
    let cfg = PlannerConfig { window: 3, ..PlannerConfig::default() };
    assert!(plan_single(&grid, &distances, Pos::new(1, 0), Pos::new(2, 0), &obstacles, &cfg).is_err());
}
