//! Lifelong runs offline: a fleet that gets its next errand on arrival, planned one step at a
//! time for a fixed number of ticks, with its throughput measured and its moves checked.
//!
//! [`tasks`] hands out the errands, [`step`] moves the whole fleet one tick, [`run`] plays the
//! ticks (handing out errands, timing every step against its budget, recording every errand),
//! [`verify`] checks what was executed (the repo's checker on the trajectories, and every
//! errand against them) and [`report`] turns a checked run into its measures, among them the
//! free-flow bound: the robots divided by the mean BFS distance of an errand (from the cell
//! where the robot got it to the errand's cell), the throughput of a fleet that never meets.
//!
//! Deterministic for a seed: the step planner is single-threaded and seeded, and wall-clock
//! time is only measured, never acted on.

pub mod step;
pub mod tasks;

use crate::checker::{self, CheckReport};
use crate::distance::{DistanceTable, UNREACHABLE};
use crate::grid::{Grid, Pos};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};
use step::{StepPlanner, Tables};
use tasks::TaskStream;

/// Settings of a lifelong run.
#[derive(Clone, Debug)]
pub struct LifelongConfig {
    /// Ticks to run.
    pub steps: u32,
    /// Wall-clock budget of one step (planning and handing out errands).
    pub step_budget: Duration,
    pub seed: u64,
}

/// One errand as it was handed out and done.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ErrandRecord {
    pub id: u64,
    pub robot: usize,
    pub cell: Pos,
    pub assigned_tick: u32,
    /// The tick the robot stood on the cell; `None` when the run ended first.
    pub done_tick: Option<u32>,
    /// BFS distance from where the robot stood when it got the errand.
    #[serde(skip)]
    pub distance: u32,
}

/// What a lifelong run did, before it is checked.
#[derive(Clone, Debug)]
pub struct LifelongRun {
    /// `paths[r][t]` for t in 0..=steps.
    pub paths: Vec<Vec<Pos>>,
    /// Every errand handed out, in id order.
    pub errands: Vec<ErrandRecord>,
    /// Wall-clock time of every step.
    pub step_times: Vec<Duration>,
    /// Per robot: ticks without an errand (the stream had run dry).
    pub idle_ticks: Vec<u32>,
    /// Per robot: ticks with an errand in which it did not move.
    pub wait_ticks: Vec<u32>,
    pub retries: u64,
    pub stalls: u64,
}

/// The free cells reachable from the first robot's start, when every start is among them.
pub fn region(grid: &Grid, starts: &[Pos]) -> Result<Vec<bool>, String> {
    let Some(&first) = starts.first() else { return Err("no robots".into()) };
    let table = DistanceTable::from_target(grid, grid.index(first));
    let region: Vec<bool> = (0..grid.cell_count()).map(|c| table.get(c) != UNREACHABLE).collect();
    if let Some((r, p)) = starts.iter().enumerate().find(|(_, p)| !region[grid.index(**p)]) {
        return Err(format!(
            "robot {r} starts at {p}, which walls separate from robot 0's start {first}: a lifelong fleet shares one connected part of the map"
        ));
    }
    Ok(region)
}

/// The fleet's state while it runs.
struct FleetState {
    at: Vec<u32>,
    /// Index into the errand records of each robot's open errand.
    open: Vec<Option<usize>>,
    target: Vec<u32>,
    dist: Vec<Arc<DistanceTable>>,
    handed_at: Vec<u32>,
    errands: Vec<ErrandRecord>,
    tables: Tables,
}

impl FleetState {
    /// Give robot `r` its next errand at `tick`. An errand on the robot's own cell is done at
    /// once (at most one a tick, so a tiny map cannot spin here); with the stream dry the robot
    /// idles where it is.
    fn hand_out(&mut self, grid: &Grid, stream: &mut TaskStream, r: usize, tick: u32) {
        let mut done_here = 0;
        loop {
            let Some(errand) = stream.next() else {
                self.open[r] = None;
                self.retarget(grid, r, self.at[r]);
                return;
            };
            let cell = grid.index(errand.cell) as u32;
            let table = self.tables.to(grid, cell);
            let distance = table.get(self.at[r] as usize);
            let done = (distance == 0 && done_here == 0).then_some(tick);
            self.errands.push(ErrandRecord {
                id: errand.id,
                robot: r,
                cell: errand.cell,
                assigned_tick: tick,
                done_tick: done,
                distance,
            });
            self.handed_at[r] = tick;
            if done.is_some() {
                done_here += 1;
                continue;
            }
            self.open[r] = Some(self.errands.len() - 1);
            self.target[r] = cell;
            self.dist[r] = table;
            return;
        }
    }

