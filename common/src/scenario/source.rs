//! Where a command's robots come from: a scenario TOML file, or a MovingAI `.map` + `.scen` pair
//! and an agent count. [`ScenarioSource`] is the one type every binary resolves these arguments
//! into; with the `cli` feature, [`ScenarioArgs`] is the one clap argument group for them.

use super::Scenario;
use crate::error::{InputError, Location};
use std::path::PathBuf;

/// A scenario file, or a MovingAI map and the first `agents` usable rows of a `.scen` file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScenarioSource {
    /// A TOML scenario file.
    Toml(PathBuf),
    /// A MovingAI map and the first `agents` rows of a `.scen` file.
    MovingAi { map: PathBuf, scen: PathBuf, agents: usize },
}

impl ScenarioSource {
    /// Load and validate the scenario.
    pub fn load(&self) -> Result<Scenario, InputError> {
        match self {
            ScenarioSource::Toml(path) => Scenario::load(path),
            ScenarioSource::MovingAi { map, scen, agents } => Scenario::from_movingai(map, scen, *agents),
        }
    }

    /// The command-line arguments that name this source to another qfleet binary: the file, or
    /// `--map M --scen S --agents N`.
    pub fn to_args(&self) -> Vec<String> {
        match self {
            ScenarioSource::Toml(path) => vec![path.display().to_string()],
            ScenarioSource::MovingAi { map, scen, agents } => vec![
                "--map".into(),
                map.display().to_string(),
                "--scen".into(),
                scen.display().to_string(),
                "--agents".into(),
                agents.to_string(),
            ],
        }
    }

    /// The source named by the four optional arguments, if they name one: a file wins; else all
    /// of map, scen and agents are needed.
    pub fn from_parts(
        scenario: Option<PathBuf>,
        map: Option<PathBuf>,
        scen: Option<PathBuf>,
        agents: Option<usize>,
    ) -> Result<Self, InputError> {
        match (scenario, map, scen, agents) {
            (Some(path), None, None, None) => Ok(ScenarioSource::Toml(path)),
            (None, Some(map), Some(scen), Some(agents)) => Ok(ScenarioSource::MovingAi { map, scen, agents }),
            (Some(_), ..) => Err(usage("give either a scenario file or --map/--scen/--agents, not both")),
            _ => Err(usage("give a scenario file, or --map, --scen and --agents together")),
        }
    }
}

fn usage(message: &str) -> InputError {
    InputError::MapSection { at: Location::file("command line"), message: message.into() }
}

/// `<SCENARIO.toml> | --map M --scen S --agents N`: flatten it into a subcommand's arguments
/// with `#[command(flatten)]`, then call [`ScenarioArgs::source`].
#[cfg(feature = "cli")]
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ScenarioArgs {
    /// Scenario file (TOML); or give --map, --scen and --agents instead.
    #[arg(value_name = "SCENARIO", required_unless_present = "map", conflicts_with = "map")]
    pub scenario: Option<PathBuf>,
    /// MovingAI .map file (with --scen and --agents).
    #[arg(long, value_name = "MAP", requires_all = ["scen", "agents"])]
    pub map: Option<PathBuf>,
    /// MovingAI .scen file: the robots are its first N usable rows.
    #[arg(long, value_name = "SCEN", requires = "map")]
    pub scen: Option<PathBuf>,
    /// How many agents (rows of --scen) to take.
    #[arg(long, value_name = "N", requires = "map")]
    pub agents: Option<usize>,
}

#[cfg(feature = "cli")]
impl ScenarioArgs {
    /// The source these arguments name.
    pub fn source(&self) -> Result<ScenarioSource, InputError> {
        ScenarioSource::from_parts(self.scenario.clone(), self.map.clone(), self.scen.clone(), self.agents)
    }

    /// Load and validate the scenario these arguments name.
    pub fn load(&self) -> Result<Scenario, InputError> {
        self.source()?.load()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_round_trip_through_their_arguments() {
        let movingai = ScenarioSource::MovingAi { map: "a.map".into(), scen: "a.scen".into(), agents: 4 };
        assert_eq!(movingai.to_args(), ["--map", "a.map", "--scen", "a.scen", "--agents", "4"]);
        let toml = ScenarioSource::from_parts(Some("x.toml".into()), None, None, None).unwrap();
        assert_eq!(toml.to_args(), ["x.toml"]);
    }

    #[test]
    fn incomplete_movingai_arguments_are_an_error() {
        let err = ScenarioSource::from_parts(None, Some("a.map".into()), None, Some(3)).unwrap_err();
        assert!(err.to_string().contains("--map, --scen and --agents"), "{err}");
    }
}
