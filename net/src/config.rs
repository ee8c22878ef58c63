//! Zenoh session configuration: the embedded loopback default, or a user's JSON5 file.
//!
//! The embedded default needs no router: the coordinator listens on a loopback endpoint, agents
//! connect to it and also listen on an ephemeral loopback port. Gossip scouting (on by default in
//! Zenoh) tells every peer the others' endpoints, so agents form a mesh and keep talking when the
//! coordinator is gone. Multicast scouting is off (nothing leaks onto the LAN), the scouting delay
//! is short so start-up is fast, failed connections are retried quickly, and the link lease is
//! short so a frozen process is noticed within about half a second.
//!
//! With `--zenoh-config FILE` the file is the whole configuration (for example peers or clients
//! of `zenohd` routers across machines); explicit `--listen` / `--connect` / `--zenoh-mode` flags
//! are applied on top.
//!
//! `--zenoh-mode client` is the deployment Zenoh recommends for large fleets: the process is a
//! client of the routers given with `--connect`, listens on nothing and takes no part in gossip,
//! so n processes hold n links to the routers instead of a full mesh of n² / 2. [`router_config`]
//! is the configuration of such a router (the scenario runner opens one in its own process).

use std::path::PathBuf;

/// Which process a session is for; it picks the default endpoints.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Role {
    /// Listens on [`DEFAULT_COORDINATOR_ENDPOINT`] unless told otherwise.
    Coordinator,
    /// Connects to [`DEFAULT_COORDINATOR_ENDPOINT`] and listens on an ephemeral loopback port.
    Agent,
    /// A recorder or test client: like an agent.
    Observer,
}

/// The coordinator's default TCP port. Not 7447 (the port of `zenohd` and of the ROS 2
/// `rmw_zenoh` router, so a qfleet fleet on a ROS 2 machine would collide with it), nor 7446
/// (Zenoh multicast scouting) or 8000 (the Zenoh REST plugin).
pub const DEFAULT_PORT: u16 = 7481;

/// The default coordinator endpoint: loopback, [`DEFAULT_PORT`].
pub const DEFAULT_COORDINATOR_ENDPOINT: &str = "tcp/127.0.0.1:7481";

/// Lowest port [`free_loopback_port`] hands out.
const FIRST_LISTEN_PORT: u16 = 10_000;

/// A TCP port on 127.0.0.1 that is free right now (bound and released), for the ephemeral
/// endpoints of tests and scenario runs.
///
/// It is taken below the kernel's ephemeral range (`ip_local_port_range`), never from it: a
/// port the kernel hands out for port 0 or for an outgoing connection can be given to another
/// socket in the moment between this check and the listener that uses it, and in a fleet run
/// hundreds of Zenoh links open at once (a coordinator once failed to bind its port so). Ports
/// are tried one after another from a point that differs per process and call, so processes
/// that look for ports at the same time start far apart; with no room below the ephemeral
/// range it falls back to port 0.
pub fn free_loopback_port() -> std::io::Result<u16> {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let ephemeral = ephemeral_range_start().unwrap_or(32_768);
    if ephemeral > FIRST_LISTEN_PORT + 100 {
        let span = u32::from(ephemeral - FIRST_LISTEN_PORT);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let seed = std::process::id().wrapping_mul(7_919).wrapping_add(nanos / 1_000);
        for _ in 0..span.min(2_000) {
            let offset = seed.wrapping_add(NEXT.fetch_add(1, Ordering::Relaxed).wrapping_mul(13)) % span;
            let port = FIRST_LISTEN_PORT + offset as u16;
            if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
                return Ok(port);
            }
        }
    }
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

/// The first port of the kernel's ephemeral range, where the system says.
fn ephemeral_range_start() -> Option<u16> {
    let range = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok()?;
    range.split_whitespace().next()?.parse().ok()
}

/// Link lease of the embedded default, in milliseconds.
pub const DEFAULT_LEASE_MS: u64 = 500;

