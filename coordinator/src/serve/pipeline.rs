//! Planning one window off the event loop, against a deadline, with the backbone as safety net.
//!
//! Every window first takes the backbone's next steps along a complete LaCAM plan (kept across
//! windows, with the livelock detector, in the planner's shared memory) on a blocking thread.
//! The QUBO planner then runs on another, with a time budget taken from the time left before
//! the window must be published, and its window is committed only when it is strictly cheaper.
//! If the QUBO planner misses the deadline or fails, the backbone's steps already in hand are
//! committed instead (counted as a fallback window). Whatever comes back is checked once more
//! before it may be published: right length, right first cells, and the window checker.
//! [`WindowPlanner::plan`] is the async form the Zenoh driver uses; [`WindowPlanner::plan_blocking`]
//! plans in the calling thread with no time budget (deterministic; the simulator uses it).
//!
//! With [`FleetPlanner::Rolling`] a window is planned afresh from where the robots are, by PIBT
//! steps under the fleet's rules ([`qfleet_common::planner::rolling`]): no backbone, no search.
//!
//! With [`FleetPlanner::Living`] a window is only the backbone's next steps (a lookup along the
//! kept plan, LaCAM again when the robots left it), and the kept plan is the living plan: a
//! [`LivingRefiner`] thread refines it between and during windows under the fleet's rules
//! (see [`qfleet_common::planner::living`]); in [`WindowPlanner::plan_blocking`] one
//! refinement step of [`SIM_REFINE_ITERATIONS`] runs before each window instead.

use qfleet_common::checker::check_window_with_static;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::lns::LnsConfig;
use qfleet_common::planner::living::{LivingConfig, StepOutcome, no_deadline, refine_once};
use qfleet_common::planner::{
    LivingStats, PlanError, PlannerConfig, WindowContext, WindowPlan, WindowRequest, WindowRobot,
    plan_window_backbone, plan_window_classical, plan_window_rolling, plan_window_with,
};
use qfleet_common::scenario::FleetPlanner;
use qfleet_net::clock::Timebase;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One window to plan.
#[derive(Clone, Debug)]
pub struct WindowJob {
    pub window: u64,
    pub start_tick: u64,
    /// Robots in id order, at their predicted cells at `start_tick`.
    pub robots: Vec<WindowRobot>,
    /// Cells of stopped robots.
    pub statics: Vec<Pos>,
    /// When the plan must be ready (machine time, see [`Timebase`]).
    pub deadline: Duration,
}

/// What came of a window.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub job: WindowJob,
    /// Validated paths, one per robot of the job (`None` when nothing valid was found).
    pub paths: Option<Vec<Vec<Pos>>>,
    pub missed_deadline: bool,
    /// The fallback planned the window: the backbone's steps for the QUBO planner, the
    /// prioritised window plan for the classical one.
    pub classical: bool,
    /// The QUBO's window beat the backbone's steps and was committed.
    pub qubo_won: bool,
    /// The livelock detector handed the window to the backbone.
    pub forced_backbone: bool,
    /// The robots were not on the backbone's kept plan: LaCAM searched again.
    pub lacam_run: bool,
    /// LaCAM found no plan: the backbone's steps were PIBT's.
    pub pibt_backbone: bool,
    pub repairs: u64,
    pub invalid_rejected: bool,
    pub error: Option<String>,
}

impl Outcome {
    /// The outcome of `job` before anything is planned: no paths, nothing happened.
    pub(crate) fn new(job: WindowJob) -> Self {
        Outcome {
            job,
            paths: None,
            missed_deadline: false,
            classical: false,
            qubo_won: false,
            forced_backbone: false,
            lacam_run: false,
            pibt_backbone: false,
            repairs: 0,
            invalid_rejected: false,
            error: None,
        }
    }
}

/// The planners and what they share across windows.
#[derive(Clone)]
pub struct WindowPlanner {
    pub grid: Arc<Grid>,
    pub distances: Arc<DistanceCache>,
    pub cfg: PlannerConfig,
    pub kind: FleetPlanner,
    /// The map with stopped robots walled in (for the last set of them), and the window context
    /// every window shares: the backbone's kept plan and the livelock detector.
    pub walled: Arc<Mutex<PlannerMemory>>,
    /// The clock deadlines are read on.
    pub time: Timebase,
}

