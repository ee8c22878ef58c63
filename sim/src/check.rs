//! The simulator's invariants, checked on what the robots did (their `Moved` outputs), tick by
//! tick: no two robots in one cell, no swap, no move of more than one cell, no move off the map
//! or onto a wall, no second move of a robot in a tick it had executed already, and no move by
//! a plan of an epoch older than one the robot had accepted. Ticks are the fleet's (the tick
//! each robot executed, by its own clock): a process restarted with a clock behind its
//! predecessor's that stands still at a tick executed already moves nothing, and is no second
//! move.
//!
//! A lifelong seed's errands are checked too ([`ErrandLog`]), on what each robot's states said
//! when its agent published them: no errand done twice, no errand held by two robots at once,
//! and every errand handed out before the last fault done by the end of the run.

use qfleet_common::grid::{Grid, Pos};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// One broken invariant.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Violation {
    pub tick: u64,
    pub kind: &'static str,
    pub message: String,
}

/// What every robot did, tick by tick.
#[derive(Clone, Debug)]
pub struct History {
    /// The map the robots move on (walls and bounds).
    grid: Arc<Grid>,
    /// Per robot: its cell after each tick it executed.
    cells: Vec<BTreeMap<u64, Pos>>,
    starts: Vec<Pos>,
    /// Per robot: the cell it is in now (the physical truth).
    now: Vec<Pos>,
    /// Per robot: the newest epoch it had accepted.
    accepted: Vec<Option<u64>>,
    /// The epochs of the plans robots moved by.
    epochs: std::collections::BTreeSet<u64>,
    pub violations: Vec<Violation>,
}

impl History {
    pub fn new(grid: Arc<Grid>, starts: &[Pos]) -> Self {
        History {
            grid,
            cells: vec![BTreeMap::new(); starts.len()],
            starts: starts.to_vec(),
            now: starts.to_vec(),
            accepted: vec![None; starts.len()],
            epochs: Default::default(),
            violations: Vec::new(),
        }
    }

    /// Where robot `r` physically is.
    pub fn cell(&self, r: usize) -> Pos {
        self.now[r]
    }

    /// Robot `r` executed `tick`, from `from` to `to`, by a plan of `epoch` (if any).
    pub fn moved(&mut self, r: usize, tick: u64, from: Pos, to: Pos, epoch: Option<u64>) {
        let executed = self.cells[r].keys().next_back().is_some_and(|&last| tick <= last);
        if executed && from == to && to == self.now[r] {
            // A restarted process whose clock is behind its predecessor's, standing still: it
            // moves nothing, and its tick's cell stays the one the robot had then.
            return;
        }
        if from != self.now[r] {
            self.violations.push(Violation {
                tick,
                kind: "teleport",
                message: format!("robot {r} moved from {from} but stood on {}", self.now[r]),
            });
        }
        if from.manhattan(to) > 1 {
            self.violations.push(Violation {
                tick,
                kind: "jump",
                message: format!("robot {r} moved {from} -> {to} in one tick"),
            });
        }
        if !self.grid.in_bounds(to) {
            self.violations.push(Violation {
                tick,
                kind: "off-map",
                message: format!(
                    "robot {r} moved to {to}, off the {}x{} map",
                    self.grid.width(),
                    self.grid.height()
                ),
            });
        } else if !self.grid.is_free(to) {
            self.violations.push(Violation {
                tick,
                kind: "wall",
                message: format!("robot {r} moved onto the wall {to}"),
            });
        }
        // A robot executes each tick once: a move at a tick it executed already (or an earlier
        // one) is a robot driven twice in one tick.
        if executed {
            let last = self.last_tick_of(r);
            self.violations.push(Violation {
                tick,
                kind: "double-move",
                message: format!("robot {r} moved {from} -> {to} at tick {tick} after executing tick {last}"),
            });
        }
        if let (Some(e), Some(a)) = (epoch, self.accepted[r])
            && e < a
        {
            self.violations.push(Violation {
                tick,
                kind: "old-epoch",
                message: format!("robot {r} moved by a plan of epoch {e} after accepting {a}"),
            });
        }
        self.epochs.extend(epoch);
        self.now[r] = to;
        self.cells[r].insert(tick, to);
    }

    /// Robot `r` has accepted `epoch` (its machine's newest).
    pub fn accepted(&mut self, r: usize, epoch: Option<u64>) {
        if epoch > self.accepted[r] {
            self.accepted[r] = epoch;
        }
    }

    /// Robot `r`'s cell at `tick`: the last one it recorded at or before `tick`.
    fn at(&self, r: usize, tick: u64) -> Pos {
        self.cells[r].range(..=tick).next_back().map_or(self.starts[r], |(_, p)| *p)
    }

    /// The tick after which robot `r` stayed on `goal` (its cost; 0 if it never left it).
    pub fn cost(&self, r: usize, goal: Pos) -> u64 {
        let away = self.cells[r].iter().rev().find(|&(_, &p)| p != goal).map(|(&t, _)| t + 1);
        away.unwrap_or(u64::from(self.starts[r] != goal))
    }