/// Link lease between a router and its clients, in milliseconds. Longer than the embedded
/// default's: the router topology is for large fleets on loaded machines, where a client or the
/// router can be starved of CPU for more than half a second; a lost link withdraws every token
/// of the process (its peers then take it for stopped) and, reopened at once, made the router
/// mix up the client's declared key expressions (payloads arrived on the wrong keys). A killed
/// process's link still closes at once (its socket is closed), and a frozen coordinator is
/// caught by its heartbeats' silence, not by the lease; only a frozen or cut-off client's
/// tokens stay up longer, and its peers keep clear of every cell it could reach meanwhile.
pub const ROUTER_LEASE_MS: u64 = 2_000;

/// How a process joins the Zenoh network (`--zenoh-mode`).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ZenohMode {
    /// A peer: listens, connects, and links to every peer gossip tells it about (a full mesh).
    #[default]
    Peer,
    /// A client of the routers given with `--connect`: one link per router, listens on nothing.
    Client,
}

impl ZenohMode {
    fn json(self) -> &'static str {
        match self {
            ZenohMode::Peer => "\"peer\"",
            ZenohMode::Client => "\"client\"",
        }
    }
}

/// Command-line flags every qfleet process accepts for its Zenoh session.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ZenohArgs {
    /// Zenoh mode: `peer` (a full mesh over gossip, the embedded default) or `client` (of the
    /// Zenoh routers given with --connect; listens on nothing).
    #[arg(long = "zenoh-mode", value_name = "MODE", value_enum)]
    pub mode: Option<ZenohMode>,
    /// Endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7481.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7481.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file used instead of the embedded default.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Secured mode: this member's credentials folder (fleet CA, own certificate and key, fleet
    /// access-control policy). Every link is then mutual TLS and every message is checked
    /// against the sender's certificate.
    #[arg(long = "secure", value_name = "DIR")]
    pub secure: Option<PathBuf>,
}

/// Why a Zenoh session could not be configured or opened.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("cannot read Zenoh configuration {path}: {reason}")]
    ConfigFile { path: String, reason: String },
    #[error("invalid Zenoh setting {key} = {value}: {reason}")]
    Setting { key: String, value: String, reason: String },
    #[error("--zenoh-mode client: {0}")]
    Client(&'static str),
    #[error("cannot open the Zenoh session: {0}")]
    Open(String),
    #[error(transparent)]
    Secure(#[from] crate::secure::SecureError),
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), NetError> {
    config.insert_json5(key, value).map_err(|e| NetError::Setting {
        key: key.to_string(),
        value: value.to_string(),
        reason: e.to_string(),
    })
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// Build the session configuration for `role` from the flags.
pub fn build_config(args: &ZenohArgs, role: Role) -> Result<zenoh::Config, NetError> {
    let mut config = unsecured_config(args, role)?;
    if let Some(dir) = &args.secure {
        crate::secure::apply(&mut config, dir)?;
    }
    Ok(config)
}

fn unsecured_config(args: &ZenohArgs, role: Role) -> Result<zenoh::Config, NetError> {
    if args.mode == Some(ZenohMode::Client) {
        if !args.listen.is_empty() {
            return Err(NetError::Client("a client listens on nothing; drop --listen"));
        }
        if args.connect.is_empty() && args.zenoh_config.is_none() {
            return Err(NetError::Client("give the routers to connect to with --connect ENDPOINT"));
        }
    }
    let tls = |endpoints: &[String]| -> Vec<String> {
        if args.secure.is_some() {
            endpoints.iter().map(|e| crate::secure::tls_endpoint(e)).collect()
        } else {
            endpoints.to_vec()
        }
    };
    if let Some(path) = &args.zenoh_config {
        let mut config = zenoh::Config::from_file(path)
            .map_err(|e| NetError::ConfigFile { path: path.display().to_string(), reason: e.to_string() })?;
        if !args.listen.is_empty() {
            set(&mut config, "listen/endpoints", &json_list(&tls(&args.listen)))?;
        }
        if !args.connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&tls(&args.connect)))?;
        }
        if let Some(mode) = args.mode {
            set(&mut config, "mode", mode.json())?;
        }
        return Ok(config);
    }
    let mode = args.mode.unwrap_or_default();
    let (listen, connect) = match mode {
        ZenohMode::Peer => default_endpoints(args, role),
        ZenohMode::Client => (Vec::new(), args.connect.clone()),
    };
    let (listen, connect) = (tls(&listen), tls(&connect));
    let mut config = zenoh::Config::default();
    set(&mut config, "mode", mode.json())?;
    set(&mut config, "listen/endpoints", &json_list(&listen))?;
    set(&mut config, "connect/endpoints", &json_list(&connect))?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    set(&mut config, "scouting/gossip/enabled", "true")?;
    set(&mut config, "scouting/delay", "100")?;
    set(
        &mut config,
        "connect/retry",
        "{ period_init_ms: 50, period_max_ms: 250, period_increase_factor: 1.5 }",
    )?;
    let lease = if mode == ZenohMode::Client { ROUTER_LEASE_MS } else { DEFAULT_LEASE_MS };
    set(&mut config, "transport/link/tx/lease", &lease.to_string())?;
    set(&mut config, "transport/link/tx/keep_alive", "4")?;
    if mode == ZenohMode::Client {
        // A client's first connection waits for its router (the default gives up at once), and
        // reconnects are retried as above.
        set(&mut config, "connect/timeout_ms", "10000")?;
    }
    Ok(config)
}

