//! One planning window for many robots: backbone steps, prune, decompose, solve, decode,
//! validate, repair, and the choice between the QUBO's window and the backbone's.
//!
//! The pipeline per window:
//! 1. the backbone (see [`super::backbone`]) gives the window's next W steps along a complete
//!    LaCAM plan; when the livelock detector has handed the window to the backbone, those steps
//!    are the plan and the QUBO is skipped,
//! 2. otherwise the backbone steps are the warm start: their cells are added to the robots'
//!    pruned domains, so a valid state always exists in the encoding (with `warm_start` off,
//!    each robot's greedy path inside its domain is the start state), and robots whose backbone
//!    path already meets their own lower bound are fixed to it,
//! 3. the others are split into independent components (see [`super::decompose`]), each encoded
//!    as its own QUBO and solved in parallel; results are merged in component order, so they do
//!    not depend on the thread count,
//! 4. the merged window is checked; on failure it is re-solved with another seed and stronger
//!    penalties, then with a wider slack, then the offending robots are repaired with
//!    space-time A*,
//! 5. commit rule: the QUBO's window is committed only when it is valid and strictly cheaper
//!    than the backbone's by the window cost (per robot: the steps of the window it spends off
//!    its goal, each weighted by its parking cost, plus its goal distance at the window's end;
//!    summed over robots, which is what the QUBO's objective measures); otherwise, on ties too,
//!    the backbone's steps are committed, so the robots keep following the complete plan.
//!    For cautious robots ([`WindowContext::cautious`], a fleet's) the QUBO's window must also
//!    hold up beyond the window: a complete plan from where its committed steps end must cost
//!    less, carried out in its order, than the rest of the kept plan; it then becomes the kept
//!    plan. No invalid window is returned.

use super::backbone::{Backbone, BackboneSource, BackboneWindow};
use super::classical_window::classical_paths;
use super::config::{PenaltyPreset, PlannerConfig};
use super::decompose::components;
use super::repair::repair_offenders;
use super::request::{PlanError, WindowPlan, WindowRequest, WindowStats, checked, validate_request};
use super::seed::mix;
use super::solve::{ComponentInput, ComponentResult, paths_valid, solve_component, window_report_ok};
use crate::checker::check_window_with_static;
use crate::classical::ordered::without_following;
use crate::distance::{DistanceTable, UNREACHABLE};
use crate::grid::{CellId, Pos};
use crate::mapf::{DomainLimits, EncodeRobot, EncodedWindow, Penalties, RobotDomain, robot_domain};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Extra knowledge the receding horizon passes between windows.
#[derive(Clone, Debug, Default)]
pub struct WindowContext {
    /// Cells each robot (by id) visited in earlier windows (softened backtracking).
    pub history: HashMap<u32, Vec<CellId>>,
    /// The previous window's plan by robot id, already shifted by the committed steps.
    pub previous: HashMap<u32, Vec<Pos>>,
    /// Extra cost per step off the goal for robots (by id) parked on their goals, typically half
    /// the time they have been parked (see [`crate::mapf::EncodeRobot::off_goal_cost`]).
    pub off_goal_cost: HashMap<u32, f64>,
    /// Keep every component's encoded QUBO in the result (for `--export-qubo`).
    pub keep_encodings: bool,
    /// The backbone's kept plan and livelock detector, shared by the windows of one run.
    pub backbone: Arc<Mutex<Backbone>>,
    /// The robots carry windows out cautiously, as a fleet's do: none enters a cell that was
    /// occupied at the tick before, so one planned in right behind another waits a tick. The
    /// backbone's plan is then rotation-free and followed in its order, and the QUBO's window
    /// is committed only when a complete plan from where its first steps end costs less than
    /// the rest of the kept plan (see the commit rule above).
    pub cautious: bool,
    /// Robots that left the backbone's kept plan are re-planned alone, with the rest as
    /// obstacles in time, before LaCAM searches for a new plan for everyone (the living plan's
    /// repair; cautious robots only).
    pub repair: bool,
    /// Set by the caller once it has given up on this window (it ran past its deadline and
    /// another window was committed in its place): the window then skips its remaining QUBO
    /// attempts and its completion search, and never replaces the kept plan, which must stay
    /// the plan of the window committed. A window's own flag: give each window a new one (a
    /// clone of the context shares it).
    pub abandoned: Arc<AtomicBool>,
    /// What the rolling planner keeps between windows (see [`super::rolling`]).
    pub rolling: Arc<Mutex<super::rolling::RollingMemory>>,
}

