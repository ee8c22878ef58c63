//! The Python example client (`examples/python/agent.py`, eclipse-zenoh from PyPI) joins a
//! fleet of the real coordinator and follows its plans to its goal. Skipped, with the reason
//! printed, when `python3` or its `zenoh` module is not available.

use qfleet_tests::process::{Binaries, ChildGuard, free_port};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Why the test cannot run here, if it cannot.
fn python_missing() -> Option<String> {
    match Command::new("python3").args(["-c", "import zenoh"]).output() {
        Err(e) => Some(format!("no python3 ({e})")),
        Ok(out) if !out.status.success() => Some(format!(
            "python3 cannot import zenoh (pip install eclipse-zenoh): {}",
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
        )),
        Ok(_) => None,
    }
}

#[test]

fn python_robots_join_a_fleet_and_follow_its_plans_to_their_goals() {
    if let Some(reason) = python_missing() {
        eprintln!("skipping the Python client test: {reason}");
        return;
    }
    let bins = Binaries::locate_once().expect("fleet binaries");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let fleet = format!("py-{}", std::process::id());
    let scenario = workspace().join("scenarios/paper/5x5-easy-2.toml");
    let stats = dir.path().join("coordinator.stats.json");
    let args: Vec<String> = vec![
        "serve".into(),
        scenario.display().to_string(),
        "--fleet".into(),
        fleet.clone(),
        "--listen".into(),
        endpoint.clone(),
        "--tick-ms".into(),
        "100".into(),
        "--stats-out".into(),
        stats.display().to_string(),
    ];
    let mut coordinator =
        ChildGuard::spawn("coordinator", &bins.coordinator, &args, &dir.path().join("coordinator.log"))
            .unwrap();
    // Robots 1 and 2 of the scenario: opposite corners, crossing paths.
    let robots = [(1, "0,0", "4,4"), (2, "0,4", "4,0")];
    let children: Vec<_> = robots
        .iter()
        .map(|(id, start, goal)| {
            Command::new("python3")
                .arg(workspace().join("examples/python/agent.py"))
                .args(["--fleet", &fleet, "--connect", &endpoint, "--robot", &id.to_string()])
                .args(["--start", start, "--goal", goal, "--timeout-s", "60"])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("python3 starts")
        })
        .collect();
    for (child, (id, _, goal)) in children.into_iter().zip(robots) {
        let out = child.wait_with_output().unwrap();
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "robot {id} failed:\n{stdout}\n{stderr}");
        let goal = goal.replace(',', ", ");
        assert!(stdout.contains(&format!("robot {id} arrived at [{goal}]")), "{stdout}");
        assert!(stdout.contains("0 messages dropped"), "{stdout}");
    }
    coordinator.terminate(Duration::from_secs(5));
    let stats = std::fs::read_to_string(&stats).unwrap_or_default();
    assert!(stats.contains("windows"), "coordinator stats: {stats}");
}
