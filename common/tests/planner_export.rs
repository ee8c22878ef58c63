//! An exported window (dimod COO) loads back with identical energies.

use qfleet_common::distance::DistanceCache;
use qfleet_common::planner::{PlannerConfig, WindowContext, WindowRequest, WindowRobot, plan_window_with};
use qfleet_common::qubo::coo;
use qfleet_common::{Grid, Pos};
use rand::{Rng, SeedableRng};

#[test]
fn exported_window_loads_back_with_identical_energies() {
    let grid = Grid::open(10, 10);
    let distances = DistanceCache::new();
    let robots = [
        WindowRobot { id: 1, pos: Pos::new(0, 0), goal: Pos::new(9, 9) },
        WindowRobot { id: 2, pos: Pos::new(9, 0), goal: Pos::new(0, 9) },
        WindowRobot { id: 3, pos: Pos::new(0, 9), goal: Pos::new(9, 0) },
        WindowRobot { id: 4, pos: Pos::new(9, 9), goal: Pos::new(0, 0) },
    ];
    let req = WindowRequest {
        grid: &grid,
        distances: &distances,
        robots: &robots,
        static_obstacles: &[],
        window_index: 0,
    };
    let ctx = WindowContext { keep_encodings: true, ..WindowContext::default() };
    let cfg = PlannerConfig { window: 6, commit: 3, focus: false, ..PlannerConfig::default() };
    let plan = plan_window_with(&req, &ctx, &cfg).expect("window plans");
    assert!(!plan.encodings.is_empty());
    let dir = tempfile::tempdir().expect("temp dir");
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    for (k, (_, encoded)) in plan.encodings.iter().enumerate() {
        let path = dir.path().join(format!("w{k}.coo"));
        coo::write(&path, &encoded.qubo).expect("write");
        let back = coo::read(&path).expect("read back");
        assert_eq!(back.num_vars(), encoded.qubo.num_vars());
        let mut states: Vec<Vec<u8>> = encoded.warm_state.iter().cloned().collect();
        for _ in 0..50 {
            states.push((0..encoded.qubo.num_vars()).map(|_| u8::from(rng.random_bool(0.1))).collect());
        }
        for x in &states {
            let (a, b) = (encoded.qubo.energy(x), back.energy(x));
            assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "energy {a} became {b}");
        }
    }
}
