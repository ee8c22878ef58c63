//! Receding horizon: plan W steps, commit E, re-plan from the committed cells until all arrive.
//!
//! Robots join the encoding at their `start_time` on the global clock; until then they wait on
//! their start cell (as in the solution format), which is a static obstacle for everyone else.
//! Commits are cut short so a robot always joins at a window boundary. Every window commits
//! either the QUBO's window or the backbone's steps along a complete LaCAM plan (see
//! [`super::window`]); livelock is detected and broken by the backbone (see
//! [`super::backbone`]), so the run ends with every robot on its goal, or with LaCAM's report
//! that no plan exists (or none was found within its budget) once every robot has started.

use super::config::PlannerConfig;
use super::request::{PlanError, WindowRequest, WindowRobot};
use super::window::{DetailedWindowPlan, WindowContext, plan_window_with};
use crate::distance::DistanceCache;
use crate::grid::{Grid, Pos};
use std::collections::HashMap;
use std::time::Instant;

/// A robot of a whole scenario.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct ScenarioRobot {
    pub id: u32,
    pub start: Pos,
    pub goal: Pos,
    /// Global tick at which the robot appears and starts moving.
    pub start_time: u64,
}

/// Totals over a whole receding-horizon run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PlanStats {
    pub windows: usize,
    pub retries: usize,
    pub widenings: usize,
    pub repairs: usize,
    /// Livelocks detected (each hands windows to the backbone until the goal distance falls).
    pub escalations: usize,
    /// Windows that fell back to the prioritised window plan (the backbone's steps were invalid).
    pub classical_windows: usize,
    /// Windows where the QUBO's window was strictly cheaper than the backbone's and committed.
    pub qubo_windows: usize,
    /// Windows that committed the backbone's steps.
    pub backbone_windows: usize,
    /// Of those, windows the livelock detector handed to the backbone (no QUBO run).
    pub forced_backbone_windows: usize,
    /// LaCAM searches (windows whose robots were not on the kept plan).
    pub lacam_runs: usize,
    /// Windows whose backbone steps came from PIBT because LaCAM found no plan.
    pub pibt_windows: usize,
    /// Components where a QUBO sample beat the warm starts.
    pub solver_improved: usize,
    /// Components solved in total.
    pub components: usize,
    pub variables_full: usize,
    pub variables_kept: usize,
    pub variables_in_qubo: usize,
    /// Robot-windows fixed to a classical path already at their own lower bound.
    pub robots_fixed: usize,
    pub variables_aux: usize,
    pub qubo_terms: usize,
    pub solver_ms: f64,
    pub planning_ms: f64,
    /// Wall time of each window, in order.
    pub window_ms: Vec<f64>,
}

impl PlanStats {
    /// Share of the paper's full variable count removed by pruning, in percent.
    pub fn reduction_pct(&self) -> f64 {
        if self.variables_full == 0 {
            return 0.0;
        }
        100.0 * (1.0 - self.variables_kept as f64 / self.variables_full as f64)
    }
}

/// The planned scenario: `paths[r]` for `robots[r]`, all of one length.
#[derive(Clone, Debug)]
pub struct ScenarioPlan {
    pub paths: Vec<Vec<Pos>>,
    pub solved: bool,
    /// Why not, when not solved (LaCAM's report from the configuration where the run stopped).
    pub reason: Option<String>,
    pub stats: PlanStats,
}

/// Plan a whole scenario with the windowed QUBO planner.
pub fn plan_scenario(
    grid: &Grid,
    robots: &[ScenarioRobot],
    cfg: &PlannerConfig,
) -> Result<ScenarioPlan, PlanError> {
    plan_scenario_with(grid, robots, cfg, false, &mut |_, _, _| {})
}