impl WindowContext {
    fn is_abandoned(&self) -> bool {
        self.abandoned.load(Ordering::Relaxed)
    }
}

/// A window plan together with the QUBOs it was solved from (when asked for).
#[derive(Clone, Debug)]
pub struct DetailedWindowPlan {
    pub plan: WindowPlan,
    /// `(robot indices of the component, encoded QUBO)`.
    pub encodings: Vec<(Vec<usize>, EncodedWindow)>,
}

/// Plan one window with the QUBO; the returned paths are validated.
pub fn plan_window(req: &WindowRequest, cfg: &PlannerConfig) -> Result<WindowPlan, PlanError> {
    plan_window_with(req, &WindowContext::default(), cfg).map(|d| d.plan)
}

/// [`plan_window`] with history, a previous plan to warm-start from, the backbone kept across
/// windows, and optional encodings. The stages of the module's pipeline, in order.
pub fn plan_window_with(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
) -> Result<DetailedWindowPlan, PlanError> {
    let started = Instant::now();
    validate_request(req)?;
    check_config(cfg)?;
    let deadline = cfg.time_budget.map(|b| started + b);
    let backbone = backbone_window(req, ctx, cfg, deadline);
    let mut stats = backbone_stats(&backbone);
    if backbone.forced {
        return commit_backbone(req, ctx, cfg, backbone, stats, started);
    }
    let setup = WindowSetup::new(req, ctx, cfg, &backbone, &mut stats);
    let solved = solve_attempts(req, ctx, cfg, &setup, deadline, &mut stats);
    let qubo_paths = valid_or_repaired(req, cfg, solved.paths, solved.valid, &mut stats);
    let committed = commit_choice(req, ctx, cfg, &setup, qubo_paths, deadline, &mut stats);
    stats.total_ms = started.elapsed().as_secs_f64() * 1e3;
    let plan = checked(req, cfg, WindowPlan { paths: committed, stats })?;
    Ok(DetailedWindowPlan { plan, encodings: solved.encodings })
}

/// What every attempt at a window's QUBO starts from: the robots' goal tables and starts, the
/// two warm starts (the backbone's steps, the prioritised window plan), the previous window's
/// plan and the robots' history, and the robots fixed to the cheaper warm start.
struct WindowSetup {
    tables: Vec<Arc<DistanceTable>>,
    starts: Vec<CellId>,
    backbone_cells: Vec<Vec<CellId>>,
    /// Empty without `warm_start`.
    prioritised: Vec<Vec<CellId>>,
    /// The prioritised plan is the reference robots are fixed to (else the backbone's).
    prioritised_is_reference: bool,
    previous: Option<Vec<Vec<CellId>>>,
    history: Vec<Vec<CellId>>,
    off_goal: Vec<f64>,
    base: Penalties,
    blocked: HashSet<CellId>,
    fixed: Vec<bool>,
    /// `(step, cell)` and `(step, from, to)` of the fixed robots.
    fixed_cells: HashSet<(usize, CellId)>,
    fixed_moves: HashSet<(usize, CellId, CellId)>,
}

