//! The `[run]` and `[[faults]]` sections of a scenario file: how a multi-process fleet run is
//! scripted (fleet name, clock, limits, and faults injected at given ticks).
//!
//! Fault actions are parsed into [`FaultAction`] when the file is read, so a typo such as
//! `kill-coordinatr` is reported with the field name instead of being ignored at run time.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// `[run]`: settings for `qfleet-scenario run`; every key optional, command-line flags win.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Zenoh fleet name: every key expression lives under `qfleet/{fleet}/`.
    pub fleet: Option<crate::fleet::FleetName>,
    /// Length of one tick of the global clock, in milliseconds.
    pub tick_ms: Option<u64>,
    /// Stop the run after this many ticks even if robots have not arrived.
    pub max_ticks: Option<u64>,
    /// A lifelong run of this many ticks: each robot gets its next errand when it finishes
    /// one (errands from `[tasks]`, else random free cells seeded by `seed`).
    pub lifelong: Option<u64>,
    /// An agent declares the coordinator lost after this much silence (default: three ticks).
    pub silence_ms: Option<u64>,
    /// The coordinator publishes each window this long before it starts.
    pub lead_ms: Option<u64>,
    /// How the coordinator plans its windows (`window_planner`; `planner` is the old spelling):
    /// `qubo` or `classical`.
    #[serde(rename = "window_planner", alias = "planner")]
    pub planner: Option<super::FleetPlanner>,
    /// Seed handed to the coordinator and (offset by robot id) to the agents.
    pub seed: Option<u64>,
    /// Robots per agent process (`qfleet-agent --robots`): the runner starts ceil(n / K)
    /// agent processes of K robots each, sharing one Zenoh session per process. Default 1.
    pub agents_per_process: Option<std::num::NonZeroUsize>,
    /// Side in cells of the regions robots' states are partitioned by, so an agent hears only
    /// the robots around it (and every robot's beacon now and then); 0 turns regions off.
    pub region_size: Option<u32>,
    /// How the fleet's processes reach each other: `auto` (the default: the mesh for a few
    /// processes, the router beyond), `mesh` (Zenoh peers), `router` (Zenoh clients of a router
    /// the runner keeps up) or `routers:K` (K linked routers, the processes spread over them).
    pub topology: Option<super::Topology>,
    /// Mean delay injected into every sample each fleet process receives, in milliseconds.
    pub net_delay_ms: Option<u64>,
    /// Jitter of that delay: uniform in mean ± jitter (so samples are reordered), milliseconds.
    pub net_jitter_ms: Option<u64>,
    /// Probability that a received sample is dropped, 0 to 1.
    pub net_loss: Option<f64>,
}

/// An injected network impairment: every sample a process receives is dropped with probability
/// `loss`, else delivered after a delay drawn uniformly from `delay_ms ± jitter_ms` (at least 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Impairment {
    pub delay_ms: u64,
    pub jitter_ms: u64,
    pub loss: f64,
}

impl Impairment {
    /// No delay and no loss.
    pub fn is_none(&self) -> bool {
        self.delay_ms == 0 && self.jitter_ms == 0 && self.loss == 0.0
    }

    /// The `--net-delay-ms` form: `MEAN` or `MEAN,JITTER` (milliseconds).
    pub fn parse_delay(text: &str) -> Result<(u64, u64), String> {
        let number = |s: &str, what: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| format!("`{text}`: {what} is not a whole number of milliseconds"))
        };
        match text.split_once(',') {
            Some((mean, jitter)) => Ok((number(mean, "the mean")?, number(jitter, "the jitter")?)),
            None => Ok((number(text, "the mean")?, 0)),
        }
    }

    /// The `--net-loss` form: a probability from 0 to 1.
    pub fn parse_loss(text: &str) -> Result<f64, String> {
        let p = text.trim().parse::<f64>().map_err(|_| format!("`{text}` is not a probability"))?;
        Self::check_loss(p)
    }

    /// `p` when it is a probability, else an error saying so.
    pub fn check_loss(p: f64) -> Result<f64, String> {
        if (0.0..=1.0).contains(&p) {
            Ok(p)
        } else {
            Err(format!("loss {p} is not a probability from 0 to 1"))
        }
    }
}

impl fmt::Display for Impairment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "delay {} ± {} ms, loss {}%", self.delay_ms, self.jitter_ms, self.loss * 100.0)
    }
}

/// One `[[faults]]` entry: `action` (e.g. `kill-coordinator`, `kill-agent:3`) applied at `tick`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSection {
    pub action: FaultAction,
    /// Tick of the global clock at which the action is applied (ignored by `no-coordinator`).
    #[serde(default)]
    pub tick: u64,
}

