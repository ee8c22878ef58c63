//! The deterministic fleet simulation in CI: a fixed set of seeds, each a random small map,
//! fleet, network (delay, loss, duplication, reordering) and fault schedule (partitions,
//! coordinator kill, freeze and restart, agent crashes), checked against every invariant, and
//! the same seed must replay the same run.
//!
//! Not every seed passes yet. The seeds below are the open findings of the simulator, each
//! replayable with `qfleet-scenario simulate --first SEED --seeds 1` (`QFLEET_SIM_TRACE=1`
//! prints every input and output): the test fails on any other failing seed, so a regression
//! is caught, and on a listed seed that starts to pass, so the list only shrinks.

use qfleet_tests::sim;

/// Seeds of `0..1000` that break a safety invariant (two robots on one cell): open bugs.
const OPEN_SAFETY: [u64; 4] = [49, 269, 580, 715];
/// Seeds of `0..1000` where some robot is not home 400 ticks after the last fault: open bugs
/// (livelock or deadlock in fallback, or a robot left waiting after a partition).
const OPEN_LIVENESS: [u64; 31] = [
    10, 21, 30, 100, 184, 194, 205, 232, 265, 298, 337, 351, 423, 435, 470, 509, 532, 555, 573, 582, 680,
    711, 754, 766, 821, 833, 850, 913, 929, 979, 985,
];
/// Seeds that once failed and were fixed: each a regression test.
const FIXED: [u64; 3] = [
    8,  // vertex conflict at tick 3: a robot followed a peer into a cell it did not leave
    29, // the same at tick 2, with 2 robots
    69, // a restarted agent moved before it had heard where its peers were
];

#[test]
fn a_thousand_seeds_keep_every_invariant_but_the_listed_open_ones() {
    let summary = sim::run_seeds(0, 1000);
    let mut unexpected = Vec::new();
    for o in &summary.failing {
        let safety = o.violations.iter().any(|v| v.kind != "not-arrived");
        let listed = if safety { OPEN_SAFETY.contains(&o.seed) } else { OPEN_LIVENESS.contains(&o.seed) };
        if !listed {
            let first = &o.violations[0];
            unexpected
                .push(format!("seed {}: tick {}: {}: {}", o.seed, first.tick, first.kind, first.message));
        }
    }
    assert!(unexpected.is_empty(), "new failing seeds:\n{}", unexpected.join("\n"));
    let failing: Vec<u64> = summary.failing.iter().map(|o| o.seed).collect();
    let fixed: Vec<u64> =
        OPEN_SAFETY.iter().chain(&OPEN_LIVENESS).copied().filter(|s| !failing.contains(s)).collect();
    assert!(fixed.is_empty(), "seeds {fixed:?} pass now: take them off the open lists");
    // Every fault kind was injected somewhere.
    for kind in sim::FAULT_KINDS {
        assert!(
            summary.faults.get(kind).copied().unwrap_or(0) > 0,
            "no {kind} injected: {:?}",
            summary.faults
        );
    }
}

#[test]
fn fixed_seeds_stay_fixed() {
    for seed in FIXED {
        let o = sim::run_seed(seed);
        assert!(o.ok(), "seed {seed}: {:?}", o.violations.first());
    }
}

#[test]
fn a_seed_replays_exactly() {
    for seed in [3, 17, 49] {
        let (a, b) = (sim::run_seed(seed), sim::run_seed(seed));
        assert_eq!((a.ticks, &a.faults, a.arrived), (b.ticks, &b.faults, b.arrived), "seed {seed}");
        assert_eq!(a.violations, b.violations);
    }
}