impl WindowSetup {
    fn new(
        req: &WindowRequest,
        ctx: &WindowContext,
        cfg: &PlannerConfig,
        backbone: &BackboneWindow,
        stats: &mut WindowStats,
    ) -> Self {
        let w = cfg.window;
        let n = req.robots.len();
        let grid = req.grid;
        let tables: Vec<Arc<DistanceTable>> =
            req.robots.iter().map(|r| req.distances.to_goal(grid, r.goal)).collect();
        let starts: Vec<CellId> = req.robots.iter().map(|r| grid.index(r.pos)).collect();
        let (backbone_cells, classical_used) = valid_backbone_cells(req, backbone, w);
        stats.classical = classical_used;
        // the prioritised window plan is a second warm start; the cheaper of the two is the
        // reference robots are fixed to (the backbone on ties)
        let prioritised: Vec<Vec<CellId>> = if cfg.warm_start {
            classical_paths(req, w).iter().map(|p| p.iter().map(|&c| grid.index(c)).collect()).collect()
        } else {
            Vec::new()
        };
        let previous = previous_paths(req, ctx, w);
        let history: Vec<Vec<CellId>> =
            req.robots.iter().map(|r| ctx.history.get(&r.id).cloned().unwrap_or_default()).collect();
        let off_goal = off_goal_costs(req, ctx);
        stats.variables_full = grid.cell_count() * w * n;
        let base = match cfg.penalties {
            PenaltyPreset::Qfleet => Penalties::qfleet(),
            PenaltyPreset::Paper => Penalties::paper(),
        };
        let blocked: HashSet<CellId> =
            req.static_obstacles.iter().filter(|p| grid.in_bounds(**p)).map(|&p| grid.index(p)).collect();
        let prioritised_is_reference = !prioritised.is_empty()
            && window_cost(&prioritised, &tables, &off_goal)
                < window_cost(&backbone_cells, &tables, &off_goal) - 1e-9
            && paths_valid(grid, &prioritised, req.static_obstacles);
        let reference = if prioritised_is_reference { &prioritised } else { &backbone_cells };
        let fixed = fixed_robots(req, &tables, reference, &off_goal, cfg);
        stats.robots_fixed = fixed.iter().filter(|f| **f).count();
        let fixed_cells: HashSet<(usize, CellId)> = (0..n)
            .filter(|&r| fixed[r])
            .flat_map(|r| reference[r].iter().enumerate().skip(1).map(|(t, &c)| (t, c)).collect::<Vec<_>>())
            .collect();
        let fixed_moves: HashSet<(usize, CellId, CellId)> = (0..n)
            .filter(|&r| fixed[r])
            .flat_map(|r| {
                reference[r].windows(2).enumerate().map(|(t, m)| (t, m[0], m[1])).collect::<Vec<_>>()
            })
            .collect();
        WindowSetup {
            tables,
            starts,
            backbone_cells,
            prioritised,
            prioritised_is_reference,
            previous,
            history,
            off_goal,
            base,
            blocked,
            fixed,
            fixed_cells,
            fixed_moves,
        }
    }

    /// The warm start the fixed robots keep to.
    fn reference(&self) -> &[Vec<CellId>] {
        if self.prioritised_is_reference { &self.prioritised } else { &self.backbone_cells }
    }

    /// The other warm start.
    fn other_warm_start(&self) -> &[Vec<CellId>] {
        if self.prioritised_is_reference { &self.backbone_cells } else { &self.prioritised }
    }

    /// A move from `a` to `b` at step `t` that swaps with a fixed robot.
    fn forbidden(&self, t: usize, a: CellId, b: CellId) -> bool {
        a != b && self.fixed_moves.contains(&(t, b, a))
    }
}

/// The QUBO's window after its attempts: the merged paths, whether they are valid, and the
/// encodings of the last attempt.
struct Solved {
    paths: Vec<Vec<CellId>>,
    valid: bool,
    encodings: Vec<(Vec<usize>, EncodedWindow)>,
}