/// The configuration of a Zenoh router for a fleet of clients: listens on `listen`, connects to
/// the fleet's other routers at `peers` (none for a lone router; a router per host links to the
/// others, and the routers route between their clients), no multicast scouting, the clients'
/// lease [`ROUTER_LEASE_MS`] (a killed client's tokens are withdrawn as soon as its link closes,
/// a frozen one's within the lease).
pub fn router_config(listen: &[String], peers: &[String]) -> Result<zenoh::Config, NetError> {
    let mut config = zenoh::Config::default();
    set(&mut config, "mode", "\"router\"")?;
    set(&mut config, "listen/endpoints", &json_list(listen))?;
    set(&mut config, "connect/endpoints", &json_list(peers))?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    set(&mut config, "transport/link/tx/lease", &ROUTER_LEASE_MS.to_string())?;
    set(&mut config, "transport/link/tx/keep_alive", "4")?;
    Ok(config)
}

fn default_endpoints(args: &ZenohArgs, role: Role) -> (Vec<String>, Vec<String>) {
    let ephemeral = vec!["tcp/127.0.0.1:0".to_string()];
    let coordinator = vec![DEFAULT_COORDINATOR_ENDPOINT.to_string()];
    let or =
        |given: &Vec<String>, default: Vec<String>| if given.is_empty() { default } else { given.clone() };
    match role {
        Role::Coordinator => (or(&args.listen, coordinator), args.connect.clone()),
        Role::Agent | Role::Observer => (or(&args.listen, ephemeral), or(&args.connect, coordinator)),
    }
}