/// What the planner keeps between windows.
#[derive(Default)]
pub struct PlannerMemory {
    walled: Option<WalledMap>,
    context: WindowContext,
}

/// The grid with some cells turned into walls, and BFS distances on it.
pub struct WalledMap {
    walls: Vec<Pos>,
    grid: Arc<Grid>,
    distances: Arc<DistanceCache>,
}

/// Time kept back from the QUBO budget for the fallback and publishing.
const RESERVE: Duration = Duration::from_millis(3);

/// Least budget of the backbone's LaCAM search when the robots left the kept plan, even with
/// the deadline passed (PIBT steps are used when it finds nothing in time).
const FALLBACK_FLOOR: Duration = Duration::from_millis(2);

impl WindowPlanner {
    /// Plan the window of `robots` (in id order, on their cells) once before the run and drop
    /// the result: the backbone's LaCAM plan is then kept for the first window, and the solver
    /// threads and caches are warm when the first deadline runs.
    ///
    /// Each of its two passes is bounded by `budget`: unbounded, a 200-robot fleet's warm-up
    /// took half a minute and a 100-robot one 0.8 s on a loaded machine, and a restarted
    /// coordinator's robots wait in fallback for all of it (its plan from the scenario's starts
    /// is of no use to them, only the warm threads are). A LaCAM plan it does not finish in
    /// time is searched for by the first window, within that window's budget.
    pub fn warm_up(&self, robots: &[WindowRobot], budget: Duration) {
        if robots.is_empty() || matches!(self.kind, FleetPlanner::Classical | FleetPlanner::Rolling) {
            return;
        }
        let job = WindowJob {
            window: 0,
            start_tick: 0,
            robots: robots.to_vec(),
            statics: Vec::new(),
            deadline: Duration::ZERO,
        };
        let (grid, distances, context) = self.map_for(&job);
        let req = WindowRequest {
            grid: &grid,
            distances: &distances,
            robots: &job.robots,
            static_obstacles: &[],
            window_index: 0,
        };
        let cfg = PlannerConfig { time_budget: Some(budget), ..self.cfg.clone() };
        let started = std::time::Instant::now();
        if self.kind == FleetPlanner::Living {
            // the living plan's first solution, refined from its start for the second pass
            match Step::Backbone.run(&req, &context, &cfg) {
                Ok(_) => {
                    let step = self.first_refinement(&LnsConfig::default(), Instant::now() + budget);
                    tracing::debug!("living plan warm-up: {step:?}");
                }
                Err(e) => tracing::warn!("planner warm-up failed: {e}"),
            }
            return;
        }
        // a fresh context for the QUBO pass, so the livelock detector does not see this window
        let qubo = Step::Qubo.run(&req, &WindowContext::default(), &cfg);
        let qubo_ms = started.elapsed().as_secs_f64() * 1e3;
        let backbone = Step::Backbone.run(&req, &context, &cfg);
        let total_ms = started.elapsed().as_secs_f64() * 1e3;
        tracing::debug!(
            "planner warm-up of {} robots: {total_ms:.0} ms (QUBO {qubo_ms:.0} ms, backbone {:.0} ms)",
            robots.len(),
            total_ms - qubo_ms
        );
        if let Err(e) = qubo.and(backbone) {
            tracing::warn!("planner warm-up failed: {e}");
        }
    }