/// Solve the window's QUBO until its merged paths are valid: each attempt with stronger
/// penalties and another seed, the last with a widened slack; stopped by the deadline or when
/// the window is abandoned.
fn solve_attempts(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    setup: &WindowSetup,
    deadline: Option<Instant>,
    stats: &mut WindowStats,
) -> Solved {
    let (w, n, grid) = (cfg.window, req.robots.len(), req.grid);
    let mut slack = cfg.slack;
    let mut solved = Solved { paths: Vec::new(), valid: false, encodings: Vec::new() };
    let attempts = cfg.max_tries.max(1) + 1; // the last attempt runs with a widened slack
    for attempt in 0..attempts {
        if attempt + 1 == attempts {
            slack += cfg.slack.max(1) * 2;
            stats.widenings += 1;
        }
        if attempt > 0 {
            stats.retries += 1;
        }
        let limits = DomainLimits { window: w, slack };
        if attempt == 0 {
            stats.variables_kept = (0..n)
                .map(|r| {
                    robot_domain(grid, &setup.tables[r], setup.starts[r], limits, |_, c| {
                        setup.blocked.contains(&c)
                    })
                    .variable_count()
                })
                .sum();
        }
        let free: Vec<usize> = (0..n).filter(|&r| !setup.fixed[r]).collect();
        let domains = free_domains(setup, grid, &free, limits, cfg.warm_start);
        stats.variables_in_qubo = domains.iter().map(RobotDomain::variable_count).sum();
        let groups: Vec<Vec<usize>> = components(&domains, grid.cell_count());
        stats.components = groups.len();
        let penalties = setup.base.strengthened(2f64.powi(attempt as i32));
        let seed = mix(cfg.seed, req.window_index, attempt as u64);
        let results: Vec<ComponentResult> = groups
            .par_iter()
            .map(|group| {
                // `group` indexes the free robots (and their domains); `robots` the fleet
                let robots: Vec<EncodeRobot> = group
                    .iter()
                    .map(|&k| EncodeRobot {
                        domain: &domains[k],
                        to_goal: &setup.tables[free[k]],
                        history: &setup.history[free[k]],
                        off_goal_cost: setup.off_goal[free[k]],
                    })
                    .collect();
                let group: Vec<usize> = group.iter().map(|&k| free[k]).collect();
                let group_starts: Vec<CellId> = group.iter().map(|&r| setup.starts[r]).collect();
                let warm = warm_starts(setup, grid, &group, &free, &domains, cfg.warm_start);
                let forbidden = |t: usize, a: CellId, b: CellId| setup.forbidden(t, a, b);
                let input = ComponentInput {
                    grid,
                    robots: &robots,
                    starts: &group_starts,
                    warm: &warm,
                    static_obstacles: req.static_obstacles,
                    penalties,
                    seed: mix(seed, group[0] as u64, req.robots[group[0]].id as u64),
                    keep_encoding: ctx.keep_encodings,
                    forbidden: &forbidden,
                    fixed_cells: &setup.fixed_cells,
                };
                solve_component(&input, cfg, deadline)
            })
            .collect();
        solved.paths =
            (0..n).map(|r| if setup.fixed[r] { setup.reference()[r].clone() } else { Vec::new() }).collect();
        if attempt == 0 {
            stats.variables_aux = results.iter().map(|r| r.aux_vars).sum();
            stats.qubo_terms = results.iter().map(|r| r.terms).sum();
        }
        stats.solver_ms += results.iter().map(|r| r.solver_ms).sum::<f64>();
        stats.solver_improved += results.iter().filter(|r| r.solver_won).count();
        solved.encodings.clear();
        for (group, result) in groups.iter().zip(results) {
            let group: Vec<usize> = group.iter().map(|&k| free[k]).collect();
            for (k, &r) in group.iter().enumerate() {
                solved.paths[r] =
                    result.paths.get(k).cloned().unwrap_or_else(|| vec![setup.starts[r]; w + 1]);
            }
            if let Some(enc) = result.encoded {
                solved.encodings.push((group, enc));
            }
        }
        solved.valid = window_report_ok(grid, &to_pos(req, &solved.paths), req.static_obstacles);
        if solved.valid || deadline.is_some_and(|d| Instant::now() >= d) || ctx.is_abandoned() {
            break;
        }
    }
    solved
}

