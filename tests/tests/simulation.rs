//! The deterministic fleet simulation in CI: a fixed set of seeds, each a random small map,
//! fleet, network (delay, loss, duplication, reordering) and fault schedule (partitions,
//! coordinator kill, freeze and restart, agent crashes and stalls), with skewed and drifting
//! clocks, a stranger forging messages and every message through the codec on some seeds,
//! checked against every invariant; the same seed must replay the same trajectories.
//!
//! Every seed of the CI set must keep every invariant, and every robot must be home within
//! the settle time after the last fault. A failing seed replays with
//! `qfleet-scenario simulate --first SEED --seeds 1` (`QFLEET_SIM_TRACE=1` prints the map and
//! every input and output).

use qfleet_sim as sim;

/// Seeds that once failed and were fixed: each a regression test.
const FIXED: [u64; 48] = [
    8,  // vertex conflict at tick 3: a robot followed a peer into a cell it did not leave
    29, // the same at tick 2, with 2 robots
    69, // a restarted agent moved before it had heard where its peers were
    // A robot cut off by a partition moved on after its last state got out; coordinator and
    // peers took it for standing where it was last seen and sent another robot into its cell.
    49, 269, 580, 715, // Liveness, same cause: a stopped robot's possible cells are now kept free.
    337, 582, 979,
    // A robot in fallback held up by a peer was never where the coordinator predicted it (by its
    // intent), so it never took a plan once the coordinator was back: it now holds and rejoins.
    10, 30, 184, 232, 298, 351, 509, 532, 680, 711, 766, 833, 913,
    // The coordinator sent a robot in right behind another, which an agent refuses (the one in
    // front may not move): a stall every window, a livelock. Windows now wait those robots a tick.
    194, 265, 423, 555, 754, 850,
    // The window planner locked robots that must pass each other in a corridor (seed 21: with no
    // fault at all). A stalled fleet now follows a whole LaCAM plan.
    21, 100, 205, 435, 470, 573, 821, 929, 985,
    // A (re)started agent knew only the peers it heard from: one restarted while a peer was
    // crashed or cut off drove into it. Agents now know the whole fleet from the scenario.
    2979, 11117, 25514, 29194, 29886,
    // Liveness: a robot left out of a window (two robots predicted on one cell) was not an
    // obstacle for the others, who were sent into it and refused, window after window; its
    // possible cells are now kept free. (16275, 24386: the simulator delivered a token loss
    // meant for a killed coordinator to its successor, which then ignored that robot for good;
    // a liveliness change now reaches only the incarnation it was meant for.)
    2564, 4826, 19276, 16275, 24386,
];

/// Every seed of `summary` kept every invariant; else the first violation of each failing one.
fn assert_no_failing_seeds(summary: &sim::Summary) {
    let failing: Vec<String> = summary
        .failing
        .iter()
        .map(|o| {
            let first = &o.violations[0];
            format!("seed {}: tick {}: {}: {}", o.seed, first.tick, first.kind, first.message)
        })
        .collect();
    assert!(failing.is_empty(), "{} failing seeds:\n{}", failing.len(), failing.join("\n"));
}

#[test]
fn a_thousand_seeds_keep_every_invariant() {
    // On small maps: the large ones take seconds each in a debug build (two follow below; a
    // soak with `qfleet-scenario simulate` runs them all).
    let summary = sim::run_seeds_with(0, 1000, sim::Coverage::SMALL_MAPS);
    assert_no_failing_seeds(&summary);
    assert_eq!(summary.violations, 0);
    assert_eq!(summary.seeds, 1000);
    // Regions were on for most seeds, off for some, and states went on region keys.
    assert!(summary.region_seeds > 500 && summary.region_seeds < 1000, "{}", summary.region_seeds);
    assert!(summary.region_deliveries > 0 && summary.region_deliveries < summary.peer_deliveries);
    // Every fault kind was injected somewhere (lifelong fleets run in a test of their own).
    for kind in sim::FAULT_KINDS.into_iter().filter(|&k| k != "large-map" && k != "lifelong") {
        assert!(
            summary.faults.get(kind).copied().unwrap_or(0) > 0,
            "no {kind} injected: {:?}",
            summary.faults
        );
    }
}

