//! The shared "which scenario" arguments of every subcommand: a scenario TOML file, or a
//! MovingAI `.map` + `.scen` pair and an agent count.

use qfleet_common::error::InputError;
use qfleet_common::scenario::Scenario;
use std::path::PathBuf;

/// `<SCENARIO.toml> | --map M --scen S --agents N`. Flatten it into a subcommand's args with
/// `#[command(flatten)]`.
#[derive(clap::Args, Clone, Debug)]
pub struct ScenarioSource {
    /// Scenario file (TOML); or give --map, --scen and --agents instead.
    #[arg(value_name = "SCENARIO", required_unless_present = "map", conflicts_with = "map")]
    pub scenario: Option<PathBuf>,
    /// MovingAI .map file (with --scen and --agents).
    #[arg(long, value_name = "MAP", requires_all = ["scen", "agents"])]
    pub map: Option<PathBuf>,
    /// MovingAI .scen file: robots are its first N usable rows.
    #[arg(long, value_name = "SCEN", requires = "map")]
    pub scen: Option<PathBuf>,
    /// How many agents (rows of --scen) to take.
    #[arg(long, value_name = "N", requires = "map")]
    pub agents: Option<usize>,
}

impl ScenarioSource {
    /// Load and validate the scenario named by these arguments.
    pub fn load(&self) -> Result<Scenario, InputError> {
        match (&self.scenario, &self.map, &self.scen, self.agents) {
            (Some(path), ..) => Scenario::load(path),
            (None, Some(map), Some(scen), Some(n)) => Scenario::from_movingai(map, scen, n),
            // clap enforces one of the two forms; this is only reached when called from code.
            _ => Err(InputError::MapSection {
                at: qfleet_common::error::Location::file("<command line>"),
                message: "give a scenario file, or --map, --scen and --agents".into(),
            }),
        }
    }
}
