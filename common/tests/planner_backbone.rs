//! The receding-horizon planner with the LaCAM backbone: it finishes on maps where the QUBO
//! windows alone livelock, reports unsolvable instances, follows the backbone when windows are
//! forced onto it, and never commits a window costlier than the backbone's.

use qfleet_common::checker::{check, check_window};
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::{
    PlannerConfig, ScenarioRobot, WindowContext, WindowRequest, WindowRobot, plan_scenario,
    plan_window_backbone, plan_window_with,
};
use qfleet_common::scenario::Scenario;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

fn movingai(map: &str, scen: &str, n: usize) -> Scenario {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("data/mapf");
    match Scenario::from_movingai(&dir.join(map), &dir.join(scen), n) {
        Ok(s) => s,
        Err(e) => panic!("cannot load {map} / {scen}: {e}"),
    }
}

fn robots(s: &Scenario) -> Vec<ScenarioRobot> {
    s.robots
        .iter()
        .map(|r| ScenarioRobot { id: r.id, start: r.start, goal: r.goal, start_time: r.start_time })
        .collect()
}

/// `s`'s robots standing on `pos`.
fn standing(s: &Scenario, pos: &[Pos]) -> Vec<WindowRobot> {
    s.robots.iter().zip(pos).map(|(r, &p)| WindowRobot { id: r.id, pos: p, goal: r.goal }).collect()
}

/// Window `window` of `robots` on `s`'s map, no static obstacles.
fn request<'a>(
    s: &'a Scenario,
    distances: &'a DistanceCache,
    robots: &'a [WindowRobot],
    window: u64,
) -> WindowRequest<'a> {
    WindowRequest { grid: &s.grid, distances, robots, static_obstacles: &[], window_index: window }
}

/// Plan with the window planner; the plan must be solved and pass the checker. Returns SoC.
fn solve_checked(s: &Scenario, cfg: &PlannerConfig, what: &str) -> u64 {
    let plan = match plan_scenario(&s.grid, &robots(s), cfg) {
        Ok(p) => p,
        Err(e) => panic!("{what}: {e}"),
    };
    assert!(plan.solved, "{what}: not solved: {:?}", plan.reason);
    let report = check(&s.grid, &s.starts(), &s.goals(), &plan.paths);
    assert!(report.feasible, "{what}: {}", report.summary(5));
    assert_eq!(
        plan.stats.qubo_windows + plan.stats.backbone_windows + plan.stats.classical_windows,
        plan.stats.windows,
        "{what}: every window is committed from the QUBO, the backbone or the prioritised plan"
    );
    report.metrics.map(|m| m.soc).unwrap_or(0)
}

#[test]
fn every_tiny_hard_map_is_solved_by_the_window_planner() {
    for (name, agents) in
        [("tunnel", 3), ("string", 3), ("corners", 4), ("loop-chain", 3), ("connector", 4), ("tree", 3)]
    {
        let s = movingai(&format!("{name}.map"), &format!("{name}-random-1.scen"), agents);
        assert_eq!(s.robots.len(), agents, "{name}");
        for seed in 1..=3 {
            let cfg = PlannerConfig { seed, ..PlannerConfig::default() };
            solve_checked(&s, &cfg, &format!("{name} seed {seed}"));
        }
    }
}

#[test]
fn maze_with_narrow_corridors_is_solved() {
    let s = movingai("maze-32-32-4.map", "maze-32-32-4-random-1.scen", 30);
    let cfg = PlannerConfig { reads: 2, sweeps: 60, ..PlannerConfig::default() };
    solve_checked(&s, &cfg, "maze-32-32-4, 30 agents");
}

#[test]
fn dense_random_map_is_solved() {
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 150);
    let cfg = PlannerConfig { reads: 2, sweeps: 60, ..PlannerConfig::default() };
    solve_checked(&s, &cfg, "random-32-32-10, 150 agents");
}

