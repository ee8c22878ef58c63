//! A secured fleet end to end: real coordinator and agent processes over mutual TLS with the
//! fleet's access-control policy, a stranger forging heartbeats, plans and states from the
//! start, and a coordinator killed and restarted. The run must succeed as if the stranger were
//! not there, and the stranger must neither link to any member nor read any fleet message.

use qfleet_common::scenario::run::{FaultAction, FaultSection};
use qfleet_harness::process::Binaries;
use qfleet_harness::runner::{self, RunOptions, Source};
use std::path::PathBuf;

#[test]
fn a_secured_fleet_shuts_out_a_stranger_and_survives_a_coordinator_restart() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/10x10-hard-4.toml");
    let faults = vec![
        FaultSection { action: FaultAction::Forge, tick: 1 },
        FaultSection { action: FaultAction::KillCoordinator, tick: 4 },
        FaultSection { action: FaultAction::RestartCoordinator, tick: 8 },
    ];
    let opts = RunOptions {
        tick_ms: Some(100),
        max_ticks: Some(200),
        faults: Some(faults),
        work_dir: Some(dir.path().to_path_buf()),
        binaries: Some(Binaries::locate_once().expect("fleet binaries")),
        secure: true,
        ..RunOptions::default()
    };
    let outcome = runner::run(&Source::Toml(scenario), &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    let report = &outcome.report;
    assert!(report.secure);
    assert!(
        report.success,
        "secured run failed: {}\n{}run dir {}",
        outcome.check.summary(10),
        report.table(),
        outcome.work_dir.display()
    );
    assert_eq!((report.conflicts.vertex, report.conflicts.swap), (0, 0));
    let stranger = report.stranger.as_ref().expect("the forge fault ran");
    assert!(stranger.forged_sent > 0, "the stranger forged nothing: {stranger:?}");
    assert_eq!(stranger.messages_read, 0, "the stranger read fleet messages: {stranger:?}");
    assert_eq!(stranger.peers_linked, 0, "a member linked to the stranger: {stranger:?}");
    // The kill was noticed and the agents rejoined the restarted coordinator.
    assert!(report.fallback.agents_switched > 0, "{}", report.table());
    assert!(report.fallback.rejoin_ms_max.is_some(), "no agent rejoined: {}", report.table());
}