    fn retarget(&mut self, grid: &Grid, r: usize, cell: u32) {
        self.target[r] = cell;
        self.dist[r] = self.tables.to(grid, cell);
    }
}

/// Run the fleet from `starts` for `cfg.steps` ticks, errands from `stream`. Every robot gets
/// an errand at tick 0 (in robot order) and its next one on the tick it arrives. Every cell of
/// `stream` must be reachable from the starts (see [`region`]).
pub fn run(grid: &Grid, starts: &[Pos], stream: &mut TaskStream, cfg: &LifelongConfig) -> LifelongRun {
    let n = starts.len();
    let at: Vec<u32> = starts.iter().map(|&p| grid.index(p) as u32).collect();
    let mut tables = Tables::default();
    let dist: Vec<Arc<DistanceTable>> = at.iter().map(|&c| tables.to(grid, c)).collect();
    let mut fleet = FleetState {
        target: at.clone(),
        at,
        open: vec![None; n],
        dist,
        handed_at: vec![0; n],
        errands: Vec::new(),
        tables,
    };
    let mut planner = StepPlanner::new(grid, n, cfg.seed);
    let mut paths: Vec<Vec<Pos>> = starts.iter().map(|&p| vec![p]).collect();
    for path in &mut paths {
        path.reserve(cfg.steps as usize);
    }
    let mut step_times = Vec::with_capacity(cfg.steps as usize);
    let (mut idle_ticks, mut wait_ticks) = (vec![0u32; n], vec![0u32; n]);
    let mut age = vec![0u32; n];
    for t in 0..cfg.steps {
        let began = Instant::now();
        if t == 0 {
            for r in 0..n {
                fleet.hand_out(grid, stream, r, 0);
            }
        }
        for (a, (open, &handed)) in age.iter_mut().zip(fleet.open.iter().zip(&fleet.handed_at)) {
            *a = if open.is_some() { t - handed + 1 } else { 0 };
        }
        let next = planner.step(grid, &fleet.at, &fleet.target, &fleet.dist, &age);
        for r in 0..n {
            match fleet.open[r] {
                None => idle_ticks[r] += 1,
                Some(_) if next[r] == fleet.at[r] => wait_ticks[r] += 1,
                Some(_) => {}
            }
            paths[r].push(grid.pos(next[r] as usize));
        }
        fleet.at = next;
        for r in 0..n {
            if let Some(e) = fleet.open[r].filter(|_| fleet.at[r] == fleet.target[r]) {
                fleet.errands[e].done_tick = Some(t + 1);
                fleet.hand_out(grid, stream, r, t + 1);
            }
        }
        if t % 64 == 63 {
            fleet.tables.evict_unused();
        }
        step_times.push(began.elapsed());
    }
    LifelongRun {
        paths,
        errands: fleet.errands,
        step_times,
        idle_ticks,
        wait_ticks,
        retries: planner.retries,
        stalls: planner.stalls,
    }
}

/// Check an executed run: the trajectories by the repo's checker (starts, map, single steps,
/// vertex and swap conflicts), then every errand against them ([`verify_errands`]), with ids
/// handed out in order from 0 and none skipped.
pub fn verify(grid: &Grid, starts: &[Pos], run: &LifelongRun) -> Result<CheckReport, String> {
    let report = check_trajectories(grid, starts, &run.paths)?;
    if let Some((k, e)) = run.errands.iter().enumerate().find(|(k, e)| e.id != *k as u64) {
        return Err(format!("errand {} is record {k}: an id was skipped or handed out twice", e.id));
    }
    verify_errands(&run.paths, &run.errands)?;
    Ok(report)
}