/// The pruned domain of each free robot, clear of static obstacles and the fixed robots'
/// cells, with both warm starts' paths added (`warm_start`).
fn free_domains(
    setup: &WindowSetup,
    grid: &crate::grid::Grid,
    free: &[usize],
    limits: DomainLimits,
    warm_start: bool,
) -> Vec<RobotDomain> {
    free.iter()
        .map(|&r| {
            let taken =
                |t: usize, c: CellId| setup.blocked.contains(&c) || setup.fixed_cells.contains(&(t, c));
            let mut d = robot_domain(grid, &setup.tables[r], setup.starts[r], limits, taken);
            if warm_start {
                d.include_path(&setup.backbone_cells[r]);
                d.include_path(&setup.prioritised[r]);
            }
            d
        })
        .collect()
}

/// The warm starts of one component's robots (`group`, robot indices): the reference and the
/// other warm start, the previous window's plan; without `warm_start`, each robot's greedy
/// path in its domain (others ignored), a cheap start state for the reads and, when it is
/// valid, a candidate.
fn warm_starts(
    setup: &WindowSetup,
    grid: &crate::grid::Grid,
    group: &[usize],
    free: &[usize],
    domains: &[RobotDomain],
    warm_start: bool,
) -> Vec<Vec<Vec<CellId>>> {
    let mut warm = Vec::new();
    if warm_start {
        warm.push(group.iter().map(|&r| setup.reference()[r].clone()).collect());
        warm.push(group.iter().map(|&r| setup.other_warm_start()[r].clone()).collect());
    }
    if let Some(prev) = &setup.previous {
        warm.push(group.iter().map(|&r| prev[r].clone()).collect());
    }
    if !warm_start {
        let greedy: Option<Vec<Vec<CellId>>> = group
            .iter()
            .map(|&r| domains[free.iter().position(|&f| f == r)?].greedy_path(grid, &setup.tables[r]))
            .collect();
        warm.extend(greedy);
    }
    warm
}

/// The QUBO's window as positions if valid, else with its offending robots repaired by
/// space-time A* (`None` when that fails too).
fn valid_or_repaired(
    req: &WindowRequest,
    cfg: &PlannerConfig,
    paths: Vec<Vec<CellId>>,
    valid: bool,
    stats: &mut WindowStats,
) -> Option<Vec<Vec<Pos>>> {
    let pos_paths = to_pos(req, &paths);
    if valid {
        return Some(pos_paths);
    }
    let report = check_window_with_static(req.grid, &pos_paths, req.static_obstacles);
    let offenders: Vec<usize> = report.violations.iter().flat_map(|v| v.robots.iter().copied()).collect();
    repair_offenders(req, &pos_paths, &offenders, cfg.window).map(|(repaired, count)| {
        stats.repairs += count;
        repaired
    })
}

/// The commit rule: the QUBO's window when it is strictly cheaper than the backbone's steps
/// (and, for cautious robots, holds up beyond the window), else the backbone's.
fn commit_choice(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    setup: &WindowSetup,
    qubo_paths: Option<Vec<Vec<Pos>>>,
    deadline: Option<Instant>,
    stats: &mut WindowStats,
) -> Vec<Vec<Pos>> {
    let backbone_cost = window_cost(&setup.backbone_cells, &setup.tables, &setup.off_goal);
    stats.backbone_cost = backbone_cost;
    stats.committed_cost = backbone_cost;
    let committed: Vec<Vec<Pos>> = to_pos(req, &setup.backbone_cells);
    let Some(q) = qubo_paths.filter(|q| *q != committed) else { return committed };
    let cells: Vec<Vec<CellId>> = q.iter().map(|p| p.iter().map(|&c| req.grid.index(c)).collect()).collect();
    let cost = window_cost(&cells, &setup.tables, &setup.off_goal);
    if cost < backbone_cost - 1e-9 && (!ctx.cautious || lasts(req, ctx, cfg, &q, deadline)) {
        stats.qubo_won = true;
        stats.backbone_committed = false;
        stats.committed_cost = cost;
        return q;
    }
    committed
}