    /// How many coordinator epochs the robots moved by (two coordinators, or one restarted).
    pub fn epochs_followed(&self) -> usize {
        self.epochs.len()
    }

    /// The newest coordinator epoch any robot moved by.
    pub fn newest_epoch_followed(&self) -> Option<u64> {
        self.epochs.last().copied()
    }

    /// Robot `r`'s trajectory: its cell after each tick it executed, in tick order (what a
    /// replay must reproduce exactly).
    pub fn trajectory(&self, r: usize) -> Vec<(u64, Pos)> {
        self.cells[r].iter().map(|(&t, &p)| (t, p)).collect()
    }

    fn last_tick_of(&self, r: usize) -> u64 {
        self.cells[r].keys().next_back().copied().unwrap_or(0)
    }

    /// The last tick any robot executed.
    pub fn last_tick(&self) -> u64 {
        self.cells.iter().filter_map(|c| c.keys().next_back().copied()).max().unwrap_or(0)
    }

    /// Check ticks `from..=to` for vertex and swap conflicts.
    pub fn check_ticks(&mut self, from: u64, to: u64) {
        let n = self.cells.len();
        for tick in from..=to {
            let cells: Vec<Pos> = (0..n).map(|r| self.at(r, tick)).collect();
            let before: Vec<Pos> = (0..n).map(|r| self.at(r, tick.saturating_sub(1))).collect();
            for a in 0..n {
                for b in a + 1..n {
                    if cells[a] == cells[b] {
                        self.violations.push(Violation {
                            tick,
                            kind: "vertex",
                            message: format!("robots {a} and {b} both on {}", cells[a]),
                        });
                    }
                    if tick > 0 && before[a] != cells[a] && before[a] == cells[b] && before[b] == cells[a] {
                        self.violations.push(Violation {
                            tick,
                            kind: "swap",
                            message: format!("robots {a} and {b} swapped {} <-> {}", cells[a], cells[b]),
                        });
                    }
                }
            }
        }
    }
}

/// A coordinator process that sent errands: its slot and incarnation.
pub type Sender = (usize, u32);

/// What a lifelong seed's errands did, as the robots' states and the coordinators' sends tell.
#[derive(Clone, Debug, Default)]
pub struct ErrandLog {
    /// Per robot: the errand its agent's latest state names (none once the agent is gone).
    holding: Vec<Option<u64>>,
    /// Per robot: the latest errand done its agent's latest state names.
    last_done: Vec<Option<u64>>,
    /// Per errand done: the robot and tick.
    done: BTreeMap<u64, (usize, u64)>,
    /// Per errand taken: the first tick a robot's state named it.
    taken: BTreeMap<u64, u64>,
    /// Per errand sent: the first tick it went out, and every coordinator that sent it.
    sent: BTreeMap<u64, (u64, BTreeSet<Sender>)>,
    pub violations: Vec<Violation>,
}

/// A lifelong run's errands, counted at its end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ErrandCounts {
    /// Errands sent by a coordinator.
    pub handed: u64,
    /// Errands a robot took.
    pub taken: u64,
    pub done: u64,
    /// Errands sent before the last fault that no robot ever took and whose every sender is
    /// gone, or outranked by a newer coordinator the robots follow: the coordinator's book
    /// skips them after a restart by design (it learns only what the robots hold), so they are
    /// counted, not a violation.
    pub dropped: u64,
}

impl ErrandLog {
    pub fn new(robots: usize) -> Self {
        ErrandLog { holding: vec![None; robots], last_done: vec![None; robots], ..Self::default() }
    }

    /// Coordinator `sender` sent errand `id` at `tick`.
    pub fn sent(&mut self, id: u64, tick: u64, sender: Sender) {
        self.sent.entry(id).or_insert((tick, BTreeSet::new())).1.insert(sender);
    }

    /// Robot `r`'s agent published a state at `tick` naming errand `on` and, done last, `done`.
    pub fn state(&mut self, r: usize, tick: u64, on: Option<u64>, done: Option<u64>) {
        if let Some(d) = done
            && self.last_done[r] != done
        {
            if let Some(&(first, at)) = self.done.get(&d) {
                self.violations.push(Violation {
                    tick,
                    kind: "errand-twice",
                    message: format!("robot {r} did errand {d}, which robot {first} had done at tick {at}"),
                });
            } else {
                self.done.insert(d, (r, tick));
                self.taken.entry(d).or_insert(tick);
            }
        }
        if let Some(k) = on
            && self.holding[r] != on
        {
            if let Some(other) = (0..self.holding.len()).find(|&o| o != r && self.holding[o] == on) {
                self.violations.push(Violation {
                    tick,
                    kind: "errand-shared",
                    message: format!("robots {other} and {r} both on errand {k}"),
                });
            }
            self.taken.entry(k).or_insert(tick);
        }
        self.holding[r] = on;
        self.last_done[r] = done;
    }

    /// Robot `r`'s agent is gone (crashed): it holds nothing, and its successor starts afresh.
    pub fn forgot(&mut self, r: usize) {
        self.holding[r] = None;
        self.last_done[r] = None;
    }