/// Open a session with the configuration for `role`.
pub async fn open(args: &ZenohArgs, role: Role) -> Result<zenoh::Session, NetError> {
    let config = build_config(args, role)?;
    zenoh::open(config).await.map_err(|e| NetError::Open(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_endpoint_uses_the_default_port_and_not_zenohd_s() {
        assert!(DEFAULT_COORDINATOR_ENDPOINT.ends_with(&format!(":{DEFAULT_PORT}")));
        assert_ne!(DEFAULT_PORT, 7447);
    }

    /// Listen ports come from below the kernel's ephemeral range, so no outgoing connection
    /// or port-0 listener can take one between the check and its use; each is bindable.
    #[test]
    fn free_ports_are_bindable_and_outside_the_ephemeral_range() {
        let ephemeral = ephemeral_range_start().unwrap_or(32_768);
        let ports: Vec<u16> = (0..20).map(|_| free_loopback_port().unwrap()).collect();
        for &port in &ports {
            assert!(port > 0);
            if ephemeral > FIRST_LISTEN_PORT + 100 {
                assert!((FIRST_LISTEN_PORT..ephemeral).contains(&port), "{port} vs {ephemeral}");
            }
            drop(std::net::TcpListener::bind(("127.0.0.1", port)).unwrap());
        }
        let distinct: std::collections::BTreeSet<u16> = ports.iter().copied().collect();
        assert!(distinct.len() > 15, "calls one after another spread out: {ports:?}");
    }

    #[test]
    fn embedded_defaults_build() {
        for role in [Role::Coordinator, Role::Agent, Role::Observer] {
            build_config(&ZenohArgs::default(), role).unwrap();
        }
        let args = ZenohArgs { listen: vec!["tcp/127.0.0.1:7999".into()], ..Default::default() };
        let (listen, connect) = default_endpoints(&args, Role::Coordinator);
        assert_eq!(listen, vec!["tcp/127.0.0.1:7999".to_string()]);
        assert!(connect.is_empty());
        let (listen, connect) = default_endpoints(&ZenohArgs::default(), Role::Agent);
        assert_eq!(listen, vec!["tcp/127.0.0.1:0".to_string()]);
        assert_eq!(connect, vec![DEFAULT_COORDINATOR_ENDPOINT.to_string()]);
    }

    #[test]
    fn a_config_file_is_read_and_bad_ones_are_named() {
        let dir = std::env::temp_dir().join(format!("qfleet-net-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("peer.json5");
        std::fs::write(&good, "{ mode: 'client', connect: { endpoints: ['tcp/127.0.0.1:7447'] } }").unwrap();
        let args = ZenohArgs { zenoh_config: Some(good), ..Default::default() };
        build_config(&args, Role::Agent).unwrap();
        let bad = dir.join("bad.json5");
        std::fs::write(&bad, "{ mode: ").unwrap();
        let args = ZenohArgs { zenoh_config: Some(bad.clone()), ..Default::default() };
        let err = build_config(&args, Role::Agent).unwrap_err().to_string();
        assert!(err.contains("bad.json5"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn client_mode_connects_to_the_routers_and_listens_on_nothing() {
        let args = ZenohArgs {
            mode: Some(ZenohMode::Client),
            connect: vec!["tcp/127.0.0.1:7999".into()],
            ..Default::default()
        };
        for role in [Role::Coordinator, Role::Agent, Role::Observer] {
            let config = build_config(&args, role).unwrap();
            assert_eq!(config.get_json("mode").unwrap(), "\"client\"");
            assert_eq!(config.get_json("listen/endpoints").unwrap(), "[]");
            assert!(config.get_json("connect/endpoints").unwrap().contains("7999"));
        }
        let no_router = ZenohArgs { mode: Some(ZenohMode::Client), ..Default::default() };
        let err = build_config(&no_router, Role::Agent).unwrap_err().to_string();
        assert!(err.contains("--connect"), "{err}");
        let listening = ZenohArgs { listen: vec!["tcp/127.0.0.1:1".into()], ..args.clone() };
        let err = build_config(&listening, Role::Coordinator).unwrap_err().to_string();
        assert!(err.contains("--listen"), "{err}");
        // The default stays the peer mesh.
        let peer = build_config(&ZenohArgs::default(), Role::Agent).unwrap();
        assert_eq!(peer.get_json("mode").unwrap(), "\"peer\"");
        let router = router_config(&["tcp/127.0.0.1:7998".into()], &[]).unwrap();
        assert_eq!(router.get_json("mode").unwrap(), "\"router\"");
    }

    #[test]
    fn the_example_files_for_operators_are_valid_configurations() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/zenoh");
        let mut seen = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json5") {
                let args = ZenohArgs { zenoh_config: Some(path.clone()), ..Default::default() };
                let config =
                    build_config(&args, Role::Agent).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                let mode = config.get_json("mode").unwrap();
                seen.push((path.file_stem().unwrap().to_string_lossy().into_owned(), mode));
            }
        }
        seen.sort();
        let names: Vec<&str> = seen.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["client", "peer-to-router", "router", "router-per-host"], "{seen:?}");
        let modes: Vec<&str> = seen.iter().map(|(_, m)| m.as_str()).collect();
        assert_eq!(modes, ["\"client\"", "\"peer\"", "\"router\"", "\"router\""]);
    }
}
