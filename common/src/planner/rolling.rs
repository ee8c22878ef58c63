//! The rolling-horizon window planner of lifelong fleets: every window is planned afresh from
//! where the robots are, conflicts are resolved within its horizon only, and what a robot
//! would do beyond it is not planned at all (rolling-horizon collision resolution, Li et al.,
//! AAAI 2021; windowed PIBT, as in the League of Robot Runners' strongest entries).
//!
//! A window is `cfg.window` steps of PIBT under the fleet's rules
//! ([`crate::classical::fleet_pibt`]: no robot enters a cell occupied at the tick before), so
//! the fleet carries it out tick for tick at any timing and a late robot never causes a
//! collision. Robots decide in order of how long their errand has been open: ticks since their
//! goal was first seen, 0 for a robot standing on its goal (it waits for its next errand and
//! only moves to make way; pushed off it, it counts again from then), ties broken by a number
//! fixed per robot id. This is PIBT's rule for
//! iterated goals: robots older than a robot's errand can only finish theirs (a new errand is
//! the youngest), so its rank only rises, and the oldest one decides first every tick.
//!
//! Bound: while every robot the oldest one asks to make way has an empty neighbour, the
//! oldest robot gains a cell of its shortest path every two ticks, so it is done within twice
//! its distance; an errand is then done within the robots ahead of it times twice the map's
//! diameter. Where the robot asked cannot move (the end of a corridor), it is lifted above its
//! asker until its own errand is done ([`FleetPibt::donations`](crate::classical::fleet_pibt::FleetPibt::donations));
//! that breaks the deadlock but is outside the bound.
//!
//! What the planner keeps between windows ([`RollingMemory`]): each robot's goal and the tick
//! it was first seen, and the priority donated to it. A restarted coordinator starts with none:
//! ages then count from its first window. Deterministic for a seed: one thread, seeded by the
//! window index.

use super::config::PlannerConfig;
use super::request::{PlanError, WindowPlan, WindowRequest, WindowStats, checked, validate_request};
use super::seed::mix;
use crate::distance::DistanceTable;
use crate::grid::Pos;
use crate::lifelong::step::StepPlanner;
use crate::lns::Rules;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// What the rolling planner keeps between windows, by robot id.
#[derive(Clone, Debug, Default)]
pub struct RollingMemory {
    /// Each robot's goal and the tick (window index times commit) it was first seen.
    errands: HashMap<u32, (Pos, u64)>,
    /// Priority donated to a robot on top of its age, until its goal changes.
    boost: HashMap<u32, u32>,
    /// Priority donations so far.
    pub donations: u64,
}

