//! The backbone of the windowed planner: a complete plan from the window's configuration to
//! the goals (LaCAM), cached and followed across windows, and the livelock detector that hands
//! windows to it.
//!
//! Every window asks the backbone for its next W steps. They are the QUBO's warm start and the
//! plan the window commits whenever the QUBO's answer is not strictly better (see
//! [`super::window`]). The LaCAM solution is computed from the window's configuration and kept;
//! the next window looks its configuration up among the last window's steps (robots that
//! followed it are found a few steps further on, late ones a few steps behind) and only
//! searches again when the robots left it (the QUBO's window was committed instead), the robot
//! set or goals changed, or the static obstacles did. Static obstacles are walls for the search.
//!
//! Cautious robots (a fleet's: none enters a cell occupied at the tick before) get a
//! rotation-free plan, refined by [`REFINE_ITERATIONS`] of the LNS, and its steps in its order
//! rather than its timing ([`OrderedPlan`]), so the steps they commit are the steps they can
//! carry out and they stay on the plan. For them a QUBO window is committed only with a
//! [`Completion`] that beats the rest of the kept plan ([`Backbone::remaining_cost`]).
//!
//! When LaCAM finds no plan (unsolvable, or out of budget), the backbone steps are W steps of
//! PIBT (each one collision-free on its own), and the outcome says why, so a whole-scenario run
//! can report it.
//!
//! Livelock: the detector sums the robots' goal distances at each window's start. When that sum
//! has not fallen below its best for `livelock_windows` windows, windows are forced onto the
//! backbone (no QUBO) until it does. Following the backbone moves along a complete plan whose
//! end has distance sum 0, so the sum does fall again; each such break lowers the best sum, so
//! there are finitely many of them and a run always terminates.

use super::config::PlannerConfig;
use super::request::WindowRequest;
use crate::checker::check_feasibility;
use crate::classical::ordered::has_rotation;
use crate::classical::pibt::{Adjacency, NONE, Pibt};
use crate::classical::{LacamLimits, LacamResult, OrderedPlan, lacam, path_cost};
use crate::distance::{DistanceCache, DistanceTable, UNREACHABLE};
use crate::grid::{Grid, Pos};
use crate::lns::{Instance, LnsConfig, refine};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where a window's backbone steps came from.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BackboneSource {
    /// The kept LaCAM plan, followed from where the robots stand.
    #[default]
    Cached,
    /// A new LaCAM search from the window's configuration.
    Lacam,
    /// PIBT steps: LaCAM found no plan (see [`BackboneWindow::failure`]).
    Pibt,
}

/// Why LaCAM gave no plan for a window.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BackboneFailure {
    /// No plan exists from this configuration (search space exhausted, or invalid instance).
    Unsolvable(String),
    /// The time budget ran out first.
    GaveUp { nodes: usize, budget: Duration },
}

impl std::fmt::Display for BackboneFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BackboneFailure::Unsolvable(why) => write!(f, "LaCAM: unsolvable: {why}"),
            BackboneFailure::GaveUp { nodes, budget } => {
                write!(f, "LaCAM found no plan within {} ms ({nodes} nodes)", budget.as_millis())
            }
        }
    }
}

/// The backbone's steps for one window: `paths[r]` has `horizon + 1` cells from robot `r`'s
/// current cell, collision-free and clear of the static obstacles.
#[derive(Clone, Debug)]
pub struct BackboneWindow {
    pub paths: Vec<Vec<Pos>>,
    pub source: BackboneSource,
    /// Set when the steps are PIBT's because LaCAM found no plan.
    pub failure: Option<BackboneFailure>,
    /// The livelock detector forced this window onto the backbone.
    pub forced: bool,
}

/// A complete plan from the end of a window's first steps (see [`Backbone::completion`]).
#[derive(Clone, Debug)]
pub struct Completion {
    /// The plan from where the steps end (LaCAM's, refined).
    pub plan: OrderedPlan,
    /// Sum of costs of the steps and this plan joined, carried out in its order.
    pub cost: u64,
}