/// Whether the QUBO's window `q` holds up beyond the window, for cautious robots: a complete
/// plan from where its first `commit` steps (carried out cautiously) end must cost less than
/// the rest of the kept plan. Then that plan becomes the kept one. When neither exists (LaCAM
/// found no plan for either), the window cost decides alone. This makes the cost of what is
/// left fall with every QUBO window committed, so the QUBO cannot undo the backbone's progress
/// window after window.
fn lasts(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    q: &[Vec<Pos>],
    deadline: Option<Instant>,
) -> bool {
    if ctx.is_abandoned() {
        return false;
    }
    let executed = without_following(q, cfg.commit.clamp(1, cfg.window));
    let mut state = ctx.backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let kept = state.remaining_cost();
    match state.completion(req, &executed, cfg, deadline) {
        // Checked again under the lock, where the caller's fallback waits for it.
        _ if ctx.is_abandoned() => false,
        Some(c) if kept.is_none_or(|k| c.cost < k) => {
            state.adopt(req, c);
            true
        }
        Some(_) => false,
        None => kept.is_none(),
    }
}

/// Plan one window with the backbone's steps only (no QUBO): what the coordinator commits when
/// the QUBO misses its deadline or fails. Uses and updates the kept plan of `ctx` and feeds the
/// livelock detector (once per window index, so the QUBO's window of the same index gets the
/// same verdict: see `forced_backbone`). Validated.
pub fn plan_window_backbone(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
) -> Result<WindowPlan, PlanError> {
    let started = Instant::now();
    validate_request(req)?;
    check_config(cfg)?;
    let deadline = cfg.time_budget.map(|b| started + b);
    let backbone = backbone_window(req, ctx, cfg, deadline);
    let stats = backbone_stats(&backbone);
    commit_backbone(req, ctx, cfg, backbone, stats, started).map(|d| d.plan)
}

/// The backbone's steps for this window from the context's kept state, with the livelock
/// detector fed this window's start (once per window index).
fn backbone_window(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    deadline: Option<Instant>,
) -> BackboneWindow {
    let mut state = ctx.backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    state.observe(req, cfg.livelock_windows);
    state.repair = ctx.repair;
    state.window(req, cfg.window, cfg, deadline, ctx.cautious)
}

fn backbone_stats(b: &BackboneWindow) -> WindowStats {
    WindowStats {
        backbone_committed: true,
        forced_backbone: b.forced,
        lacam_run: matches!(b.source, BackboneSource::Lacam | BackboneSource::Pibt),
        pibt_backbone: b.source == BackboneSource::Pibt,
        backbone_failure: b.failure.as_ref().map(ToString::to_string),
        ..WindowStats::default()
    }
}

/// Commit the backbone's steps (the prioritised window plan if they are not valid, which a
/// correct backbone never gives).
fn commit_backbone(
    req: &WindowRequest,
    ctx: &WindowContext,
    cfg: &PlannerConfig,
    backbone: BackboneWindow,
    mut stats: WindowStats,
    started: Instant,
) -> Result<DetailedWindowPlan, PlanError> {
    let (cells, classical) = valid_backbone_cells(req, &backbone, cfg.window);
    stats.classical = classical;
    let tables: Vec<Arc<DistanceTable>> =
        req.robots.iter().map(|r| req.distances.to_goal(req.grid, r.goal)).collect();
    stats.backbone_cost = window_cost(&cells, &tables, &off_goal_costs(req, ctx));
    stats.committed_cost = stats.backbone_cost;
    stats.total_ms = started.elapsed().as_secs_f64() * 1e3;
    let plan = checked(req, cfg, WindowPlan { paths: to_pos(req, &cells), stats })?;
    Ok(DetailedWindowPlan { plan, encodings: Vec::new() })
}

/// Extra cost per step off the goal of robots parked on their goals (0 for the others).
fn off_goal_costs(req: &WindowRequest, ctx: &WindowContext) -> Vec<f64> {
    req.robots
        .iter()
        .map(|r| if r.pos == r.goal { ctx.off_goal_cost.get(&r.id).copied().unwrap_or(0.0) } else { 0.0 })
        .collect()
}

