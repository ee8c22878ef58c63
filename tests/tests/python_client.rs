//! The Python example client (`examples/python/plan_follower.py`, eclipse-zenoh from PyPI) joins
//! a fleet of the real coordinator and follows its plans to its goal. The interpreter is
//! `QFLEET_PYTHON`, else `python3` when it imports zenoh, else a virtual environment it makes
//! under target/ from examples/python/requirements.txt; when none can import zenoh the test
//! fails, saying how to install it, so that CI never passes it by skipping it.

use qfleet_harness::process::{Binaries, ChildGuard, free_port};
use qfleet_net::{Role, ZenohArgs};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The interpreter the test runs the client with.
const PYTHON_VAR: &str = "QFLEET_PYTHON";

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python() -> String {
    std::env::var(PYTHON_VAR).unwrap_or_else(|_| "python3".to_string())
}

/// Why the test cannot run here, if it cannot.
fn python_missing(python: &str) -> Option<String> {
    match Command::new(python).args(["-c", "import zenoh"]).output() {
        Err(e) => Some(format!("cannot run {python} ({e})")),
        Ok(out) if !out.status.success() => Some(format!(
            "{python} cannot import zenoh: {}",
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
        )),
        Ok(_) => None,
    }
}

/// The virtual environment the test makes for itself when no interpreter is named and
/// `python3` cannot import zenoh (the one `.ci/run` makes, too).
fn venv_dir() -> PathBuf {
    workspace().join("target/python-venv")
}

