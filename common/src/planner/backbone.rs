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
use super::seed::mix;
use crate::checker::check_feasibility;
use crate::classical::ordered::has_rotation;
use crate::classical::pibt::{Adjacency, NONE, Pibt};
use crate::classical::{LacamLimits, LacamResult, OrderedPlan, lacam, path_cost};
use crate::distance::{DistanceCache, DistanceTable, UNREACHABLE};
use crate::grid::{Grid, Pos};
use crate::lns::astar::{Query as SippQuery, Searcher};
use crate::lns::table::PathTable;
use crate::lns::{Instance, LnsConfig, Rules, refine};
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
    /// The kept plan repaired: the robots that left it re-planned, the rest kept.
    Repaired,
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

impl Miss {
    /// Whether a repair may fit the kept plan again (not when the static obstacles changed
    /// or no plan is kept).
    fn repairable(&self) -> bool {
        match self {
            Miss::Changed(what) => !what.contains("static"),
            Miss::NoPlan => false,
            _ => true,
        }
    }

    /// The cause's index in [`LivingStats::replans`] (see [`REPLAN_CAUSES`]).
    fn cause(&self) -> usize {
        match self {
            Miss::NoPlan => 0,
            Miss::Changed(_) => 1,
            Miss::OffPath(..) => 2,
            Miss::OutOfOrder => 3,
            Miss::LeftSteps => 4,
        }
    }
}

/// Why the kept plan was searched for again, as [`LivingStats::replans`] counts them: no plan
/// kept (the start, a restart, LaCAM failed before), the robots, goals or static obstacles
/// changed (a robot joined, left or rejoined from fallback), a robot off its path (it waited on
/// a blocker or was moved), the robots out of the plan's order (a late robot passed), robots
/// off the last window's steps (plans followed in their timing).
pub const REPLAN_CAUSES: [&str; 5] = ["no_plan", "changed", "off_path", "out_of_order", "left_steps"];

/// What the living plan did: its first sum of costs, what refinement took off it, and why it was
/// searched for again.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LivingStats {
    /// Sum of costs of the first kept plan, carried out in its order (`None`: none yet).
    pub soc_start: Option<u64>,
    /// Sum of costs of the kept plan as it last changed, carried out in its order from where
    /// it began (after refinements: the first plan less what they removed).
    pub soc_end: Option<u64>,
    /// Refined plans adopted, and refinements dropped because the robots had moved past
    /// where they began (or the plan had been searched for again).
    pub adopted: u64,
    pub dropped: u64,
    /// Sum of costs removed by adopted refinements, and the part their QUBO moves removed.
    pub improved_soc: u64,
    pub qubo_improved_soc: u64,
    /// LaCAM searches for a new kept plan, by cause (see [`REPLAN_CAUSES`]).
    pub replans: [u64; 5],
    /// Repairs of the kept plan by cause (see [`REPLAN_CAUSES`]), and the robots re-planned.
    pub repairs: [u64; 5],
    pub repaired_robots: u64,
    /// Sum of costs the selection QUBO removed from repairs' prioritised paths, deciding the
    /// re-planned robots together.
    pub repair_qubo_soc: u64,
}

/// A stretch of the kept plan handed to the refiner: the plan carried out in its order from
/// `lead` ticks past the last window's start, as a timed plan in which no robot follows
/// another (see [`Backbone::living_job`]).
#[derive(Clone, Debug)]
pub struct LivingJob {
    plan: Arc<KeptPlan>,
    /// The robots' indices on the kept plan where the stretch begins.
    at: Vec<usize>,
    walled: Option<Arc<Walled>>,
    pub starts: Vec<Pos>,
    pub goals: Vec<Pos>,
    /// The stretch, tick by tick, every path as long (at least one cell).
    pub paths: Vec<Vec<Pos>>,
}

