//! The network of a run: a mesh of Zenoh peers (the coordinator listens, everyone connects to it
//! and to the runner, gossip does the rest), one Zenoh router that every fleet process joins as
//! a client, or K routers linked to each other (a router per host) with the fleet's processes
//! spread over them; and which of these `auto` picks for a fleet of a given size.
//!
//! The routers are router-mode sessions in the runner's own process (or, with `--router-bin`,
//! `zenohd`s the runner starts), each on a free loopback port. No fault touches them, so a
//! coordinator that is killed or restarted leaves the agents linked to each other through them.

use crate::process::{ChildGuard, ProcessError, free_port};
use qfleet_common::scenario::Topology;
use qfleet_net::config::{build_config, router_config};
use qfleet_net::{Role, ZenohArgs, ZenohMode};
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long a `zenohd` may take to accept connections.
const ROUTER_STARTUP: Duration = Duration::from_secs(10);

/// The most agent processes `auto` runs as a mesh: the largest mesh measured to carry its fleet
/// on 2 cores, well short of the size at which a mesh no longer starts (BENCHMARKS.md, "Mesh and
/// router topologies"). A mesh holds a link per pair of processes, a router one per process.
pub const MESH_MAX_AGENT_PROCESSES: usize = 20;

/// The most robots `auto` runs as a mesh: the largest fleet measured to start as one (200 robots
/// in 4 processes); 450 in 9 processes did not reach tick 0 as a mesh, and did as clients of a
/// router (BENCHMARKS.md).
pub const MESH_MAX_ROBOTS: usize = 200;

/// The topology a run uses, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Choice {
    /// Never [`Topology::Auto`].
    pub topology: Topology,
    pub reason: String,
}

/// Resolves `requested` for a fleet of `robots` in `agent_processes` processes. `auto` is the
/// mesh up to [`MESH_MAX_AGENT_PROCESSES`] processes and [`MESH_MAX_ROBOTS`] robots, the router
/// beyond; a secured run is always a mesh (the only topology its access control supports), and
/// `--router-bin` asks for a router.
pub fn choose(
    requested: Topology,
    robots: usize,
    agent_processes: usize,
    secure: bool,
    router_bin: bool,
) -> Choice {
    let (max, max_robots) = (MESH_MAX_AGENT_PROCESSES, MESH_MAX_ROBOTS);
    let fleet = format!("{robots} robots in {agent_processes} agent processes");
    let (topology, reason) = match requested {
        Topology::Auto if secure => (Topology::Mesh, format!("auto: a secured run is a mesh ({fleet})")),
        Topology::Auto if router_bin => (Topology::Router, "auto: --router-bin names the router".to_string()),
        Topology::Auto if agent_processes <= max && robots <= max_robots => {
            (Topology::Mesh, format!("auto: {fleet}, a mesh up to {max} processes and {max_robots} robots"))
        }
        Topology::Auto => (
            Topology::Router,
            format!("auto: {fleet}, more than a mesh of {max} processes and {max_robots} robots carries"),
        ),
        given => (given, "as given".to_string()),
    };
    Choice { topology, reason }
}

/// The endpoints of a run and, for the router topologies, the routers themselves.
pub enum Network {
    Mesh {
        /// The coordinator listens here; agents connect to it.
        coordinator: String,
        /// The runner's recorder listens here (the rendezvous when there is no coordinator).
        runner: String,
    },
    Routers {
        /// [`Topology::Router`] or [`Topology::Routers`].
        topology: Topology,
        /// The first is the coordinator's and the recorder's.
        routers: Vec<RouterNode>,
    },
}

/// One router of a run: where the fleet reaches it, and who runs it.
pub struct RouterNode {
    pub endpoint: String,
    host: RouterHost,
}

/// Who runs a router.
enum RouterHost {
    /// A router-mode session in this process.
    InProcess(zenoh::Session),
    /// A `zenohd` child process.
    Zenohd(ChildGuard),
}

impl Network {
    /// Picks the endpoints and, for the router topologies, starts the routers, each linked to
    /// those started before it. `router_bin` is a `zenohd` to run instead of the in-process
    /// routers; the log of router i goes to `work_dir/zenohd.log` (`zenohd-i.log` beyond the
    /// first). `topology` must be resolved ([`choose`]).
    pub fn start(topology: Topology, router_bin: Option<&Path>, work_dir: &Path) -> Result<Self, String> {
        let endpoint =
            || free_port().map(|p| format!("tcp/127.0.0.1:{p}")).map_err(|e: ProcessError| e.to_string());
        match topology {
            Topology::Mesh => Ok(Network::Mesh { coordinator: endpoint()?, runner: endpoint()? }),
            Topology::Auto => Err("the topology `auto` must be resolved before the network starts".into()),
            Topology::Router | Topology::Routers(_) => {
                let mut routers: Vec<RouterNode> = Vec::new();
                for i in 0..topology.routers() {
                    let at = endpoint()?;
                    let peers: Vec<String> = routers.iter().map(|r| r.endpoint.clone()).collect();
                    let host = match router_bin {
                        None => {
                            let config = router_config(std::slice::from_ref(&at), &peers)
                                .map_err(|e| e.to_string())?;
                            let session = zenoh::open(config)
                                .wait()
                                .map_err(|e| format!("cannot open the run's Zenoh router on {at}: {e}"))?;
                            RouterHost::InProcess(session)
                        }
                        Some(bin) => {
                            RouterHost::Zenohd(start_zenohd(bin, i, &at, &peers, &zenohd_log(work_dir, i))?)
                        }
                    };
                    routers.push(RouterNode { endpoint: at, host });
                }
                Ok(Network::Routers { topology, routers })
            }
        }
    }