    /// Plan `job`: the backbone's steps first, then the QUBO against them with what is left of
    /// the budget, then the final check.
    ///
    /// The backbone's steps are cheap while the robots keep to the kept plan, and once they are
    /// in hand a QUBO that misses its deadline costs nothing more: they are committed at once.
    /// (Planned after the QUBO gave up, they waited for the backbone's lock, which the QUBO's
    /// thread may hold in its completion search until its next deadline check; on a loaded
    /// machine that put windows past half a tick.)
    pub async fn plan(&self, job: WindowJob) -> Outcome {
        let mut out = Outcome::new(job);
        let alone = match self.kind {
            FleetPlanner::Classical => Some((Step::Classical, "fallback")),
            FleetPlanner::Rolling => Some((Step::Rolling, "rolling")),
            _ => None,
        };
        if let Some((step, what)) = alone {
            out.classical = step == Step::Classical;
            let result = match self.solve(&out.job, step, None, Arc::default()).await {
                Ok(plan) => Some(plan),
                Err(e) => {
                    out.error = Some(format!("{what} window {}: {e}", out.job.window));
                    None
                }
            };
            return self.finish(out, result);
        }
        let budget = self.time_left(&out.job).max(FALLBACK_FLOOR);
        match self.solve(&out.job, Step::Backbone, Some(budget), Arc::default()).await {
            Ok(backbone) if self.kind == FleetPlanner::Living => self.finish(out, Some(backbone)),
            Ok(backbone) => self.qubo_against(out, backbone).await,
            Err(e) => {
                out.error = Some(format!("backbone window {}: {e}", out.job.window));
                out.classical = true;
                self.finish(out, None)
            }
        }
    }

    /// The QUBO's window against the backbone's steps in hand, with the time left: those steps
    /// when the QUBO misses its deadline, fails, or is not to run (the livelock detector handed
    /// the window to the backbone).
    async fn qubo_against(&self, mut out: Outcome, backbone: WindowPlan) -> Outcome {
        if backbone.stats.forced_backbone {
            return self.finish(out, Some(backbone));
        }
        let budget = self.time_left(&out.job);
        if budget < RESERVE {
            out.missed_deadline = true;
            out.classical = true;
            return self.finish(out, Some(backbone));
        }
        // Given up at the deadline, the QUBO's thread runs on (a thread cannot be stopped) but
        // ends at its next check, and leaves the kept plan alone for the backbone's steps
        // committed in its place.
        let abandoned = Arc::new(AtomicBool::new(false));
        let qubo = tokio::time::timeout(
            budget + RESERVE / 2,
            self.solve(&out.job, Step::Qubo, Some(budget), abandoned.clone()),
        )
        .await;
        let lacam_run = backbone.stats.lacam_run;
        let mut plan = match qubo {
            Ok(Ok(plan)) => plan,
            Ok(Err(e)) => {
                out.error = Some(format!("QUBO window {}: {e}", out.job.window));
                out.classical = true;
                backbone
            }
            Err(_) => {
                abandoned.store(true, Ordering::Relaxed);
                out.missed_deadline = true;
                out.classical = true;
                backbone
            }
        };
        plan.stats.lacam_run |= lacam_run;
        self.finish(out, Some(plan))
    }

    /// Time left for planning before `job`'s deadline, less what publishing needs.
    fn time_left(&self, job: &WindowJob) -> Duration {
        job.deadline.saturating_sub(self.time.now()).saturating_sub(RESERVE)
    }

    /// Plan `job` in this thread with no time budget: the chosen planner, the fallback if it
    /// fails, then the final check.
    pub fn plan_blocking(&self, job: WindowJob) -> Outcome {
        let mut out = Outcome::new(job);
        let mut result = None;
        if self.kind == FleetPlanner::Living {
            if !self.backbone().lock().is_ok_and(|b| b.has_plan()) {
                // the first solution, refined from its start before its first steps leave
                if let Err(e) = self.solve_here(&out.job, Step::Backbone, None) {
                    out.error = Some(format!("backbone window {}: {e}", out.job.window));
                    return self.finish(out, None);
                }
                let lns = LnsConfig { max_iterations: Some(SIM_FIRST_ITERATIONS), ..LnsConfig::default() };
                self.first_refinement(&lns, no_deadline());
            }
            let lns = LnsConfig { max_iterations: Some(SIM_REFINE_ITERATIONS), ..LnsConfig::default() };
            self.refine_step(&lns, out.job.window, 0, no_deadline());
            match self.solve_here(&out.job, Step::Backbone, None) {
                Ok(plan) => result = Some(plan),
                Err(e) => out.error = Some(format!("backbone window {}: {e}", out.job.window)),
            }
            return self.finish(out, result);
        }
        let first = match self.kind {
            FleetPlanner::Qubo => Some((Step::Qubo, "QUBO")),
            FleetPlanner::Rolling => Some((Step::Rolling, "rolling")),
            _ => None,
        };
        if let Some((step, what)) = first {
            match self.solve_here(&out.job, step, None) {
                Ok(plan) => result = Some(plan),
                Err(e) => out.error = Some(format!("{what} window {}: {e}", out.job.window)),
            }
        }
        if result.is_none() {
            out.classical = true;
            let step = if self.kind == FleetPlanner::Qubo { Step::Backbone } else { Step::Classical };
            match self.solve_here(&out.job, step, None) {
                Ok(plan) => result = Some(plan),
                Err(e) => out.error = Some(format!("fallback window {}: {e}", out.job.window)),
            }
        }
        self.finish(out, result)
    }

