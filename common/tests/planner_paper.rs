//! The paper's benchmark scenarios through the windowed QUBO planner.

use qfleet_common::checker::check;
use qfleet_common::planner::{PlannerConfig, ScenarioRobot, plan_scenario};
use qfleet_common::scenario::Scenario;
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("scenarios/paper").join(name);
    match Scenario::load(&path) {
        Ok(s) => s,
        Err(e) => panic!("cannot load {}: {e}", path.display()),
    }
}

fn robots(s: &Scenario) -> Vec<ScenarioRobot> {
    s.robots
        .iter()
        .map(|r| ScenarioRobot { id: r.id, start: r.start, goal: r.goal, start_time: r.start_time })
        .collect()
}

#[test]
fn ten_by_ten_four_robots_reach_soc_72_for_seeds_1_to_5() {
    soc_72_for_seeds(true);
}

/// The same with every robot of every window put into an annealed QUBO (no fixing).
#[test]
fn ten_by_ten_soc_72_with_every_robot_in_the_qubo() {
    soc_72_for_seeds(false);
}

fn soc_72_for_seeds(focus: bool) {
    for name in ["10x10-easy-4.toml", "10x10-medium-4.toml", "10x10-hard-4.toml"] {
        let s = scenario(name);
        for seed in 1..=5 {
            let cfg = PlannerConfig { seed, focus, ..PlannerConfig::default() };
            let plan = match plan_scenario(&s.grid, &robots(&s), &cfg) {
                Ok(p) => p,
                Err(e) => panic!("{name} seed {seed}: {e}"),
            };
            assert!(plan.solved, "{name} seed {seed} not solved");
            let report = check(&s.grid, &s.starts(), &s.goals(), &plan.paths);
            assert!(report.feasible, "{name} seed {seed}: {}", report.summary(5));
            let soc = report.metrics.map(|m| m.soc).unwrap_or(0);
            assert_eq!(soc, 72, "{name} seed {seed}: sum of costs");
            if !focus {
                assert!(plan.stats.components > 0 && plan.stats.variables_in_qubo > 0, "the QUBO was solved");
            }
        }
    }
}

#[test]
fn delayed_robots_join_at_their_start_time() {
    let s = scenario("10x10-hard-4-delayed.toml");
    assert!(s.robots.iter().any(|r| r.start_time > 0));
    let plan = plan_scenario(&s.grid, &robots(&s), &PlannerConfig::default()).expect("plans");
    assert!(plan.solved);
    let report = check(&s.grid, &s.starts(), &s.goals(), &plan.paths);
    assert!(report.feasible, "{}", report.summary(5));
    for (r, spec) in s.robots.iter().enumerate() {
        for t in 0..=spec.start_time as usize {
            assert_eq!(plan.paths[r][t], spec.start, "robot {} moved before its start time", spec.id);
        }
    }
}