/// Why the kept plan does not fit a window's robots.
#[derive(Debug)]
enum Miss {
    NoPlan,
    Changed(&'static str),
    /// A robot (id, cell) stands on no cell of its path the robots could have reached.
    OffPath(u32, Pos),
    /// The robots stand where carrying the plan out in its order cannot leave them.
    OutOfOrder,
    /// Robots following the plan's timing stand where none of its last steps left them.
    LeftSteps,
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Miss::NoPlan => write!(f, "no plan kept"),
            Miss::Changed(what) => write!(f, "{what} changed"),
            Miss::OffPath(id, pos) => write!(f, "robot {id} on {pos} is not on its path"),
            Miss::OutOfOrder => write!(f, "the robots left the plan's order"),
            Miss::LeftSteps => write!(f, "the robots left the plan's steps"),
        }
    }
}

/// A LaCAM plan kept for the robots (in request order) it was computed for.
#[derive(Debug)]
struct KeptPlan {
    ids: Vec<u32>,
    goals: Vec<Pos>,
    statics: Vec<Pos>,
    /// The plan, ending on the goals, carried out in its order (robots never follow closely).
    plan: OrderedPlan,
}

/// The livelock detector's memory.
#[derive(Clone, Debug, Default)]
struct Progress {
    /// `(id, goal)` of the robots it tracks; a different set starts it afresh.
    robots: Vec<(u32, Pos)>,
    best: u64,
    stalled: usize,
    forced: bool,
    last_window: Option<u64>,
    breaks: usize,
}

/// The grid with the static obstacles walled in, and its distances.
#[derive(Debug)]
struct Walled {
    statics: Vec<Pos>,
    grid: Grid,
    distances: DistanceCache,
}

/// What the backbone keeps between windows: the LaCAM plan, the walled map and the livelock
/// detector. Cheap to clone (the plan and map are shared).
#[derive(Clone, Debug, Default)]
pub struct Backbone {
    plan: Option<Arc<KeptPlan>>,
    /// The robots' indices on the kept plan at each step of the last window's backbone steps
    /// (where the next window may start).
    progress: Vec<Vec<usize>>,
    walled: Option<Arc<Walled>>,
    livelock: Progress,
    /// LaCAM searches run so far.
    pub lacam_runs: usize,
}

impl Backbone {
    /// Livelocks detected so far (each one forced windows onto the backbone until progress).
    pub fn livelock_breaks(&self) -> usize {
        self.livelock.breaks
    }

    /// Feed the window's start configuration to the livelock detector (once per window index)
    /// and say whether this window must commit the backbone's steps.
    pub fn observe(&mut self, req: &WindowRequest, livelock_windows: usize) -> bool {
        let p = &mut self.livelock;
        if p.last_window == Some(req.window_index) {
            return p.forced;
        }
        p.last_window = Some(req.window_index);
        let robots: Vec<(u32, Pos)> = req.robots.iter().map(|r| (r.id, r.goal)).collect();
        let remaining: u64 = req
            .robots
            .iter()
            .map(|r| {
                let d = req.distances.to_goal(req.grid, r.goal).get(req.grid.index(r.pos));
                if d == UNREACHABLE { 0 } else { u64::from(d) }
            })
            .sum();
        if p.robots != robots {
            *p = Progress {
                robots,
                best: remaining,
                breaks: p.breaks,
                last_window: p.last_window,
                ..Progress::default()
            };
            return false;
        }
        if remaining < p.best {
            p.best = remaining;
            p.stalled = 0;
            p.forced = false;
        } else if !p.forced {
            p.stalled += 1;
            if p.stalled >= livelock_windows.max(1) {
                p.forced = true;
                p.stalled = 0;
                p.breaks += 1;
            }
        }
        p.forced
    }