    /// The backbone the windows share.
    fn backbone(&self) -> Arc<Mutex<qfleet_common::planner::Backbone>> {
        let memory = self.walled.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        memory.context.backbone.clone()
    }

    /// Refine the kept plan just made (whose first steps were not published) from its start.
    fn first_refinement(&self, lns: &LnsConfig, deadline: Instant) -> StepOutcome {
        let backbone = self.backbone();
        backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).forget_steps();
        let cfg = LivingConfig { lead: 0, lns: LnsConfig { seed: self.cfg.seed, ..lns.clone() } };
        refine_once(&backbone, &self.grid, &self.distances, &cfg, deadline)
    }

    /// One refinement step of the living plan (see [`refine_once`]), seeded by `round`, on a
    /// stretch that begins `windows_ahead` commits past the window after the last one planned.
    fn refine_step(
        &self,
        lns: &LnsConfig,
        round: u64,
        windows_ahead: usize,
        deadline: Instant,
    ) -> StepOutcome {
        let backbone = self.backbone();
        let cfg = LivingConfig {
            lead: self.cfg.window + self.cfg.commit * (1 + windows_ahead),
            lns: LnsConfig { seed: self.cfg.seed ^ round.wrapping_mul(0x9e37_79b9_7f4a_7c15), ..lns.clone() },
        };
        refine_once(&backbone, &self.grid, &self.distances, &cfg, deadline)
    }

    /// What the living plan did (`None` unless this planner is [`FleetPlanner::Living`]).
    pub fn living_stats(&self) -> Option<LivingStats> {
        if self.kind != FleetPlanner::Living {
            return None;
        }
        let backbone = self.backbone();
        let stats = backbone.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).living_stats().clone();
        Some(stats)
    }

    /// Start refining the living plan on a thread of its own (`None` unless this planner is
    /// [`FleetPlanner::Living`]), `period` being the time between two windows. The thread
    /// refines for half of each period and sleeps the other half, so it takes at most half a
    /// core from the heartbeats and windows beside it, and runs at a lower priority than they
    /// do; it stops when the returned handle is dropped.
    pub fn start_refiner(&self, period: Duration) -> Option<LivingRefiner> {
        if self.kind != FleetPlanner::Living {
            return None;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let planner = self.clone();
        let flag = stop.clone();
        let busy = (period / 2).max(Duration::from_millis(5));
        let thread = std::thread::Builder::new()
            .name("living-plan".into())
            .spawn(move || {
                lower_priority();
                let lns = LnsConfig::default();
                let mut round = 0u64;
                while !flag.load(Ordering::Relaxed) {
                    let began = Instant::now();
                    // one commit of slack: the step may run into the next window's planning
                    let outcome = planner.refine_step(&lns, round, 1, began + busy);
                    round += 1;
                    let rest = if outcome == StepOutcome::Idle { period } else { busy };
                    std::thread::sleep(rest.saturating_sub(began.elapsed().saturating_sub(busy)));
                }
            })
            .ok();
        if thread.is_none() {
            tracing::warn!(
                "cannot start the living plan's refiner thread; windows follow the plan unrefined"
            );
        }
        Some(LivingRefiner { stop, thread })
    }

    fn finish(&self, mut out: Outcome, result: Option<WindowPlan>) -> Outcome {
        if let Some(plan) = result {
            out.repairs = plan.stats.repairs as u64;
            out.qubo_won = plan.stats.qubo_won;
            out.forced_backbone = plan.stats.forced_backbone;
            out.lacam_run = plan.stats.lacam_run;
            out.pibt_backbone = plan.stats.pibt_backbone;
            match self.check(&out.job, &plan.paths) {
                Ok(()) => out.paths = Some(plan.paths),
                Err(why) => {
                    out.invalid_rejected = true;
                    out.error = Some(format!("window {} rejected: {why}", out.job.window));
                }
            }
        }
        out
    }

    /// The map the window is planned on: stopped robots become walls, so the distances that
    /// guide the planner route round them instead of waiting behind them, unless walling them
    /// in would cut some robot off from its goal (then they stay plain static obstacles). Also
    /// the shared window context.
    fn map_for(&self, job: &WindowJob) -> (Arc<Grid>, Arc<DistanceCache>, WindowContext) {
        let mut memory = self.walled.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        // The fleet's robots carry windows out cautiously (see `without_following`).
        let context = WindowContext {
            cautious: true,
            repair: self.kind == FleetPlanner::Living,
            ..memory.context.clone()
        };
        if job.statics.is_empty() {
            return (self.grid.clone(), self.distances.clone(), context);
        }
        let walled = match memory.walled.as_ref() {
            Some(w) if w.walls == job.statics => (w.grid.clone(), w.distances.clone()),
            _ => {
                let mut grid = (*self.grid).clone();
                for &p in &job.statics {
                    if grid.in_bounds(p) {
                        grid.set_free(p, false);
                    }
                }
                let (grid, distances) = (Arc::new(grid), Arc::new(DistanceCache::new()));
                memory.walled = Some(WalledMap {
                    walls: job.statics.clone(),
                    grid: grid.clone(),
                    distances: distances.clone(),
                });
                (grid, distances)
            }
        };
        drop(memory);
        let (grid, distances) = &walled;
        let reachable = job.robots.iter().all(|r| {
            grid.is_free(r.goal) && distances.to_goal(grid, r.goal).distance(grid.index(r.pos)).is_some()
        });
        if reachable {
            (walled.0, walled.1, context)
        } else {
            (self.grid.clone(), self.distances.clone(), context)
        }
    }

    fn solve_here(
        &self,
        job: &WindowJob,
        step: Step,
        budget: Option<Duration>,
    ) -> Result<WindowPlan, String> {
        let (grid, distances, context) = self.map_for(job);
        let mut cfg = self.cfg.clone();
        cfg.time_budget = budget;
        let req = WindowRequest {
            grid: &grid,
            distances: &distances,
            robots: &job.robots,
            static_obstacles: &job.statics,
            window_index: job.window,
        };
        step.run(&req, &context, &cfg).map_err(|e| e.to_string())
    }

    async fn solve(
        &self,
        job: &WindowJob,
        step: Step,
        budget: Option<Duration>,
        abandoned: Arc<AtomicBool>,
    ) -> Result<WindowPlan, String> {
        let (grid, distances, context) = self.map_for(job);
        let context = WindowContext { abandoned, ..context };
        let mut cfg = self.cfg.clone();
        cfg.time_budget = budget;
        let (robots, statics, window) = (job.robots.clone(), job.statics.clone(), job.window);
        let task = tokio::task::spawn_blocking(move || -> Result<WindowPlan, PlanError> {
            let req = WindowRequest {
                grid: &grid,
                distances: &distances,
                robots: &robots,
                static_obstacles: &statics,
                window_index: window,
            };
            step.run(&req, &context, &cfg)
        });
        match task.await {
            Ok(r) => r.map_err(|e| e.to_string()),
            Err(e) => Err(format!("planner thread failed: {e}")),
        }
    }

    /// The coordinator's own check of a plan before it leaves: cheap, and independent of the
    /// planner's internal validation.
    fn check(&self, job: &WindowJob, paths: &[Vec<Pos>]) -> Result<(), String> {
        if paths.len() != job.robots.len() {
            return Err(format!("{} paths for {} robots", paths.len(), job.robots.len()));
        }
        for (robot, path) in job.robots.iter().zip(paths) {
            if path.first() != Some(&robot.pos) {
                return Err(format!("robot {} path does not start at {}", robot.id, robot.pos));
            }
            if path.len() < 2 {
                return Err(format!("robot {} path has {} cells", robot.id, path.len()));
            }
        }
        let report = check_window_with_static(&self.grid, paths, &job.statics);
        if report.feasible { Ok(()) } else { Err(report.summary(3)) }
    }
}

