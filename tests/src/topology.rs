//! The network of a run: a mesh of Zenoh peers (the coordinator listens, everyone connects to it
//! and to the runner, gossip does the rest), or a Zenoh router that every fleet process joins as
//! a client.
//!
//! The router is a router-mode session in the runner's own process (or, with `--router-bin`, a
//! `zenohd` the runner starts), on a free loopback port. No fault touches it, so a coordinator
//! that is killed or restarted leaves the agents linked to each other through it.

use crate::process::{ChildGuard, ProcessError, free_port};
use qfleet_common::scenario::Topology;
use qfleet_net::config::{build_config, router_config};
use qfleet_net::{Role, ZenohArgs, ZenohMode};
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long a `zenohd` may take to accept connections.
const ROUTER_STARTUP: Duration = Duration::from_secs(10);

/// The endpoints of a run and, for the router topology, the router itself.
pub enum Network {
    Mesh {
        /// The coordinator listens here; agents connect to it.
        coordinator: String,
        /// The runner's recorder listens here (the rendezvous when there is no coordinator).
        runner: String,
    },
    Router {
        endpoint: String,
        host: RouterHost,
    },
}

/// Who runs the router.
pub enum RouterHost {
    /// A router-mode session in this process.
    InProcess(zenoh::Session),
    /// A `zenohd` child process.
    Zenohd(ChildGuard),
}

impl Network {
    /// Picks the endpoints and, for [`Topology::Router`], starts the router. `router_bin` is a
    /// `zenohd` to run instead of the in-process router; its log goes to `work_dir/zenohd.log`.
    pub fn start(topology: Topology, router_bin: Option<&Path>, work_dir: &Path) -> Result<Self, String> {
        let endpoint =
            || free_port().map(|p| format!("tcp/127.0.0.1:{p}")).map_err(|e: ProcessError| e.to_string());
        match topology {
            Topology::Mesh => Ok(Network::Mesh { coordinator: endpoint()?, runner: endpoint()? }),
            Topology::Router => {
                let at = endpoint()?;
                let host = match router_bin {
                    None => {
                        let config = router_config(std::slice::from_ref(&at)).map_err(|e| e.to_string())?;
                        let session = zenoh::open(config)
                            .wait()
                            .map_err(|e| format!("cannot open the run's Zenoh router on {at}: {e}"))?;
                        RouterHost::InProcess(session)
                    }
                    Some(bin) => RouterHost::Zenohd(start_zenohd(bin, &at, work_dir)?),
                };
                Ok(Network::Router { endpoint: at, host })
            }
        }
    }

    pub fn topology(&self) -> Topology {
        match self {
            Network::Mesh { .. } => Topology::Mesh,
            Network::Router { .. } => Topology::Router,
        }
    }

    /// The Zenoh flags of a coordinator process.
    pub fn coordinator_args(&self) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, .. } => vec!["--listen".into(), coordinator.clone()],
            Network::Router { endpoint, .. } => client_args(endpoint),
        }
    }

    /// The Zenoh flags of an agent process.
    pub fn agent_args(&self) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, runner } => {
                vec!["--connect".into(), coordinator.clone(), "--connect".into(), runner.clone()]
            }
            Network::Router { endpoint, .. } => client_args(endpoint),
        }
    }

    /// The endpoints a stranger (the `forge` fault) connects to.
    pub fn entry_points(&self) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, runner } => vec![coordinator.clone(), runner.clone()],
            Network::Router { endpoint, .. } => vec![endpoint.clone()],
        }
    }

    /// The recorder's session: in the mesh it listens on the runner's endpoint and connects to
    /// the coordinator's (retried across restarts); with a router it is a client of it.
    /// `secure` is the observer's credentials folder of a secured run.
    pub fn recorder_config(&self, secure: Option<&Path>) -> Result<zenoh::Config, String> {
        match self {
            Network::Mesh { coordinator, runner } => {
                crate::recorder::session_config(runner, coordinator, secure)
            }
            Network::Router { endpoint, .. } => {
                let args = ZenohArgs {
                    mode: Some(ZenohMode::Client),
                    connect: vec![endpoint.clone()],
                    secure: secure.map(Path::to_path_buf),
                    ..Default::default()
                };
                build_config(&args, Role::Observer).map_err(|e| e.to_string())
            }
        }
    }

    /// A router process that exited on its own, by name.
    pub fn failed_router(&mut self) -> Option<String> {
        match self {
            Network::Router { host: RouterHost::Zenohd(child), .. } => {
                (!child.is_running()).then(|| child.name().to_string())
            }
            _ => None,
        }
    }

    /// Stops the router (after every fleet process is gone).
    pub fn close(self) {
        match self {
            Network::Router { host: RouterHost::InProcess(session), .. } => {
                if let Err(err) = session.close().wait() {
                    tracing::debug!("closing the run's router: {err}");
                }
            }
            Network::Router { host: RouterHost::Zenohd(mut child), .. } => {
                child.kill();
            }
            Network::Mesh { .. } => {}
        }
    }
}

fn client_args(router: &str) -> Vec<String> {
    vec!["--zenoh-mode".into(), "client".into(), "--connect".into(), router.to_string()]
}

/// Starts `bin` (a `zenohd`) listening on `endpoint` with the router lease of the runner's own
/// router ([`qfleet_net::config::ROUTER_LEASE_MS`]), and waits
/// until it accepts TCP connections.
fn start_zenohd(bin: &Path, endpoint: &str, work_dir: &Path) -> Result<ChildGuard, String> {
    let args: Vec<String> = [
        "--listen",
        endpoint,
        "--no-multicast-scouting",
        "--cfg",
        &format!("transport/link/tx/lease:{}", qfleet_net::config::ROUTER_LEASE_MS),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let log = work_dir.join("zenohd.log");
    let mut child = ChildGuard::spawn("zenohd", bin, &args, &log).map_err(|e| e.to_string())?;
    let address = endpoint.strip_prefix("tcp/").unwrap_or(endpoint).to_string();
    let deadline = Instant::now() + ROUTER_STARTUP;
    while Instant::now() < deadline {
        if !child.is_running() {
            return Err(format!("{} exited at start-up; see {}", bin.display(), log.display()));
        }
        if std::net::TcpStream::connect(&address).is_ok() {
            return Ok(child);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(format!(
        "{} did not listen on {endpoint} within {ROUTER_STARTUP:?}; see {}",
        bin.display(),
        log.display()
    ))
}
