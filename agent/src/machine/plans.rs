//! The coordinator's window plans an agent holds, and which of them the robot moves by.
//!
//! The robot follows the newest plan it is on: each window's plan starts where the one before
//! leaves the robot, so the last [`KEPT_PLANS`] cover the window being executed, the one after
//! it and a late one. A plan that comes while the robot is in fallback waits as the *pending*
//! plan until its start tick, and ends the fallback only if the robot then stands on its
//! first cell, in the epoch it was made in.

use crate::track::Track;
use qfleet_common::grid::Pos;

/// Window plans kept, oldest dropped first.
pub const KEPT_PLANS: usize = 3;

/// A coordinator plan that waits for its start tick to end the fallback.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pending {
    pub window: u64,
    pub epoch: u64,
    pub track: Track,
}

/// What a pending plan did at a tick.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PendingOutcome {
    /// None is pending.
    None,
    /// It starts now where the robot stands, in the current epoch: the robot follows it.
    Taken { window: u64 },
    /// Its start passed with the robot elsewhere, or its epoch is over: dropped.
    Dropped,
    /// Still to come.
    Waiting,
}

/// The window plans of the current epoch, the pending one, and what the robot moved by.
#[derive(Clone, Debug, Default)]
pub struct Plans {
    /// `(window, track)`, oldest first.
    windows: Vec<(u64, Track)>,
    pending: Option<Pending>,
    /// The window of the plan the robot last moved by (`None` in fallback).
    window: Option<u64>,
    /// The epoch of the plan the robot last moved by.
    followed_epoch: Option<u64>,
}

impl Plans {
    /// The window of the plan the robot last moved by.
    pub fn window(&self) -> Option<u64> {
        self.window
    }

    /// The epoch of the plan the robot last moved by.
    pub fn followed_epoch(&self) -> Option<u64> {
        self.followed_epoch
    }

    pub fn pending(&self) -> Option<&Pending> {
        self.pending.as_ref()
    }

    /// Keep `track` as window `window`'s plan (replacing an earlier copy).
    pub fn keep(&mut self, window: u64, track: Track) {
        self.windows.retain(|(w, _)| *w != window);
        self.windows.push((window, track));
        if self.windows.len() > KEPT_PLANS {
            self.windows.remove(0);
        }
    }

    /// Wait for `pending` to start (replacing one that waited).
    pub fn set_pending(&mut self, pending: Pending) {
        self.pending = Some(pending);
    }

    /// The step for `tick` from `pos` (the robot's cell at the tick before), and the window it
    /// is of: the newest plan the robot is on.
    pub fn step(&self, tick: u64, pos: Pos) -> Option<(u64, Pos)> {
        self.windows.iter().rev().find_map(|(w, t)| t.step(tick, pos).map(|c| (*w, c)))
    }

    /// The robot moved by window `window`'s plan of `epoch`.
    pub fn moved_by(&mut self, window: u64, epoch: Option<u64>) {
        self.window = Some(window);
        self.followed_epoch = epoch;
    }

    /// The robot no longer moves by any window (it plans its own way, or holds).
    pub fn leave_window(&mut self) {
        self.window = None;
    }

    /// The rest of the plans from `tick`, chained, if the robot stands on them at `pos`.
    pub fn committed_rest(&self, tick: u64, pos: Pos) -> Option<Track> {
        let mut plans: Vec<&Track> = self.windows.iter().map(|(_, t)| t).collect();
        plans.sort_by_key(|t| t.start_tick);
        let first = plans.iter().position(|t| t.cell_at(tick) == Some(pos) && t.end_tick() > tick)?;
        let mut rest = plans[first].rest_from(tick);
        for next in &plans[first + 1..] {
            if next.start_tick == rest.end_tick() && next.path.first() == rest.path.last() {
                rest.path.extend(next.path.iter().skip(1));
            }
        }
        (rest.path.len() > 1).then_some(rest)
    }

    /// A newer epoch: plans of older ones no longer count.
    pub fn new_epoch(&mut self, epoch: u64) {
        self.windows.clear();
        if self.pending.as_ref().is_some_and(|p| p.epoch != epoch) {
            self.pending = None;
        }
    }

    /// Fallback: no plan counts any more.
    pub fn clear(&mut self) {
        self.windows.clear();
        self.pending = None;
    }

