//! The named choices a scenario file or a command-line flag can make: the MAPF solver of `plan`,
//! the fleet coordinator's planner, the QUBO annealer, the penalty set and the network topology
//! of a fleet run.
//!
//! Each is a serde enum (so a bad value in a scenario file is a TOML error with its file, line
//! and column) and parses from the same lowercase names on the command line ([`FromStr`]), with
//! the accepted names in the error. With the `cli` feature the ones a flag takes directly derive
//! `clap::ValueEnum`, so the binaries need no mirror of them.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::num::NonZeroUsize;
use std::str::FromStr;

/// Generates `NAMES`, `name()`, `Display` and `FromStr` from one table of spellings.
macro_rules! choice {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every accepted name, in the order `--help` lists them.
            pub const NAMES: &'static [&'static str] = &[$($name),+];

            /// The name used in files, flags and reports.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($name => Ok($ty::$variant),)+
                    other => Err(format!(
                        concat!("unknown ", $what, " `{}`; use one of: {}"),
                        other,
                        Self::NAMES.join(", ")
                    )),
                }
            }
        }
    };
}

/// The whole-scenario MAPF solver of `qfleet-coordinator plan` (`[planner] solver`, `--solver`).
///
/// To add a solver: add a variant here, its flags as a struct flattened into the coordinator's
/// `PlanArgs`, and a match arm in its `solve` returning a `SolverOutcome`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum MapfSolver {
    /// Prioritised planning with space-time A* (fast, incomplete).
    #[default]
    Pp,
    /// Conflict-based search (optimal sum of costs, small instances).
    Cbs,
    /// LaCAM: complete search over configurations with PIBT (first solution; refinement only
    /// with --refine).
    Lacam,
    /// LaCAM's first solution refined by large-neighbourhood search whose groups are re-planned
    /// as path-selection QUBOs, until --time-limit-ms (default 3000; --refine changes the
    /// re-planner, --annealer qaoa uses simulated QAOA for tiny QUBOs).
    Qubo,
    /// The receding-horizon windowed QUBO planner (flags --window, --commit, --export-qubo, ...).
    Window,
}
choice!(MapfSolver, "solver", { Pp => "pp", Cbs => "cbs", Lacam => "lacam", Qubo => "qubo", Window => "window" });

/// What the fleet coordinator plans its windows with (`[run] window_planner`,
/// `--window-planner`). The living plan is the default: in real fleets it plays far closer to
/// the lower bound than planning every window anew.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum FleetPlanner {
    /// The windowed QUBO planner against the backbone's steps (the backbone's steps alone when
    /// it misses its deadline or fails).
    Qubo,
    /// Prioritised space-time A* for every window.
    Classical,
    /// The living plan: each window the next steps of the kept plan of the whole fleet, which a
    /// thread of its own refines continuously by QUBO-LNS under the fleet's rules.
    #[default]
    Living,
    /// Rolling horizon: every window planned afresh from where the robots are by PIBT steps
    /// under the fleet's rules, robots ordered by the age of their errand (lifelong fleets).
    Rolling,
}
choice!(FleetPlanner, "fleet planner", { Qubo => "qubo", Classical => "classical", Living => "living", Rolling => "rolling" });

/// Which QUBO solver handles components too large for exact enumeration (`[planner] annealer`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Annealer {
    /// Simulated annealing (default).
    #[default]
    Sa,
    /// Exact enumeration for every component that fits; annealing above the limit.
    Exact,
    /// Simulated QAOA for tiny components; annealing above its qubit limit.
    Qaoa,
}
choice!(Annealer, "annealer", { Sa => "sa", Exact => "exact", Qaoa => "qaoa" });

/// Which objective and penalty weights encode a window (`[planner] penalties`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PenaltyPreset {
    /// Sum of costs plus exact cost-to-go, hard weights derived from the soft terms.
    #[default]
    Qfleet,
    /// The paper's hand-tuned weight set and soft terms.
    Paper,
}
choice!(PenaltyPreset, "penalty set", { Qfleet => "qfleet", Paper => "paper" });

/// How the processes of a `qfleet-scenario run` fleet reach each other (`[run] topology`):
/// `auto`, `mesh`, `router` or `routers:K`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Topology {
    /// The runner picks by the size of the fleet: the mesh for a few processes, its router
    /// beyond (see `qfleet_harness::topology::choose`).
    #[default]
    Auto,
    /// Every process a Zenoh peer, linked to every other by gossip (a full mesh).
    Mesh,
    /// Every process a Zenoh client of one router the runner keeps up for the whole run.
    Router,
    /// K Zenoh routers linked to each other, a router per host: the robots' processes are
    /// spread over them, the coordinator a client of the first.
    Routers(NonZeroUsize),
}

impl Topology {
    /// Every accepted spelling, in the order `--help` lists them (`K` a whole number >= 1).
    pub const NAMES: &'static [&'static str] = &["auto", "mesh", "router", "routers:K"];

    /// How many routers the run keeps up.
    pub fn routers(self) -> usize {
        match self {
            Topology::Auto | Topology::Mesh => 0,
            Topology::Router => 1,
            Topology::Routers(k) => k.get(),
        }
    }
}

impl fmt::Display for Topology {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Topology::Auto => f.write_str("auto"),
            Topology::Mesh => f.write_str("mesh"),
            Topology::Router => f.write_str("router"),
            Topology::Routers(k) => write!(f, "routers:{k}"),
        }
    }
}

impl FromStr for Topology {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Topology::Auto),
            "mesh" => Ok(Topology::Mesh),
            "router" => Ok(Topology::Router),
            other => match other.strip_prefix("routers:") {
                Some(k) => k.parse::<NonZeroUsize>().map(Topology::Routers).map_err(|_| {
                    format!("topology `{other}`: the number of routers must be a whole number of at least 1")
                }),
                None => Err(format!("unknown topology `{other}`; use one of: {}", Self::NAMES.join(", "))),
            },
        }
    }
}

impl TryFrom<String> for Topology {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Topology> for String {
    fn from(t: Topology) -> String {
        t.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_from_str_and_serde() {
        for name in Annealer::NAMES {
            let a: Annealer = name.parse().unwrap();
            assert_eq!(a.name(), *name);
            assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{name}\""));
        }
        for name in MapfSolver::NAMES {
            assert_eq!(name.parse::<MapfSolver>().unwrap().to_string(), *name);
        }
        for name in FleetPlanner::NAMES {
            assert_eq!(name.parse::<FleetPlanner>().unwrap().to_string(), *name);
        }
        for name in ["auto", "mesh", "router", "routers:1", "routers:3"] {
            let t: Topology = name.parse().unwrap();
            assert_eq!(t.to_string(), name);
            assert_eq!(serde_json::to_string(&t).unwrap(), format!("\"{name}\""));
            assert_eq!(serde_json::from_str::<Topology>(&format!("\"{name}\"")).unwrap(), t);
        }
        assert_eq!("routers:3".parse::<Topology>().unwrap().routers(), 3);
        for bad in ["routers:0", "routers:", "routers:x", "star"] {
            let err = bad.parse::<Topology>().unwrap_err();
            assert!(err.contains(bad), "{err}");
        }
        for name in PenaltyPreset::NAMES {
            assert_eq!(name.parse::<PenaltyPreset>().unwrap().to_string(), *name);
        }
    }

    #[test]
    fn unknown_names_list_the_accepted_ones() {
        let err = "annealing".parse::<Annealer>().unwrap_err();
        assert_eq!(err, "unknown annealer `annealing`; use one of: sa, exact, qaoa");
        assert!("Classical".parse::<FleetPlanner>().is_err());
    }
}