/// Seeds that failed once clocks were skewed, strangers forged and JSON came in, and were fixed.
const FIXED_WITH_COVERAGE: [u64; 13] = [
    // An agent restarted with a clock origin read on a clock 2 s off the coordinator's ran 8
    // ticks ahead of the fleet and took every heartbeat for a late one: it never rejoined, its
    // states were from the future for its peers, and a peer waited for it for good. A clock
    // from the origin hint now yields to the coordinator's first trusted heartbeat.
    30, 265,
    // Old epoch, each with a second coordinator and an agent crash: the robot took the second
    // coordinator's newer epoch, its agent crashed, and the restarted agent, which kept no epoch
    // across the restart, followed the first (older) coordinator, which the robots that had not
    // restarted refuse for good. An agent now keeps its epoch floor on disk (`--epoch-file`;
    // here the agent's slot keeps it over a crash) and never takes an epoch below it. (799,
    // 6599, 9499 are on MovingAI maps. 5688 already passed without the floor once lost token
    // events healed; the other nine still fail without it.)
    799, 5688, 6599, 9164, 9499, 9506, 14212, 14806, 15525, 24952,
    // Liveness with a second coordinator and an agent crash (a robot not home in time): passes
    // with or without the floor since lost token events heal; its cause was not traced.
    21886,
];

#[test]
fn seeds_on_movingai_maps_keep_every_invariant() {
    // Two of the quick ones: 24 robots on empty-16-16 with skewed clocks, 34 on a 32x32 map
    // with a delaying, reordering network.
    for seed in [199, 999] {
        assert!(sim::maps::is_large(seed));
        let o = sim::run_seed(seed);
        assert!(o.robots >= 20 && o.faults.contains_key("large-map"), "seed {seed}: {} robots", o.robots);
        assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
    }
}

#[test]
fn a_scripted_restart_keeps_every_invariant_on_200_networks() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/10x10-hard-4-restart.toml");
    let sc = qfleet_common::scenario::Scenario::load(&path).expect("the scenario loads");
    for seed in 0..200 {
        let o = sim::scripted::run(&sc, seed).expect("the simulator runs it");
        assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
        assert_eq!(
            (o.faults.get("kill-coordinator"), o.faults.get("restart-coordinator")),
            (Some(&1), Some(&1))
        );
    }
}

/// Open findings of the soak of seeds 0-29 999 with every kind of coverage (see BENCHMARKS.md),
/// not fixed yet; each replays with `qfleet-scenario simulate --first SEED --seeds 1`. (The
/// old-epoch findings of that soak are fixed: see [`FIXED_WITH_COVERAGE`].)
/// - A robot not home in time: on MovingAI maps 1299, 10799, 13699, 18299, 18499, 18899,
///   25599; on small maps (all with a second coordinator) 4086, 19392. In 4086 robot 4 is cut
///   off and healed while the first coordinator is frozen and the second runs; the first, on
///   resuming, logs robot 4's agent as gone, and 400 ticks on still plans it (and robots 1 and
///   3 beside it) to wait where it stands, window after window. Traced with the coordinator's
///   inputs: on resuming it reads the partition's token loss from its backlog, asks for robot
///   4's tokens and gets it back at once, and takes its states from then on; the robots still
///   wait, so the trust rules are not the cause; the windows are (not traced further).
const OPEN: [u64; 9] = [1299, 10799, 13699, 18299, 18499, 18899, 25599, 4086, 19392];

#[test]
#[ignore = "open findings: liveness"]
fn open_findings_keep_every_invariant() {
    let failing: Vec<String> = OPEN
        .iter()
        .map(|&seed| sim::run_seed(seed))
        .filter(|o| !o.ok())
        .map(|o| format!("seed {}: {:?}", o.seed, o.violations.first()))
        .collect();
    assert!(failing.is_empty(), "{}", failing.join("\n"));
}

/// Every kind of coverage but lifelong fleets.
const NOT_LIFELONG: sim::Coverage = sim::Coverage { lifelong: false, ..sim::Coverage::ALL };

#[test]
fn fixed_seeds_stay_fixed() {
    for seed in FIXED {
        // As it was pinned, and with the coverage added since.
        let o = sim::run_seed_with(seed, sim::Coverage::CLASSIC);
        assert!(o.ok(), "seed {seed} as pinned: {:?}", o.violations.first());
        // With the coverage added since, but lifelong fleets: a lifelong seed is another run
        // (checked, and its open findings pinned, in the lifelong test below).
        let o = sim::run_seed_with(seed, NOT_LIFELONG);
        assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
    }
    for seed in FIXED_WITH_COVERAGE {
        let o = sim::run_seed_with(seed, NOT_LIFELONG);
        assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
    }
}

