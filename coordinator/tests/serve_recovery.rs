//! Stateless recovery of the real coordinator binary: a coordinator plans for a robot that runs
//! on the fleet's clock, is killed, and a new one started in its place adopts the running clock
//! from the robot's states and resumes planning ahead of it, in a newer epoch than the first.

use qfleet_common::wire::{Encoding, HeartbeatMsg, PlanMsg};
use qfleet_net::payload::{decode_sample, zenoh_encoding};
use qfleet_net::{FleetKeys, Role, ZenohArgs};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    listener.local_addr().expect("local address").port()
}

fn start_coordinator(fleet: &str, endpoint: &str) -> Killed {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/5x5-easy-1.toml");
    Killed(
        Command::new(env!("CARGO_BIN_EXE_qfleet-coordinator"))
            .arg("serve")
            .arg(&scenario)
            .args(["--fleet", fleet, "--connect", endpoint, "--tick-ms", "50"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn qfleet-coordinator"),
    )
}

/// Publish the robot's state (it has been running for 1000 ticks, in fallback, standing on its
/// start cell) until a heartbeat and a plan from a coordinator other than `not_from` arrive.
async fn until_planned(
    session: &zenoh::Session,
    keys: &FleetKeys,
    started: Instant,
    not_from: Option<&str>,
) -> (HeartbeatMsg, PlanMsg) {
    let heartbeats = session.declare_subscriber(keys.heartbeat()).await.expect("subscribe");
    let plans = session.declare_subscriber(keys.plan(1)).await.expect("subscribe");
    let zid = session.zid().to_string();
    let waited = Instant::now();
    let mut heartbeat: Option<HeartbeatMsg> = None;
    let mut plan: Option<PlanMsg> = None;
    loop {
        if let (Some(h), Some(p)) = (&heartbeat, &plan) {
            return (h.clone(), p.clone());
        }
        assert!(waited.elapsed() < Duration::from_secs(60), "no heartbeat and plan within 60 s");
        let tick = 1000 + (started.elapsed().as_millis() / 50) as u64;
        let state = format!(
            r#"{{"v":1,"robot":1,"tick":{tick},"pos":[0,0],"goal":[4,4],"mode":"fallback","plan_window":null,"agent":"{zid}"}}"#
        );
        session.put(keys.state(1), state).encoding(zenoh_encoding(Encoding::Json)).await.expect("put");
        tokio::time::sleep(Duration::from_millis(50)).await;
        let other = |c: &str| not_from.is_none_or(|n| n != c);
        while let Ok(Some(sample)) = heartbeats.try_recv() {
            if let Ok((hb, _)) = decode_sample::<HeartbeatMsg>(&sample)
                && other(&hb.coordinator)
            {
                heartbeat = Some(hb);
            }
        }
        while let Ok(Some(sample)) = plans.try_recv() {
            if let Ok((p, _)) = decode_sample::<PlanMsg>(&sample)
                && other(&p.coordinator)
            {
                plan = Some(p);
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_restarted_coordinator_adopts_the_running_clock_in_a_newer_epoch() {
    let fleet = "serve-recovery";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let args = ZenohArgs { listen: vec![endpoint.clone()], ..Default::default() };
    let session = qfleet_net::config::open(&args, Role::Observer).await.expect("open the robot's session");
    let keys = FleetKeys::new(fleet);
    let zid = session.zid().to_string();
    let _token = session.liveliness().declare_token(keys.robot_alive(1, &zid)).await.expect("token");
    let started = Instant::now();

    let first = start_coordinator(fleet, &endpoint);
    let (hb1, plan1) = until_planned(&session, &keys, started, None).await;
    assert_eq!(plan1.epoch, hb1.epoch);
    assert!(!hb1.coordinator.is_empty(), "heartbeats name the coordinator");
    drop(first); // killed
    let killed_tick = 1000 + (started.elapsed().as_millis() / 50) as u64;

    let _second = start_coordinator(fleet, &endpoint);
    let (hb2, plan2) = until_planned(&session, &keys, started, Some(&hb1.coordinator)).await;
    let now_tick = 1000 + (started.elapsed().as_millis() / 50) as u64;
    assert!(
        hb2.epoch > hb1.epoch,
        "the restarted coordinator's epoch {} is not newer than {}",
        hb2.epoch,
        hb1.epoch
    );
    assert_eq!(plan2.epoch, hb2.epoch);
    assert_eq!(plan2.coordinator, hb2.coordinator);
    assert!(
        hb2.tick >= killed_tick && hb2.tick <= now_tick + 2,
        "heartbeat tick {} vs robot clock {now_tick}",
        hb2.tick
    );
    assert!(
        plan2.start_tick > killed_tick,
        "the plan resumes ahead of the running clock, not at tick {}",
        plan2.start_tick
    );
    assert_eq!(plan2.path.first(), Some(&[0, 0]));
    let _ = session.close().await;
}