/// The repo's checker on lifelong trajectories (their goals are wherever they end).
pub fn check_trajectories(grid: &Grid, starts: &[Pos], paths: &[Vec<Pos>]) -> Result<CheckReport, String> {
    let finals: Vec<Pos> = paths.iter().zip(starts).map(|(p, &s)| p.last().copied().unwrap_or(s)).collect();
    let report = checker::check_feasibility(grid, starts, &finals, paths);
    if !report.feasible {
        return Err(format!("the executed trajectories fail the checker:\n{}", report.summary(10)));
    }
    Ok(report)
}

/// Check errands (in id order) against the trajectories `paths[robot][tick]`: no id twice, each
/// to a robot that exists, a robot's next errand handed out only once it finished the one
/// before, and a done errand's robot on its cell at its done tick.
pub fn verify_errands(paths: &[Vec<Pos>], errands: &[ErrandRecord]) -> Result<(), String> {
    let mut busy_until: Vec<Option<u32>> = vec![Some(0); paths.len()];
    let mut last_id: Option<u64> = None;
    for e in errands {
        if last_id.is_some_and(|l| e.id <= l) {
            return Err(format!("errand {} comes twice or out of order", e.id));
        }
        last_id = Some(e.id);
        let Some(free_from) = busy_until.get(e.robot).copied() else {
            return Err(format!("errand {} went to robot {}, which does not exist", e.id, e.robot));
        };
        if free_from.is_none_or(|f| e.assigned_tick < f) {
            return Err(format!("errand {} was handed to robot {} while it had one open", e.id, e.robot));
        }
        if let Some(done) = e.done_tick {
            let there = paths[e.robot].get(done as usize) == Some(&e.cell);
            if done < e.assigned_tick || !there {
                return Err(format!("errand {} is marked done at tick {done} off its cell {}", e.id, e.cell));
            }
        }
        busy_until[e.robot] = e.done_tick;
    }
    // Errands checked in id order: a robot's errands must also follow each other in time.
    let mut by_robot: Vec<Vec<&ErrandRecord>> = vec![Vec::new(); paths.len()];
    for e in errands {
        by_robot[e.robot].push(e);
    }
    for (r, list) in by_robot.iter_mut().enumerate() {
        list.sort_by_key(|e| e.assigned_tick);
        for w in list.windows(2) {
            if w[0].done_tick.is_none_or(|d| w[1].assigned_tick < d) {
                return Err(format!(
                    "robot {r} got errand {} at tick {} while errand {} was open",
                    w[1].id, w[1].assigned_tick, w[0].id
                ));
            }
        }
    }
    Ok(())
}

/// What the errands of a run come to, offline or in a fleet: throughput against the
/// free-flow bound, errand times and idle ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ErrandMeasures {
    pub errands_handed: usize,
    pub errands_done: usize,
    /// Errands done per tick.
    pub throughput: f64,
    /// Robots over the mean BFS distance of an errand.
    pub free_flow_bound: f64,
    pub throughput_over_bound: f64,
    pub mean_errand_distance: f64,
    /// Ticks from hand-out to done, over the errands done.
    pub errand_ticks_mean: f64,
    pub errand_ticks_max: u32,
    /// Ticks the oldest errand still open at the end had been open.
    pub oldest_open_errand_ticks: u32,
    pub idle_ticks_total: u64,
    pub idle_ticks_max: u32,
}