    /// The backbone's next `horizon` steps for the window's robots. `deadline` bounds a new
    /// LaCAM search (with `cfg.backbone_time_limit`).
    /// With `cautious`, the robots enter no cell that was occupied at the tick before (the
    /// fleet's rule): the plan is rotation-free and its steps are carried out in its order (see
    /// [`OrderedPlan`]); else they follow its timing.
    pub fn window(
        &mut self,
        req: &WindowRequest,
        horizon: usize,
        cfg: &PlannerConfig,
        deadline: Option<Instant>,
        cautious: bool,
    ) -> BackboneWindow {
        let forced = self.livelock.forced && self.livelock.last_window == Some(req.window_index);
        match self.find(req, cautious) {
            Ok(at) => {
                let paths = self.follow(at, horizon, cautious);
                return BackboneWindow { paths, source: BackboneSource::Cached, failure: None, forced };
            }
            Err(why) => tracing::debug!("window {}: LaCAM searches again: {why}", req.window_index),
        }
        let walled = self.map_for(req);
        let (grid, distances) = match walled.as_deref() {
            Some(w) => (&w.grid, &w.distances),
            None => (req.grid, req.distances),
        };
        let starts: Vec<Pos> = req.robots.iter().map(|r| r.pos).collect();
        let goals: Vec<Pos> = req.robots.iter().map(|r| r.goal).collect();
        // Cautious robots carry the plan out in its order (see `follow`): a rotation would
        // stop them.
        let limits = search_limits(cfg, req.window_index, 0x1aca, deadline, !cautious);
        self.lacam_runs += 1;
        let searched = Instant::now();
        let failure = match lacam(grid, distances, &starts, &goals, &limits) {
            LacamResult::Solved(s) => {
                let found = Instant::now();
                let paths = if cautious {
                    refined(grid, distances, &starts, &goals, s.paths, limits.seed, deadline, cfg)
                } else {
                    s.paths
                };
                tracing::debug!(
                    "window {}: LaCAM found a plan in {:.1} ms, refined in {:.1} ms",
                    req.window_index,
                    (found - searched).as_secs_f64() * 1e3,
                    found.elapsed().as_secs_f64() * 1e3
                );
                let kept = KeptPlan {
                    ids: req.robots.iter().map(|r| r.id).collect(),
                    goals,
                    statics: req.static_obstacles.to_vec(),
                    plan: OrderedPlan::new(paths),
                };
                self.plan = Some(Arc::new(kept));
                let paths = self.follow(vec![0; starts.len()], horizon, cautious);
                return BackboneWindow { paths, source: BackboneSource::Lacam, failure: None, forced };
            }
            LacamResult::Unsolvable { reason, .. } => BackboneFailure::Unsolvable(reason),
            LacamResult::GaveUp { nodes } => {
                BackboneFailure::GaveUp { nodes, budget: limits.time_limit.unwrap_or_default() }
            }
        };
        tracing::debug!(
            "window {}: {failure} after {:.1} ms; PIBT steps",
            req.window_index,
            searched.elapsed().as_secs_f64() * 1e3
        );
        self.plan = None;
        self.progress.clear();
        let paths = pibt_steps(req, grid, horizon, cfg.seed);
        BackboneWindow { paths, source: BackboneSource::Pibt, failure: Some(failure), forced }
    }

    /// What is left of the kept plan from where this window starts: its sum of costs as the
    /// robots carry it out in its order (see [`OrderedPlan::executed_costs`]), which a plan
    /// whose robots follow each other closely takes longer to do than its timing says. `None`
    /// when no plan is kept.
    pub fn remaining_cost(&self) -> Option<u64> {
        let kept = self.plan.as_deref()?;
        let at = self.progress.first()?;
        Some(kept.plan.executed_costs(at, &kept.goals)?.iter().sum())
    }

