//! Stateless recovery of the real coordinator binary: started while a robot is already running
//! on the fleet's clock, it adopts that clock from the robot's states and resumes planning at a
//! window boundary ahead of it, in a new epoch.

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

#[tokio::test(flavor = "multi_thread")]
async fn a_restarted_coordinator_adopts_the_running_clock() {
    let fleet = "serve-recovery";
    let port = free_port();
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/5x5-easy-1.toml");
    let _coordinator = Killed(
        Command::new(env!("CARGO_BIN_EXE_qfleet-coordinator"))
            .arg("serve")
            .arg(&scenario)
            .args(["--fleet", fleet, "--listen", &format!("tcp/127.0.0.1:{port}"), "--tick-ms", "50"])
            .args(["--epoch", "7"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn qfleet-coordinator"),
    );
    let args = ZenohArgs { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
    let session = qfleet_net::config::open(&args, Role::Observer).await.expect("open a client session");
    let keys = FleetKeys::new(fleet);
    let heartbeats = session.declare_subscriber(keys.heartbeat()).await.expect("subscribe");
    let plans = session.declare_subscriber(keys.plan(1)).await.expect("subscribe");

    // The robot has been running for 1000 ticks, in fallback, standing on its start cell.
    let started = Instant::now();
    let mut heartbeat: Option<HeartbeatMsg> = None;
    let mut plan: Option<PlanMsg> = None;
    while plan.is_none() || heartbeat.is_none() {
        assert!(started.elapsed() < Duration::from_secs(30), "no heartbeat and plan within 30 s");
        let tick = 1000 + (started.elapsed().as_millis() / 50) as u64;
        let state = format!(
            r#"{{"v":1,"robot":1,"tick":{tick},"pos":[0,0],"goal":[4,4],"mode":"fallback","plan_window":null}}"#
        );
        session.put(keys.state(1), state).encoding(zenoh_encoding(Encoding::Json)).await.expect("put");
        tokio::time::sleep(Duration::from_millis(50)).await;
        while let Ok(Some(sample)) = heartbeats.try_recv() {
            if let Ok((hb, _)) = decode_sample::<HeartbeatMsg>(&sample) {
                heartbeat = Some(hb);
            }
        }
        while let Ok(Some(sample)) = plans.try_recv() {
            plan = decode_sample::<PlanMsg>(&sample).ok().map(|(p, _)| p);
        }
    }
    let (hb, plan) = (heartbeat.expect("heartbeat"), plan.expect("plan"));
    let now_tick = 1000 + (started.elapsed().as_millis() / 50) as u64;
    assert_eq!(hb.epoch, 7);
    assert!(
        hb.tick >= 1000 && hb.tick <= now_tick + 2,
        "heartbeat tick {} vs robot clock {now_tick}",
        hb.tick
    );
    assert_eq!(plan.epoch, 7);
    assert!(
        plan.start_tick > 1000,
        "the plan resumes ahead of the running clock, not at tick {}",
        plan.start_tick
    );
    assert_eq!(plan.path.first(), Some(&[0, 0]));
    let _ = session.close().await;
}