#[test]
fn the_window_planner_never_gives_up_after_a_window_count() {
    // A corridor with a pocket: the two robots must back into it one after the other, which
    // greedy windows never do on their own.
    let mut g = Grid::open(7, 2);
    for x in [0, 1, 2, 4, 5, 6] {
        g.set_free(Pos::new(x, 1), false);
    }
    let robots = [
        ScenarioRobot { id: 0, start: Pos::new(0, 0), goal: Pos::new(6, 0), start_time: 0 },
        ScenarioRobot { id: 1, start: Pos::new(6, 0), goal: Pos::new(0, 0), start_time: 0 },
    ];
    for seed in 1..=5 {
        let cfg =
            PlannerConfig { seed, window: 2, commit: 1, livelock_windows: 1, ..PlannerConfig::default() };
        let plan = plan_scenario(&g, &robots, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(plan.solved, "seed {seed}: {:?}", plan.reason);
        let starts = [robots[0].start, robots[1].start];
        let goals = [robots[0].goal, robots[1].goal];
        assert!(check(&g, &starts, &goals, &plan.paths).feasible);
    }
}

#[test]
fn an_unsolvable_instance_is_reported_with_lacams_reason() {
    let g = Grid::open(3, 1);
    let robots = [
        ScenarioRobot { id: 0, start: Pos::new(0, 0), goal: Pos::new(2, 0), start_time: 0 },
        ScenarioRobot { id: 1, start: Pos::new(2, 0), goal: Pos::new(0, 0), start_time: 0 },
    ];
    let plan = plan_scenario(&g, &robots, &PlannerConfig::default()).expect("plans");
    assert!(!plan.solved);
    let reason = plan.reason.unwrap_or_default();
    assert!(reason.contains("unsolvable"), "{reason}");
    assert!(check_window(&g, &plan.paths).feasible, "committed steps stay valid");
}

#[test]
fn committed_window_is_never_costlier_than_the_backbone() {
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 40);
    let distances = DistanceCache::new();
    let window_robots: Vec<WindowRobot> =
        s.robots.iter().map(|r| WindowRobot { id: r.id, pos: r.start, goal: r.goal }).collect();
    let ctx = WindowContext::default();
    let cfg = PlannerConfig { focus: false, ..PlannerConfig::default() };
    let req = WindowRequest {
        grid: &s.grid,
        distances: &distances,
        robots: &window_robots,
        static_obstacles: &[],
        window_index: 0,
    };
    let plan = plan_window_with(&req, &ctx, &cfg).expect("plans").plan;
    let st = &plan.stats;
    assert!(st.lacam_run && !st.pibt_backbone, "the first window runs LaCAM");
    assert!(st.committed_cost <= st.backbone_cost + 1e-9, "{st:?}");
    assert_eq!(st.qubo_won, st.committed_cost < st.backbone_cost - 1e-9);
    assert!(check_window(&s.grid, &plan.paths).feasible);
    // the backbone alone, for the same window of the same run, comes from the kept plan
    let backbone = plan_window_backbone(&req, &ctx, &cfg).expect("plans");
    assert!(!backbone.stats.lacam_run, "the kept plan is reused");
    assert!((backbone.stats.backbone_cost - st.backbone_cost).abs() < 1e-9);
    assert!(check_window(&s.grid, &backbone.paths).feasible);
}

#[test]
fn robots_that_follow_the_backbone_reuse_the_kept_plan() {
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 20);
    let distances = DistanceCache::new();
    let ctx = WindowContext::default();
    let cfg = PlannerConfig::default();
    let mut pos: Vec<Pos> = s.robots.iter().map(|r| r.start).collect();
    for window in 0..3u64 {
        let window_robots = standing(&s, &pos);
        let req = request(&s, &distances, &window_robots, window);
        let plan = plan_window_backbone(&req, &ctx, &cfg).expect("plans");
        assert_eq!(plan.stats.lacam_run, window == 0, "window {window}");
        assert!(plan.stats.backbone_committed);
        pos = plan.paths.iter().map(|p| p[cfg.commit]).collect();
    }
}