    /// A complete plan that starts with `executed` (the robots' first steps of another window,
    /// every path as long, from the request's cells): LaCAM from where `executed` ends, found
    /// within `deadline`, and the sum of costs of the two joined. `None` when LaCAM finds none.
    pub fn completion(
        &mut self,
        req: &WindowRequest,
        executed: &[Vec<Pos>],
        cfg: &PlannerConfig,
        deadline: Option<Instant>,
    ) -> Option<Completion> {
        let walled = self.map_for(req);
        let (grid, distances) = match walled.as_deref() {
            Some(w) => (&w.grid, &w.distances),
            None => (req.grid, req.distances),
        };
        let starts: Vec<Pos> = executed.iter().map(|p| p.last().copied()).collect::<Option<_>>()?;
        let goals: Vec<Pos> = req.robots.iter().map(|r| r.goal).collect();
        let limits = search_limits(cfg, req.window_index, 0xc0de, deadline, false);
        self.lacam_runs += 1;
        let LacamResult::Solved(s) = lacam(grid, distances, &starts, &goals, &limits) else { return None };
        let paths = refined(grid, distances, &starts, &goals, s.paths, limits.seed, deadline, cfg);
        let plan = OrderedPlan::new(paths);
        let rest = plan.executed_costs(&vec![0; goals.len()], &goals)?;
        let steps = executed.first().map_or(0, |p| p.len() as u64 - 1);
        let cost = executed
            .iter()
            .zip(&rest)
            .zip(&goals)
            .map(|((done, &rest), &g)| if rest > 0 { steps + rest } else { path_cost(done, g) })
            .sum();
        Some(Completion { plan, cost })
    }

    /// Keep `completion` as the plan, for robots that will stand on its first cells when the
    /// next window starts.
    pub fn adopt(&mut self, req: &WindowRequest, completion: Completion) {
        self.plan = Some(Arc::new(KeptPlan {
            ids: req.robots.iter().map(|r| r.id).collect(),
            goals: req.robots.iter().map(|r| r.goal).collect(),
            statics: req.static_obstacles.to_vec(),
            plan: completion.plan,
        }));
        self.progress = vec![vec![0; req.robots.len()]];
    }

    /// `horizon` steps of the kept plan from the indices `at`, carried out in its order
    /// (`cautious`) or in its timing, remembering the indices after each step for the next
    /// window.
    fn follow(&mut self, mut at: Vec<usize>, horizon: usize, cautious: bool) -> Vec<Vec<Pos>> {
        let Some(kept) = self.plan.clone() else { return Vec::new() };
        let mut paths: Vec<Vec<Pos>> = (0..at.len()).map(|r| vec![kept.plan.cell(r, at[r])]).collect();
        self.progress.clear();
        self.progress.push(at.clone());
        for _ in 0..horizon {
            if cautious {
                kept.plan.tick(&mut at);
            } else {
                at.iter_mut().for_each(|i| *i += 1);
            }
            for (r, path) in paths.iter_mut().enumerate() {
                path.push(kept.plan.cell(r, at[r]));
            }
            self.progress.push(at.clone());
        }
        paths
    }

