//! The `qfleet-scenario` command line: a scenario file with `[run]` and `[[faults]]` end to end
//! (report JSON keys, solution file, trace), and clear errors for bad input.

use qfleet_common::checker;
use qfleet_common::scenario::Scenario;
use qfleet_common::solution::Solution;
use qfleet_harness::process::Binaries;
use qfleet_harness::trace::read_trace;
use std::path::PathBuf;
use std::process::Command;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scenario_cmd() -> Command {
    // The runner finds the coordinator and agent next to itself; make sure they are fresh.
    Binaries::locate_once().expect("fleet binaries");
    Command::new(env!("CARGO_BIN_EXE_qfleet-scenario"))
}

#[test]
fn a_scenario_file_with_a_kill_fault_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (report, solution, trace) =
        (dir.path().join("report.json"), dir.path().join("run.solution"), dir.path().join("trace.jsonl"));
    let scenario = workspace().join("scenarios/10x10-hard-4-kill.toml");
    let out = scenario_cmd()
        .arg("run")
        .arg(&scenario)
        .args(["--quiet", "--tick-ms", "100", "--max-ticks", "150"])
        .arg("--report")
        .arg(&report)
        .arg("--solution-out")
        .arg(&solution)
        .arg("--trace")
        .arg(&trace)
        .arg("--work-dir")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("detection max"), "no final table:\n{stdout}");

    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let mut keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "agent_processes",
            "agents",
            "agents_per_process",
            "arrived",
            "conflicts",
            "coordinator_nice",
            "fallback",
            "fleet_nice",
            "freezes",
            "late_ticks",
            "makespan",
            "max_ticks",
            "max_ticks_reason",
            "messages",
            "network",
            "news_waits",
            "secure",
            "soc",
            "soc_lb",
            "stalls",
            "success",
            "topology",
            "topology_reason",
            "traffic",
            "trajectories",
            "windows"
        ]
    );
    assert_eq!(json["success"], true);
    // Four agent processes: `auto` runs them as a mesh, and says so.
    assert_eq!(json["topology"], "mesh");
    assert!(json["topology_reason"].as_str().is_some_and(|r| r.starts_with("auto")), "{json}");
    assert_eq!(
        (json["max_ticks"].as_u64(), json["max_ticks_reason"].as_str()),
        (Some(150), Some("--max-ticks"))
    );
    assert!(stdout.contains("tick cap") && stdout.contains("topology"), "{stdout}");
    assert_eq!(json["fleet_nice"], qfleet_harness::runner::DEFAULT_FLEET_NICE);
    assert_eq!(json["coordinator_nice"], qfleet_harness::runner::DEFAULT_COORDINATOR_NICE);
    assert_eq!(json["fallback"]["agents_switched"], 4);
    assert!(json["fallback"]["detection_ms_max"].as_f64().is_some());
    for key in ["centralized", "fallback"] {
        assert!(json["conflicts"]["by_mode"][key]["vertex"].is_u64());
    }
    for key in [
        "planned",
        "missed_deadline",
        "repaired",
        "qubo_won",
        "lacam_searches",
        "robots_left_out",
        "plan_ms_p50",
        "plan_ms_p99",
    ] {
        assert!(json["windows"].get(key).is_some(), "windows.{key} missing");
    }

    // The executed run is a valid solution of the scenario.
    let sc = Scenario::load(&scenario).unwrap();
    let sol = Solution::load(&solution).unwrap();
    let check = checker::check(&sc.grid, &sc.starts(), &sc.goals(), &sol.paths);
    assert!(check.feasible, "{}", check.summary(5));

    // The trace has the fault and states from every robot.
    let lines = read_trace(&trace).unwrap();
    assert!(lines.iter().any(|l| matches!(&l.event, qfleet_harness::trace::TraceEvent::Fault { action, tick: 4, .. } if action == "kill-coordinator")));
    for r in &sc.robots {
        assert!(
            lines
                .iter()
                .any(|l| matches!(&l.event, qfleet_harness::trace::TraceEvent::State(s) if s.robot == r.id))
        );
    }
}

#[test]
fn unknown_fault_actions_are_named_and_nothing_starts() {
    let scenario = workspace().join("scenarios/paper/10x10-hard-4.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_qfleet-scenario"))
        .arg("run")
        .arg(&scenario)
        .args(["--fault", "kill-coordinatr@3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--fault") && stderr.contains("kill-coordinatr"), "{stderr}");
}

#[test]
fn a_bad_fault_in_a_scenario_file_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(workspace().join("scenarios/paper/5x5-easy-1.toml")).unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, format!("{text}\n[[faults]]\naction = \"kill-agent\"\ntick = 2\n")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_qfleet-scenario")).arg("run").arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.toml") && stderr.contains("needs a robot id"), "{stderr}");
}

#[test]
fn a_fault_naming_an_unknown_robot_is_an_error() {
    let scenario = workspace().join("scenarios/paper/10x10-hard-4.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_qfleet-scenario"))
        .arg("run")
        .arg(&scenario)
        .args(["--fault", "kill-agent:42@3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("robot 42"), "{stderr}");
}

/// A scenario that is the 5x5 easy one plus `extra`, as `bad.toml` in `dir`; returns its path and
/// the 1-based line of the first line of `extra`.
fn with_extra(dir: &std::path::Path, extra: &str) -> (PathBuf, usize) {
    let text = std::fs::read_to_string(workspace().join("scenarios/paper/5x5-easy-1.toml")).unwrap();
    let path = dir.join("bad.toml");
    let text = format!("{}\n", text.trim_end());
    let line = text.lines().count() + 1;
    std::fs::write(&path, format!("{text}{extra}")).unwrap();
    (path, line)
}

#[test]
fn bad_settings_in_a_scenario_file_name_the_file_and_line_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, offset, what) in [
        ("[planner]\nannealer = \"annealing\"\n", 1, "`sa`"),
        ("[planner]\nwindow = 4\ncommit = 9\n", 2, "commit = 9"),
        ("[run]\nplanner = \"quantum\"\n", 1, "`classical`"),
        ("[run]\nfleet = \"a/*\"\n", 1, "may not contain"),
    ] {
        let (path, line) = with_extra(dir.path(), extra);
        let out = Command::new(env!("CARGO_BIN_EXE_qfleet-scenario")).arg("run").arg(&path).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{extra}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let at = format!("bad.toml:{}", line + offset);
        assert!(
            stderr.contains(&at) && stderr.contains(what),
            "{extra}: expected {at} and {what} in {stderr}"
        );
    }
}

#[test]
fn fleet_names_with_wildcards_are_refused_on_the_command_line() {
    let scenario = workspace().join("scenarios/paper/5x5-easy-1.toml");
    // `--fleet-name` is the old spelling of `--fleet`, kept as an alias.
    for (flag, name) in [("--fleet", "a*"), ("--fleet", "a/b"), ("--fleet-name", "$x"), ("--fleet", "")] {
        let out = Command::new(env!("CARGO_BIN_EXE_qfleet-scenario"))
            .arg("run")
            .arg(&scenario)
            .args([flag, name])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{name}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("fleet name"), "{name}: {stderr}");
    }
}
