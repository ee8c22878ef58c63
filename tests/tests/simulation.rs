//! The deterministic fleet simulation in CI: a fixed set of seeds, each a random small map,
//! fleet, network (delay, loss, duplication, reordering) and fault schedule (partitions,
//! coordinator kill, freeze and restart, agent crashes), must keep every invariant, and the same
//! seed must replay the same run.

use qfleet_tests::sim;

#[test]
fn a_thousand_seeds_keep_every_invariant() {
    let summary = sim::run_seeds(0, 1000);
    let failing: Vec<String> = summary
        .failing
        .iter()
        .take(10)
        .map(|o| {
            let first = &o.violations[0];
            format!("seed {}: tick {}: {}: {}", o.seed, first.tick, first.kind, first.message)
        })
        .collect();
    assert!(
        failing.is_empty(),
        "{} failing seeds, first ones:\n{}",
        summary.failing.len(),
        failing.join("\n")
    );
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
fn a_seed_replays_exactly() {
    for seed in [3, 17, 123] {
        let (a, b) = (sim::run_seed(seed), sim::run_seed(seed));
        assert_eq!((a.ticks, &a.faults, a.arrived), (b.ticks, &b.faults, b.arrived), "seed {seed}");
        assert_eq!(a.violations, b.violations);
    }
}
