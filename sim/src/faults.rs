//! The fault injector's schedules: what goes wrong in a seed's run, and when. A random seed
//! draws up to three faults (coordinator kill and restart, freeze and resume, agent crash and
//! restart, agent stall and resume, partition and heal of one robot) from the world's
//! generator, in the order they always were; a second coordinator comes from a generator of
//! its own. The world carries the actions out ([`FaultAction`]).

use crate::{ms, tick_start};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Duration;

/// Something the fault injector does to the fleet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FaultAction {
    KillCoordinator,
    RestartCoordinator,
    FreezeCoordinator,
    ResumeCoordinator,
    CrashAgent(usize),
    RestartAgent(usize),
    Partition(usize),
    Heal(usize),
    /// The agent's process gets no CPU: its robot stands still, its tokens stay up, and what
    /// reaches it waits until it runs again, when it reads all of it in one step.
    StallAgent(usize),
    ResumeAgent(usize),
    /// A second coordinator starts on another machine while the first runs (the world's second coordinator slot), and
    /// stops again.
    StartRival,
    StopRival,
}

/// Faults with the true times they happen, and the last tick any of them happens at.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FaultSchedule {
    pub events: Vec<(Duration, FaultAction)>,
    pub last_tick: u64,
}

/// Up to three random faults on a fleet of `n` robots, each lasting 2-15 ticks from a tick in
/// 2..40; the coordinator is down (killed or frozen) at most once.
pub fn random(rng: &mut Xoshiro256PlusPlus, n: usize) -> FaultSchedule {
    let mut schedule = FaultSchedule::default();
    let faults = rng.random_range(0..=3);
    let mut coordinator_down = false;
    for _ in 0..faults {
        let at = rng.random_range(2..40u64);
        let dur = rng.random_range(2..15u64);
        let kind = rng.random_range(0..6);
        let (a, b) = (tick_start(at) + ms(rng.random_range(0..100)), tick_start(at + dur));
        let (start, end) = match kind {
            0 if !coordinator_down => {
                coordinator_down = true;
                (FaultAction::KillCoordinator, FaultAction::RestartCoordinator)
            }
            1 if !coordinator_down => {
                coordinator_down = true;
                (FaultAction::FreezeCoordinator, FaultAction::ResumeCoordinator)
            }
            2 => {
                let r = rng.random_range(0..n);
                (FaultAction::CrashAgent(r), FaultAction::RestartAgent(r))
            }
            5 => {
                let r = rng.random_range(0..n);
                (FaultAction::StallAgent(r), FaultAction::ResumeAgent(r))
            }
            _ => {
                let r = rng.random_range(0..n);
                (FaultAction::Partition(r), FaultAction::Heal(r))
            }
        };
        schedule.events.push((a, start));
        schedule.events.push((b, end));
        schedule.last_tick = schedule.last_tick.max(at + dur);
    }
    schedule
}

/// A second coordinator for a fifth of the seeds, from a generator of their own: it starts at
/// a random tick while the first runs, with a later (so newer) epoch, and stops after a while,
/// or stays to the end with the first (both planning, each with its own epoch).
pub fn rival(seed: u64) -> FaultSchedule {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7269_7661_6c21_2121);
    let mut schedule = FaultSchedule::default();
    if !rng.random_bool(0.2) {
        return schedule;
    }
    let start = rng.random_range(2..12u64);
    schedule.events.push((tick_start(start) + ms(rng.random_range(0..100)), FaultAction::StartRival));
    schedule.last_tick = start;
    if rng.random_bool(0.7) {
        let stop = start + rng.random_range(3..40u64);
        schedule.events.push((tick_start(stop) + ms(rng.random_range(0..100)), FaultAction::StopRival));
        schedule.last_tick = stop;
    }
    schedule
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_pair_each_fault_with_its_end_and_bound_the_last_tick() {
        let mut kinds = std::collections::BTreeSet::new();
        for seed in 0..200 {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let s = random(&mut rng, 4);
            assert_eq!(s.events.len() % 2, 0);
            assert!(s.events.len() <= 6 && s.last_tick < 54, "seed {seed}: {s:?}");
            for pair in s.events.chunks(2) {
                assert!(pair[0].0 < pair[1].0, "seed {seed}: ends after it starts: {pair:?}");
                kinds.insert(format!("{:?}", pair[0].1).split('(').next().unwrap_or("").to_string());
            }
        }
        assert_eq!(kinds.len(), 5, "{kinds:?}");
        let rivals = (0..100).filter(|&s| !rival(s).events.is_empty()).count();
        assert!((8..35).contains(&rivals), "{rivals} of 100 seeds with a second coordinator");
    }
}
