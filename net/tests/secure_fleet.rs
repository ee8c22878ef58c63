//! The secured mode over real Zenoh sessions on loopback: members talk over mutual TLS, each
//! member's messages are checked against its certificate, and a process without the fleet's
//! credentials can neither publish nor read.
//!
//! Negative checks are ordered, not timed: a forbidden message is sent before an allowed one on
//! the same link, so once the allowed one has arrived the forbidden one would have too.

use std::path::Path;
use std::time::Duration;

use qfleet_net::credentials;
use qfleet_net::secure::{FleetPolicy, Member};
use qfleet_net::{Role, ZenohArgs};
use zenoh::Session;
use zenoh::sample::Locality;

const FLEET: &str = "secured";
/// Generous bound for a message that must arrive on a loaded machine.
const ARRIVAL: Duration = Duration::from_secs(20);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

async fn member(dir: Option<&Path>, role: Role, listen: Option<&str>, connect: &str) -> Session {
    let args = ZenohArgs {
        listen: listen.map(|l| vec![l.to_string()]).unwrap_or_default(),
        connect: vec![connect.to_string()],
        zenoh_config: None,
        mode: None,
        secure: dir.map(Path::to_path_buf),
    };
    qfleet_net::config::open(&args, role).await.unwrap()
}

/// Keys received by a subscriber on the whole fleet, as strings with their payload.
async fn next_sample(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> (String, String) {
    let sample = tokio::time::timeout(ARRIVAL, sub.recv_async()).await.expect("a sample in time").unwrap();
    let payload = sample.payload().try_to_string().map(|s| s.to_string()).unwrap_or_default();
    (sample.key_expr().as_str().to_string(), payload)
}

async fn wait_for_peers(session: &Session, n: usize) {
    let deadline = tokio::time::Instant::now() + ARRIVAL;
    while session.info().peers_zid().await.count() < n {
        assert!(tokio::time::Instant::now() < deadline, "members did not connect");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn members_are_held_to_their_own_keys_and_strangers_are_shut_out() {
    let creds = tempfile::tempdir().unwrap();
    let policy = FleetPolicy { fleet: FLEET.into(), robots: vec![1, 2] };
    credentials::create(creds.path(), &policy, &credentials::default_names()).unwrap();
    let dir = |m: Member| creds.path().join(m.common_name());
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");

    let coordinator =
        member(Some(&dir(Member::Coordinator)), Role::Coordinator, Some(&endpoint), "tcp/127.0.0.1:1").await;
    let robot1 = member(Some(&dir(Member::Robot(1))), Role::Agent, None, &endpoint).await;
    let robot2 = member(Some(&dir(Member::Robot(2))), Role::Agent, None, &endpoint).await;
    wait_for_peers(&coordinator, 2).await;
    wait_for_peers(&robot1, 1).await;

    let everything = format!("qfleet/{FLEET}/**");
    let seen_by_robot1 = robot1.declare_subscriber(everything.as_str()).await.unwrap();
    let seen_by_coordinator = coordinator.declare_subscriber(everything.as_str()).await.unwrap();

    // The stranger: the plain-TCP form of the coordinator's endpoint, no credentials.
    let args = ZenohArgs { connect: vec![endpoint.clone()], ..Default::default() };
    let mut plain_config = qfleet_net::config::build_config(&args, Role::Observer).unwrap();
    plain_config.insert_json5("connect/timeout_ms", "0").unwrap();
    let stranger = zenoh::open(plain_config).await.unwrap();
    let seen_by_stranger =
        stranger.declare_subscriber(everything.as_str()).allowed_origin(Locality::Remote).await.unwrap();
    // A stranger that speaks TLS and trusts the fleet CA, but has no member certificate.
    let tls_stranger_dir = tempfile::tempdir().unwrap();
    std::fs::copy(dir(Member::Robot(1)).join(credentials::CA_FILE), tls_stranger_dir.path().join("ca.pem"))
        .unwrap();
    let mut tls_config = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", "[]".to_string()),
        ("connect/endpoints", format!("[\"tls/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_string()),
        ("connect/timeout_ms", "0".to_string()),
        (
            "transport/link/tls/root_ca_certificate",
            format!("{:?}", tls_stranger_dir.path().join("ca.pem").display().to_string()),
        ),
    ] {
        tls_config.insert_json5(k, &v).unwrap();
    }
    let tls_stranger = zenoh::open(tls_config).await.unwrap();
    let seen_by_tls_stranger =
        tls_stranger.declare_subscriber(everything.as_str()).allowed_origin(Locality::Remote).await.unwrap();
    for s in [&stranger, &tls_stranger] {
        let forged = "{\"v\":1,\"tick\":1000000000,\"epoch\":4611686018427387904,\"robots\":0}";
        s.put(format!("qfleet/{FLEET}/coordinator/heartbeat"), forged).await.unwrap();
        s.put(format!("qfleet/{FLEET}/robot/1/plan"), "forged plan").await.unwrap();
        s.put(format!("qfleet/{FLEET}/robot/2/state"), "forged state").await.unwrap();
    }

    // Robot 2 tries what only others may do, then does what it may.
    robot2.put(format!("qfleet/{FLEET}/coordinator/heartbeat"), "forged by robot 2").await.unwrap();
    robot2.put(format!("qfleet/{FLEET}/robot/1/plan"), "forged by robot 2").await.unwrap();
    robot2.put(format!("qfleet/{FLEET}/robot/2/plan"), "forged by robot 2").await.unwrap();
    robot2.put(format!("qfleet/{FLEET}/robot/1/state"), "forged by robot 2").await.unwrap();
    // Region keys: robot 2 may not put on robot 1's, not even nested under a key of its own.
    robot2.put(format!("qfleet/{FLEET}/robot/1/state/0_0"), "forged by robot 2").await.unwrap();
    robot2.put(format!("qfleet/{FLEET}/robot/1/state/robot/2/x"), "forged by robot 2").await.unwrap();
    robot2.put(format!("qfleet/{FLEET}/robot/2/state/3_4"), "robot 2 region state").await.unwrap();
    for seen in [&seen_by_robot1, &seen_by_coordinator] {
        assert_eq!(
            next_sample(seen).await,
            (format!("qfleet/{FLEET}/robot/2/state/3_4"), "robot 2 region state".to_string())
        );
    }
    robot2.put(format!("qfleet/{FLEET}/robot/2/state"), "robot 2 state").await.unwrap();
    assert_eq!(
        next_sample(&seen_by_robot1).await,
        (format!("qfleet/{FLEET}/robot/2/state"), "robot 2 state".to_string())
    );
    assert_eq!(
        next_sample(&seen_by_coordinator).await,
        (format!("qfleet/{FLEET}/robot/2/state"), "robot 2 state".to_string())
    );

    // The coordinator's heartbeat and plans reach the robots.
    coordinator.put(format!("qfleet/{FLEET}/coordinator/heartbeat"), "real heartbeat").await.unwrap();
    coordinator.put(format!("qfleet/{FLEET}/robot/1/plan"), "real plan").await.unwrap();
    assert_eq!(
        next_sample(&seen_by_robot1).await,
        (format!("qfleet/{FLEET}/coordinator/heartbeat"), "real heartbeat".to_string())
    );
    assert_eq!(
        next_sample(&seen_by_robot1).await,
        (format!("qfleet/{FLEET}/robot/1/plan"), "real plan".to_string())
    );

    // The strangers never joined: no link, nothing read.
    assert_eq!(stranger.info().peers_zid().await.count(), 0);
    assert_eq!(tls_stranger.info().peers_zid().await.count(), 0);
    assert!(seen_by_stranger.try_recv().unwrap().is_none());
    assert!(seen_by_tls_stranger.try_recv().unwrap().is_none());
    // And nothing they sent arrived anywhere (the robot's next message is the one below).
    robot2.put(format!("qfleet/{FLEET}/robot/2/state"), "last").await.unwrap();
    assert_eq!(
        next_sample(&seen_by_robot1).await,
        (format!("qfleet/{FLEET}/robot/2/state"), "last".to_string())
    );
}
