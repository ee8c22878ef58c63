//! What an offline solver of `qfleet-coordinator plan` hands back to the command.

use qfleet_common::Pos;
use serde_json::{Map, Value};

/// What a solver hands back to the `plan` command.
pub struct SolverOutcome {
    /// `paths[r][t]` in scenario robot order; empty when not solved.
    pub paths: Vec<Vec<Pos>>,
    pub solved: bool,
    /// Why it is not solved, when it is not.
    pub reason: Option<String>,
    /// Extra keys for the JSON line (solver statistics).
    pub extra: Map<String, Value>,
}
