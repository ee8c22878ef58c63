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
    for flag in ["--robot", "--silence-ms", "--clock-origin-ms", "--zenoh-config"] {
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