/// Something the runner does to the fleet while it runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum FaultAction {
    /// SIGKILL the coordinator.
    KillCoordinator,
    /// SIGSTOP the coordinator: it stays connected but silent until resumed.
    FreezeCoordinator,
    /// SIGCONT a frozen coordinator.
    ResumeCoordinator,
    /// Start a new coordinator process (new epoch) on the same endpoint, killing any old one.
    RestartCoordinator,
    /// SIGKILL one agent.
    KillAgent(u32),
    /// Start a killed agent again from its last published cell.
    RestartAgent(u32),
    /// SIGSTOP one agent: its robot stands still and its process is silent until resumed.
    FreezeAgent(u32),
    /// SIGCONT a frozen agent.
    ResumeAgent(u32),
    /// A stranger (no credentials, no liveliness token) joins and, from this tick on, publishes
    /// forged heartbeats, plans and states every tick and reads what it can.
    Forge,
    /// Never start a coordinator: agents plan locally from a shared clock origin.
    NoCoordinator,
}

/// The accepted spellings, for error messages and `--help`.
pub const FAULT_ACTIONS: &str = "kill-coordinator, freeze-coordinator, resume-coordinator, \
     restart-coordinator, kill-agent:ID, restart-agent:ID, freeze-agent:ID, resume-agent:ID, no-coordinator, forge";

/// Why a fault action or an `ACTION@TICK` string could not be parsed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FaultParseError {
    #[error("unknown fault action `{0}` (expected one of: {FAULT_ACTIONS})")]
    UnknownAction(String),
    #[error("fault action `{action}` needs a robot id, e.g. `{action}:3`")]
    MissingRobot { action: String },
    #[error("fault action `{0}`: robot id is not a non-negative integer")]
    BadRobot(String),
    #[error("fault `{0}`: expected ACTION@TICK, e.g. kill-coordinator@20")]
    MissingTick(String),
    #[error("fault `{0}`: tick is not a non-negative integer")]
    BadTick(String),
}

impl FromStr for FaultAction {
    type Err = FaultParseError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        let (name, robot) = match text.split_once(':') {
            Some((name, id)) => (name, Some(id)),
            None => (text, None),
        };
        let simple = match name {
            "kill-coordinator" => Some(FaultAction::KillCoordinator),
            "freeze-coordinator" => Some(FaultAction::FreezeCoordinator),
            "resume-coordinator" => Some(FaultAction::ResumeCoordinator),
            "restart-coordinator" => Some(FaultAction::RestartCoordinator),
            "no-coordinator" => Some(FaultAction::NoCoordinator),
            "forge" => Some(FaultAction::Forge),
            _ => None,
        };
        if let Some(action) = simple {
            return match robot {
                None => Ok(action),
                Some(_) => Err(FaultParseError::UnknownAction(text.to_string())),
            };
        }
        let make: fn(u32) -> FaultAction = match name {
            "kill-agent" => FaultAction::KillAgent,
            "restart-agent" => FaultAction::RestartAgent,
            "freeze-agent" => FaultAction::FreezeAgent,
            "resume-agent" => FaultAction::ResumeAgent,
            _ => return Err(FaultParseError::UnknownAction(text.to_string())),
        };
        let id = robot.ok_or_else(|| FaultParseError::MissingRobot { action: name.to_string() })?;
        id.trim().parse::<u32>().map(make).map_err(|_| FaultParseError::BadRobot(text.to_string()))
    }
}

impl fmt::Display for FaultAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultAction::KillCoordinator => f.write_str("kill-coordinator"),
            FaultAction::FreezeCoordinator => f.write_str("freeze-coordinator"),
            FaultAction::ResumeCoordinator => f.write_str("resume-coordinator"),
            FaultAction::RestartCoordinator => f.write_str("restart-coordinator"),
            FaultAction::KillAgent(id) => write!(f, "kill-agent:{id}"),
            FaultAction::RestartAgent(id) => write!(f, "restart-agent:{id}"),
            FaultAction::FreezeAgent(id) => write!(f, "freeze-agent:{id}"),
            FaultAction::ResumeAgent(id) => write!(f, "resume-agent:{id}"),
            FaultAction::NoCoordinator => f.write_str("no-coordinator"),
            FaultAction::Forge => f.write_str("forge"),
        }
    }
}

impl TryFrom<String> for FaultAction {
    type Error = FaultParseError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        text.parse()
    }
}

impl From<FaultAction> for String {
    fn from(action: FaultAction) -> String {
        action.to_string()
    }
}

impl FaultSection {
    /// Parses the command-line form `ACTION@TICK` (`no-coordinator` may omit `@TICK`).
    pub fn parse_cli(text: &str) -> Result<Self, FaultParseError> {
        let text = text.trim();
        match text.rsplit_once('@') {
            Some((action, tick)) => {
                let action = action.parse()?;
                let tick = tick.trim().parse().map_err(|_| FaultParseError::BadTick(text.to_string()))?;
                Ok(FaultSection { action, tick })
            }
            None => match text.parse()? {
                FaultAction::NoCoordinator => {
                    Ok(FaultSection { action: FaultAction::NoCoordinator, tick: 0 })
                }
                _ => Err(FaultParseError::MissingTick(text.to_string())),
            },
        }
    }
}

