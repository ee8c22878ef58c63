//! Property tests of the windowed QUBO planner on random maps: every plan it returns passes the
//! checker (or the instance is reported unsolved, with every committed step still valid), and on
//! tiny windows the exact ground state of the encoding is itself a valid plan (the derived
//! penalty weight makes breaking a hard constraint never pay).

use proptest::prelude::*;
use qfleet_common::checker::{check, check_window};
use qfleet_common::distance::{DistanceCache, DistanceTable, UNREACHABLE};
use qfleet_common::mapf::{DomainLimits, EncodeRobot, Penalties, decode_paths, encode_window, robot_domain};
use qfleet_common::planner::{
    PlannerConfig, ScenarioRobot, WindowRequest, WindowRobot, plan_scenario, plan_window,
};
use qfleet_common::solver::{ExactSolver, SolveOptions, Solver};
use qfleet_common::{CellId, Grid, Pos};

/// A random grid with distinct free starts and goals, every goal reachable from its start.
#[derive(Clone, Debug)]
struct Instance {
    grid: Grid,
    starts: Vec<Pos>,
    goals: Vec<Pos>,
}

fn instance(
    size: std::ops::RangeInclusive<u32>,
    density: std::ops::Range<f64>,
    robots: std::ops::RangeInclusive<usize>,
) -> impl Strategy<Value = Option<Instance>> {
    (size.clone(), size, density, robots)
        .prop_flat_map(|(w, h, d, n)| {
            let cells = (w * h) as usize;
            (
                Just((w, h, n)),
                prop::collection::vec(prop::bool::weighted(d), cells),
                prop::collection::vec(any::<u32>(), 2 * n),
            )
        })
        .prop_map(|((w, h, n), blocked, picks)| {
            let grid = Grid::from_free(w, h, blocked.iter().map(|b| !b).collect());
            let free: Vec<CellId> = (0..grid.cell_count()).filter(|&c| grid.is_free_id(c)).collect();
            let (mut starts, mut goals) = (Vec::new(), Vec::new());
            for k in 0..n {
                let s_opts: Vec<CellId> =
                    free.iter().copied().filter(|c| !starts.contains(&grid.pos(*c))).collect();
                let s = *s_opts.get(picks[2 * k] as usize % s_opts.len().max(1))?;
                let table = DistanceTable::from_target(&grid, s);
                let g_opts: Vec<CellId> = free
                    .iter()
                    .copied()
                    .filter(|c| table.get(*c) != UNREACHABLE && !goals.contains(&grid.pos(*c)))
                    .collect();
                let g = *g_opts.get(picks[2 * k + 1] as usize % g_opts.len().max(1))?;
                starts.push(grid.pos(s));
                goals.push(grid.pos(g));
            }
            Some(Instance { grid, starts, goals })
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn every_scenario_plan_passes_the_checker_or_is_reported_unsolved(inst in instance(8..=16, 0.10..0.25, 2..=12)) {
        let Some(inst) = inst else { return Ok(()) };
        let robots: Vec<ScenarioRobot> = (0..inst.starts.len())
            .map(|r| ScenarioRobot { id: r as u32, start: inst.starts[r], goal: inst.goals[r], start_time: (r % 3) as u64 })
            .collect();
        let cfg = PlannerConfig::default();
        let plan = plan_scenario(&inst.grid, &robots, &cfg).map_err(|e| TestCaseError::fail(e.to_string()))?;
        if plan.solved {
            let report = check(&inst.grid, &inst.starts, &inst.goals, &plan.paths);
            prop_assert!(report.feasible, "{}", report.summary(5));
        } else {
            let report = check_window(&inst.grid, &plan.paths);
            prop_assert!(report.feasible, "unsolved but committed steps invalid: {}", report.summary(5));
        }
    }

    #[test]
    fn every_window_plan_is_valid_and_shaped(inst in instance(8..=12, 0.10..0.25, 2..=12), window in 2usize..=8, seed in 0u64..1000) {
        let Some(inst) = inst else { return Ok(()) };
        let robots: Vec<WindowRobot> =
            (0..inst.starts.len()).map(|r| WindowRobot { id: r as u32, pos: inst.starts[r], goal: inst.goals[r] }).collect();
        let distances = DistanceCache::new();
        let req = WindowRequest { grid: &inst.grid, distances: &distances, robots: &robots, static_obstacles: &[], window_index: seed };
        let cfg = PlannerConfig { window, commit: 1, seed, warm_start: seed % 2 == 0, focus: seed % 4 == 0, ..PlannerConfig::default() };
        let plan = plan_window(&req, &cfg).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(plan.paths.len(), robots.len());
        for (p, r) in plan.paths.iter().zip(&robots) {
            prop_assert_eq!(p.len(), window + 1);
            prop_assert_eq!(p[0], r.pos);
        }
        let report = check_window(&inst.grid, &plan.paths);
        prop_assert!(report.feasible, "{}", report.summary(5));
    }

    #[test]
    fn exact_ground_state_of_a_tiny_window_is_valid(inst in instance(3..=4, 0.0..0.2, 2..=2)) {
        let Some(inst) = inst else { return Ok(()) };
        let grid = &inst.grid;
        let tables: Vec<DistanceTable> = inst.goals.iter().map(|g| DistanceTable::from_target(grid, grid.index(*g))).collect();
        let domains: Vec<_> = (0..2)
            .map(|r| robot_domain(grid, &tables[r], grid.index(inst.starts[r]), DomainLimits { window: 2, slack: 1 }, |_, _| false))
            .collect();
        prop_assume!(domains.iter().all(|d| d.is_feasible()));
        let robots: Vec<EncodeRobot> = (0..2)
            .map(|r| EncodeRobot { domain: &domains[r], to_goal: &tables[r], history: &[], off_goal_cost: 0.0 })
            .collect();
        let encoded = encode_window(grid, &robots, &Penalties::qfleet(), &|_, _, _| false, None);
        prop_assume!(encoded.qubo.num_vars() <= 24);
        // a valid joint plan exists when both robots may wait in place (distinct starts)
        let waits: Vec<Vec<CellId>> = (0..2).map(|r| vec![grid.index(inst.starts[r]); 3]).collect();
        prop_assume!(encoded.state_of(&waits).is_some());
        let options = SolveOptions { reads: 1, ..SolveOptions::default() };
        let best = ExactSolver { limit: 24 }.solve(&encoded.qubo, &options).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let state = &best[0].state;
        let starts: Vec<CellId> = inst.starts.iter().map(|p| grid.index(*p)).collect();
        let cells = decode_paths(&encoded, grid, &starts, state);
        // the ground state is exactly one-hot and decodes to itself
        let decoded = encoded.state_of(&cells);
        prop_assert_eq!(decoded.as_deref(), Some(state.as_slice()));
        let paths: Vec<Vec<Pos>> = cells.iter().map(|p| p.iter().map(|&c| grid.pos(c)).collect()).collect();
        let report = check_window(grid, &paths);
        prop_assert!(report.feasible, "ground state invalid: {}", report.summary(5));
    }
}
