//! The agent binary rejects bad input with a clear message and exit code 2, without a panic and
//! without touching the network. (Building this test also builds the `qfleet-agent` binary, which
//! the multi-process tests of the scenario runner spawn.)

use std::process::Command;

fn agent(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_qfleet-agent")).args(args).output().expect("run qfleet-agent");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn scenario(name: &str) -> String {
    format!("{}/../scenarios/paper/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn help_lists_the_options() {
    let out = Command::new(env!("CARGO_BIN_EXE_qfleet-agent")).arg("--help").output().expect("run");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in ["--robot", "--robots", "--silence-ms", "--clock-origin-ms", "--zenoh-config"] {
        assert!(text.contains(flag), "--help must list {flag}: {text}");
    }
}

#[test]
fn a_missing_scenario_file_is_named() {
    let (code, err) = agent(&["no/such/scenario.toml", "--robot", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no/such/scenario.toml"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_robot_that_is_not_in_the_scenario_is_an_error() {
    let path = scenario("10x10-hard-4.toml");
    let (code, err) = agent(&[&path, "--robot", "99"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robot 99 is not in scenario"), "{err}");
}

#[test]
fn a_zero_tick_is_rejected() {
    let path = scenario("10x10-hard-4.toml");
    let (code, err) = agent(&[&path, "--robot", "1", "--tick-ms", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--tick-ms must be at least 1"), "{err}");
}

#[test]
fn bad_planner_settings_name_the_scenario_file_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = std::fs::read_to_string(scenario("10x10-hard-4.toml")).expect("scenario");
    let text = format!("{}\n", text.trim_end());
    let line = text.lines().count() + 2;
    for (extra, what) in [
        ("[planner]\nannealer = \"annealing\"\n", "`sa`"),
        ("[planner]\ncommit = 0\n", "commit"),
        ("[planner]\nwindow = 0\n", "window"),
    ] {
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, format!("{text}{extra}")).expect("write");
        let (code, err) = agent(&[path.to_str().expect("utf-8 path"), "--robot", "1"]);
        assert_eq!(code, 2, "{extra}: {err}");
        assert!(err.contains(&format!("bad.toml:{line}")) && err.contains(what), "{extra}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn fleet_names_that_would_be_wildcards_are_refused() {
    let path = scenario("10x10-hard-4.toml");
    for name in ["a*", "x/y", "$", "a b", ""] {
        let (code, err) = agent(&[&path, "--robot", "1", "--fleet", name]);
        assert_eq!(code, 2, "--fleet {name:?}: {err}");
        assert!(err.contains("--fleet"), "{err}");
    }
}

#[test]
fn robots_lists_are_checked_before_the_network() {
    let path = scenario("10x10-hard-4.toml");
    // Ids missing from the scenario are named.
    let (code, err) = agent(&[&path, "--robots", "1..=4,7,9"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots 7, 9 (2 of 6) are not in scenario"), "{err}");
    let (code, err) = agent(&[&path, "--robots", "0..3"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robot 0 is not in scenario"), "{err}");
    // A malformed list is a usage error naming it.
    let (code, err) = agent(&[&path, "--robots", "4..2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--robots") && err.contains("range is empty"), "{err}");
    // Several robots need `{id}` in their per-robot output paths.
    let dir = tempfile::tempdir().expect("temp dir");
    let stats = dir.path().join("stats.json");
    let (code, err) = agent(&[&path, "--robots", "1..=4", "--stats-out", stats.to_str().expect("utf-8")]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--stats-out") && err.contains("{id}"), "{err}");
    let trajectory = dir.path().join("t.jsonl");
    let (code, err) =
        agent(&[&path, "--robots", "1,2", "--trajectory-out", trajectory.to_str().expect("utf-8")]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--trajectory-out") && err.contains("{id}"), "{err}");
    assert!(!trajectory.exists(), "nothing is written for a refused command line");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn robots_excludes_robot_and_start_goal() {
    let path = scenario("10x10-hard-4.toml");
    for args in [
        vec![path.as_str(), "--robots", "1,2", "--robot", "1"],
        vec!["--robots", "1,2", "--start", "0,0", "--goal", "1,1"],
    ] {
        let (code, err) = agent(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("cannot be used with"), "{args:?}: {err}");
    }
    let (code, err) = agent(&[&path]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--robot"), "{err}");
}