/// Makes [`venv_dir`] with examples/python/requirements.txt installed; the error says which step
/// failed and how to do it by hand.
fn make_venv() -> Result<String, String> {
    let venv = venv_dir();
    let python = venv.join("bin/python");
    let run = |cmd: &mut Command, what: &str| -> Result<(), String> {
        match cmd.output() {
            Err(e) => Err(format!("{what}: {e}")),
            Ok(out) if !out.status.success() => {
                Err(format!("{what}: {}", String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")))
            }
            Ok(_) => Ok(()),
        }
    };
    if !python.exists() {
        run(Command::new("python3").arg("-m").arg("venv").arg(&venv), "python3 -m venv")?;
    }
    let requirements = workspace().join("examples/python/requirements.txt");
    run(
        Command::new(&python)
            .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r"])
            .arg(&requirements),
        "pip install -r examples/python/requirements.txt",
    )?;
    Ok(python.display().to_string())
}

/// The interpreter to run the client with: `QFLEET_PYTHON`, else `python3` when it imports zenoh,
/// else a virtual environment made once under target/. Panics, saying how to install it by
/// hand, when none of them can import zenoh: the test fails rather than skip.
fn python_with_zenoh() -> String {
    static CHOSEN: std::sync::OnceLock<Result<String, String>> = std::sync::OnceLock::new();
    let chosen = CHOSEN.get_or_init(|| {
        let named = std::env::var(PYTHON_VAR).is_ok();
        let python = python();
        match python_missing(&python) {
            None => Ok(python),
            Some(reason) if named => Err(reason),
            Some(reason) => make_venv()
                .and_then(|venv| python_missing(&venv).map_or(Ok(venv), Err))
                .map_err(|e| format!("{reason}; and a virtual environment could not be made: {e}")),
        }
    });
    match chosen {
        Ok(python) => python.clone(),
        Err(reason) => panic!(
            "the Python client test needs eclipse-zenoh: {reason}. Install it in a virtual \
             environment and name its interpreter in {PYTHON_VAR}:\n  python3 -m venv target/python-venv\n  \
             target/python-venv/bin/pip install -r examples/python/requirements.txt\n  \
             export {PYTHON_VAR}=$PWD/target/python-venv/bin/python"
        ),
    }
}

/// A coordinator serving `scenario` (in `scenarios/paper/`) on `endpoint` for `fleet`.
fn coordinator(dir: &Path, scenario: &str, fleet: &str, endpoint: &str, tick_ms: u64) -> ChildGuard {
    let bins = Binaries::locate_once().expect("fleet binaries");
    let args: Vec<String> = vec![
        "serve".into(),
        workspace().join("scenarios/paper").join(scenario).display().to_string(),
        "--fleet".into(),
        fleet.into(),
        "--listen".into(),
        endpoint.into(),
        "--tick-ms".into(),
        tick_ms.to_string(),
        "--stats-out".into(),
        dir.join("coordinator.stats.json").display().to_string(),
    ];
    ChildGuard::spawn("coordinator", &bins.coordinator, &args, &dir.join("coordinator.log")).unwrap()
}

/// The Python plan follower as robot `id` from `start` to `goal`.
fn python_robot(
    python: &str,
    fleet: &str,
    endpoint: &str,
    robot: (u32, &str, &str),
    timeout_s: u32,
) -> Child {
    let (id, start, goal) = robot;
    Command::new(python)
        .arg(workspace().join("examples/python/plan_follower.py"))
        .args(["--fleet", fleet, "--connect", endpoint, "--robot", &id.to_string()])
        .args(["--start", start, "--goal", goal, "--timeout-s", &timeout_s.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the Python client starts")
}

#[test]
fn python_robots_join_a_fleet_and_follow_its_plans_to_their_goals() {
    let python = python_with_zenoh();
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let fleet = format!("py-{}", std::process::id());
    let mut coordinator = coordinator(dir.path(), "5x5-easy-2.toml", &fleet, &endpoint, 100);
    // Robots 1 and 2 of the scenario: opposite corners, crossing paths.
    let robots = [(1, "0,0", "4,4"), (2, "0,4", "4,0")];
    let children: Vec<_> = robots.iter().map(|&r| python_robot(&python, &fleet, &endpoint, r, 60)).collect();
    for (child, (id, _, goal)) in children.into_iter().zip(robots) {
        let out = child.wait_with_output().unwrap();
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "robot {id} failed:\n{stdout}\n{stderr}");
        let goal = goal.replace(',', ", ");
        assert!(stdout.contains(&format!("robot {id} arrived at [{goal}]")), "{stdout}");
        assert!(stdout.contains("0 messages dropped"), "{stdout}");
    }
    coordinator.terminate(Duration::from_secs(5));
    let stats = std::fs::read_to_string(dir.path().join("coordinator.stats.json")).unwrap_or_default();
    assert!(stats.contains("windows"), "coordinator stats: {stats}");
}

/// The client is a plan follower without fallback: once the coordinator is killed, its clock
/// stops and it holds its cell (at most the one step of a heartbeat already on its way), never
/// going on along the rest of its plan on its own.
#[test]
fn a_python_robot_holds_its_cell_while_the_coordinator_is_gone() {
    let python = python_with_zenoh();
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let fleet = format!("py-hold-{}", std::process::id());
    // Slow ticks: the robot needs eight of them to its goal, and is killed after its first move.
    let mut coordinator = coordinator(dir.path(), "5x5-easy-1.toml", &fleet, &endpoint, 300);
    let observer = ZenohArgs { connect: vec![endpoint.clone()], ..Default::default() };
    let config = qfleet_net::config::build_config(&observer, Role::Observer).unwrap();
    let session = zenoh::open(config).wait().expect("observer session");
    let states = session.declare_subscriber(format!("qfleet/{fleet}/robot/1/state")).wait().unwrap();
    let mut robot = python_robot(&python, &fleet, &endpoint, (1, "0,0", "4,4"), 8);
    let cell = |sample: &zenoh::sample::Sample| -> Option<(u64, [u64; 2])> {
        let state: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).ok()?;
        let pos = state["pos"].as_array()?;
        Some((state["tick"].as_u64()?, [pos.first()?.as_u64()?, pos.get(1)?.as_u64()?]))
    };
    let until = Instant::now() + Duration::from_secs(30);
    let at_kill = loop {
        assert!(Instant::now() < until, "the robot never moved");
        if let Ok(Some(sample)) = states.recv_timeout(Duration::from_millis(100))
            && let Some((tick, pos)) = cell(&sample)
            && tick > 0
            && pos != [0, 0]
        {
            coordinator.kill();
            break pos;
        }
    };
    let mut last = at_kill;
    while robot.try_wait().unwrap().is_none() {
        if let Ok(Some(sample)) = states.recv_timeout(Duration::from_millis(100))
            && let Some((_, pos)) = cell(&sample)
        {
            last = pos;
        }
    }
    let out = robot.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "the robot went on alone: {stderr}");
    let steps = last[0].abs_diff(at_kill[0]) + last[1].abs_diff(at_kill[1]);
    assert!(steps <= 1, "the robot went on from {at_kill:?} to {last:?} without a coordinator");
    assert_ne!(last, [4, 4]);
    assert!(stderr.contains(&format!("at [{}, {}]", last[0], last[1])), "{stderr}");
}

/// `requirements.txt` pins the eclipse-zenoh of the Rust build (Cargo.lock), so the example
/// speaks the protocol version of the fleet it joins.
#[test]
fn the_python_requirements_pin_the_zenoh_of_the_rust_build() {
    let lock = std::fs::read_to_string(workspace().join("Cargo.lock")).expect("Cargo.lock");
    let version = lock
        .split("[[package]]")
        .find_map(|p| {
            let mut lines = p.lines().map(str::trim);
            (lines.find(|l| !l.is_empty()) == Some("name = \"zenoh\""))
                .then(|| lines.next())
                .flatten()
                .and_then(|l| l.strip_prefix("version = \""))
                .and_then(|l| l.strip_suffix('"'))
                .map(String::from)
        })
        .expect("zenoh in Cargo.lock");
    let requirements = std::fs::read_to_string(workspace().join("examples/python/requirements.txt"))
        .expect("requirements.txt");
    let pins: Vec<&str> =
        requirements.lines().map(str::trim).filter(|l| !l.starts_with('#') && !l.is_empty()).collect();
    assert_eq!(pins, [format!("eclipse-zenoh=={version}")]);
}
