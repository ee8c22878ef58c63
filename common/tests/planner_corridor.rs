//! A corridor with one side pocket: two robots must pass each other. The planner solves it, and
//! the encoding itself forbids the swap: the swapping assignment's raw QUBO energy is higher
//! than the legal one's, both at the fixed first step and at a later step (auxiliary variables).

use qfleet_common::checker::check;
use qfleet_common::distance::DistanceTable;
use qfleet_common::mapf::{DomainLimits, EncodeRobot, EncodedWindow, Penalties, encode_window, robot_domain};
use qfleet_common::planner::{PlannerConfig, ScenarioRobot, plan_scenario};
use qfleet_common::{CellId, Grid, Pos};

/// `.......` over `@@@.@@@`: a 7-cell corridor with a pocket below its middle.
fn corridor() -> Grid {
    let mut g = Grid::open(7, 2);
    for x in [0, 1, 2, 4, 5, 6] {
        g.set_free(Pos::new(x, 1), false);
    }
    g
}

fn cells(g: &Grid, path: &[(u32, u32)]) -> Vec<CellId> {
    path.iter().map(|&(x, y)| g.index(Pos::new(x, y))).collect()
}

fn encode(g: &Grid, starts: [(u32, u32); 2], goals: [(u32, u32); 2], window: usize) -> EncodedWindow {
    let tables: Vec<DistanceTable> =
        goals.iter().map(|&(x, y)| DistanceTable::from_target(g, g.index(Pos::new(x, y)))).collect();
    let domains: Vec<_> = (0..2)
        .map(|r| {
            let s = g.index(Pos::new(starts[r].0, starts[r].1));
            robot_domain(g, &tables[r], s, DomainLimits { window, slack: 4 }, |_, _| false)
        })
        .collect();
    let robots: Vec<EncodeRobot> = (0..2)
        .map(|r| EncodeRobot { domain: &domains[r], to_goal: &tables[r], history: &[], off_goal_cost: 0.0 })
        .collect();
    encode_window(g, &robots, &Penalties::qfleet(), &|_, _, _| false, None)
}

#[test]
fn two_robots_pass_each_other_using_the_pocket() {
    let g = corridor();
    let robots = [
        ScenarioRobot { id: 1, start: Pos::new(0, 0), goal: Pos::new(6, 0), start_time: 0 },
        ScenarioRobot { id: 2, start: Pos::new(6, 0), goal: Pos::new(0, 0), start_time: 0 },
    ];
    for seed in 1..=3 {
        let cfg = PlannerConfig { seed, ..PlannerConfig::default() };
        let plan = plan_scenario(&g, &robots, &cfg).expect("plans");
        assert!(plan.solved, "seed {seed}");
        let report =
            check(&g, &[robots[0].start, robots[1].start], &[robots[0].goal, robots[1].goal], &plan.paths);
        assert!(report.feasible, "seed {seed}: {}", report.summary(5));
        let used_pocket = plan.paths.iter().any(|p| p.contains(&Pos::new(3, 1)));
        assert!(used_pocket, "passing needs the pocket");
    }
}

#[test]
fn swap_at_the_first_step_costs_more_than_stepping_aside() {
    let g = corridor();
    let e = encode(&g, [(2, 0), (3, 0)], [(6, 0), (0, 0)], 3);
    let swap = [cells(&g, &[(2, 0), (3, 0), (4, 0), (5, 0)]), cells(&g, &[(3, 0), (2, 0), (1, 0), (0, 0)])];
    let legal = [cells(&g, &[(2, 0), (3, 0), (4, 0), (5, 0)]), cells(&g, &[(3, 0), (3, 1), (3, 0), (2, 0)])];
    let (xs, xl) = (e.state_of(&swap).expect("swap in domain"), e.state_of(&legal).expect("legal in domain"));
    let (es, el) = (e.qubo.energy(&xs), e.qubo.energy(&xl));
    assert!(es > el, "swap {es} must cost more than legal {el}");
    assert!(es - el >= e.hard_weight - 8.0, "the swap pays the hard weight minus at most the soft saving");
}

#[test]
fn swap_at_a_later_step_costs_more_than_stepping_aside() {
    let g = corridor();
    let e = encode(&g, [(1, 0), (4, 0)], [(6, 0), (0, 0)], 4);
    assert!(e.aux_vars > 0, "later swaps need auxiliary move variables");
    let swap = [
        cells(&g, &[(1, 0), (2, 0), (3, 0), (4, 0), (5, 0)]),
        cells(&g, &[(4, 0), (3, 0), (2, 0), (1, 0), (0, 0)]),
    ];
    let legal = [
        cells(&g, &[(1, 0), (2, 0), (3, 0), (4, 0), (5, 0)]),
        cells(&g, &[(4, 0), (3, 0), (3, 1), (3, 1), (3, 0)]),
    ];
    let (xs, xl) = (e.state_of(&swap).expect("swap in domain"), e.state_of(&legal).expect("legal in domain"));
    let (es, el) = (e.qubo.energy(&xs), e.qubo.energy(&xl));
    assert!(es > el, "swap {es} must cost more than legal {el}");
    // the legal plan's energy is exactly its cost: steps off the goal plus cost-to-go
    // robot 1: 4 steps off goal + 1 to go = 5; robot 2: 4 steps off goal + 3 to go = 7
    assert!((el - 12.0).abs() < 1e-9, "legal energy {el}");
}
