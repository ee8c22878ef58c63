//! A lifelong run's throughput over time: errands done by each tick (sampled), the throughput
//! of each stretch between its faults (before, during, after), and how long after the last
//! fault the fleet took to work at its pace from before the first one again.

use qfleet_common::lifelong::ErrandRecord;
use serde::{Deserialize, Serialize};

/// Ticks between two samples of the errands done over time.
pub const SAMPLE_TICKS: u64 = 10;
/// The stretch over which throughput counts as back to its level before the faults.
pub const RECOVERY_WINDOW_TICKS: u64 = 20;
/// The share of the level before the faults that counts as back to it.
pub const RECOVERY_SHARE: f64 = 1.0;

/// Throughput over one stretch of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stretch {
    /// `before`, or the fault that began it (`kill-coordinator@300`).
    pub after: String,
    pub from_tick: u64,
    /// The tick the next stretch begins at (the run's last tick, which the last stretch
    /// counts, for the last).
    pub to_tick: u64,
    pub errands_done: u64,
    /// Errands done per tick.
    pub throughput: f64,
}

/// The run's throughput over time.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// `done_by_tick[i]`: errands done at ticks `<= i * SAMPLE_TICKS` (the last sample at the
    /// run's last tick).
    pub done_by_tick: Vec<u64>,
    /// One stretch from tick 0 to the first fault, then one per fault until the next.
    pub stretches: Vec<Stretch>,
    /// Ticks from the last fault until the fleet did, over the next [`RECOVERY_WINDOW_TICKS`],
    /// at least [`RECOVERY_SHARE`] of its throughput before the first fault; `None` with no
    /// fault, no errand done before it, or no such stretch before the run ended.
    pub recovered_after_ticks: Option<u64>,
}

/// The throughput profile of `errands` over `ticks` ticks with `faults` (what, at which tick).
pub fn profile(errands: &[ErrandRecord], ticks: u64, faults: &[(String, u64)]) -> Profile {
    let per_tick = done_per_tick(errands, ticks);
    let mut cumulative = Vec::with_capacity(per_tick.len());
    let mut total = 0;
    for &n in &per_tick {
        total += n;
        cumulative.push(total);
    }
    let sample = |t: u64| cumulative.get(t as usize).copied().unwrap_or(total);
    let mut done_by_tick: Vec<u64> = (0..=ticks / SAMPLE_TICKS).map(|i| sample(i * SAMPLE_TICKS)).collect();
    if !ticks.is_multiple_of(SAMPLE_TICKS) {
        done_by_tick.push(sample(ticks));
    }
    let len = per_tick.len() as u64;
    let done_in =
        |from: u64, to: u64| per_tick[from.min(len) as usize..to.min(len) as usize].iter().sum::<u64>();
    let mut faults: Vec<&(String, u64)> = faults.iter().filter(|(_, t)| *t < ticks).collect();
    faults.sort_by_key(|(_, t)| *t);
    let mut bounds: Vec<(String, u64)> = vec![("before".to_string(), 0)];
    bounds.extend(faults.iter().map(|(what, t)| (format!("{what}@{t}"), *t)));
    let stretches: Vec<Stretch> = bounds
        .iter()
        .enumerate()
        .map(|(i, (after, from))| {
            let next = bounds.get(i + 1).map(|b| b.1);
            let to = next.unwrap_or(ticks);
            // The last stretch counts the run's last tick too.
            let done = done_in(*from, next.unwrap_or(ticks + 1));
            let span = to.saturating_sub(*from);
            Stretch {
                after: after.clone(),
                from_tick: *from,
                to_tick: to,
                errands_done: done,
                throughput: if span == 0 { 0.0 } else { done as f64 / span as f64 },
            }
        })
        .collect();
    let recovered_after_ticks = match (stretches.first(), faults.last()) {
        (Some(before), Some((_, last))) if before.errands_done > 0 => {
            let target = RECOVERY_SHARE * before.throughput * RECOVERY_WINDOW_TICKS as f64;
            (*last..=ticks.saturating_sub(RECOVERY_WINDOW_TICKS))
                .find(|&t| done_in(t, t + RECOVERY_WINDOW_TICKS) as f64 >= target)
                .map(|t| t - last)
        }
        _ => None,
    };
    Profile { done_by_tick, stretches, recovered_after_ticks }
}

/// Errands done at each tick `0..=ticks` (later ones left out).
fn done_per_tick(errands: &[ErrandRecord], ticks: u64) -> Vec<u64> {
    let mut per_tick = vec![0u64; ticks as usize + 1];
    for tick in errands.iter().filter_map(|e| e.done_tick) {
        if let Some(n) = per_tick.get_mut(tick as usize) {
            *n += 1;
        }
    }
    per_tick
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::Pos;

    fn done_at(ticks: &[u32]) -> Vec<ErrandRecord> {
        ticks
            .iter()
            .enumerate()
            .map(|(id, &t)| ErrandRecord {
                id: id as u64,
                robot: 0,
                cell: Pos::new(0, 0),
                assigned_tick: 0,
                done_tick: Some(t),
                distance: 1,
            })
            .collect()
    }

    #[test]
    fn errands_done_are_sampled_every_few_ticks_up_to_the_last_tick() {
        let p = profile(&done_at(&[0, 5, 10, 11, 24, 30]), 25, &[]);
        assert_eq!(p.done_by_tick, vec![1, 3, 4, 5]);
        assert_eq!(p.stretches.len(), 1);
        assert_eq!((p.stretches[0].errands_done, p.recovered_after_ticks), (5, None));
    }

    #[test]
    fn each_fault_begins_a_stretch_and_recovery_counts_from_the_last() {
        // One errand a tick before tick 100, none until 150, then one a tick again from 170.
        let ticks: Vec<u32> = (0..100).chain(170..400).collect();
        let faults = [("restart-coordinator".to_string(), 150), ("kill-coordinator".to_string(), 100)];
        let p = profile(&done_at(&ticks), 400, &faults);
        let got: Vec<(&str, u64, u64, u64)> =
            p.stretches.iter().map(|s| (s.after.as_str(), s.from_tick, s.to_tick, s.errands_done)).collect();
        assert_eq!(
            got,
            [
                ("before", 0, 100, 100),
                ("kill-coordinator@100", 100, 150, 0),
                ("restart-coordinator@150", 150, 400, 230)
            ]
        );
        assert_eq!(p.stretches[0].throughput, 1.0);
        // Each of the next 20 ticks must bring an errand: from tick 170 on.
        assert_eq!(p.recovered_after_ticks, Some(20));
    }

    #[test]
    fn a_fleet_that_never_comes_back_has_no_recovery() {
        let p = profile(&done_at(&(0..100).collect::<Vec<u32>>()), 300, &[("kill-coordinator".into(), 100)]);
        assert_eq!(p.recovered_after_ticks, None);
        assert_eq!(p.stretches[1].throughput, 0.0);
    }
}