/// LNS iterations of the living plan's refinement step before each window planned by
/// [`WindowPlanner::plan_blocking`] (no time budget there, so a run stays deterministic).
pub const SIM_REFINE_ITERATIONS: usize = 100;

/// LNS iterations refining the first solution before its first steps leave, in
/// [`WindowPlanner::plan_blocking`] (the fleet's warm-up refines for its second pass instead).
pub const SIM_FIRST_ITERATIONS: usize = 1000;

/// The living plan's refiner thread: stopped and joined when dropped.
pub struct LivingRefiner {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for LivingRefiner {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Lower the calling thread's scheduling priority by 10 (Linux keeps a nice value per thread,
/// as `--nice` relies on), so a refinement never takes the CPU from the threads that send
/// heartbeats and windows.
fn lower_priority() {
    if rustix::process::nice(10).is_err() {
        tracing::debug!("cannot lower the refiner thread's priority");
    }
}

/// Which planner a solve runs.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Step {
    /// The QUBO window against the backbone's steps.
    Qubo,
    /// The backbone's steps alone.
    Backbone,
    /// The prioritised window plan.
    Classical,
    /// RobotBook-rule PIBT steps from where the robots are (a lifelong fleet's rolling horizon).
    Rolling,
}

impl Step {
    fn run(
        self,
        req: &WindowRequest,
        ctx: &WindowContext,
        cfg: &PlannerConfig,
    ) -> Result<WindowPlan, PlanError> {
        match self {
            Step::Qubo => plan_window_with(req, ctx, cfg).map(|d| d.plan),
            Step::Backbone => plan_window_backbone(req, ctx, cfg),
            Step::Classical => plan_window_classical(req, cfg),
            Step::Rolling => plan_window_rolling(req, &ctx.rolling, cfg),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::grid::Pos;

    fn planner(grid: Grid, kind: FleetPlanner) -> WindowPlanner {
        WindowPlanner {
            grid: Arc::new(grid),
            distances: Arc::new(DistanceCache::new()),
            cfg: PlannerConfig::default(),
            kind,
            walled: Arc::default(),
            time: Timebase::new(),
        }
    }

    /// A corridor with one pocket: the robots must pass each other, which only works when
    /// someone backs into the pocket; windows follow the backbone until both arrive.
    #[test]
    fn qubo_windows_on_the_backbone_bring_every_robot_home() {
        let mut grid = Grid::open(7, 2);
        for x in [0, 1, 2, 4, 5, 6] {
            grid.set_free(Pos::new(x, 1), false);
        }
        let p = planner(grid, FleetPlanner::Qubo);
        let goals = [Pos::new(6, 0), Pos::new(0, 0)];
        let mut robots = vec![
            WindowRobot { id: 0, pos: Pos::new(0, 0), goal: goals[0] },
            WindowRobot { id: 1, pos: Pos::new(6, 0), goal: goals[1] },
        ];
        p.warm_up(&robots, Duration::from_secs(1));
        let mut windows = 0;
        while robots.iter().any(|r| r.pos != r.goal) {
            assert!(windows < 40, "not home after {windows} windows: {robots:?}");
            let job = WindowJob {
                window: windows,
                start_tick: windows * 2,
                robots: robots.clone(),
                statics: Vec::new(),
                deadline: Duration::ZERO,
            };
            let out = p.plan_blocking(job);
            assert!(out.error.is_none() && !out.classical, "{:?}", out.error);
            let paths = out.paths.unwrap_or_default();
            assert_eq!(paths.len(), 2);
            for (r, path) in robots.iter_mut().zip(&paths) {
                r.pos = path[p.cfg.commit];
            }
            windows += 1;
        }
    }
}