/// Plan the window of `req` by `cfg.window` fleet-rule PIBT steps (see the module doc),
/// checked by the window checker like every window.
pub fn plan_window_rolling(
    req: &WindowRequest,
    memory: &Mutex<RollingMemory>,
    cfg: &PlannerConfig,
) -> Result<WindowPlan, PlanError> {
    validate_request(req)?;
    let started = std::time::Instant::now();
    let grid = req.grid;
    let now = req.window_index.saturating_mul(cfg.commit.max(1) as u64);
    let mut mem = memory.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let known = std::mem::take(&mut mem.errands);
    let mut age = Vec::with_capacity(req.robots.len());
    let mut boost = Vec::with_capacity(req.robots.len());
    for r in req.robots {
        let open = r.pos != r.goal;
        let since = match known.get(&r.id) {
            Some(&(goal, since)) if goal == r.goal && open => since,
            _ => {
                mem.boost.remove(&r.id);
                now
            }
        };
        mem.errands.insert(r.id, (r.goal, since));
        age.push(if open { u32::try_from(now.saturating_sub(since) + 1).unwrap_or(u32::MAX) } else { 0 });
        boost.push(if open { mem.boost.get(&r.id).copied().unwrap_or(0) } else { 0 });
    }
    let tie: Vec<f32> =
        req.robots.iter().map(|r| (mix(cfg.seed, u64::from(r.id), 0x0074_6965) >> 40) as f32).collect();
    let rng = Xoshiro256PlusPlus::seed_from_u64(mix(cfg.seed, req.window_index, 0x726f_6c6c));
    let mut steps = StepPlanner::with_ties(grid, tie, rng, Rules::NoFollowing);
    steps.set_boosts(boost);
    steps.held = req
        .static_obstacles
        .iter()
        .filter(|&&p| grid.in_bounds(p) && grid.is_free(p))
        .map(|&p| grid.index(p) as u32)
        .collect();
    steps.held.sort_unstable();
    steps.held.dedup();
    let goals: Vec<u32> = req.robots.iter().map(|r| grid.index(r.goal) as u32).collect();
    let dist: Vec<Arc<DistanceTable>> =
        req.robots.iter().map(|r| req.distances.to_goal(grid, r.goal)).collect();
    let mut at: Vec<u32> = req.robots.iter().map(|r| grid.index(r.pos) as u32).collect();
    let mut paths: Vec<Vec<Pos>> = req.robots.iter().map(|r| Vec::from([r.pos])).collect();
    let commit = cfg.commit.clamp(1, cfg.window.max(1));
    for step in 0..cfg.window {
        let next = steps.step(grid, &at, &goals, &dist, &age);
        for (r, path) in paths.iter_mut().enumerate() {
            path.push(grid.pos(next[r] as usize));
            age[r] = if next[r] == goals[r] { 0 } else { age[r].saturating_add(1) };
        }
        at = next;
        if step < commit {
            // a robot on its goal during the committed steps counts again from there
            for (r, robot) in req.robots.iter().enumerate() {
                if at[r] == goals[r] {
                    mem.errands.insert(robot.id, (robot.goal, now + step as u64 + 1));
                }
            }
        }
        if step + 1 == commit {
            // what the robots will have done when the next window is planned
            for (r, &b) in req.robots.iter().zip(steps.boosts()) {
                if b > 0 {
                    mem.boost.insert(r.id, b);
                } else {
                    mem.boost.remove(&r.id);
                }
            }
        }
    }
    mem.donations += steps.donations;
    drop(mem);
    let stats = WindowStats { total_ms: started.elapsed().as_secs_f64() * 1e3, ..WindowStats::default() };
    checked(req, cfg, WindowPlan { paths, stats })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checker::{check_window, following};
    use crate::distance::DistanceCache;
    use crate::grid::Grid;
    use crate::planner::WindowRobot;

    fn request<'a>(
        grid: &'a Grid,
        distances: &'a DistanceCache,
        robots: &'a [WindowRobot],
        window: u64,
    ) -> WindowRequest<'a> {
        WindowRequest { grid, distances, robots, static_obstacles: &[], window_index: window }
    }

    /// An open map with two rows of robots crossing it, each to the mirror cell, windows committed two steps at a time: every window passes the
    /// checker with nobody following anybody, and every robot reaches its goal.
    #[test]
    fn windows_keep_the_fleets_rules_and_bring_robots_home() {
        let grid = Grid::open(8, 8);
        let distances = DistanceCache::new();
        let mut robots: Vec<WindowRobot> = (0..16)
            .map(|i| WindowRobot {
                id: i,
                pos: Pos::new(i % 8, 2 * (i / 8)),
                goal: Pos::new(7 - i % 8, 7 - 2 * (i / 8)),
            })
            .collect();
        let cfg = PlannerConfig::default();
        let memory = Mutex::new(RollingMemory::default());
        let mut windows = 0;
        while robots.iter().any(|r| r.pos != r.goal) {
            assert!(windows < 60, "not home after {windows} windows: {robots:?}");
            let plan = plan_window_rolling(&request(&grid, &distances, &robots, windows), &memory, &cfg)
                .unwrap_or_else(|e| panic!("{e}"));
            assert!(check_window(&grid, &plan.paths).feasible);
            assert!(following(&plan.paths).is_empty());
            for (r, p) in robots.iter_mut().zip(&plan.paths) {
                r.pos = p[cfg.commit];
            }
            windows += 1;
        }
    }

    /// A corridor one cell wide with pockets on both sides: robots shuttle between its ends,
    /// half of them each way, and none is held back on an errand for long.
    #[test]
    fn no_robot_starves_in_a_corridor() {
        let mut grid = Grid::open(12, 3);
        for x in 0..12 {
            if x % 3 != 1 {
                grid.set_free(Pos::new(x, 0), false);
                grid.set_free(Pos::new(x, 2), false);
            }
        }
        let distances = DistanceCache::new();
        let ends = [Pos::new(0, 1), Pos::new(11, 1)];
        let mut robots: Vec<WindowRobot> = (0..4)
            .map(|i| WindowRobot { id: i, pos: Pos::new(1 + 3 * i, 1), goal: ends[(i % 2) as usize] })
            .collect();
        let cfg = PlannerConfig::default();
        let memory = Mutex::new(RollingMemory::default());
        let mut done = [0u32; 4];
        let mut open_for = [0u32; 4];
        for w in 0..150 {
            let plan = plan_window_rolling(&request(&grid, &distances, &robots, w), &memory, &cfg)
                .unwrap_or_else(|e| panic!("{e}"));
            assert!(following(&plan.paths).is_empty());
            for (k, (r, p)) in robots.iter_mut().zip(&plan.paths).enumerate() {
                r.pos = p[cfg.commit];
                open_for[k] += 1;
                if r.pos == r.goal {
                    done[k] += 1;
                    open_for[k] = 0;
                    r.goal = if r.goal == ends[0] { ends[1] } else { ends[0] };
                }
                assert!(open_for[k] < 40, "robot {k} on one errand for {} windows", open_for[k]);
            }
        }
        assert!(done.iter().all(|&d| d >= 4), "{done:?}");
    }

    /// The same seed gives the same windows; another seed other ones somewhere.
    #[test]
    fn windows_depend_on_the_seed_alone() {
        let grid = Grid::open(10, 10);
        let distances = DistanceCache::new();
        let robots: Vec<WindowRobot> = (0..30)
            .map(|i| WindowRobot {
                id: i,
                pos: Pos::new(i % 10, i / 10),
                goal: Pos::new(9 - i % 10, 9 - i / 10),
            })
            .collect();
        let run = |seed: u64| {
            let cfg = PlannerConfig { seed, ..PlannerConfig::default() };
            let memory = Mutex::new(RollingMemory::default());
            (0..3)
                .map(|w| {
                    plan_window_rolling(&request(&grid, &distances, &robots, w), &memory, &cfg)
                        .map(|p| p.paths)
                })
                .collect::<Result<Vec<_>, _>>()
                .unwrap_or_else(|e| panic!("{e}"))
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }
}