impl LivingJob {
    /// The map the stretch lies on: `grid` with the plan's static obstacles walled in.
    pub fn map<'a>(&'a self, grid: &'a Grid, distances: &'a DistanceCache) -> (&'a Grid, &'a DistanceCache) {
        match self.walled.as_deref() {
            Some(w) => (&w.grid, &w.distances),
            None => (grid, distances),
        }
    }

    /// Sum of costs of the stretch.
    pub fn soc(&self) -> u64 {
        self.paths.iter().zip(&self.goals).map(|(p, &g)| path_cost(p, g)).sum()
    }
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
    living: LivingStats,
    /// Repair the kept plan when some robots left it (re-plan only them, the rest as
    /// obstacles in time) before searching for a new one (cautious robots only).
    pub repair: bool,
    /// The window of the last search that ran past its window's deadline (see
    /// [`FIRST_SEARCH_LIMIT`]) and still found nothing.
    long_search_failed: Option<u64>,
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
        let had_plan = self.plan.is_some();
        match self.find(req, cautious) {
            Ok(at) => {
                let paths = self.follow(at, horizon, cautious);
                return BackboneWindow { paths, source: BackboneSource::Cached, failure: None, forced };
            }
            Err(why) => {
                if self.repair
                    && cautious
                    && why.repairable()
                    && let Some(repaired) = self.repaired(req, cfg, deadline, &why)
                {
                    tracing::debug!("window {}: repaired {repaired} robots: {why}", req.window_index);
                    self.living.repairs[why.cause()] += 1;
                    self.living.repaired_robots += repaired as u64;
                    self.note_new_plan();
                    let paths = self.follow(vec![0; req.robots.len()], horizon, cautious);
                    return BackboneWindow { paths, source: BackboneSource::Repaired, failure: None, forced };
                }
                tracing::debug!("window {}: LaCAM searches again: {why}", req.window_index);
                self.living.replans[why.cause()] += 1;
            }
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
        // With no plan kept (the first window, a restarted coordinator, or after a search
        // that failed) the search may run past the window's deadline: the window is then
        // dropped and the robots wait where they are, so the plan found still fits the next
        // window. Cut at every deadline instead, a search that needs a little more than one
        // window's budget (hundreds of robots on a loaded machine) never finishes, and the
        // fleet moves by PIBT's steps for good.
        // A long search that found nothing is not tried again for a while: the fleet moves by
        // PIBT's steps meanwhile instead of waiting on searches that fail.
        let may_search_long = !had_plan
            && self.long_search_failed.is_none_or(|w| req.window_index >= w + LONG_SEARCH_RETRY_WINDOWS);
        let search_deadline = match deadline {
            Some(d) if may_search_long => Some(d.max(Instant::now() + FIRST_SEARCH_LIMIT)),
            d => d,
        };
        let limits = search_limits(cfg, req.window_index, 0x1aca, search_deadline, !cautious);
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
                self.note_new_plan();
                let paths = self.follow(vec![0; starts.len()], horizon, cautious);
                return BackboneWindow { paths, source: BackboneSource::Lacam, failure: None, forced };
            }
            LacamResult::Unsolvable { reason, .. } => BackboneFailure::Unsolvable(reason),
            LacamResult::GaveUp { nodes } => {
                BackboneFailure::GaveUp { nodes, budget: limits.time_limit.unwrap_or_default() }
            }
        };
        if search_deadline != deadline {
            self.long_search_failed = Some(req.window_index);
        }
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

    /// Whether a plan is kept.
    pub fn has_plan(&self) -> bool {
        self.plan.is_some()
    }

    /// Forget the steps the last window took along the kept plan, which were not published
    /// (a warm-up): a refinement may then change the plan from its very start.
    pub fn forget_steps(&mut self) {
        self.progress.truncate(1);
    }

    /// What the living plan did so far.
    pub fn living_stats(&self) -> &LivingStats {
        &self.living
    }

    /// The kept plan's sum of costs carried out in its order from its start: the first one
    /// is the living plan's start, every one its latest.
    fn note_new_plan(&mut self) {
        let Some(kept) = self.plan.as_deref() else { return };
        let Some(costs) = kept.plan.executed_costs(&vec![0; kept.plan.len()], &kept.goals) else { return };
        let soc = costs.iter().sum();
        self.living.soc_start.get_or_insert(soc);
        self.living.soc_end = Some(soc);
    }

    /// The stretch of the kept plan from `lead` ticks past the start of the last window's
    /// steps (carried out in its order), for the refiner: `None` when no plan is kept or the
    /// robots would stop short of their goals on it.
    pub fn living_job(&self, lead: usize) -> Option<LivingJob> {
        let kept = self.plan.clone()?;
        let mut at = self.progress.first()?.clone();
        for _ in 0..lead {
            if !kept.plan.tick(&mut at) {
                break;
            }
        }
        let paths = kept.plan.carried_out(&at)?;
        let starts = paths.iter().map(|p| p[0]).collect();
        Some(LivingJob {
            walled: if kept.statics.is_empty() { None } else { self.walled.clone() },
            goals: kept.goals.clone(),
            plan: kept,
            at,
            starts,
            paths,
        })
    }

    /// Take `refined` (a checked plan from `job.starts` to its goals under the fleet's rules,
    /// cheaper than the job's stretch) into the kept plan: the kept plan as the robots carry
    /// it out from the last window's start up to where the job began, then `refined`. Only
    /// while the plan is the one the job was cut from and the last window's steps end no later
    /// than where the job began (the robots may already be on their way along them); else the
    /// refinement is dropped. `qubo_gain`: the part of the gain the QUBO's moves made.
    pub fn adopt_refined(&mut self, job: &LivingJob, refined: &[Vec<Pos>], qubo_gain: u64) -> bool {
        let taken = self.splice(job, refined);
        match taken {
            Some((plan, steps)) => {
                let gain = job.soc().saturating_sub(
                    refined.iter().zip(&job.goals).map(|(p, &g)| path_cost(p, g)).sum::<u64>(),
                );
                let n = plan.len();
                self.plan = Some(Arc::new(KeptPlan {
                    ids: job.plan.ids.clone(),
                    goals: job.plan.goals.clone(),
                    statics: job.plan.statics.clone(),
                    plan,
                }));
                // the last window's steps are the first ones of the new plan, tick for tick
                self.progress = (0..steps).map(|k| vec![k; n]).collect();
                self.living.adopted += 1;
                self.living.improved_soc += gain;
                self.living.qubo_improved_soc += qubo_gain.min(gain);
                self.living.soc_end = self.living.soc_end.map(|s| s.saturating_sub(gain));
                true
            }
            None => {
                self.living.dropped += 1;
                false
            }
        }
    }

    /// The spliced plan of [`Backbone::adopt_refined`] and the number of the last window's
    /// steps it starts with, or `None` when the job no longer fits.
    fn splice(&self, job: &LivingJob, refined: &[Vec<Pos>]) -> Option<(OrderedPlan, usize)> {
        let kept = self.plan.as_deref()?;
        if !std::ptr::eq(kept, job.plan.as_ref()) || refined.len() != job.starts.len() {
            return None;
        }
        let mut at = self.progress.first()?.clone();
        let mut prefix: Vec<Vec<Pos>> = (0..at.len()).map(|r| vec![kept.plan.cell(r, at[r])]).collect();
        // the job began at most `lead` ticks past a start of the last window's steps
        let bound = self.progress.len() + job.paths.first().map_or(0, Vec::len) + 1;
        while at != job.at {
            if prefix[0].len() > bound || !kept.plan.tick(&mut at) {
                return None;
            }
            for (r, p) in prefix.iter_mut().enumerate() {
                p.push(kept.plan.cell(r, at[r]));
            }
        }
        if prefix.first().map_or(0, Vec::len) < self.progress.len() {
            return None;
        }
        let paths: Vec<Vec<Pos>> = prefix
            .into_iter()
            .zip(refined)
            .map(|(mut p, tail)| {
                p.extend(tail.iter().skip(1));
                p
            })
            .collect();
        Some((OrderedPlan::new(paths), self.progress.len()))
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

    /// Repair the kept plan for the request's robots, which left it (`why`): the robots still
    /// on their paths, with the same goals and in the plan's order, go on along the kept plan
    /// carried out in its order (no robot following another); the others (off their paths,
    /// out of order, new, or with new goals) are re-planned one by one by SIPP under the
    /// fleet's rules, with the rest as obstacles in time. Kept as the new plan when it passes
    /// the checker with no robot following another; returns the number of robots re-planned.
    /// `None` when some robot finds no path, or the repair would re-plan most of the fleet (a
    /// new LaCAM plan is then cheaper and better).
    fn repaired(
        &mut self,
        req: &WindowRequest,
        cfg: &PlannerConfig,
        deadline: Option<Instant>,
        why: &Miss,
    ) -> Option<usize> {
        let kept = self.plan.clone()?;
        let furthest = self.progress.last()?.clone();
        let walled = self.map_for(req);
        let (grid, distances) = match walled.as_deref() {
            Some(w) => (&w.grid, &w.distances),
            None => (req.grid, req.distances),
        };
        // per request robot: its robot on the kept plan and its index there, when on its path
        let mut on: Vec<Option<(usize, usize)>> = req
            .robots
            .iter()
            .map(|w| {
                let k = kept.ids.iter().position(|&id| id == w.id)?;
                if kept.goals[k] != w.goal {
                    return None;
                }
                kept.plan.index_at(k, w.pos, furthest.get(k).copied().unwrap_or(0)).map(|i| (k, i))
            })
            .collect();
        let keep_order = |on: &[Option<(usize, usize)>]| -> (OrderedPlan, Vec<usize>, Vec<usize>) {
            let members: Vec<usize> = (0..on.len()).filter(|&i| on[i].is_some()).collect();
            let paths: Vec<Vec<Pos>> =
                members.iter().filter_map(|&i| on[i]).map(|(k, _)| kept.plan.paths()[k].clone()).collect();
            let at: Vec<usize> = members.iter().filter_map(|&i| on[i]).map(|(_, idx)| idx).collect();
            (OrderedPlan::new(paths), at, members)
        };
        let n = req.robots.len();
        let adj = Adjacency::new(grid);
        let mut searcher = Searcher::default();
        let limit = deadline.unwrap_or_else(|| Instant::now() + cfg.backbone_time_limit);
        let mut timed: Vec<Vec<Pos>> = vec![Vec::new(); n];
        let mut off: Vec<usize> = Vec::new();
        // A robot that finds no path has robots of the rest in its way: those that pass its
        // cell within the next two windows are re-planned with it on the next attempt.
        let mut planned = false;
        for _attempt in 0..REPAIR_ATTEMPTS {
            // robots out of the order of the rest are re-planned too (the order of what is
            // left is taken again, twice at most)
            let (mut rest, mut at, mut members) = keep_order(&on);
            for _ in 0..2 {
                let late = rest.out_of_order(&at);
                if late.is_empty() {
                    break;
                }
                for l in late {
                    on[members[l]] = None;
                }
                (rest, at, members) = keep_order(&on);
            }
            off = (0..n).filter(|&i| on[i].is_none()).collect();
            if off.is_empty() || !rest.reachable(&at) || off.len() * 2 > n {
                break;
            }
            let rest_paths = rest.carried_out(&at)?;
            timed = vec![Vec::new(); n];
            for (m, path) in members.iter().zip(rest_paths) {
                timed[*m] = path;
            }
            let mut table = PathTable::no_following(grid.cell_count());
            for &m in &members {
                let g = req.robots[m].goal;
                let cost = path_cost(&timed[m], g) as usize;
                let cells: Vec<u32> =
                    timed[m][..=cost.min(timed[m].len() - 1)].iter().map(|&p| grid.index(p) as u32).collect();
                table.add(m as u32, &cells, true);
            }
            // the robots still to be planned hold their cells meanwhile, so the first ones
            // planned do not run into them at once (the ticks nobody else has: the table
            // keeps one robot per cell and tick)
            let held: Vec<Vec<u32>> = off
                .iter()
                .map(|&r| {
                    let c = grid.index(req.robots[r].pos) as u32;
                    let free = |t: u32| table.at(c, t) == NONE;
                    let ticks = if free(0) { if free(1) { 2 } else { 1 } } else { 0 };
                    vec![c; ticks]
                })
                .collect();
            for (&r, h) in off.iter().zip(&held) {
                table.add(r as u32, h, false);
            }
            let mut stuck = None;
            for (&r, h) in off.iter().zip(&held) {
                table.remove(r as u32, h);
                let robot = &req.robots[r];
                let dist = distances.to_goal(grid, robot.goal);
                let found = searcher.plan_sipp(&SippQuery {
                    table: &table,
                    adj: &adj,
                    dist: &dist,
                    start: grid.index(robot.pos) as u32,
                    goal: grid.index(robot.goal) as u32,
                    t0: 0,
                    max_expansions: 8 * grid.free_count() + 10_000,
                    deadline: Some(limit),
                });
                let Some(found) = found else {
                    stuck = Some(r);
                    break;
                };
                table.add(r as u32, &found, true);
                timed[r] = found.iter().map(|&c| grid.pos(c as usize)).collect();
            }
            let Some(r) = stuck else {
                planned = true;
                break;
            };
            if Instant::now() >= limit {
                break;
            }
            let cell = req.robots[r].pos;
            let in_way: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&m| timed[m].iter().take(2 * cfg.window + 2).any(|&p| p == cell))
                .collect();
            if in_way.is_empty() {
                break;
            }
            for m in in_way {
                on[m] = None;
            }
        }
        if !planned {
            tracing::debug!(
                "window {}: no repair for {why}: {} robots off the plan",
                req.window_index,
                off.len()
            );
            return None;
        }
        crate::classical::pad_paths(&mut timed);
        let starts: Vec<Pos> = req.robots.iter().map(|r| r.pos).collect();
        let goals: Vec<Pos> = req.robots.iter().map(|r| r.goal).collect();
        let inst = Instance { grid, distances, starts: &starts, goals: &goals, start_times: &[] };
        let (timed, qubo_gain) = jointly_repaired(&inst, timed, &off, cfg.seed, req.window_index, limit);
        let report = check_feasibility(grid, &starts, &goals, &timed);
        if !report.feasible || !crate::checker::following(&timed).is_empty() {
            tracing::warn!("window {}: repaired plan rejected: {}", req.window_index, report.summary(3));
            return None;
        }
        self.plan = Some(Arc::new(KeptPlan {
            ids: req.robots.iter().map(|r| r.id).collect(),
            goals,
            statics: req.static_obstacles.to_vec(),
            plan: OrderedPlan::new(timed),
        }));
        self.living.repair_qubo_soc += qubo_gain;
        Some(off.len())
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

/// The re-planned robots `off` of a repaired plan `timed` decided again together: their
/// prioritised paths (each planned with the earlier ones fixed) are the selection QUBO's
/// starting choice, beside other priority orders and each one's shortest path, with every
/// other robot an obstacle in time. Returns the plan (never costlier, under the fleet's rules)
/// and the sum of costs the QUBO removed.
fn jointly_repaired(
    inst: &Instance,
    timed: Vec<Vec<Pos>>,
    off: &[usize],
    seed: u64,
    window_index: u64,
    deadline: Instant,
) -> (Vec<Vec<Pos>>, u64) {
    if off.len() < 2 {
        return (timed, 0);
    }
    let cfg = LnsConfig {
        seed: mix(seed, window_index, 0x7265_7061_6972),
        rules: Rules::NoFollowing,
        pp_orders: 2,
        shortest_candidates: true,
        focus: off.to_vec(),
        max_iterations: Some(off.len().div_ceil(JOINT_REPAIR_GROUP)),
        group_sizes: vec![JOINT_REPAIR_GROUP],
        ..LnsConfig::default()
    };
    let (paths, stats) = refine(inst, &timed, &cfg, deadline);
    if stats.soc_final >= stats.soc_first {
        return (timed, 0);
    }
    (paths, stats.qubo_improved_soc)
}

/// The least time a LaCAM search gets when no plan is kept, whatever the window's deadline.
pub const FIRST_SEARCH_LIMIT: Duration = Duration::from_secs(2);

/// Windows after a long search that failed before the next may run (see
/// [`FIRST_SEARCH_LIMIT`]).
pub const LONG_SEARCH_RETRY_WINDOWS: u64 = 10;

/// Robots of a repair decided by one selection QUBO (a repair of more is decided in groups).
const JOINT_REPAIR_GROUP: usize = 16;

/// Attempts of a repair, each re-planning the robots that found no path on the previous one
/// together with those of the rest in their way.
const REPAIR_ATTEMPTS: usize = 6;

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
        seed: mix(cfg.seed, window, salt),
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
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix(seed, req.window_index, 0x9b17));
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
