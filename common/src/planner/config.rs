//! Planner settings: window length, commit length, pruning slack, solver effort and penalty set,
//! and [`PlannerConfig::resolve`], the one place they are combined from defaults, a scenario's
//! `[planner]` section and command-line flags.

use crate::error::{InputError, Location};
use crate::scenario::PlannerSection;
use std::time::Duration;

pub use crate::scenario::choices::{Annealer, PenaltyPreset};

/// Everything a window solve may be told.
#[derive(Clone, Debug)]
pub struct PlannerConfig {
    /// Steps planned per window (W); paths have `window + 1` cells.
    pub window: usize,
    /// Steps committed per window before re-planning (E <= W), used by the receding horizon.
    pub commit: usize,
    /// Detour slack K of the pruning rule (extra steps a robot may lose within a window).
    pub slack: usize,
    /// Annealing reads per component.
    pub reads: usize,
    /// Annealing sweeps per read.
    pub sweeps: usize,
    pub seed: u64,
    /// Deadline for one window solve; the best valid plan so far is returned when it runs out.
    pub time_budget: Option<Duration>,
    pub annealer: Annealer,
    pub penalties: PenaltyPreset,
    /// Re-solve attempts (new seed, stronger penalties) before widening and repair.
    pub max_tries: usize,
    /// Components with at most this many variables are solved exactly.
    pub exact_limit: usize,
    /// Windows without progress of the summed goal distance before windows are handed to the
    /// backbone (LaCAM's plan, followed until the sum falls again).
    pub livelock_windows: usize,
    /// Budget of one LaCAM search of the backbone (also bounded by `time_budget`).
    pub backbone_time_limit: Duration,
    /// Start the solver from the backbone's window steps and keep their cells inside the pruned
    /// domains (the previous window's plan, shifted, is always a warm start when it fits).
    pub warm_start: bool,
    /// Fix robots whose backbone window path already meets their own lower bound, and put only
    /// the others into the QUBO (needs `warm_start`).
    pub focus: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            window: 8,
            commit: 2,
            slack: 2,
            reads: 4,
            sweeps: 200,
            seed: 1,
            time_budget: None,
            annealer: Annealer::Sa,
            penalties: PenaltyPreset::Qfleet,
            max_tries: 3,
            exact_limit: 20,
            livelock_windows: 4,
            backbone_time_limit: Duration::from_secs(30),
            warm_start: true,
            focus: true,
        }
    }
}

/// Planner settings given on the command line; every `Some` wins over the scenario's
/// `[planner]` key of the same name. `flags` name the options in messages (`--commit`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlannerOverrides {
    pub window: Option<usize>,
    pub commit: Option<usize>,
    pub slack: Option<usize>,
    pub reads: Option<usize>,
    pub sweeps: Option<usize>,
    pub seed: Option<u64>,
    pub annealer: Option<Annealer>,
    pub penalties: Option<PenaltyPreset>,
    pub time_limit_ms: Option<u64>,
    pub livelock_windows: Option<usize>,
    /// `Some(false)`: do not start the solver from the classical window plan (implies no focus).
    pub warm_start: Option<bool>,
    /// `Some(false)`: put every robot into the QUBO.
    pub focus: Option<bool>,
}

/// Exact enumeration limit (variables per component) when `annealer = exact` is asked for.
pub const EXACT_ANNEALER_LIMIT: usize = 24;

/// Where a setting came from, for the message of a bad value.
fn origin(section: &PlannerSection, from_flag: bool, key: &'static str) -> Location {
    if from_flag {
        Location::file("command line").with_field(format!("--{}", key.replace('_', "-")))
    } else {
        section.location(key)
    }
}

