//! The real coordinator binary over real Zenoh: bad payloads on a state key do not stop it, a
//! JSON state gets a JSON plan back, and the `map` queryable answers in either encoding.

use qfleet_common::wire::{self, Encoding, MapMsg, PlanMsg, StateMsg};
use qfleet_net::payload::{decode_sample, zenoh_encoding};
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A coordinator process, stopped when dropped.
struct Coordinator {
    child: Child,
    port: u16,
    stats: PathBuf,
    _dir: tempfile::TempDir,
}

impl Drop for Coordinator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    listener.local_addr().expect("local address").port()
}

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("scenarios/paper").join(name)
}

fn start_coordinator(fleet: &str, scenario_file: &Path) -> Coordinator {
    let dir = tempfile::tempdir().expect("temp dir");
    let stats = dir.path().join("stats.json");
    let port = free_port();
    let child = Command::new(env!("CARGO_BIN_EXE_qfleet-coordinator"))
        .arg("serve")
        .arg(scenario_file)
        .args(["--fleet", fleet, "--listen", &format!("tcp/127.0.0.1:{port}"), "--tick-ms", "50"])
        .arg("--stats-out")
        .arg(&stats)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn qfleet-coordinator");
    Coordinator { child, port, stats, _dir: dir }
}

async fn client(port: u16) -> zenoh::Session {
    let args = ZenohArgs { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
    qfleet_net::config::open(&args, Role::Observer).await.expect("open a client session")
}

/// Query `map` until the coordinator answers (it is up and its declarations reached us).
async fn wait_for_map(session: &zenoh::Session, keys: &FleetKeys, selector: &str) -> (MapMsg, Encoding) {
    let until = Instant::now() + Duration::from_secs(30);
    while Instant::now() < until {
        if let Ok(replies) = session.get(selector).timeout(Duration::from_millis(500)).await {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result()
                    && let Ok(found) = decode_sample::<MapMsg>(sample)
                {
                    return found;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("no answer from {} within 30 s", keys.map());
}

async fn put_raw(session: &zenoh::Session, key: &str, bytes: Vec<u8>, enc: Encoding) {
    session.put(key, bytes).encoding(zenoh_encoding(enc)).await.expect("put");
}

fn stop(coordinator: &mut Coordinator) -> serde_json::Value {
    let status =
        Command::new("kill").args(["-TERM", &coordinator.child.id().to_string()]).status().expect("kill");
    assert!(status.success());
    let until = Instant::now() + Duration::from_secs(15);
    loop {
        if let Some(status) = coordinator.child.try_wait().expect("wait") {
            assert!(status.success(), "coordinator exited with {status}");
            break;
        }
        assert!(Instant::now() < until, "coordinator did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
    let text = std::fs::read_to_string(&coordinator.stats).expect("stats file written on SIGTERM");
    serde_json::from_str(&text).expect("stats are JSON")
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_payloads_are_dropped_and_a_json_state_gets_a_json_plan() {
    let fleet = "serve-robust";
    let mut coordinator = start_coordinator(fleet, &scenario("5x5-easy-1.toml"));
    let session = client(coordinator.port).await;
    let keys = FleetKeys::new(fleet);
    let plans = session.declare_subscriber(keys.plan(1)).await.expect("subscribe to plans");
    wait_for_map(&session, &keys, &keys.map()).await;

    let state_key = keys.state(1);
    put_raw(&session, &state_key, vec![0xde, 0xad, 0xbe, 0xef, 0x00, 0x01], Encoding::Bincode).await;
    put_raw(&session, &state_key, b"{ not json".to_vec(), Encoding::Json).await;
    let wrong =
        r#"{"v":99,"robot":1,"tick":0,"pos":[0,0],"goal":[4,4],"mode":"centralized","plan_window":null}"#;
    put_raw(&session, &state_key, wrong.as_bytes().to_vec(), Encoding::Json).await;
    put_raw(&session, &state_key, vec![b'x'; wire::MAX_MESSAGE_BYTES + 1], Encoding::Bincode).await;
    let stranger = StateMsg::new(42, 0, [1, 1], [4, 4]);
    put_raw(&session, &keys.state(42), wire::encode(&stranger, Encoding::Json), Encoding::Json).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(coordinator.child.try_wait().expect("wait").is_none(), "the coordinator died on bad input");

    // A state that names no live token of robot 1 is not taken.
    let untrusted =
        r#"{"v":1,"robot":1,"tick":0,"pos":[0,0],"goal":[4,4],"mode":"centralized","plan_window":null}"#;
    put_raw(&session, &state_key, untrusted.as_bytes().to_vec(), Encoding::Json).await;
    // A plain JSON state, as a client with only a Zenoh library would send it: it holds the
    // robot's liveliness token and names its session id.
    let zid = session.zid().to_string();
    let _token = session.liveliness().declare_token(keys.robot_alive(1, &zid)).await.expect("token");
    let state = format!(
        r#"{{"v":1,"robot":1,"tick":0,"pos":[0,0],"goal":[4,4],"mode":"centralized","plan_window":null,"agent":"{zid}"}}"#
    );
    let until = Instant::now() + Duration::from_secs(30);
    let (plan, enc) = loop {
        assert!(Instant::now() < until, "no plan for the JSON robot within 30 s");
        put_raw(&session, &state_key, state.as_bytes().to_vec(), Encoding::Json).await;
        match tokio::time::timeout(Duration::from_millis(200), plans.recv_async()).await {
            Ok(Ok(sample)) => break decode_sample::<PlanMsg>(&sample).expect("a well-formed plan"),
            _ => continue,
        }
    };
    assert_eq!(enc, Encoding::Json, "a JSON robot is answered in JSON");
    assert_eq!(plan.robot, 1);
    assert_eq!(plan.path.first(), Some(&[0, 0]), "the plan starts at the robot's cell");
    assert!(plan.path.len() >= 2);
    assert!(plan.path.windows(2).all(|w| w[0][0].abs_diff(w[1][0]) + w[0][1].abs_diff(w[1][1]) <= 1));

    let stats = stop(&mut coordinator);
    assert!(stats["malformed_dropped"].as_u64().unwrap_or(0) >= 4, "{stats}");
    assert!(stats["unknown_robot_ids"].as_u64().unwrap_or(0) >= 1, "{stats}");
    assert!(stats["windows_planned"].as_u64().unwrap_or(0) >= 1, "{stats}");
    assert!(stats["untrusted_dropped"].as_u64().unwrap_or(0) >= 1, "{stats}");
    let _ = session.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn the_map_queryable_answers_in_both_encodings() {
    let fleet = "serve-map";
    let _coordinator = start_coordinator(fleet, &scenario("10x10-hard-4.toml"));
    let _port = _coordinator.port;
    let session = client(_coordinator.port).await;
    let keys = FleetKeys::new(fleet);
    let (map, enc) = wait_for_map(&session, &keys, &keys.map()).await;
    assert_eq!(enc, Encoding::Bincode);
    assert_eq!((map.width, map.height), (10, 10));
    assert_eq!(map.rows[1], "....@@....");
    let (json_map, enc) = wait_for_map(&session, &keys, &format!("{}?encoding=json", keys.map())).await;
    assert_eq!(enc, Encoding::Json);
    assert_eq!(json_map, map);
    let _ = session.close().await;
}
