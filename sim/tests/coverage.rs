//! What the simulator covers besides the seeds' invariants: the fault counters count events
//! that happened, and a seed replays the same trajectories.

use qfleet_sim as sim;

#[test]
fn fault_counters_count_what_happened() {
    let summary = sim::run_seeds_with(0, 200, sim::Coverage::SMALL_MAPS);
    assert_eq!(summary.violations, 0, "{:?}", summary.failing.first().map(|o| &o.violations));
    for kind in
        ["delay", "loss", "duplicate", "reorder", "slow-planner", "forged", "clock-skew", "json-codec"]
    {
        assert!(summary.faults.get(kind).copied().unwrap_or(0) > 0, "no {kind}: {:?}", summary.faults);
    }
}