/// 30 robots on random-32-32-10, carried out cautiously, with the default settings.
fn thirty_cautious_robots() -> (Scenario, DistanceCache, WindowContext, PlannerConfig) {
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 30);
    (s, DistanceCache::new(), cautious(), PlannerConfig::default())
}

#[test]
fn a_late_robot_and_the_robots_behind_it_stay_on_the_kept_plan() {
    // A fleet's robot can be late (it waits when it cannot tell whether its next cell is
    // free): it stands a step behind the backbone's steps, and the plan goes on from there.
    let (s, distances, ctx, cfg) = thirty_cautious_robots();
    let start: Vec<Pos> = s.robots.iter().map(|r| r.start).collect();
    let first = standing(&s, &start);
    let plan = plan_window_backbone(&request(&s, &distances, &first, 0), &ctx, &cfg).expect("plans");
    assert!(plan.stats.lacam_run);
    let c = cfg.commit;
    let late = plan.paths.iter().position(|p| p[c - 1] != p[c]).expect("some robot moves");
    let pos: Vec<Pos> =
        plan.paths.iter().enumerate().map(|(r, p)| if r == late { p[c - 1] } else { p[c] }).collect();
    let next = standing(&s, &pos);
    let plan = plan_window_backbone(&request(&s, &distances, &next, 1), &ctx, &cfg).expect("plans");
    assert!(!plan.stats.lacam_run, "LaCAM searched again for one late robot");
    assert!(plan.paths.iter().zip(&pos).all(|(p, &at)| p[0] == at));
    assert!(check_window(&s.grid, &plan.paths).feasible);
}

#[test]
fn a_robot_a_step_short_of_the_plan_gets_that_step_back() {
    // The window the kept plan was made for started a robot on a cell next to its own (the
    // coordinator predicted a step its agent did not make): the plan goes on with that step.
    let (s, distances, ctx, cfg) = thirty_cautious_robots();
    let starts: Vec<Pos> = s.robots.iter().map(|r| r.start).collect();
    let grid = &s.grid;
    let neighbours = |p: Pos| grid.neighbors(grid.index(p)).map(|c| grid.pos(c));
    for (k, robot) in s.robots.iter().enumerate() {
        for predicted in neighbours(robot.start).filter(|q| !starts.contains(q)) {
            let mut planned_from = starts.clone();
            planned_from[k] = predicted;
            let ctx = WindowContext { backbone: Arc::default(), ..ctx.clone() };
            let first = standing(&s, &planned_from);
            let plan = plan_window_backbone(&request(&s, &distances, &first, 0), &ctx, &cfg).expect("plans");
            if plan.paths[k].contains(&robot.start) {
                continue; // its path comes back through its cell: not this case
            }
            let real = standing(&s, &starts);
            let next = plan_window_backbone(&request(&s, &distances, &real, 1), &ctx, &cfg).expect("plans");
            assert!(!next.stats.lacam_run, "LaCAM searched again for robot {k} a step short");
            assert!(next.paths.iter().zip(&starts).all(|(p, &at)| p[0] == at));
            assert!(check_window(&s.grid, &next.paths).feasible);
            return;
        }
    }
    panic!("no robot to put a step short of its plan");
}

#[test]
fn windows_are_forced_onto_the_backbone_when_progress_stops() {
    // the same window asked again and again: no progress, so the detector hands it over
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 10);
    let distances = DistanceCache::new();
    let window_robots: Vec<WindowRobot> =
        s.robots.iter().map(|r| WindowRobot { id: r.id, pos: r.start, goal: r.goal }).collect();
    let ctx = WindowContext::default();
    let cfg = PlannerConfig { livelock_windows: 2, ..PlannerConfig::default() };
    let forced: Vec<bool> = (0..4u64)
        .map(|window_index| {
            let req = WindowRequest {
                grid: &s.grid,
                distances: &distances,
                robots: &window_robots,
                static_obstacles: &[],
                window_index,
            };
            let plan = plan_window_with(&req, &ctx, &cfg).expect("plans").plan;
            assert!(check_window(&s.grid, &plan.paths).feasible);
            plan.stats.forced_backbone
        })
        .collect();
    assert_eq!(forced, [false, false, true, true]);
}

