//! Scenarios: TOML scenario files and scenarios built from a MovingAI `.map` + `.scen` pair.
//!
//! A [`Scenario`] is the validated problem every command works on: a grid, robots with start,
//! goal and start tick, planner settings, and the `[run]` / `[[faults]]` sections of fleet runs.
//! Loading checks everything a planner would otherwise trip over (cells out of the map or on
//! obstacles, shared starts or goals, duplicate ids, unreachable goals, no robots) and names the
//! file, line or field of the problem. The TOML format is parsed in [`file`], `.scen` rows in
//! [`movingai`], and the checks live in [`validate`].

pub mod choices;
pub mod file;
pub mod movingai;
pub mod run;
pub mod source;
pub mod tasks;
pub mod validate;

pub use choices::{Annealer, FleetPlanner, MapfSolver, PenaltyPreset, Topology};
#[cfg(feature = "cli")]
pub use source::ScenarioArgs;
pub use source::ScenarioSource;

use crate::error::{InputError, Location};
use crate::grid::{Grid, Pos};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One robot of a scenario.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotSpec {
    pub id: u32,
    pub start: Pos,
    pub goal: Pos,
    /// Tick of the global clock at which the robot appears at its start (0 = from the beginning).
    pub start_time: u64,
}

/// `[planner]`: planner settings as plain data, every key optional (defaults are the planner's).
/// Command-line flags override them; `PlannerConfig::resolve` in the planner is the one place
/// that combines the two and checks the result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSection {
    /// The MAPF solver of `plan`.
    pub solver: Option<MapfSolver>,
    /// Window length W in steps.
    pub window: Option<usize>,
    /// Steps E committed from each window (E <= W).
    pub commit: Option<usize>,
    /// Detour slack K of the pruning.
    pub slack: Option<usize>,
    /// Annealing reads per window.
    pub reads: Option<usize>,
    /// Annealing sweeps per read.
    pub sweeps: Option<usize>,
    pub seed: Option<u64>,
    /// Penalty set.
    pub penalties: Option<PenaltyPreset>,
    /// QUBO solver for components above the exact limit.
    pub annealer: Option<Annealer>,
    /// Planning time budget per window, in milliseconds.
    pub time_limit_ms: Option<u64>,
    /// Where each key that was set came from (file, line, field), for messages; empty for
    /// sections built in code.
    #[serde(skip)]
    pub lines: BTreeMap<&'static str, Location>,
}

impl PlannerSection {
    /// Where `key` was set, or the section of an unknown file when it was not read from one.
    pub fn location(&self, key: &'static str) -> Location {
        self.lines
            .get(key)
            .cloned()
            .unwrap_or_else(|| Location::file("[planner]").with_field(format!("planner.{key}")))
    }
}

/// Where a scenario's map came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MapSource {
    /// A MovingAI `.map` file (path as resolved against the scenario's folder).
    File(PathBuf),
    /// Rows written into the scenario file itself.
    Inline,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub grid: Grid,
    pub map: MapSource,
    pub robots: Vec<RobotSpec>,
    pub planner: PlannerSection,
    pub run: run::RunSection,
    pub faults: Vec<run::FaultSection>,
    /// `[tasks]`: where a lifelong run's errands come from (`None`: not given).
    pub tasks: Option<tasks::TasksSection>,
    /// The file the scenario was read from (the TOML file, or the `.scen` file).
    pub source: PathBuf,
}

impl Scenario {
    /// Load and validate a TOML scenario file.
    pub fn load(path: &Path) -> Result<Scenario, InputError> {
        file::load(path)
    }

    /// Parse and validate TOML scenario text; `path` is used for messages and to resolve
    /// `[map] file` (relative to the folder of `path`).
    pub fn parse(text: &str, path: &Path) -> Result<Scenario, InputError> {
        file::parse(text, path)
    }

    /// A scenario from a MovingAI map and the first `n` usable rows of a `.scen` file.
    /// Robot ids are the row order, 0 to n-1.
    pub fn from_movingai(map_path: &Path, scen_path: &Path, n: usize) -> Result<Scenario, InputError> {
        movingai::scenario(map_path, scen_path, n)
    }

    /// A scenario from parts built in code, validated like a file would be.
    pub fn from_parts(name: &str, grid: Grid, robots: Vec<RobotSpec>) -> Result<Scenario, InputError> {
        let origin = Location::file(format!("<scenario {name}>"));
        let locate = |i: usize, field: &str| origin.clone().with_field(format!("robots[{i}].{field}"));
        validate::robots(&grid, &robots, &origin, &locate)?;
        Ok(Scenario {
            name: name.to_string(),
            grid,
            map: MapSource::Inline,
            robots,
            planner: PlannerSection::default(),
            run: run::RunSection::default(),
            faults: Vec::new(),
            tasks: None,
            source: PathBuf::from(name),
        })
    }

    /// Start cells in robot order.
    pub fn starts(&self) -> Vec<Pos> {
        self.robots.iter().map(|r| r.start).collect()
    }

    /// Goal cells in robot order.
    pub fn goals(&self) -> Vec<Pos> {
        self.robots.iter().map(|r| r.goal).collect()
    }

    /// The robot with this id.
    pub fn robot(&self, id: u32) -> Option<&RobotSpec> {
        self.robots.iter().find(|r| r.id == id)
    }

    /// The map's name for the `map_file=` line of solution files: the `.map` file name, or the
    /// scenario's name for inline maps.
    pub fn map_label(&self) -> String {
        match &self.map {
            MapSource::File(path) => path
                .file_name()
                .map_or_else(|| crate::error::display(path), |n| n.to_string_lossy().into_owned()),
            MapSource::Inline => format!("{}.map", self.name),
        }
    }
}