    /// At `tick`, with the robot at `pos` and `epoch` current: take the pending plan if it
    /// starts now where the robot is (it becomes the only plan kept), drop it if it cannot be
    /// taken any more.
    pub fn take_pending(&mut self, tick: u64, pos: Pos, epoch: Option<u64>) -> PendingOutcome {
        let Some(p) = &self.pending else { return PendingOutcome::None };
        let current = epoch == Some(p.epoch);
        if p.track.start_tick == tick && p.track.path.first() == Some(&pos) && current {
            let Some(p) = self.pending.take() else { return PendingOutcome::None };
            self.windows = vec![(p.window, p.track)];
            self.moved_by(p.window, Some(p.epoch));
            return PendingOutcome::Taken { window: p.window };
        }
        if p.track.start_tick <= tick || !current {
            self.pending = None;
            return PendingOutcome::Dropped;
        }
        PendingOutcome::Waiting
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(start_tick: u64, cells: &[(u32, u32)]) -> Track {
        Track { start_tick, path: cells.iter().map(|&(x, y)| Pos::new(x, y)).collect() }
    }

    #[test]
    fn the_newest_plan_the_robot_is_on_gives_its_step() {
        let mut plans = Plans::default();
        plans.keep(1, track(0, &[(0, 0), (1, 0), (2, 0)]));
        plans.keep(2, track(1, &[(1, 0), (1, 1), (1, 2)]));
        assert_eq!(plans.step(2, Pos::new(1, 0)), Some((2, Pos::new(1, 1))));
        assert_eq!(plans.step(1, Pos::new(0, 0)), Some((1, Pos::new(1, 0))));
        assert_eq!(plans.step(2, Pos::new(5, 5)), None, "off every plan");
    }

    #[test]
    fn only_the_last_plans_are_kept_and_a_window_sent_again_replaces_its_copy() {
        let mut plans = Plans::default();
        for w in 0..5 {
            plans.keep(w, track(w * 2, &[(0, 0), (0, 0)]));
        }
        plans.keep(3, track(6, &[(0, 0), (0, 0)]));
        let windows: Vec<u64> = plans.windows.iter().map(|(w, _)| *w).collect();
        assert_eq!(windows, vec![2, 4, 3]);
    }

    #[test]
    fn the_committed_rest_chains_the_windows_that_follow_on() {
        let mut plans = Plans::default();
        plans.keep(2, track(2, &[(1, 0), (2, 0), (3, 0)]));
        plans.keep(1, track(0, &[(0, 0), (0, 1), (1, 0)]));
        let rest = plans.committed_rest(1, Pos::new(0, 1)).expect("on the plan");
        assert_eq!(rest, track(1, &[(0, 1), (1, 0), (2, 0), (3, 0)]));
        assert_eq!(plans.committed_rest(1, Pos::new(3, 3)), None);
        assert_eq!(plans.committed_rest(4, Pos::new(3, 0)), None, "nothing left to do");
    }

    #[test]
    fn a_pending_plan_is_taken_at_its_start_where_the_robot_stands_in_its_epoch() {
        let mut plans = Plans::default();
        let pending = Pending { window: 7, epoch: 3, track: track(5, &[(1, 1), (1, 2)]) };
        plans.set_pending(pending.clone());
        assert_eq!(plans.take_pending(4, Pos::new(1, 1), Some(3)), PendingOutcome::Waiting);
        assert_eq!(plans.take_pending(5, Pos::new(1, 1), Some(3)), PendingOutcome::Taken { window: 7 });
        assert_eq!((plans.window(), plans.followed_epoch()), (Some(7), Some(3)));
        assert_eq!(plans.step(6, Pos::new(1, 1)), Some((7, Pos::new(1, 2))));

        plans.set_pending(pending.clone());
        assert_eq!(plans.take_pending(5, Pos::new(0, 1), Some(3)), PendingOutcome::Dropped, "elsewhere");
        plans.set_pending(pending.clone());
        assert_eq!(plans.take_pending(4, Pos::new(1, 1), Some(4)), PendingOutcome::Dropped, "epoch over");
        plans.set_pending(pending);
        plans.new_epoch(4);
        assert_eq!(plans.pending(), None);
    }
}
