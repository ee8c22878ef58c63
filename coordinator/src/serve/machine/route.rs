//! The way out of a stall: when the windows make no progress for [`STALL_WINDOWS`], the fleet
//! follows a whole LaCAM plan, window by window, while its robots keep to it.

use super::{Coordinator, Level};
use crate::serve::pipeline::WindowJob;
use qfleet_common::checker::check_feasibility;
use qfleet_common::classical::{LacamLimits, LacamResult, OrderedPlan, lacam};
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::Pos;

/// Windows without progress (the summed distance to the goals not falling) after which the
/// windows come from a whole plan of a complete solver: the windowed planner sees only a few
/// ticks ahead and can lock robots that must pass each other in a corridor.
pub const STALL_WINDOWS: u32 = 4;

/// The search budget of that whole plan (LaCAM nodes; a node budget, not a time limit, so the
/// same inputs give the same plan).
pub const ROUTE_NODES: usize = 50_000;

/// A robot's id and goal: the windows' progress is counted for one set of them.
pub(super) type RobotGoal = (u32, Pos);

/// A whole plan (LaCAM, complete) carried out window by window while the robots keep to it.
#[derive(Clone, Debug)]
pub(super) struct Route {
    ids: Vec<u32>,
    statics: Vec<Pos>,
    /// The plan, carried out in its order (rotation-free, so it never stops short).
    plan: OrderedPlan,
    /// How far along its path each robot is at `tick`.
    at: Vec<usize>,
    tick: u64,
}

impl Route {
    fn cells(&self) -> Vec<Pos> {
        self.at.iter().enumerate().map(|(r, &i)| self.plan.cell(r, i)).collect()
    }
}

impl Coordinator {
    /// Count a window's progress; true when the windows have stalled (see [`STALL_WINDOWS`]).
    /// Progress is measured against the same robots and goals: a lifelong fleet's new errands
    /// start the count again (a sum of distances to other goals says nothing of a stall).
    pub(super) fn stalled(&mut self, job: &WindowJob) -> bool {
        let ids: Vec<RobotGoal> = job.robots.iter().map(|r| (r.id, r.goal)).collect();
        let total: u64 = job
            .robots
            .iter()
            .map(|r| {
                let d = self.distances.to_goal(&self.grid, r.goal).distance(self.grid.index(r.pos));
                u64::from(d.unwrap_or(0))
            })
            .sum();
        let stale = match &mut self.progress {
            Some((known, best, stale)) if *known == ids => {
                if total < *best {
                    *best = total;
                    *stale = 0;
                } else {
                    *stale += 1;
                }
                *stale
            }
            _ => {
                self.progress = Some((ids, total, 0));
                0
            }
        };
        stale >= STALL_WINDOWS && self.route.is_none()
    }

    /// Plan the whole way home from the window's start with LaCAM (stopped robots as walls).
    pub(super) fn start_route(&mut self, job: &WindowJob) -> bool {
        let mut grid = (*self.grid).clone();
        for &p in &job.statics {
            if grid.in_bounds(p) {
                grid.set_free(p, false);
            }
        }
        let starts: Vec<Pos> = job.robots.iter().map(|r| r.pos).collect();
        let goals: Vec<Pos> = job.robots.iter().map(|r| r.goal).collect();
        let limits = LacamLimits {
            time_limit: None,
            max_nodes: Some(ROUTE_NODES),
            seed: 0,
            swap: true,
            rotations: false,
        };
        let solved = match lacam(&grid, &DistanceCache::new(), &starts, &goals, &limits) {
            LacamResult::Solved(s) if check_feasibility(&grid, &starts, &goals, &s.paths).feasible => s,
            other => {
                let why = match other {
                    LacamResult::Solved(_) => "its plan failed the checker".to_string(),
                    LacamResult::Unsolvable { reason, .. } => reason,
                    LacamResult::GaveUp { nodes } => format!("no plan within {nodes} nodes"),
                };
                self.log(
                    Level::Warn,
                    format!("window {}: windows stalled, no whole plan: {why}", job.window),
                );
                if let Some((_, _, stale)) = &mut self.progress {
                    *stale = 0;
                }
                return false;
            }
        };
        self.log(
            Level::Info,
            format!(
                "window {}: windows stalled for {STALL_WINDOWS}: following a whole plan (makespan {})",
                job.window, solved.makespan
            ),
        );
        self.route = Some(Route {
            ids: job.robots.iter().map(|r| r.id).collect(),
            statics: job.statics.clone(),
            at: vec![0; solved.paths.len()],
            plan: OrderedPlan::new(solved.paths),
            tick: job.start_tick,
        });
        true
    }

    /// The next window from the whole plan, while the robots keep to it: the same robots, on
    /// the plan's cells at the window's start, the same stopped robots. Else it is dropped.
    pub(super) fn route_window(&mut self, job: &WindowJob) -> Option<Vec<Vec<Pos>>> {
        let route = self.route.as_mut()?;
        let cells: Vec<Pos> = job.robots.iter().map(|r| r.pos).collect();
        let ids: Vec<u32> = job.robots.iter().map(|r| r.id).collect();
        if route.tick != job.start_tick
            || route.ids != ids
            || route.cells() != cells
            || route.statics != job.statics
        {
            self.route = None;
            self.log(
                Level::Info,
                format!("window {}: the robots left the whole plan; windows again", job.window),
            );
            if let Some((_, _, stale)) = &mut self.progress {
                *stale = 0;
            }
            return None;
        }
        let steps = self.settings.commit.max(1);
        let before = route.at.clone();
        let paths = route.plan.steps(&mut route.at, steps);
        route.tick += steps as u64;
        if route.at == before || route.plan.done(&route.at) {
            // Done (or, which a rotation-free plan rules out, stuck): back to windows afterwards.
            self.route = None;
        }
        Some(paths)
    }
}