impl PlannerConfig {
    /// The planner settings of a command: the defaults, then the scenario's `[planner]` keys,
    /// then the command-line `overrides`, checked together. This is the one place planner
    /// settings are resolved; every binary calls it. A bad value names the flag, or the file,
    /// line and key of the scenario.
    ///
    /// `commit` not given anywhere is the default clamped to the window; given, it must lie in
    /// `1..=window`.
    pub fn resolve(section: &PlannerSection, overrides: &PlannerOverrides) -> Result<Self, InputError> {
        let mut cfg = PlannerConfig::default();
        let pick = |flag: Option<usize>, key: Option<usize>, default: usize| flag.or(key).unwrap_or(default);
        cfg.window = pick(overrides.window, section.window, cfg.window);
        cfg.slack = pick(overrides.slack, section.slack, cfg.slack);
        cfg.reads = pick(overrides.reads, section.reads, cfg.reads);
        cfg.sweeps = pick(overrides.sweeps, section.sweeps, cfg.sweeps);
        cfg.seed = overrides.seed.or(section.seed).unwrap_or(cfg.seed);
        cfg.annealer = overrides.annealer.or(section.annealer).unwrap_or(cfg.annealer);
        cfg.penalties = overrides.penalties.or(section.penalties).unwrap_or(cfg.penalties);
        if let Some(ms) = overrides.time_limit_ms.or(section.time_limit_ms) {
            cfg.time_budget = Some(Duration::from_millis(ms));
        }
        if let Some(n) = overrides.livelock_windows {
            cfg.livelock_windows = n.max(1);
        }
        if cfg.annealer == Annealer::Exact {
            cfg.exact_limit = EXACT_ANNEALER_LIMIT;
        }
        cfg.warm_start = overrides.warm_start.unwrap_or(cfg.warm_start);
        cfg.focus = cfg.warm_start && overrides.focus.unwrap_or(cfg.focus);

        let bad = |key: &'static str, from_flag: bool, message: String| InputError::Setting {
            at: origin(section, from_flag, key),
            message,
        };
        let window_flag = overrides.window.is_some();
        if cfg.window == 0 {
            return Err(bad("window", window_flag, "window must be at least 1 step".into()));
        }
        for (key, flag, value) in
            [("reads", overrides.reads, cfg.reads), ("sweeps", overrides.sweeps, cfg.sweeps)]
        {
            if value == 0 {
                return Err(bad(key, flag.is_some(), format!("{key} must be at least 1")));
            }
        }
        cfg.commit = match overrides.commit.or(section.commit) {
            None => cfg.commit.min(cfg.window).max(1),
            Some(commit) if (1..=cfg.window).contains(&commit) => commit,
            Some(commit) => {
                let from = if window_flag {
                    "--window"
                } else if section.window.is_some() {
                    "window"
                } else {
                    "the default window"
                };
                return Err(bad(
                    "commit",
                    overrides.commit.is_some(),
                    format!(
                        "commit = {commit} must lie between 1 and the window ({}, from {from})",
                        cfg.window
                    ),
                ));
            }
        };
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use std::path::Path;

    fn section(planner: &str) -> PlannerSection {
        let text = format!(
            "[map]\nrows = [\"...\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [2, 0]\n[planner]\n{planner}\n"
        );
        match Scenario::parse(&text, Path::new("s.toml")) {
            Ok(s) => s.planner,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn defaults_then_section_then_flags() {
        let none = PlannerConfig::resolve(&PlannerSection::default(), &PlannerOverrides::default()).unwrap();
        assert_eq!((none.window, none.commit, none.reads, none.sweeps), (8, 2, 4, 200));
        let s = section("window = 4\nreads = 7\nannealer = \"exact\"\ntime_limit_ms = 50");
        let cfg =
            PlannerConfig::resolve(&s, &PlannerOverrides { reads: Some(9), ..Default::default() }).unwrap();
        assert_eq!((cfg.window, cfg.reads, cfg.annealer), (4, 9, Annealer::Exact));
        assert_eq!(cfg.exact_limit, EXACT_ANNEALER_LIMIT);
        assert_eq!(cfg.time_budget, Some(Duration::from_millis(50)));
    }

    #[test]
    fn an_unset_commit_is_clamped_to_a_short_window() {
        let cfg = PlannerConfig::resolve(&section("window = 1"), &PlannerOverrides::default()).unwrap();
        assert_eq!((cfg.window, cfg.commit), (1, 1));
        let flags = PlannerOverrides { window: Some(1), ..Default::default() };
        assert_eq!(PlannerConfig::resolve(&PlannerSection::default(), &flags).unwrap().commit, 1);
    }

    #[test]
    fn a_bad_commit_in_the_file_names_its_line() {
        let err = PlannerConfig::resolve(&section("window = 4\ncommit = 9"), &PlannerOverrides::default())
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("s.toml:9 (planner.commit): commit = 9"), "{err}");
    }

    #[test]
    fn a_bad_flag_names_the_flag() {
        let flags = PlannerOverrides { commit: Some(0), ..Default::default() };
        let err = PlannerConfig::resolve(&PlannerSection::default(), &flags).unwrap_err().to_string();
        assert!(err.starts_with("command line (--commit)"), "{err}");
        let flags = PlannerOverrides { sweeps: Some(0), ..Default::default() };
        let err = PlannerConfig::resolve(&PlannerSection::default(), &flags).unwrap_err().to_string();
        assert!(err.contains("--sweeps"), "{err}");
    }

    #[test]
    fn focus_needs_warm_start() {
        let flags = PlannerOverrides { warm_start: Some(false), ..Default::default() };
        let cfg = PlannerConfig::resolve(&PlannerSection::default(), &flags).unwrap();
        assert!(!cfg.warm_start && !cfg.focus);
    }
}
