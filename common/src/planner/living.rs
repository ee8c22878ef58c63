//! The living plan: the backbone's kept plan of the whole fleet, refined continuously by the
//! anytime QUBO-LNS under the fleet's rules, so that each window publishes the next steps of
//! the best plan so far (a lookup) instead of searching.
//!
//! One refinement step ([`refine_once`]) cuts a stretch from the kept plan a little ahead of
//! the robots ([`Backbone::living_job`]: the plan carried out in its order, so no robot follows
//! another in it), refines it with [`lns::refine`] under [`Rules::NoFollowing`] against a
//! deadline or an iteration count, checks the result (the checker, and no following), and
//! offers it back ([`Backbone::adopt_refined`]), which takes it only if the robots have not
//! passed where the stretch began. The backbone's lock is held only to cut and to splice,
//! never while refining, so a window's lookup never waits for a refinement.
//!
//! A plan valid under the fleet's rules is carried out by the fleet at its own timing, so what
//! the refinement saves is what the robots save; the backbone's own plan (LaCAM's, refined for
//! the standard rules) loses ticks wherever one robot follows another (see
//! [`crate::classical::OrderedPlan`]).

use super::backbone::{Backbone, LivingJob};
use crate::checker::{check_feasibility, following};
use crate::distance::DistanceCache;
use crate::grid::Grid;
use crate::lns::{self, Instance, LnsConfig, Rules};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Settings of one refinement step.
#[derive(Clone, Debug)]
pub struct LivingConfig {
    /// Ticks past the start of the last window's steps where the stretch begins: at least the
    /// window length, so the robots are not yet on it when it is spliced in, plus the ticks
    /// that may pass before it is (one commit for a step run between two windows).
    pub lead: usize,
    /// Refinement settings (the rules are set to the fleet's).
    pub lns: LnsConfig,
}

/// What one refinement step did.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum StepOutcome {
    /// No plan kept, or the stretch is already as short as it can be.
    #[default]
    Idle,
    /// Refined, but nothing cheaper came out (or it failed its check).
    NoGain,
    /// A cheaper stretch was spliced into the kept plan.
    Adopted,
    /// A cheaper stretch came too late: the robots had moved past it, or the plan changed.
    Dropped,
}

/// One refinement step of the living plan kept in `backbone`, on `grid` (the request's map,
/// without the static obstacles), until `deadline` or the iteration limit of `cfg.lns`.
pub fn refine_once(
    backbone: &Mutex<Backbone>,
    grid: &Grid,
    distances: &DistanceCache,
    cfg: &LivingConfig,
    deadline: Instant,
) -> StepOutcome {
    let job = {
        let state = backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        state.living_job(cfg.lead)
    };
    let Some(job) = job else { return StepOutcome::Idle };
    let (grid, distances) = job.map(grid, distances);
    let before = job.soc();
    let lb: u64 = job
        .starts
        .iter()
        .zip(&job.goals)
        .map(|(&s, &g)| distances.to_goal(grid, g).distance(grid.index(s)).map_or(0, u64::from))
        .sum();
    if before <= lb {
        return StepOutcome::Idle;
    }
    let Some((paths, qubo_gain)) = refined(&job, grid, distances, cfg, deadline) else {
        return StepOutcome::NoGain;
    };
    let mut state = backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if state.adopt_refined(&job, &paths, qubo_gain) { StepOutcome::Adopted } else { StepOutcome::Dropped }
}