    pub fn topology(&self) -> Topology {
        match self {
            Network::Mesh { .. } => Topology::Mesh,
            Network::Routers { topology, .. } => *topology,
        }
    }

    /// The Zenoh flags of a coordinator process: a client of the first router.
    pub fn coordinator_args(&self) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, .. } => vec!["--listen".into(), coordinator.clone()],
            Network::Routers { routers, .. } => client_args(&routers[0].endpoint),
        }
    }

    /// The Zenoh flags of the agent process of group `group`: with several routers, the groups
    /// take them in turn.
    pub fn agent_args(&self, group: usize) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, runner } => {
                vec!["--connect".into(), coordinator.clone(), "--connect".into(), runner.clone()]
            }
            Network::Routers { routers, .. } => client_args(&routers[group % routers.len()].endpoint),
        }
    }

    /// The endpoints a stranger (the `forge` fault) connects to.
    pub fn entry_points(&self) -> Vec<String> {
        match self {
            Network::Mesh { coordinator, runner } => vec![coordinator.clone(), runner.clone()],
            Network::Routers { routers, .. } => routers.iter().map(|r| r.endpoint.clone()).collect(),
        }
    }

    /// The recorder's session: in the mesh it listens on the runner's endpoint and connects to
    /// the coordinator's (retried across restarts); with routers it is a client of the first.
    /// `secure` is the observer's credentials folder of a secured run.
    pub fn recorder_config(&self, secure: Option<&Path>) -> Result<zenoh::Config, String> {
        match self {
            Network::Mesh { coordinator, runner } => {
                crate::recorder::session_config(runner, coordinator, secure)
            }
            Network::Routers { routers, .. } => {
                let args = ZenohArgs {
                    mode: Some(ZenohMode::Client),
                    connect: vec![routers[0].endpoint.clone()],
                    secure: secure.map(Path::to_path_buf),
                    ..Default::default()
                };
                build_config(&args, Role::Observer).map_err(|e| e.to_string())
            }
        }
    }

    /// A router process that exited on its own: its name and log.
    pub fn failed_router(&mut self, work_dir: &Path) -> Option<(String, std::path::PathBuf)> {
        let Network::Routers { routers, .. } = self else { return None };
        routers.iter_mut().enumerate().find_map(|(i, r)| match &mut r.host {
            RouterHost::Zenohd(child) => {
                (!child.is_running()).then(|| (child.name().to_string(), zenohd_log(work_dir, i)))
            }
            RouterHost::InProcess(_) => None,
        })
    }

    /// Stops the routers (after every fleet process is gone).
    pub fn close(self) {
        let Network::Routers { routers, .. } = self else { return };
        for router in routers {
            match router.host {
                RouterHost::InProcess(session) => {
                    if let Err(err) = session.close().wait() {
                        tracing::debug!("closing the run's router on {}: {err}", router.endpoint);
                    }
                }
                RouterHost::Zenohd(mut child) => {
                    child.kill();
                }
            }
        }
    }
}

fn client_args(router: &str) -> Vec<String> {
    vec!["--zenoh-mode".into(), "client".into(), "--connect".into(), router.to_string()]
}

/// The log of the `index`th `zenohd` of a run.
fn zenohd_log(work_dir: &Path, index: usize) -> std::path::PathBuf {
    match index {
        0 => work_dir.join("zenohd.log"),
        i => work_dir.join(format!("zenohd-{i}.log")),
    }
}

/// Starts `bin` (a `zenohd`) listening on `endpoint`, linked to the routers at `peers`, with the
/// router lease of the runner's own router ([`qfleet_net::config::ROUTER_LEASE_MS`]), and waits
/// until it accepts TCP connections.
fn start_zenohd(
    bin: &Path,
    index: usize,
    endpoint: &str,
    peers: &[String],
    log: &Path,
) -> Result<ChildGuard, String> {
    let mut args: Vec<String> = [
        "--listen",
        endpoint,
        "--no-multicast-scouting",
        "--cfg",
        &format!("transport/link/tx/lease:{}", qfleet_net::config::ROUTER_LEASE_MS),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for peer in peers {
        args.extend(["--connect".to_string(), peer.clone()]);
    }
    let name = if index == 0 { "zenohd".to_string() } else { format!("zenohd-{index}") };
    let mut child = ChildGuard::spawn(&name, bin, &args, log).map_err(|e| e.to_string())?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_is_a_mesh_for_a_few_processes_and_a_router_beyond() {
        let auto = |n, secure, bin| choose(Topology::Auto, n, n, secure, bin).topology;
        assert_eq!(auto(1, false, false), Topology::Mesh);
        assert_eq!(auto(MESH_MAX_AGENT_PROCESSES, false, false), Topology::Mesh);
        assert_eq!(auto(MESH_MAX_AGENT_PROCESSES + 1, false, false), Topology::Router);
        assert_eq!(auto(100, false, false), Topology::Router);
        assert_eq!(auto(100, true, false), Topology::Mesh, "a secured run has no router");
        assert_eq!(auto(4, false, true), Topology::Router, "--router-bin asks for one");
        let hosted = |robots, processes| choose(Topology::Auto, robots, processes, false, false).topology;
        assert_eq!(hosted(MESH_MAX_ROBOTS, 4), Topology::Mesh);
        assert_eq!(hosted(450, 9), Topology::Router, "many robots in few processes");
        let c = choose(Topology::Auto, 100, 100, false, false);
        assert!(c.reason.contains("100 agent processes"), "{}", c.reason);
        let given = Topology::Routers(std::num::NonZeroUsize::new(2).unwrap());
        assert_eq!(choose(given, 3, 3, false, false), Choice { topology: given, reason: "as given".into() });
    }
}
