//! Planner settings: window length, commit length, pruning slack, solver effort and penalty set.

use std::time::Duration;

/// Which QUBO solver handles components too large for exact enumeration.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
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

/// Which objective and penalty weights encode a window.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PenaltyPreset {
    /// Sum of costs plus exact cost-to-go, hard weights derived from the soft terms.
    #[default]
    Qfleet,
    /// The paper's hand-tuned weight set and soft terms.
    Paper,
}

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

impl PlannerConfig {
    /// Apply a scenario's `[planner]` section (only the keys it sets). Errors name the key.
    pub fn apply_section(&mut self, s: &crate::scenario::PlannerSection) -> Result<(), String> {
        if let Some(v) = s.window {
            self.window = v;
        }
        if let Some(v) = s.commit {
            self.commit = v;
        } else if s.window.is_some() {
            self.commit = self.commit.min(self.window).max(1);
        }
        if let Some(v) = s.slack {
            self.slack = v;
        }
        if let Some(v) = s.reads {
            self.reads = v;
        }
        if let Some(v) = s.sweeps {
            self.sweeps = v;
        }
        if let Some(v) = s.seed {
            self.seed = v;
        }
        if let Some(v) = s.time_limit_ms {
            self.time_budget = Some(Duration::from_millis(v));
        }
        if let Some(p) = s.penalties.as_deref() {
            self.penalties = match p {
                "qfleet" => PenaltyPreset::Qfleet,
                "paper" => PenaltyPreset::Paper,
                other => {
                    return Err(format!("[planner] penalties: unknown set {other:?}, use qfleet or paper"));
                }
            };
        }
        if let Some(a) = s.annealer.as_deref() {
            self.annealer = match a {
                "sa" => Annealer::Sa,
                "exact" => Annealer::Exact,
                "qaoa" => Annealer::Qaoa,
                other => {
                    return Err(format!(
                        "[planner] annealer: unknown solver {other:?}, use sa, exact or qaoa"
                    ));
                }
            };
        }
        Ok(())
    }
}