/// The stretch refined under the fleet's rules and checked, with the sum of costs its QUBO
/// moves removed; `None` when it is no cheaper or fails its check.
fn refined(
    job: &LivingJob,
    grid: &Grid,
    distances: &DistanceCache,
    cfg: &LivingConfig,
    deadline: Instant,
) -> Option<(Vec<Vec<crate::grid::Pos>>, u64)> {
    let inst = Instance { grid, distances, starts: &job.starts, goals: &job.goals, start_times: &[] };
    let lns_cfg = LnsConfig { rules: Rules::NoFollowing, ..cfg.lns.clone() };
    let began = Instant::now();
    let (paths, stats) = lns::refine(&inst, &job.paths, &lns_cfg, deadline);
    if stats.soc_final >= job.soc() {
        return None;
    }
    let report = check_feasibility(grid, &job.starts, &job.goals, &paths);
    let follows = following(&paths);
    if !report.feasible || !follows.is_empty() {
        tracing::warn!(
            "living plan: refined stretch rejected: {} ({} moves following another robot)",
            report.summary(3),
            follows.len()
        );
        return None;
    }
    tracing::debug!(
        "living plan: {} iterations in {:.1} ms took the stretch from {} to {}",
        stats.iterations,
        began.elapsed().as_secs_f64() * 1e3,
        job.soc(),
        stats.soc_final
    );
    Some((paths, stats.qubo_improved_soc))
}

