//! A scenario file's faults under simulated timing: its map, robots and `[[faults]]` (the
//! fleet's one fault vocabulary, [`qfleet_common::scenario::FaultAction`]) are the world's,
//! and the seed draws only the network (latency, jitter, loss, duplication), the planner's
//! delays and the region grid's timing, so `qfleet-scenario simulate SCENARIO.toml --seeds N`
//! runs the script N times on N networks. Robots are renumbered 0..n in the file's order.

use super::{
    Event, FaultAction, FleetPlanner, PlannerConfig, Schedule, SimOutcome, Stranger, TICK, World,
    settle_ticks_for,
};
use qfleet_common::scenario::run::FaultAction as Scripted;
use qfleet_common::scenario::{RobotSpec, Scenario};
use qfleet_net::regions::{DEFAULT_SIZE, RegionGrid};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::BTreeMap;

/// The world of `scenario` on the network of `seed`.
pub fn world(scenario: &Scenario, seed: u64) -> Result<World, String> {
    let name = &scenario.name;
    if let Some(tick_ms) = scenario.run.tick_ms
        && u128::from(tick_ms) != TICK.as_millis()
    {
        return Err(format!(
            "{name}: [run] tick_ms = {tick_ms}: the simulator runs {} ms ticks",
            TICK.as_millis()
        ));
    }
    let index: BTreeMap<u32, usize> = scenario.robots.iter().enumerate().map(|(i, r)| (r.id, i)).collect();
    let robot = |id: u32| {
        index
            .get(&id)
            .copied()
            .ok_or_else(|| format!("{name}: a fault names robot {id}, which is not in [[robots]]"))
    };
    let robots: Vec<RobotSpec> =
        scenario.robots.iter().enumerate().map(|(i, r)| RobotSpec { id: i as u32, ..r.clone() }).collect();
    let regions = RegionGrid::with_size(scenario.run.region_size.unwrap_or(DEFAULT_SIZE));
    let rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut world = World::build(rng, scenario.grid.clone(), robots, regions, Schedule::Scripted);
    world.settle_ticks = settle_ticks_for(&world.grid, &world.robots);
    if let Some(planner) = scenario.run.planner.filter(|p| *p != FleetPlanner::Classical) {
        world.planner.kind = planner;
        world.planner.cfg = PlannerConfig { seed, ..world.planner.cfg.clone() };
    }
    let mut last = 0;
    for fault in &scenario.faults {
        let at = world.tick_time(fault.tick);
        let action = match fault.action {
            Scripted::KillCoordinator => FaultAction::KillCoordinator,
            Scripted::FreezeCoordinator => FaultAction::FreezeCoordinator,
            Scripted::ResumeCoordinator => FaultAction::ResumeCoordinator,
            Scripted::RestartCoordinator => FaultAction::RestartCoordinator,
            Scripted::KillAgent(id) => FaultAction::CrashAgent(robot(id)?),
            Scripted::RestartAgent(id) => FaultAction::RestartAgent(robot(id)?),
            Scripted::FreezeAgent(id) => FaultAction::StallAgent(robot(id)?),
            Scripted::ResumeAgent(id) => FaultAction::ResumeAgent(robot(id)?),
            Scripted::NoCoordinator => {
                world.no_coordinator = true;
                continue;
            }
            Scripted::Forge => {
                world.stranger = Some(Stranger::scripted(seed));
                world.push(at, Event::Stranger);
                last = last.max(fault.tick);
                continue;
            }
        };
        world.push(at, Event::Fault(action));
        last = last.max(fault.tick);
    }
    world.last_fault_tick = last;
    // A stranger the script lets in forges to the end.
    world.stranger_until = world.tick_time(last + world.settle_ticks);
    Ok(world)
}

/// Simulate `scenario` on the network of `seed`.
pub fn run(scenario: &Scenario, seed: u64) -> Result<SimOutcome, String> {
    Ok(world(scenario, seed)?.run(seed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn scenario(file: &str) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(file);
        Scenario::load(&path).unwrap_or_else(|e| panic!("{file}: {e}"))
    }

    #[test]
    fn a_scripted_restart_runs_on_many_networks() {
        let sc = scenario("10x10-hard-4-restart.toml");
        let mut ticks = Vec::new();
        for seed in 0..8 {
            let o = run(&sc, seed).expect("a valid scenario");
            assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
            assert_eq!(o.faults.get("kill-coordinator"), Some(&1), "seed {seed}: {:?}", o.faults);
            assert_eq!(o.faults.get("restart-coordinator"), Some(&1));
            assert_eq!(o.robots, 4);
            ticks.push(o.ticks);
        }
        // The networks differ, so the runs do too, and each replays exactly.
        assert!(
            ticks.iter().any(|&t| t != ticks[0])
                || run(&sc, 0).map(|o| o.trajectories) != run(&sc, 1).map(|o| o.trajectories)
        );
        assert_eq!(run(&sc, 3).map(|o| o.trajectories), run(&sc, 3).map(|o| o.trajectories));
    }

    #[test]
    fn every_scripted_fault_kind_runs() {
        for file in
            ["10x10-hard-4-freeze.toml", "10x10-hard-4-kill-agent.toml", "10x10-hard-4-no-coordinator.toml"]
        {
            let sc = scenario(file);
            for seed in 0..3 {
                let o = run(&sc, seed).expect("a valid scenario");
                assert!(o.ok(), "{file} seed {seed}: {:?}", o.violations.first());
            }
        }
    }

    /// Liveness, not fixed: robot 1's agent is killed for good at (9,3) on tick 12, its last
    /// state on a region key robot 2's agent did not listen to then. Robot 2's agent keeps an
    /// older sighting of it, and refuses the coordinator's plan onto its goal (9,0) for good
    /// ("robot 0 may be on (9,0); waiting", in the simulator's numbering from 0): it takes no relayed state of a robot whose token is
    /// gone, though the coordinator relays that robot's last state. 21 of seeds 0-199 of this
    /// file end so; the fix belongs to the agents' peer book (take a lost robot's relayed
    /// state up to the tick it was lost).
    #[test]
    #[ignore = "liveness: a robot killed for good is kept at an old sighting by a peer"]
    fn a_killed_robots_last_state_reaches_every_peer() {
        let sc = scenario("10x10-hard-4-kill-agent.toml");
        let o = run(&sc, 7).expect("a valid scenario");
        assert!(o.ok(), "{:?}", o.violations.first());
    }

    #[test]
    fn a_fault_naming_a_robot_not_in_the_fleet_is_an_error() {
        let mut sc = scenario("10x10-hard-4-kill-agent.toml");
        sc.faults[0].action = Scripted::KillAgent(77);
        let err = world(&sc, 0).err().unwrap_or_default();
        assert!(err.contains("robot 77"), "{err}");
    }
}
