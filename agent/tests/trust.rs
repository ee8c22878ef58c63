//! A stranger cannot take over an agent over real Zenoh: a session that does not hold the
//! coordinator's liveliness token publishes a heartbeat with a huge epoch and tick (JSON, as a
//! plain Zenoh client would), and a heartbeat that copies the real coordinator's session id but
//! carries the same absurd epoch; the agent keeps the real coordinator's clock and epoch, does
//! not fall back, and counts what it refused.

use qfleet_common::wire::{Encoding, HeartbeatMsg, Mode, StateMsg, WIRE_VERSION};
use qfleet_net::clock::unix_ms_now as unix_ms;
use qfleet_net::payload::{decode_sample, put, zenoh_encoding};
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_forged_heartbeat_without_the_token_changes_nothing() {
    let fleet = "agent-trust";
    let keys = FleetKeys::new(fleet);
    let port = qfleet_net::config::free_loopback_port().expect("a free loopback port");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // The real coordinator: a session with the token, heartbeats every 50 ms naming its id.
    let listen = ZenohArgs { listen: vec![endpoint.clone()], ..Default::default() };
    let coordinator =
        qfleet_net::config::open(&listen, Role::Coordinator).await.expect("open coordinator session");
    let zid = coordinator.zid().to_string();
    let _token = coordinator.liveliness().declare_token(keys.coordinator_alive(&zid)).await.expect("token");
    let epoch = unix_ms();
    let dir = tempfile::tempdir().expect("temp dir");
    let stats_path = dir.path().join("agent.json");
    let mut agent = Killed(
        Command::new(env!("CARGO_BIN_EXE_qfleet-agent"))
            .args(["--robot", "0", "--start", "0,0", "--goal", "4,4", "--tick-ms", "50", "--fleet", fleet])
            .arg("--map-file")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/mapf/empty-8-8.map"))
            .args(["--connect", &endpoint])
            .arg("--stats-out")
            .arg(&stats_path)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn qfleet-agent"),
    );
    let connect = ZenohArgs { connect: vec![endpoint.clone()], ..Default::default() };
    let stranger = qfleet_net::config::open(&connect, Role::Observer).await.expect("open stranger session");
    let states = coordinator.declare_subscriber(keys.robot_states(0)).await.expect("subscribe");

    let started = Instant::now();
    let tick_of = |at: Instant| 100 + (at.duration_since(started).as_millis() / 50) as u64;
    let mut last_state: Option<StateMsg> = None;
    let mut forged = false;
    while started.elapsed() < Duration::from_secs(6) {
        let hb = HeartbeatMsg {
            v: WIRE_VERSION,
            tick: tick_of(Instant::now()),
            epoch,
            robots: 1,
            coordinator: zid.clone(),
        };
        put(&coordinator, &keys.heartbeat(), &hb, Encoding::Bincode).await.expect("heartbeat");
        if started.elapsed() > Duration::from_secs(2) && !forged {
            forged = true;
            let forged_hb = r#"{"v":1,"tick":1000000000,"epoch":4611686018427387904,"robots":0}"#;
            stranger
                .put(keys.heartbeat(), forged_hb)
                .encoding(zenoh_encoding(Encoding::Json))
                .await
                .expect("put");
            let copied = format!(
                r#"{{"v":1,"tick":1000000000,"epoch":4611686018427387904,"robots":0,"coordinator":"{zid}"}}"#
            );
            stranger
                .put(keys.heartbeat(), copied)
                .encoding(zenoh_encoding(Encoding::Json))
                .await
                .expect("put");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        while let Ok(Some(sample)) = states.try_recv() {
            if let Ok((s, _)) = decode_sample::<StateMsg>(&sample) {
                if forged {
                    let now_tick = tick_of(Instant::now());
                    assert!(
                        s.tick + 5 >= now_tick && s.tick <= now_tick + 2,
                        "the agent's tick {} left the real clock ({now_tick}) after the forgery",
                        s.tick
                    );
                    assert_ne!(s.mode, Mode::Fallback, "the agent abandoned the real coordinator");
                }
                last_state = Some(s);
            }
        }
    }
    let last = last_state.expect("the agent published states");
    assert!(last.tick > 100, "the agent never took the real coordinator's clock: {last:?}");
    assert!(forged);
    // Stop the agent and read what it counted.
    let pid = agent.0.id().to_string();
    let _ = Command::new("kill").args(["-TERM", &pid]).status();
    let until = Instant::now() + Duration::from_secs(10);
    while agent.0.try_wait().ok().flatten().is_none() && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let stats = qfleet_agent::stats::AgentStats::read(&stats_path).expect("agent stats");
    assert!(stats.untrusted_dropped >= 1, "the stranger's heartbeat was not refused as untrusted: {stats:?}");
    assert!(stats.epochs_refused >= 1, "the copied-id heartbeat's epoch was not refused: {stats:?}");
    assert_eq!(stats.fallback_entries, 0, "{stats:?}");
    let _ = stranger.close().await;
    let _ = coordinator.close().await;
}