impl fmt::Display for FaultSection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.action, self.tick)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_action_round_trips_through_its_spelling() {
        let all = [
            FaultAction::KillCoordinator,
            FaultAction::FreezeCoordinator,
            FaultAction::ResumeCoordinator,
            FaultAction::RestartCoordinator,
            FaultAction::KillAgent(3),
            FaultAction::RestartAgent(12),
            FaultAction::FreezeAgent(4),
            FaultAction::ResumeAgent(4),
            FaultAction::NoCoordinator,
            FaultAction::Forge,
        ];
        for action in all {
            assert_eq!(action.to_string().parse::<FaultAction>(), Ok(action));
        }
    }

    #[test]
    fn cli_form_carries_the_tick() {
        let fault = FaultSection::parse_cli("kill-agent:2@15").unwrap();
        assert_eq!(fault, FaultSection { action: FaultAction::KillAgent(2), tick: 15 });
        assert_eq!(FaultSection::parse_cli("no-coordinator").unwrap().tick, 0);
        assert!(matches!(FaultSection::parse_cli("kill-coordinator"), Err(FaultParseError::MissingTick(_))));
        assert!(matches!(FaultSection::parse_cli("kill-coordinator@soon"), Err(FaultParseError::BadTick(_))));
    }

    #[test]
    fn impairments_parse_and_bad_ones_are_named() {
        assert_eq!(Impairment::parse_delay("40,20"), Ok((40, 20)));
        assert_eq!(Impairment::parse_delay("50"), Ok((50, 0)));
        assert!(Impairment::parse_delay("fast").unwrap_err().contains("mean"));
        assert!(Impairment::parse_delay("5,x").unwrap_err().contains("jitter"));
        assert_eq!(Impairment::parse_loss("0.05"), Ok(0.05));
        assert!(Impairment::parse_loss("5").unwrap_err().contains("probability"));
        assert!(Impairment::default().is_none());
        let run: RunSection =
            toml::from_str("net_delay_ms = 40\nnet_jitter_ms = 40\nnet_loss = 0.05\n").unwrap();
        assert_eq!((run.net_delay_ms, run.net_jitter_ms, run.net_loss), (Some(40), Some(40), Some(0.05)));
    }

    #[test]
    fn bad_actions_are_named() {
        assert!(
            matches!("kill-coordinatr".parse::<FaultAction>(), Err(FaultParseError::UnknownAction(a)) if a == "kill-coordinatr")
        );
        assert!(matches!("kill-agent".parse::<FaultAction>(), Err(FaultParseError::MissingRobot { .. })));
        assert!(matches!("kill-agent:x".parse::<FaultAction>(), Err(FaultParseError::BadRobot(_))));
        assert!(matches!(
            "kill-coordinator:1".parse::<FaultAction>(),
            Err(FaultParseError::UnknownAction(_))
        ));
    }

    #[test]
    fn toml_error_names_the_field() {
        #[derive(Debug, Deserialize)]
        struct File {
            #[allow(dead_code)]
            faults: Vec<FaultSection>,
        }
        let err =
            toml::from_str::<File>("[[faults]]\naction = \"explode\"\ntick = 3\n").unwrap_err().to_string();
        assert!(err.contains("action"), "{err}");
        assert!(err.contains("unknown fault action `explode`"), "{err}");
        let ok: File = toml::from_str("[[faults]]\naction = \"kill-agent:1\"\ntick = 3\n").unwrap();
        assert_eq!(ok.faults[0].action, FaultAction::KillAgent(1));
    }

    #[test]
    fn run_section_rejects_unknown_keys() {
        assert!(toml::from_str::<RunSection>("tick_ms = 50\ntickms = 3\n").is_err());
        let run: RunSection = toml::from_str("tick_ms = 50\nfleet = \"a\"\n").unwrap();
        assert_eq!(run.tick_ms, Some(50));
        assert_eq!(run.fleet.as_deref(), Some("a"));
        let run: RunSection = toml::from_str("lifelong = 300\n").unwrap();
        assert_eq!(run.lifelong, Some(300));
        let run: RunSection = toml::from_str("topology = \"router\"\n").unwrap();
        assert_eq!(run.topology, Some(super::super::Topology::Router));
        let run: RunSection = toml::from_str("topology = \"routers:2\"\n").unwrap();
        assert_eq!(run.topology.map(super::super::Topology::routers), Some(2));
        let err = toml::from_str::<RunSection>("topology = \"star\"\n").unwrap_err().to_string();
        assert!(err.contains("topology") && err.contains("router"), "{err}");
    }

    #[test]
    fn agents_per_process_is_positive() {
        let run: RunSection = toml::from_str("agents_per_process = 4\n").unwrap();
        assert_eq!(run.agents_per_process.map(|k| k.get()), Some(4));
        let err = toml::from_str::<RunSection>("agents_per_process = 0\n").unwrap_err().to_string();
        assert!(err.contains("agents_per_process") && err.contains("nonzero"), "{err}");
    }
}
