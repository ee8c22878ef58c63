//! The derived hard weight: every state that breaks a hard constraint pays at least `P`, checked
//! by enumerating every state of small windows; and results do not depend on the thread count.

use qfleet_common::checker::check_window;
use qfleet_common::distance::DistanceTable;
use qfleet_common::mapf::encode::VarKind;
use qfleet_common::mapf::penalties::HardWeights;
use qfleet_common::mapf::{DomainLimits, EncodeRobot, EncodedWindow, Penalties, robot_domain};
use qfleet_common::planner::{PlannerConfig, ScenarioRobot, plan_scenario};
use qfleet_common::{CellId, Grid, Pos};

/// Hard terms only, with unit weight: `P = 1`.
fn hard_only() -> Penalties {
    Penalties {
        step_cost: 0.0,
        cost_to_go: 0.0,
        hard: HardWeights::Fixed { hot: 2.0, adj: 1.0, crash: 1.0 },
        ..Penalties::qfleet()
    }
}

/// True when `x` is exactly one cell per robot and step, moves are legal, no conflicts, and
/// every move variable equals its product.
fn valid(e: &EncodedWindow, grid: &Grid, starts: &[CellId], x: &[u8]) -> bool {
    let mut paths = Vec::new();
    for (r, layers) in e.index.iter().enumerate() {
        let mut path = vec![grid.pos(starts[r])];
        for layer in layers.iter().skip(1) {
            let on: Vec<CellId> = layer.iter().filter(|(_, v)| x[*v] != 0).map(|(c, _)| *c).collect();
            if on.len() != 1 {
                return false;
            }
            path.push(grid.pos(on[0]));
        }
        paths.push(path);
    }
    let moves_ok = e.vars.iter().enumerate().all(|(i, v)| match v.kind {
        VarKind::Move { to } => {
            let p = &paths[v.robot];
            x[i] == u8::from(p[v.t] == grid.pos(v.cell) && p[v.t + 1] == grid.pos(to))
        }
        VarKind::Position => true,
    });
    moves_ok && check_window(grid, &paths).feasible
}

#[test]
fn every_invalid_state_of_small_windows_pays_the_hard_weight() {
    // a 3x2 room and a 4x1 corridor, two robots heading through each other
    let mut room = Grid::open(3, 2);
    room.set_free(Pos::new(2, 1), false);
    let corridor = Grid::open(4, 1);
    let cases = [
        (room, [Pos::new(0, 0), Pos::new(2, 0)], [Pos::new(2, 0), Pos::new(0, 0)], 2usize),
        (corridor, [Pos::new(1, 0), Pos::new(2, 0)], [Pos::new(3, 0), Pos::new(0, 0)], 2usize),
    ];
    for (grid, starts, goals, window) in cases {
        let tables: Vec<DistanceTable> =
            goals.iter().map(|g| DistanceTable::from_target(&grid, grid.index(*g))).collect();
        let start_ids: Vec<CellId> = starts.iter().map(|p| grid.index(*p)).collect();
        let domains: Vec<_> = (0..2)
            .map(|r| {
                robot_domain(&grid, &tables[r], start_ids[r], DomainLimits { window, slack: 2 }, |_, _| false)
            })
            .collect();
        let robots: Vec<EncodeRobot> = (0..2)
            .map(|r| EncodeRobot {
                domain: &domains[r],
                to_goal: &tables[r],
                history: &[],
                off_goal_cost: 0.0,
            })
            .collect();
        let e = qfleet_common::mapf::encode_window(&grid, &robots, &hard_only(), &|_, _, _| false, None);
        let n = e.qubo.num_vars();
        assert!(n <= 20, "{n} variables is too many to enumerate");
        let (mut valid_seen, mut invalid_seen) = (0, 0);
        for mask in 0u32..(1 << n) {
            let x: Vec<u8> = (0..n).map(|i| ((mask >> i) & 1) as u8).collect();
            let energy = e.qubo.energy(&x);
            if valid(&e, &grid, &start_ids, &x) {
                assert!(energy.abs() < 1e-9, "valid state with hard energy {energy}");
                valid_seen += 1;
            } else {
                assert!(energy >= 1.0 - 1e-9, "invalid state {x:?} with hard energy {energy} < P");
                invalid_seen += 1;
            }
        }
        assert!(valid_seen > 0 && invalid_seen > 0);
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut grid = Grid::open(12, 12);
    for (x, y) in [(3, 3), (3, 4), (3, 5), (7, 6), (8, 6), (9, 6), (5, 9), (6, 9)] {
        grid.set_free(Pos::new(x, y), false);
    }
    let robots: Vec<ScenarioRobot> = (0..8)
        .map(|i| ScenarioRobot { id: i, start: Pos::new(i, 0), goal: Pos::new(11 - i, 11), start_time: 0 })
        .collect();
    let cfg = PlannerConfig { focus: false, seed: 9, ..PlannerConfig::default() };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| plan_scenario(&grid, &robots, &cfg).expect("plans").paths)
    };
    assert_eq!(run(1), run(2));
}