/// The measures of `errands` of `robots` robots over `steps` ticks, with each robot's ticks
/// without an errand.
pub fn errand_measures(
    errands: &[ErrandRecord],
    robots: usize,
    steps: u32,
    idle_ticks: &[u32],
) -> ErrandMeasures {
    let done: Vec<&ErrandRecord> = errands.iter().filter(|e| e.done_tick.is_some()).collect();
    let handed = errands.len();
    let mean_distance = if handed == 0 {
        0.0
    } else {
        errands.iter().map(|e| f64::from(e.distance)).sum::<f64>() / handed as f64
    };
    let bound = if mean_distance > 0.0 { robots as f64 / mean_distance } else { 0.0 };
    let throughput = done.len() as f64 / f64::from(steps.max(1));
    let took = |e: &ErrandRecord| e.done_tick.map_or(0, |d| d - e.assigned_tick);
    let oldest_open = errands
        .iter()
        .filter(|e| e.done_tick.is_none())
        .map(|e| steps.saturating_sub(e.assigned_tick))
        .max()
        .unwrap_or(0);
    ErrandMeasures {
        errands_handed: handed,
        errands_done: done.len(),
        throughput: round3(throughput),
        free_flow_bound: round3(bound),
        throughput_over_bound: if bound > 0.0 { round3(throughput / bound) } else { 0.0 },
        mean_errand_distance: round3(mean_distance),
        errand_ticks_mean: if done.is_empty() {
            0.0
        } else {
            round3(done.iter().map(|e| f64::from(took(e))).sum::<f64>() / done.len() as f64)
        },
        errand_ticks_max: done.iter().map(|e| took(e)).max().unwrap_or(0),
        oldest_open_errand_ticks: oldest_open,
        idle_ticks_total: idle_ticks.iter().map(|&x| u64::from(x)).sum(),
        idle_ticks_max: idle_ticks.iter().copied().max().unwrap_or(0),
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// The measures of a checked run.
#[derive(Clone, Debug, Serialize)]
pub struct Measures {
    pub robots: usize,
    pub steps: u32,
    #[serde(flatten)]
    pub errands: ErrandMeasures,
    pub wait_ticks_total: u64,
    pub wait_ticks_max: u32,
    pub step_budget_ms: f64,
    pub steps_over_budget: usize,
    pub step_ms_max: f64,
    pub step_ms_median: f64,
    pub step_ms_p99: f64,
    /// Steps PIBT completed only without the swap rule, and steps every robot waited.
    pub pibt_retries: u64,
    pub pibt_stalls: u64,
    pub conflicts: usize,
}

/// The measures of `run` (checked by [`verify`]) under `cfg`.
pub fn report(run: &LifelongRun, cfg: &LifelongConfig) -> Measures {
    let robots = run.paths.len();
    let mut ms: Vec<f64> = run.step_times.iter().map(|d| d.as_secs_f64() * 1e3).collect();
    ms.sort_by(f64::total_cmp);
    let quantile = |q: f64| ms.get(((ms.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    Measures {
        robots,
        steps: cfg.steps,
        errands: errand_measures(&run.errands, robots, cfg.steps, &run.idle_ticks),
        wait_ticks_total: run.wait_ticks.iter().map(|&x| u64::from(x)).sum(),
        wait_ticks_max: run.wait_ticks.iter().copied().max().unwrap_or(0),
        step_budget_ms: cfg.step_budget.as_secs_f64() * 1e3,
        steps_over_budget: run.step_times.iter().filter(|&&d| d > cfg.step_budget).count(),
        step_ms_max: round3(ms.last().copied().unwrap_or(0.0)),
        step_ms_median: round3(quantile(0.5)),
        step_ms_p99: round3(quantile(0.99)),
        pibt_retries: run.retries,
        pibt_stalls: run.stalls,
        conflicts: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// A 12x12 map with a few walls and `n` robots on distinct random cells.
    fn fleet(n: usize, seed: u64) -> (Grid, Vec<Pos>) {
        let mut grid = Grid::open(12, 12);
        for y in 2..10 {
            if y != 6 {
                grid.set_free(Pos::new(4, y), false);
                grid.set_free(Pos::new(8, y), false);
            }
        }
        let mut cells: Vec<Pos> =
            (0..grid.cell_count()).filter(|&c| grid.is_free_id(c)).map(|c| grid.pos(c)).collect();
        cells.shuffle(&mut Xoshiro256PlusPlus::seed_from_u64(seed));
        cells.truncate(n);
        (grid, cells)
    }

    fn config(steps: u32, seed: u64) -> LifelongConfig {
        LifelongConfig { steps, step_budget: Duration::from_millis(100), seed }
    }

    fn play(n: usize, steps: u32, seed: u64) -> (Grid, Vec<Pos>, LifelongRun) {
        let (grid, starts) = fleet(n, seed);
        let reach = region(&grid, &starts).unwrap_or_else(|e| panic!("{e}"));
        let mut stream = TaskStream::random(&grid, &reach, seed);
        let run = run(&grid, &starts, &mut stream, &config(steps, seed));
        (grid, starts, run)
    }

    #[test]
    fn a_run_is_checked_clean_and_every_errand_is_handed_out_once() {
        let (grid, starts, run) = play(40, 300, 1);
        let report = verify(&grid, &starts, &run).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((report.conflicts(), report.timesteps), (0, 301));
        let m = report_of(&run, 300);
        assert!(m.errands.errands_done > 100, "{m:?}");
        assert!(
            m.errands.errands_handed >= m.errands.errands_done
                && m.errands.errands_handed <= m.errands.errands_done + 40
        );
        assert!(
            m.errands.throughput > 0.0 && m.errands.throughput <= m.errands.free_flow_bound * 1.5,
            "{m:?}"
        );
        assert_eq!((m.errands.idle_ticks_total, m.pibt_stalls), (0, 0));
        for e in &run.errands {
            if let Some(done) = e.done_tick {
                assert_eq!(run.paths[e.robot][done as usize], e.cell);
                assert!(done - e.assigned_tick >= e.distance);
            }
        }
    }

    fn report_of(run: &LifelongRun, steps: u32) -> Measures {
        report(run, &config(steps, 0))
    }

    #[test]
    fn the_same_seed_gives_the_same_run() {
        let (_, _, a) = play(30, 150, 7);
        let (_, _, b) = play(30, 150, 7);
        let (_, _, c) = play(30, 150, 8);
        assert_eq!((a.paths.clone(), a.errands.clone()), (b.paths, b.errands));
        assert_ne!(a.paths, c.paths);
    }

    /// Priorities by the age of the errand: no robot is left behind. On this map (every pair
    /// of neighbouring cells on a cycle) the oldest errand, done or still open, stays within a
    /// small multiple of the map's diameter at a density of one robot in three cells.
    #[test]
    fn no_errand_starves() {
        let (_, _, run) = play(45, 600, 3);
        let m = report_of(&run, 600);
        assert!(m.errands.errand_ticks_max < 150 && m.errands.oldest_open_errand_ticks < 150, "{m:?}");
        let per_robot = run.errands.iter().fold(vec![0; 45], |mut v, e| {
            v[e.robot] += usize::from(e.done_tick.is_some());
            v
        });
        assert!(per_robot.iter().all(|&k| k >= 3), "{per_robot:?}");
    }

    #[test]
    fn a_dry_stream_leaves_robots_idle_out_of_the_way() {
        let (grid, starts) = fleet(6, 2);
        let cells: Vec<Pos> =
            starts.iter().rev().copied().chain([Pos::new(0, 0), Pos::new(11, 11)]).collect();
        let mut stream = TaskStream::from_cells(cells, "list");
        let run = run(&grid, &starts, &mut stream, &config(120, 2));
        verify(&grid, &starts, &run).unwrap_or_else(|e| panic!("{e}"));
        let m = report_of(&run, 120);
        assert_eq!((m.errands.errands_handed, m.errands.errands_done), (8, 8), "{m:?}");
        assert!(
            m.errands.idle_ticks_total > 0 && run.idle_ticks.iter().all(|&t| t > 0),
            "{:?}",
            run.idle_ticks
        );
    }

    #[test]
    fn the_check_rejects_a_collision_and_an_errand_done_off_its_cell() {
        let (grid, starts, run) = play(20, 60, 5);
        let mut crash = run.clone();
        let (a, b) = (0, 1);
        crash.paths[b] = crash.paths[a].clone();
        crash.paths[b][0] = starts[b];
        assert!(verify(&grid, &starts, &crash).is_err_and(|e| e.contains("checker")));
        let mut off = run.clone();
        let k = off.errands.iter().position(|e| e.done_tick.is_some_and(|d| d > 0)).unwrap_or(0);
        let e = &mut off.errands[k];
        e.done_tick = e.done_tick.map(|d| d - 1).filter(|&d| off.paths[e.robot][d as usize] != e.cell);
        if e.done_tick.is_some() {
            assert!(verify(&grid, &starts, &off).is_err_and(|m| m.contains("off its cell")));
        }
        let mut twice = run;
        let dup = twice.errands[0].clone();
        twice.errands.insert(1, dup);
        assert!(verify(&grid, &starts, &twice).is_err());
    }

    #[test]
    fn robots_walled_apart_are_an_error() {
        let mut grid = Grid::open(5, 1);
        grid.set_free(Pos::new(2, 0), false);
        let err = region(&grid, &[Pos::new(0, 0), Pos::new(4, 0)]);
        assert!(err.is_err_and(|e| e.contains("robot 1")));
    }
}