    /// At the end of the run (tick `end`): every errand sent up to `last_fault` must be done,
    /// but for one no robot took whose every sender is gone (`live` says which senders still
    /// run). Its violations go to `violations`.
    pub fn finish(
        &mut self,
        end: u64,
        last_fault: u64,
        live: impl Fn(Sender) -> bool,
        violations: &mut Vec<Violation>,
    ) -> ErrandCounts {
        let mut counts = ErrandCounts {
            handed: self.sent.len() as u64,
            taken: self.taken.len() as u64,
            done: self.done.len() as u64,
            dropped: 0,
        };
        for (&id, (at, senders)) in &self.sent {
            if *at > last_fault || self.done.contains_key(&id) {
                continue;
            }
            let taken = self.taken.get(&id);
            if taken.is_none() && !senders.iter().any(|&s| live(s)) {
                counts.dropped += 1;
                continue;
            }
            let how = match taken {
                Some(t) => format!("taken at tick {t}"),
                None => "never taken".to_string(),
            };
            self.violations.push(Violation {
                tick: end,
                kind: "errand-undone",
                message: format!("errand {id}, sent at tick {at} ({how}), not done by tick {end}"),
            });
        }
        violations.append(&mut self.violations);
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn history(starts: &[Pos]) -> History {
        let mut grid = Grid::open(4, 4);
        grid.set_free(Pos::new(3, 3), false);
        History::new(Arc::new(grid), starts)
    }

    fn kinds(h: &History) -> Vec<&'static str> {
        h.violations.iter().map(|v| v.kind).collect()
    }

    #[test]
    fn each_invariant_is_caught() {
        let p = |x, y| Pos::new(x, y);
        let mut h = history(&[p(0, 0), p(2, 0)]);
        h.moved(0, 1, p(0, 0), p(1, 0), None);
        h.moved(1, 1, p(2, 0), p(1, 0), None);
        h.check_ticks(0, 1);
        assert_eq!(h.violations.iter().map(|v| v.kind).collect::<Vec<_>>(), ["vertex"]);
        let mut h = history(&[p(0, 0), p(1, 0)]);
        h.moved(0, 1, p(0, 0), p(1, 0), None);
        h.moved(1, 1, p(1, 0), p(0, 0), None);
        h.check_ticks(0, 1);
        assert_eq!(h.violations.iter().map(|v| v.kind).collect::<Vec<_>>(), ["swap"]);
        let mut h = history(&[p(0, 0)]);
        h.accepted(0, Some(5));
        h.moved(0, 1, p(0, 0), p(2, 0), Some(4));
        assert_eq!(h.violations.iter().map(|v| v.kind).collect::<Vec<_>>(), ["jump", "old-epoch"]);
        let mut h = history(&[p(0, 0)]);
        h.moved(0, 1, p(1, 1), p(1, 1), None);
        assert_eq!(kinds(&h), ["teleport"]);
    }

    #[test]
    fn a_move_onto_a_wall_or_off_the_map_is_caught() {
        let p = |x, y| Pos::new(x, y);
        let mut h = history(&[p(3, 2)]);
        h.moved(0, 1, p(3, 2), p(3, 3), None);
        assert_eq!(kinds(&h), ["wall"]);
        let mut h = history(&[p(3, 0)]);
        h.moved(0, 1, p(3, 0), p(4, 0), None);
        assert_eq!(kinds(&h), ["off-map"]);
        let mut h = history(&[p(2, 2)]);
        h.moved(0, 1, p(2, 2), p(2, 3), None);
        h.moved(0, 2, p(2, 3), p(2, 2), None);
        assert!(h.violations.is_empty(), "free cells: {:?}", h.violations);
    }

    #[test]
    fn two_moves_in_one_tick_are_caught() {
        let p = |x, y| Pos::new(x, y);
        let mut h = history(&[p(0, 0)]);
        h.moved(0, 1, p(0, 0), p(1, 0), None);
        h.moved(0, 1, p(1, 0), p(2, 0), None);
        assert_eq!(kinds(&h), ["double-move"]);
        let mut h = history(&[p(0, 0)]);
        h.moved(0, 2, p(0, 0), p(0, 0), None);
        h.moved(0, 1, p(0, 0), p(0, 1), None);
        assert_eq!(kinds(&h), ["double-move"], "a tick older than one executed");
        assert_eq!(h.trajectory(0), [(1, p(0, 1)), (2, p(0, 0))]);
        // Standing still at a tick executed already moves nothing and rewrites nothing.
        let mut h = history(&[p(0, 0)]);
        h.moved(0, 1, p(0, 0), p(1, 0), None);
        h.moved(0, 2, p(1, 0), p(2, 0), None);
        h.moved(0, 1, p(2, 0), p(2, 0), None);
        assert!(h.violations.is_empty(), "{:?}", h.violations);
        assert_eq!(h.trajectory(0), [(1, p(1, 0)), (2, p(2, 0))]);
    }
}