/// What [`cautious_run`] saw.
struct CautiousRun {
    windows: u64,
    /// LaCAM searches the windows ran.
    searches: usize,
    /// Windows whose QUBO window was committed.
    qubo_won: usize,
    /// Every robot arrived.
    home: bool,
}

/// Windows carried out the way a fleet's robots do (none enters a cell occupied at the tick
/// before), from `s`'s starts, until every robot is home or `max_windows` windows, each
/// planned with `ctx`.
fn cautious_run(s: &Scenario, cfg: &PlannerConfig, ctx: &WindowContext, max_windows: u64) -> CautiousRun {
    use qfleet_common::classical::ordered::without_following;
    let distances = DistanceCache::new();
    let mut pos: Vec<Pos> = s.robots.iter().map(|r| r.start).collect();
    let mut run = CautiousRun { windows: max_windows, searches: 0, qubo_won: 0, home: false };
    for window in 0..max_windows {
        if s.robots.iter().zip(&pos).all(|(r, &p)| p == r.goal) {
            run.windows = window;
            break;
        }
        let window_robots = standing(s, &pos);
        let req = request(s, &distances, &window_robots, window);
        let plan = plan_window_with(&req, ctx, cfg).expect("plans").plan;
        run.searches += usize::from(plan.stats.lacam_run);
        run.qubo_won += usize::from(plan.stats.qubo_won);
        let done = without_following(&plan.paths, cfg.commit);
        assert!(check_window(&s.grid, &done).feasible, "window {window}");
        pos = done.iter().map(|p| p[cfg.commit]).collect();
    }
    run.home = s.robots.iter().zip(&pos).all(|(r, &p)| p == r.goal);
    run
}

fn cautious() -> WindowContext {
    WindowContext { cautious: true, ..WindowContext::default() }
}

#[test]
fn cautious_robots_bring_a_dense_warehouse_home_on_one_kept_plan() {
    // 60 robots in the warehouse's narrow aisles, where windows alone send robots into each
    // other's way: the kept plan, carried out in its order, is followed to the end.
    let s = movingai("warehouse-10-20-10-2-1.map", "warehouse-10-20-10-2-1-even-1.scen", 60);
    let cfg = PlannerConfig { reads: 1, sweeps: 50, ..PlannerConfig::default() };
    let run = cautious_run(&s, &cfg, &cautious(), 400);
    assert!(run.home, "not home after {} windows", run.windows);
    assert_eq!(run.searches, 1, "the robots never left the kept plan but LaCAM searched again");
}

#[test]
fn an_abandoned_window_never_commits_the_qubo_or_replaces_the_kept_plan() {
    // The coordinator gives up on a window at its deadline and commits the backbone's steps
    // instead; the window's thread runs on and must not make its own QUBO window the kept plan.
    let s = movingai("random-32-32-10.map", "random-32-32-10-random-1.scen", 40);
    let cfg = PlannerConfig { reads: 1, sweeps: 50, ..PlannerConfig::default() };
    let kept = cautious_run(&s, &cfg, &cautious(), 12);
    assert!(kept.qubo_won > 0, "no QUBO window won: nothing to abandon");
    let abandoned = WindowContext { abandoned: Arc::new(AtomicBool::new(true)), ..cautious() };
    let given_up = cautious_run(&s, &cfg, &abandoned, 12);
    assert_eq!(given_up.qubo_won, 0, "an abandoned window committed its QUBO window");
    assert_eq!(given_up.searches, 1, "the robots stayed on the first kept plan");
}