/// The backbone's window as cells when it is a valid window of the right shape, else the
/// prioritised window plan (`true`).
fn valid_backbone_cells(req: &WindowRequest, b: &BackboneWindow, w: usize) -> (Vec<Vec<CellId>>, bool) {
    let shaped = b.paths.len() == req.robots.len()
        && b.paths.iter().zip(req.robots).all(|(p, r)| p.len() == w + 1 && p[0] == r.pos);
    let paths = if shaped && window_report_ok(req.grid, &b.paths, req.static_obstacles) {
        (b.paths.clone(), false)
    } else {
        tracing::warn!("window {}: backbone steps rejected, using the prioritised window", req.window_index);
        (classical_paths(req, w), true)
    };
    (paths.0.iter().map(|p| p.iter().map(|&c| req.grid.index(c)).collect()).collect(), paths.1)
}

/// The window cost of the commit rule, summed over robots: the steps after the first cell
/// spent off the goal (each `1 + off_goal[r]`), plus the goal distance of the last cell.
pub(crate) fn window_cost(paths: &[Vec<CellId>], tables: &[Arc<DistanceTable>], off_goal: &[f64]) -> f64 {
    paths
        .iter()
        .enumerate()
        .map(|(r, path)| {
            let goal = tables[r].target();
            let extra = off_goal.get(r).copied().unwrap_or(0.0);
            let steps: f64 = path.iter().skip(1).map(|&c| if c == goal { 0.0 } else { 1.0 + extra }).sum();
            let end = path.last().map_or(0, |&c| tables[r].get(c));
            steps + if end == UNREACHABLE { 0.0 } else { f64::from(end) }
        })
        .sum()
}

/// Robots whose backbone window path already costs their own lower bound (the best they could
/// do alone) are fixed to it; only the others go into the QUBO, around the fixed ones. This is
/// the planner's variable-fixing pre-processing; the backbone's steps stay a candidate, so the
/// result is never worse than them.
fn fixed_robots(
    req: &WindowRequest,
    tables: &[Arc<DistanceTable>],
    backbone: &[Vec<CellId>],
    off_goal: &[f64],
    cfg: &PlannerConfig,
) -> Vec<bool> {
    if !cfg.warm_start || !cfg.focus {
        return vec![false; req.robots.len()];
    }
    (0..req.robots.len())
        .map(|r| {
            let goal = tables[r].target();
            let path = &backbone[r];
            let start_dist = tables[r].get(path[0]) as usize;
            let w = path.len() - 1;
            let cost: f64 =
                path.iter().skip(1).map(|&c| if c == goal { 0.0 } else { 1.0 + off_goal[r] }).sum::<f64>()
                    + f64::from(tables[r].get(path[w]));
            let lower = if start_dist == 0 {
                0
            } else if start_dist <= w {
                start_dist - 1
            } else {
                start_dist
            };
            cost <= lower as f64 + 1e-9
        })
        .collect()
}

/// The previous plan shifted by the committed steps, padded by waiting, as cells per robot;
/// `None` unless every robot has one that starts at its current cell.
fn previous_paths(req: &WindowRequest, ctx: &WindowContext, w: usize) -> Option<Vec<Vec<CellId>>> {
    req.robots
        .iter()
        .map(|r| {
            let prev = ctx.previous.get(&r.id)?;
            (prev.first() == Some(&r.pos)).then(|| {
                let mut cells: Vec<CellId> = prev.iter().take(w + 1).map(|&p| req.grid.index(p)).collect();
                let last = *cells.last().unwrap_or(&req.grid.index(r.pos));
                cells.resize(w + 1, last);
                cells
            })
        })
        .collect()
}

fn to_pos(req: &WindowRequest, paths: &[Vec<CellId>]) -> Vec<Vec<Pos>> {
    paths.iter().map(|p| p.iter().map(|&c| req.grid.pos(c)).collect()).collect()
}

fn check_config(cfg: &PlannerConfig) -> Result<(), PlanError> {
    if cfg.window == 0 {
        return Err(PlanError::Config("window must be at least 1 step".into()));
    }
    if cfg.commit == 0 || cfg.commit > cfg.window {
        return Err(PlanError::Config(format!(
            "commit must be between 1 and the window ({}), got {}",
            cfg.window, cfg.commit
        )));
    }
    Ok(())
}
