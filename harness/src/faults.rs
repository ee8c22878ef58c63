//! Faults: the schedule of actions a run applies at given ticks, and the study's "modes"
//! (`centralized`, `kill@K`, `no-coordinator`, ...), which are just named fault lists.

use qfleet_common::scenario::run::{FaultAction, FaultParseError, FaultSection};

/// Faults waiting to be applied, in tick order (stable for equal ticks, so `freeze@5` given
/// before `kill@5` is applied first).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSchedule {
    pending: Vec<FaultSection>,
    no_coordinator: bool,
}

impl FaultSchedule {
    /// `no-coordinator` is taken out of the schedule: it is a way of starting, not an action.
    pub fn new(faults: &[FaultSection]) -> Self {
        let no_coordinator = faults.iter().any(|f| f.action == FaultAction::NoCoordinator);
        let mut pending: Vec<FaultSection> =
            faults.iter().filter(|f| f.action != FaultAction::NoCoordinator).cloned().collect();
        pending.sort_by_key(|f| f.tick);
        FaultSchedule { pending, no_coordinator }
    }

    /// True when the run starts without a coordinator.
    pub fn no_coordinator(&self) -> bool {
        self.no_coordinator
    }

    /// Removes and returns the faults due at `tick`.
    pub fn take_due(&mut self, tick: u64) -> Vec<FaultSection> {
        let due = self.pending.iter().take_while(|f| f.tick <= tick).count();
        self.pending.drain(..due).collect()
    }

    /// Faults not applied yet.
    pub fn pending(&self) -> &[FaultSection] {
        &self.pending
    }

    /// Robot ids named by agent faults, to check them against the scenario.
    pub fn robots(&self) -> impl Iterator<Item = u32> + '_ {
        self.pending.iter().filter_map(|f| match f.action {
            FaultAction::KillAgent(id)
            | FaultAction::RestartAgent(id)
            | FaultAction::FreezeAgent(id)
            | FaultAction::ResumeAgent(id) => Some(id),
            _ => None,
        })
    }
}

/// A study mode: a name for the table and the faults it applies.
#[derive(Clone, Debug, PartialEq)]
pub struct Mode {
    pub name: String,
    pub faults: Vec<FaultSection>,
}

/// Parses one mode: `centralized` (no faults), or faults joined by `+`, each `ACTION@TICK` with
/// the short forms `kill@K`, `freeze@K`, `resume@K`, `restart@K` for the coordinator actions,
/// e.g. `kill@10+restart@30` or `freeze@10+resume@20` or `no-coordinator`.
pub fn parse_mode(text: &str) -> Result<Mode, FaultParseError> {
    let name = text.trim().to_string();
    if name == "centralized" {
        return Ok(Mode { name, faults: Vec::new() });
    }
    let faults = name
        .split('+')
        .map(|part| {
            let part = part.trim();
            let expanded = ["kill", "freeze", "resume", "restart"]
                .iter()
                .find_map(|short| {
                    part.strip_prefix(short)
                        .and_then(|rest| rest.strip_prefix('@'))
                        .map(|tick| format!("{short}-coordinator@{tick}"))
                })
                .unwrap_or_else(|| part.to_string());
            FaultSection::parse_cli(&expanded)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Mode { name, faults })
}

/// Parses a comma-separated list of modes.
pub fn parse_modes(text: &str) -> Result<Vec<Mode>, FaultParseError> {
    text.split(',').filter(|s| !s.trim().is_empty()).map(parse_mode).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(action: FaultAction, tick: u64) -> FaultSection {
        FaultSection { action, tick }
    }

    #[test]
    fn schedule_releases_faults_in_tick_order() {
        let mut s = FaultSchedule::new(&[
            fault(FaultAction::RestartCoordinator, 20),
            fault(FaultAction::FreezeCoordinator, 5),
            fault(FaultAction::KillCoordinator, 5),
        ]);
        assert!(!s.no_coordinator());
        assert!(s.take_due(4).is_empty());
        assert_eq!(
            s.take_due(7),
            vec![fault(FaultAction::FreezeCoordinator, 5), fault(FaultAction::KillCoordinator, 5)]
        );
        assert_eq!(s.pending().len(), 1);
        assert_eq!(s.take_due(100), vec![fault(FaultAction::RestartCoordinator, 20)]);
        assert!(s.pending().is_empty());
    }

    #[test]
    fn no_coordinator_is_a_start_mode_not_an_action() {
        let s =
            FaultSchedule::new(&[fault(FaultAction::NoCoordinator, 0), fault(FaultAction::KillAgent(2), 3)]);
        assert!(s.no_coordinator());
        assert_eq!(s.pending().len(), 1);
        assert_eq!(s.robots().collect::<Vec<_>>(), vec![2]);
    }

    #[test]
    fn modes_expand_short_forms() {
        let modes =
            parse_modes("centralized,kill@10,no-coordinator,freeze@3+resume@9,kill-agent:1@4").unwrap();
        assert_eq!(modes.len(), 5);
        assert!(modes[0].faults.is_empty());
        assert_eq!(modes[1].faults, vec![fault(FaultAction::KillCoordinator, 10)]);
        assert_eq!(modes[2].faults, vec![fault(FaultAction::NoCoordinator, 0)]);
        assert_eq!(
            modes[3].faults,
            vec![fault(FaultAction::FreezeCoordinator, 3), fault(FaultAction::ResumeCoordinator, 9)]
        );
        assert_eq!(modes[4].faults, vec![fault(FaultAction::KillAgent(1), 4)]);
        assert_eq!(modes[1].name, "kill@10");
        assert!(parse_modes("explode@3").is_err());
    }
}
