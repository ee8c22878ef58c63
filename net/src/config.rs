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
//! of `zenohd` routers across machines); explicit `--listen` / `--connect` flags are added on top.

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

/// A TCP port on 127.0.0.1 that is free right now (bound to port 0 and released), for the
/// ephemeral endpoints of tests and scenario runs.
pub fn free_loopback_port() -> std::io::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

/// Link lease of the embedded default, in milliseconds.
pub const DEFAULT_LEASE_MS: u64 = 500;

/// Command-line flags every qfleet process accepts for its Zenoh session.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ZenohArgs {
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
        return Ok(config);
    }
    let (listen, connect) = default_endpoints(args, role);
    let (listen, connect) = (tls(&listen), tls(&connect));
    let mut config = zenoh::Config::default();
    set(&mut config, "mode", "\"peer\"")?;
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
    set(&mut config, "transport/link/tx/lease", &DEFAULT_LEASE_MS.to_string())?;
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
}