#[test]
fn a_seed_replays_exactly() {
    for seed in [3, 17, 49] {
        let (a, b) = (sim::run_seed(seed), sim::run_seed(seed));
        assert_eq!((a.ticks, &a.faults, a.arrived), (b.ticks, &b.faults, b.arrived), "seed {seed}");
        assert_eq!(a.violations, b.violations);
        // Every robot went the same way, tick by tick, not only as far.
        assert!(a.trajectories.iter().any(|t| !t.is_empty()), "seed {seed}: no robot moved");
        assert_eq!(a.trajectories, b.trajectories, "seed {seed}: trajectories differ");
    }
}

#[test]
fn the_settle_bound_grows_with_the_longest_route() {
    use qfleet_common::grid::{Grid, Pos};
    use qfleet_common::scenario::RobotSpec;
    let robot = |id, start: (u32, u32), goal: (u32, u32)| RobotSpec {
        id,
        start: Pos::new(start.0, start.1),
        goal: Pos::new(goal.0, goal.1),
        start_time: 0,
    };
    let small = Grid::open(10, 10);
    assert_eq!(sim::settle_ticks_for(&small, &[robot(0, (0, 0), (9, 9))]), sim::SETTLE_TICKS);
    let corridor = Grid::open(300, 1);
    let robots = [robot(0, (0, 0), (10, 0)), robot(1, (299, 0), (50, 0))];
    assert_eq!(sim::settle_ticks_for(&corridor, &robots), 4 * 249, "four times the longest route");
}

/// Open findings among the first lifelong seeds (see `sim::lifelong`), not fixed yet; each
/// replays with `qfleet-scenario simulate --first SEED --seeds 1`. (Fixed since they were found:
/// an errand handed out of id order to a robot that had done a higher one was never done, as
/// both the errand book and the agent read "the last errand done" as "every lower one done";
/// and errands an outranked coordinator sent that nobody took now count as dropped, as a
/// stopped coordinator's do.)
/// - An errand taken and not done within the run: 900, 419, 434, 521, 533, 810, 1044, 1347,
///   1915, 427, 634, 2171. In 521 the robot on it crashed while a second coordinator ran, which
///   had never heard of the errand; when its agent restarted, the coordinator that had handed
///   it out had since seen the robot on the second one's errands and no longer resent it.
/// - An errand done twice: 824 (by two robots). (902, an errand done by a robot while cut off
///   and then forgotten by its agent's crash, which the coordinator sent it again, is fixed: a
///   restarted robot standing on its errand's cell had finished it.)
const OPEN_LIFELONG: [u64; 13] = [900, 419, 434, 521, 533, 810, 1044, 1347, 1915, 427, 634, 2171, 824];

#[test]
#[ignore = "open lifelong findings"]
fn open_lifelong_findings_keep_every_invariant() {
    let failing: Vec<String> = OPEN_LIFELONG
        .iter()
        .map(|&seed| sim::run_seed_with(seed, sim::Coverage::SMALL_MAPS_LIFELONG))
        .filter(|o| !o.ok())
        .map(|o| format!("seed {}: {:?}", o.seed, o.violations.first()))
        .collect();
    assert!(failing.is_empty(), "{} failing:\n{}", failing.len(), failing.join("\n"));
}

#[test]
fn five_hundred_lifelong_seeds_keep_every_invariant() {
    // A lifelong fleet on small maps, for a fixed number of ticks past its last fault: no
    // errand done twice or held by two robots at once, every errand handed out before the last
    // fault done, and the safety invariants of every seed.
    let summary = sim::run_lifelong_seeds(0, 500, &OPEN_LIFELONG, 2);
    assert_no_failing_seeds(&summary);
    assert_eq!((summary.lifelong_seeds, summary.seeds), (500, 500));
    assert_eq!(summary.faults.get("lifelong"), Some(&500));
    // The fleets did errands, many a seed, under faults.
    assert!(summary.errands.done > 500 * 10, "{:?}", summary.errands);
    assert!(summary.faults.get("restart-coordinator").copied().unwrap_or(0) > 50, "{:?}", summary.faults);
}
