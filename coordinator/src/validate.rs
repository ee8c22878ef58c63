//! `qfleet-coordinator validate`: check a solution file against a map or scenario and print
//! the checker's report as JSON. Exit 0 when feasible, 1 when not, 2 when an input cannot be
//! read.
//!
//! Starts and goals come from the scenario (TOML, or `--scen` + `--agents` with a `.map`);
//! with a bare `.map` they come from the solution file's `starts=` and `goals=` lines. When
//! both are known, the solution's own lists must agree with the scenario's.

use qfleet_common::checker::{self, Violation, ViolationKind};
use qfleet_common::error::InputError;
use qfleet_common::mapfile;
use qfleet_common::scenario::Scenario;
use qfleet_common::solution::Solution;
use qfleet_common::{Grid, Pos};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// A MovingAI .map file, or a scenario file (.toml).
    #[arg(value_name = "MAP_OR_SCENARIO")]
    pub input: PathBuf,
    /// The solution file (lacam3/pibt2 format).
    #[arg(value_name = "SOLUTION")]
    pub solution: PathBuf,
    /// With a .map: take starts and goals from this .scen file (first --agents rows).
    #[arg(long, value_name = "SCEN", requires = "agents")]
    pub scen: Option<PathBuf>,
    /// With --scen: how many agents.
    #[arg(long, value_name = "N", requires = "scen")]
    pub agents: Option<usize>,
}

/// The instance a solution is checked against.
struct Instance {
    grid: Grid,
    /// Starts and goals from a scenario, when one was given.
    robots: Option<(Vec<Pos>, Vec<Pos>)>,
    /// Robot ids in list order (violations name list indices), when a scenario was given.
    ids: Option<Vec<u32>>,
}

impl Instance {
    fn from_scenario(s: Scenario) -> Instance {
        let ids = s.robots.iter().map(|r| r.id).collect();
        Instance { robots: Some((s.starts(), s.goals())), ids: Some(ids), grid: s.grid }
    }
}

pub fn run(args: ValidateArgs) -> ExitCode {
    let (instance, solution) = match load(&args) {
        Ok(loaded) => loaded,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (starts, goals) =
        instance.robots.clone().unwrap_or((solution.starts.clone(), solution.goals.clone()));
    let mut report = checker::check(&instance.grid, &starts, &goals, &solution.paths);
    if instance.robots.is_some() {
        let before = report.violations.len();
        list_mismatches(&solution, &starts, &goals, &mut report.violations);
        report.counts.agent_count += report.violations.len() - before;
        report.feasible = report.violations.is_empty();
    }
    let mut json = serde_json::to_value(&report).unwrap_or_default();
    if let (Some(obj), Some(ids)) = (json.as_object_mut(), &instance.ids) {
        obj.insert("robot_ids".into(), serde_json::json!(ids));
    }
    match serde_json::to_string(&json) {
        Ok(json) => println!("{json}"),
        Err(e) => {
            eprintln!("error: cannot serialise the report: {e}");
            return ExitCode::from(2);
        }
    }
    if report.feasible { ExitCode::SUCCESS } else { ExitCode::from(1) }
}

fn load(args: &ValidateArgs) -> Result<(Instance, Solution), InputError> {
    let instance = load_instance(&args.input, args.scen.as_deref(), args.agents)?;
    let solution = Solution::load(&args.solution)?;
    Ok((instance, solution))
}

fn load_instance(input: &Path, scen: Option<&Path>, agents: Option<usize>) -> Result<Instance, InputError> {
    let is_toml = input.extension().is_some_and(|e| e == "toml");
    if is_toml {
        return Ok(Instance::from_scenario(Scenario::load(input)?));
    }
    match (scen, agents) {
        (Some(scen), Some(n)) => Ok(Instance::from_scenario(Scenario::from_movingai(input, scen, n)?)),
        _ => Ok(Instance { grid: mapfile::load_map(input)?, robots: None, ids: None }),
    }
}

/// The solution file's `starts=`/`goals=` lists must match the scenario's (when it lists them).
fn list_mismatches(solution: &Solution, starts: &[Pos], goals: &[Pos], out: &mut Vec<Violation>) {
    for (what, listed, expected) in [("starts", &solution.starts, starts), ("goals", &solution.goals, goals)]
    {
        if !listed.is_empty() && listed.as_slice() != expected {
            out.push(Violation {
                kind: ViolationKind::AgentCount,
                robots: Vec::new(),
                time: None,
                cells: Vec::new(),
                message: format!("the solution's {what}= line does not match the scenario's {what}"),
            });
        }
    }
}