/// [`plan_scenario`], calling `on_window(window_index, robots, plan)` after every window
/// (with the encoded QUBOs when `keep_encodings`).
pub fn plan_scenario_with(
    grid: &Grid,
    robots: &[ScenarioRobot],
    cfg: &PlannerConfig,
    keep_encodings: bool,
    on_window: &mut dyn FnMut(u64, &[WindowRobot], &DetailedWindowPlan),
) -> Result<ScenarioPlan, PlanError> {
    let started = Instant::now();
    let distances = DistanceCache::new();
    let mut paths: Vec<Vec<Pos>> = robots.iter().map(|r| vec![r.start]).collect();
    let mut ctx = WindowContext { keep_encodings, ..WindowContext::default() };
    let mut stats = PlanStats::default();
    let mut tau: u64 = 0;
    let mut solved = false;
    let mut reason = None;
    for window_index in 0u64.. {
        let pos: Vec<Pos> = paths.iter().map(|p| *p.last().unwrap_or(&Pos::new(0, 0))).collect();
        let all_started = robots.iter().all(|r| r.start_time <= tau);
        if all_started && robots.iter().zip(&pos).all(|(r, p)| r.goal == *p) {
            solved = true;
            break;
        }
        let active: Vec<usize> = (0..robots.len()).filter(|&r| robots[r].start_time <= tau).collect();
        let waiting: Vec<Pos> =
            (0..robots.len()).filter(|&r| robots[r].start_time > tau).map(|r| robots[r].start).collect();
        let next_start = robots.iter().map(|r| r.start_time).filter(|&s| s > tau).min();
        park_costs(&mut ctx, robots, &paths, tau);
        let window_robots: Vec<WindowRobot> = active
            .iter()
            .map(|&r| WindowRobot { id: robots[r].id, pos: pos[r], goal: robots[r].goal })
            .collect();
        let req = WindowRequest {
            grid,
            distances: &distances,
            robots: &window_robots,
            static_obstacles: &waiting,
            window_index,
        };
        let step_paths: Vec<Vec<Pos>> = if window_robots.is_empty() {
            Vec::new()
        } else {
            let (step_paths, failure) = window_paths(&req, &ctx, cfg, &mut stats, on_window)?;
            // with every robot started there are no static obstacles: LaCAM's verdict is final
            if let Some(why) = failure
                && waiting.is_empty()
            {
                reason = Some(why);
                break;
            }
            step_paths
        };
        let horizon = step_paths.first().map_or(1, |p| p.len() - 1).max(1);
        let mut commit = cfg.commit.min(horizon);
        if let Some(s) = next_start {
            commit = commit.min((s - tau) as usize).max(1);
        }
        for (k, &r) in active.iter().enumerate() {
            paths[r].extend_from_slice(&step_paths[k][1..=commit]);
        }
        for r in (0..robots.len()).filter(|&r| robots[r].start_time > tau) {
            let here = pos[r];
            paths[r].extend(std::iter::repeat_n(here, commit));
        }
        remember(&mut ctx, grid, &window_robots, &step_paths, commit);
        tau += commit as u64;
        stats.windows += 1;
    }
    let backbone = ctx.backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    stats.escalations = backbone.livelock_breaks();
    stats.lacam_runs = backbone.lacam_runs;
    drop(backbone);
    crate::classical::pad_paths(&mut paths);
    stats.planning_ms = started.elapsed().as_secs_f64() * 1e3;
    Ok(ScenarioPlan { paths, solved, reason, stats })
}

/// One window, with its statistics folded into `stats`; also LaCAM's failure, if it had one.
fn window_paths(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    stats: &mut PlanStats,
    on_window: &mut dyn FnMut(u64, &[WindowRobot], &DetailedWindowPlan),
) -> Result<(Vec<Vec<Pos>>, Option<String>), PlanError> {
    let detailed = plan_window_with(req, ctx, cfg)?;
    let s = &detailed.plan.stats;
    stats.retries += s.retries;
    stats.widenings += s.widenings;
    stats.repairs += s.repairs;
    stats.classical_windows += usize::from(s.classical);
    stats.qubo_windows += usize::from(s.qubo_won);
    stats.backbone_windows += usize::from(s.backbone_committed);
    stats.forced_backbone_windows += usize::from(s.forced_backbone);
    stats.pibt_windows += usize::from(s.pibt_backbone);
    stats.solver_improved += s.solver_improved;
    stats.components += s.components;
    stats.variables_full += s.variables_full;
    stats.variables_kept += s.variables_kept;
    stats.variables_in_qubo += s.variables_in_qubo;
    stats.robots_fixed += s.robots_fixed;
    stats.variables_aux += s.variables_aux;
    stats.qubo_terms += s.qubo_terms;
    stats.solver_ms += s.solver_ms;
    stats.window_ms.push(s.total_ms);
    on_window(req.window_index, req.robots, &detailed);
    let failure = s.backbone_failure.clone();
    Ok((detailed.plan.paths, failure))
}

/// A robot parked on its goal since tick `a` pays `(tau - a) / 2` extra per step off the goal:
/// leaving and coming back (two steps at least) then costs what it adds to the sum of costs.
fn park_costs(ctx: &mut WindowContext, robots: &[ScenarioRobot], paths: &[Vec<Pos>], tau: u64) {
    ctx.off_goal_cost.clear();
    for (robot, path) in robots.iter().zip(paths) {
        if path.last() != Some(&robot.goal) {
            continue;
        }
        let since = path.iter().rposition(|&p| p != robot.goal).map_or(0, |i| i + 1) as u64;
        let since = since.max(robot.start_time);
        ctx.off_goal_cost.insert(robot.id, tau.saturating_sub(since) as f64 / 2.0);
    }
}

/// Store the uncommitted rest of the window (warm start) and the visited cells (history).
fn remember(ctx: &mut WindowContext, grid: &Grid, robots: &[WindowRobot], paths: &[Vec<Pos>], commit: usize) {
    let mut previous = HashMap::new();
    for (robot, path) in robots.iter().zip(paths) {
        previous.insert(robot.id, path[commit..].to_vec());
        let seen = ctx.history.entry(robot.id).or_default();
        seen.extend(path[..=commit].iter().map(|&p| grid.index(p)));
        seen.sort_unstable();
        seen.dedup();
    }
    ctx.previous = previous;
}