    /// The robots' indices on the kept plan where every robot of `req` stands now, if the plan
    /// is for these robots, goals and static obstacles and the robots stand where one of the
    /// last window's steps left them (they followed the backbone), or where some of them,
    /// late, waited on the way (`cautious` robots, which carry the plan out in its order: see
    /// [`OrderedPlan::reachable`]).
    ///
    /// A cautious robot a step short of its path's first cell gets that step back: the window
    /// the plan was made for was planned from where it was predicted to be, and its agent did
    /// not make that step (it waited for a peer that might still be there). The kept plan then
    /// starts one step earlier, with that step for such robots and a wait for every other one.
    /// None of those cells may be a first cell of the plan: a robot would then wait there for
    /// another that waits for it.
    fn find(&mut self, req: &WindowRequest, cautious: bool) -> Result<Vec<usize>, Miss> {
        let kept = self.plan.as_deref().ok_or(Miss::NoPlan)?;
        let same = kept.ids.len() == req.robots.len()
            && req
                .robots
                .iter()
                .zip(kept.ids.iter().zip(&kept.goals))
                .all(|(r, (&id, &g))| r.id == id && r.goal == g);
        if !same {
            return Err(Miss::Changed("the robots or their goals"));
        }
        if kept.statics != req.static_obstacles {
            return Err(Miss::Changed("the static obstacles"));
        }
        let matches =
            |at: &&Vec<usize>| req.robots.iter().enumerate().all(|(r, w)| kept.plan.cell(r, at[r]) == w.pos);
        if let Some(at) = self.progress.iter().rev().find(matches) {
            return Ok(at.clone());
        }
        if !cautious {
            return Err(Miss::LeftSteps);
        }
        // Some robots are behind the steps (a late robot waits, and so do the robots the plan
        // sends through its cell after it): each is looked up on its own path, no further on
        // than the last window's steps took it, and the plan is followed from there when
        // carrying it out in its order can leave the robots so.
        let furthest = self.progress.last().ok_or(Miss::NoPlan)?;
        let firsts: Vec<Pos> = (0..kept.plan.len()).map(|r| kept.plan.cell(r, 0)).collect();
        let mut at = Vec::with_capacity(req.robots.len());
        let mut back: Vec<Option<Pos>> = vec![None; req.robots.len()];
        for (r, w) in req.robots.iter().enumerate() {
            match kept.plan.index_at(r, w.pos, furthest[r]) {
                Some(i) => at.push(i),
                None if w.pos.manhattan(firsts[r]) == 1 && !firsts.contains(&w.pos) => back[r] = Some(w.pos),
                None => return Err(Miss::OffPath(w.id, w.pos)),
            }
        }
        if back.iter().all(Option::is_none) {
            return if kept.plan.reachable(&at) { Ok(at) } else { Err(Miss::OutOfOrder) };
        }
        // On the plan one step longer: a robot given its step back at its start, every other
        // one a step further on.
        let mut on_track = at.into_iter();
        let at: Vec<usize> =
            back.iter().map(|b| if b.is_some() { 0 } else { on_track.next().map_or(0, |i| i + 1) }).collect();
        let paths: Vec<Vec<Pos>> = kept
            .plan
            .paths()
            .iter()
            .zip(&back)
            .map(|(p, b)| b.or_else(|| p.first().copied()).into_iter().chain(p.iter().copied()).collect())
            .collect();
        let plan = OrderedPlan::new(paths);
        if !plan.reachable(&at) {
            return Err(Miss::OutOfOrder);
        }
        self.plan = Some(Arc::new(KeptPlan {
            ids: kept.ids.clone(),
            goals: kept.goals.clone(),
            statics: kept.statics.clone(),
            plan,
        }));
        Ok(at)
    }

    /// The grid with static obstacles walled in (kept while they stay the same) and its
    /// distances; `None` when there are none (the request's own grid is used).
    fn map_for(&mut self, req: &WindowRequest) -> Option<Arc<Walled>> {
        if req.static_obstacles.is_empty() {
            return None;
        }
        if let Some(w) = &self.walled
            && w.statics == req.static_obstacles
        {
            return Some(w.clone());
        }
        let mut grid = req.grid.clone();
        for &p in req.static_obstacles {
            if grid.in_bounds(p) {
                grid.set_free(p, false);
            }
        }
        let w = Arc::new(Walled {
            statics: req.static_obstacles.to_vec(),
            grid,
            distances: DistanceCache::new(),
        });
        self.walled = Some(w.clone());
        Some(w)
    }
}