/// A deadline far enough away to mean none (an iteration limit ends the step).
pub fn no_deadline() -> Instant {
    Instant::now() + Duration::from_secs(3600)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Pos;
    use crate::planner::{PlannerConfig, WindowRequest, WindowRobot};

    /// `robots` random robots on an open 10x10 map, windows of the default length planned from the
    /// kept plan with a refinement step before each; `displace` moves the first `displaced`
    /// robots to free cells far from them after that window (they were pushed, or come back
    /// from fallback elsewhere).
    /// Every window's steps are collision-free with no robot following another; returns the
    /// living plan's statistics, the refinements taken and whether every robot arrived.
    fn run_windows(
        robots: usize,
        displace: Option<u64>,
        displaced: usize,
        repair: bool,
    ) -> (crate::planner::LivingStats, u64, bool) {
        use rand::SeedableRng;
        use rand::seq::SliceRandom;
        let grid = Grid::open(10, 10);
        let distances = DistanceCache::new();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let mut cells: Vec<usize> = (0..100).collect();
        cells.shuffle(&mut rng);
        let mut goals: Vec<usize> = (0..100).collect();
        goals.shuffle(&mut rng);
        let mut robots: Vec<WindowRobot> = (0..robots)
            .map(|i| WindowRobot { id: i as u32, pos: grid.pos(cells[i]), goal: grid.pos(goals[i]) })
            .collect();
        let cfg = PlannerConfig::default();
        let mut backbone = Backbone::default();
        backbone.repair = repair;
        let backbone = Mutex::new(backbone);
        let living = LivingConfig {
            lead: cfg.window + cfg.commit,
            lns: LnsConfig { max_iterations: Some(40), seed: 3, ..LnsConfig::default() },
        };
        let mut adopted = 0;
        for window in 0..80u64 {
            if robots.iter().all(|r| r.pos == r.goal) {
                break;
            }
            if refine_once(&backbone, &grid, &distances, &living, no_deadline()) == StepOutcome::Adopted {
                adopted += 1;
            }
            let req = WindowRequest {
                grid: &grid,
                distances: &distances,
                robots: &robots,
                static_obstacles: &[],
                window_index: window,
            };
            let steps = backbone.lock().map(|mut b| b.window(&req, cfg.window, &cfg, None, true));
            let Ok(steps) = steps else { panic!("backbone lock poisoned") };
            assert!(crate::checker::check_window(&grid, &steps.paths).feasible, "window {window}");
            let committed: Vec<Vec<Pos>> = steps.paths.iter().map(|p| p[..=cfg.commit].to_vec()).collect();
            assert!(following(&committed).is_empty(), "window {window}: a robot follows another");
            for (r, path) in robots.iter_mut().zip(&steps.paths) {
                r.pos = path[cfg.commit];
            }
            if displace == Some(window) {
                for moved in 0..displaced {
                    let taken: Vec<Pos> = robots.iter().flat_map(|r| [r.pos, r.goal]).collect();
                    let here = robots[moved].pos;
                    let far = (0..100)
                        .map(|c| grid.pos(c))
                        .filter(|p| !taken.contains(p))
                        .max_by_key(|p| p.manhattan(here));
                    robots[moved].pos = far.unwrap_or(here);
                }
            }
        }
        let stats = backbone.lock().map(|b| b.living_stats().clone()).unwrap_or_default();
        (stats, adopted, robots.iter().all(|r| r.pos == r.goal))
    }

    /// LaCAM's first plan, carried out in the fleet's order, leaves room for refinement:
    /// refinement steps between windows take cost off the kept plan, and every robot arrives.
    #[test]
    fn refinement_between_windows_lowers_the_kept_plan_and_everyone_arrives() {
        let (stats, adopted, home) = run_windows(30, None, 0, false);
        assert!(home, "not home: {stats:?}");
        assert_eq!(stats.adopted, adopted);
        assert!(adopted > 0, "no refinement was taken: {stats:?}");
        assert!(stats.soc_start.is_some() && stats.soc_end <= stats.soc_start, "{stats:?}");
        assert_eq!(stats.soc_start.unwrap_or(0) - stats.soc_end.unwrap_or(0), stats.improved_soc);
        assert_eq!(stats.replans, [1, 0, 0, 0, 0], "LaCAM searched once, at the start");
    }

    /// A robot found off its path is re-planned alone with the rest as obstacles in time (a
    /// repair, no new LaCAM search), and everyone still arrives; without repairs LaCAM
    /// searches again.
    #[test]
    fn a_robot_off_its_path_is_repaired_not_replanned() {
        let (stats, _, home) = run_windows(15, Some(2), 1, true);
        assert!(home, "not home: {stats:?}");
        assert_eq!(stats.repairs[2], 1, "{stats:?}");
        assert_eq!(stats.repaired_robots, 1, "{stats:?}");
        assert_eq!(stats.replans, [1, 0, 0, 0, 0], "{stats:?}");
        let (stats, _, home) = run_windows(15, Some(2), 1, false);
        assert!(home, "not home: {stats:?}");
        assert_eq!((stats.repairs, stats.replans[2]), ([0; 5], 1), "{stats:?}");
    }

    /// Several robots found off their paths at once are repaired together (their prioritised
    /// paths decided again by one selection QUBO) and the windows stay safe.
    #[test]
    fn robots_off_their_paths_are_repaired_together() {
        let (stats, _, home) = run_windows(20, Some(3), 5, true);
        assert!(home, "not home: {stats:?}");
        assert_eq!(stats.replans, [1, 0, 0, 0, 0], "no new LaCAM search: {stats:?}");
        assert!(stats.repairs[2] >= 1 && stats.repaired_robots >= 5, "{stats:?}");
        assert!(
            stats.repair_qubo_soc > 0,
            "the joint QUBO took nothing off the prioritised repair: {stats:?}"
        );
    }

    /// With no plan kept, a window whose deadline has already passed still gets a LaCAM search
    /// (its window is late, but the plan it finds is kept for the next): cut at every deadline,
    /// a fleet whose search needs more than one window's budget would never get a plan.
    #[test]
    fn the_first_search_is_not_cut_at_a_passed_deadline() {
        use crate::planner::BackboneSource;
        let grid = Grid::open(10, 10);
        let distances = DistanceCache::new();
        let robots: Vec<WindowRobot> =
            (0..10).map(|i| WindowRobot { id: i, pos: Pos::new(i, 0), goal: Pos::new(9 - i, 9) }).collect();
        let cfg = PlannerConfig::default();
        let mut backbone = Backbone::default();
        let passed = Instant::now();
        let req = WindowRequest {
            grid: &grid,
            distances: &distances,
            robots: &robots,
            static_obstacles: &[],
            window_index: 0,
        };
        let first = backbone.window(&req, cfg.window, &cfg, Some(passed), true);
        assert_eq!(first.source, BackboneSource::Lacam, "{:?}", first.failure);
        assert!(backbone.has_plan());
        let again = backbone.window(&req, cfg.window, &cfg, Some(passed), true);
        assert_eq!(again.source, BackboneSource::Cached);
    }
}