/// A LaCAM search's limits for window `window` (its seed salted by `salt`): the backbone's
/// time limit, cut to `deadline`.
fn search_limits(
    cfg: &PlannerConfig,
    window: u64,
    salt: u64,
    deadline: Option<Instant>,
    rotations: bool,
) -> LacamLimits {
    let mut budget = cfg.backbone_time_limit;
    if let Some(d) = deadline {
        budget = budget.min(d.saturating_duration_since(Instant::now()));
    }
    LacamLimits {
        time_limit: Some(budget),
        max_nodes: None,
        seed: super::window::mix(cfg.seed, window, salt),
        swap: true,
        rotations,
    }
}

/// LNS iterations spent improving each new plan of cautious robots (fewer when the window's
/// budget runs out first). Cautious robots follow the kept plan far more than the QUBO's
/// windows (see [`Backbone::completion`]), so its quality is the fleet's.
pub const REFINE_ITERATIONS: usize = 100;

/// `paths` (a LaCAM plan) improved by [`REFINE_ITERATIONS`] iterations of the LNS, within
/// `deadline` and the backbone's time limit; the plan itself when the refined one has a
/// rotation (which cautious robots cannot carry out) or fails the checker.
#[allow(clippy::too_many_arguments)]
fn refined(
    grid: &Grid,
    distances: &DistanceCache,
    starts: &[Pos],
    goals: &[Pos],
    paths: Vec<Vec<Pos>>,
    seed: u64,
    deadline: Option<Instant>,
    cfg: &PlannerConfig,
) -> Vec<Vec<Pos>> {
    let limit = Instant::now() + cfg.backbone_time_limit;
    let deadline = deadline.map_or(limit, |d| d.min(limit));
    let inst = Instance { grid, distances, starts, goals, start_times: &[] };
    let lns = LnsConfig { seed, max_iterations: Some(REFINE_ITERATIONS), ..LnsConfig::default() };
    let (better, _) = refine(&inst, &paths, &lns, deadline);
    let checked = Instant::now();
    let keep = has_rotation(grid, &better) || !check_feasibility(grid, starts, goals, &better).feasible;
    tracing::debug!("refined plan checked in {:.1} ms", checked.elapsed().as_secs_f64() * 1e3);
    if keep {
        return paths;
    }
    better
}

/// `horizon` PIBT steps from the request's configuration on `grid` (static obstacles walled
/// in), guided by the request's distances; a step PIBT cannot complete is a wait for everyone.
fn pibt_steps(req: &WindowRequest, grid: &Grid, horizon: usize, seed: u64) -> Vec<Vec<Pos>> {
    let n = req.robots.len();
    let adj = Adjacency::new(grid);
    let dist: Vec<Arc<DistanceTable>> =
        req.robots.iter().map(|r| req.distances.to_goal(req.grid, r.goal)).collect();
    let goals: Vec<u32> = req.robots.iter().map(|r| req.grid.index(r.goal) as u32).collect();
    let mut pibt = Pibt::new(grid, &adj, &dist, &goals);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(super::window::mix(seed, req.window_index, 0x9b17));
    let mut config: Vec<u32> = req.robots.iter().map(|r| req.grid.index(r.pos) as u32).collect();
    let mut priority: Vec<f32> =
        (0..n).map(|r| dist[r].get(config[r] as usize).min(1 << 20) as f32 / (n.max(1) as f32)).collect();
    let mut paths: Vec<Vec<Pos>> = req.robots.iter().map(|r| vec![r.pos]).collect();
    let mut next = vec![NONE; n];
    for _ in 0..horizon {
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by(|&a, &b| priority[b as usize].total_cmp(&priority[a as usize]).then(a.cmp(&b)));
        next.fill(NONE);
        if !pibt.step(&config, &mut next, &order, &mut rng) {
            next.copy_from_slice(&config);
        }
        config.copy_from_slice(&next);
        for r in 0..n {
            priority[r] = if config[r] == goals[r] { priority[r].fract() } else { priority[r] + 1.0 };
            paths[r].push(grid.pos(config[r] as usize));
        }
    }
    paths
}
