//! Carrying out a plan in its order: each robot goes along its own path at its own pace, and
//! enters a cell only after the robot the plan sends through that cell before it has left.
//!
//! A fleet's robots may be late, so they never enter a cell another robot stood on at the tick
//! before (see the coordinator's window rules). A plan in which robots follow each other
//! closely cannot then be executed tick for tick: the robot behind waits a tick, and the plan's
//! timing is lost. This executor keeps the plan's *order* instead of its timing (the action
//! dependency graph of Hönig et al., "Persistent and Robust Execution of MAPF Schedules in
//! Warehouses", 2019): per robot an index on its path, and a robot advances when the previous
//! visitor of its next cell (by the plan's time) has moved past that visit. The state is the
//! index vector, so a plan can be followed across planning windows.
//!
//! Safety: two robots are never in one cell, never swap, and never enter a cell that was
//! occupied at the tick before, whatever the order in which robots are late. Progress: when
//! the plan has no rotation (no cycle of robots entering each other's cells at one step, see
//! [`super::LacamLimits::rotations`]), some robot can always advance until every robot is at the
//! end of its path.

use crate::classical::pibt::NONE;
use crate::grid::{Grid, Pos};
use std::collections::HashSet;

/// The cell visit before one robot's entry into a cell: which robot stood there, and the last
/// index of its path at which it did.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
struct Before {
    robot: u32,
    last: u32,
}

/// A plan (`paths[r][t]`, every path as long as the longest, the last cell repeated) with the
/// order of the visits of every cell.
#[derive(Clone, Debug)]
pub struct OrderedPlan {
    paths: Vec<Vec<Pos>>,
    /// `before[r][i]`: for an entry of robot `r` into a new cell at index `i`, the visit of
    /// that cell just before it in the plan (none for the first visitor or a wait).
    before: Vec<Vec<Option<Before>>>,
}

impl OrderedPlan {
    /// Order the visits of `paths`, which must be a plan free of vertex conflicts (the
    /// checker's); shorter paths are padded with their last cell.
    pub fn new(paths: Vec<Vec<Pos>>) -> Self {
        let len = paths.iter().map(Vec::len).max().unwrap_or(0);
        let paths: Vec<Vec<Pos>> = paths
            .into_iter()
            .map(|mut p| {
                if let Some(&last) = p.last() {
                    p.resize(len, last);
                }
                p
            })
            .collect();
        // Every visit (cell, first index, last index, robot), sorted by cell, then time.
        let mut visits: Vec<(Pos, u32, u32, u32)> = Vec::new();
        for (r, path) in paths.iter().enumerate() {
            let mut first = 0;
            for i in 1..=path.len() {
                if i == path.len() || path[i] != path[first] {
                    visits.push((path[first], first as u32, i as u32 - 1, r as u32));
                    first = i;
                }
            }
        }
        visits.sort_unstable_by_key(|&(cell, first, _, _)| (cell.y, cell.x, first));
        let mut before: Vec<Vec<Option<Before>>> = paths.iter().map(|p| vec![None; p.len()]).collect();
        for pair in visits.windows(2) {
            let ((c0, _, last, r0), (c1, first, _, r1)) = (pair[0], pair[1]);
            if c0 == c1 {
                before[r1 as usize][first as usize] = Some(Before { robot: r0, last });
            }
        }
        OrderedPlan { paths, before }
    }

    /// Robots in the plan.
    pub fn len(&self) -> usize {
        self.paths.len()
    }

    pub fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    pub fn paths(&self) -> &[Vec<Pos>] {
        &self.paths
    }

    /// Robot `r`'s cell at index `i` of its path (its last cell past the end).
    pub fn cell(&self, r: usize, i: usize) -> Pos {
        let p = &self.paths[r];
        p[i.min(p.len() - 1)]
    }

    /// The latest index of robot `r`'s path, at most `up_to`, at which it stands on `cell`.
    pub fn index_at(&self, r: usize, cell: Pos, up_to: usize) -> Option<usize> {
        let p = self.paths.get(r)?;
        (0..=up_to.min(p.len().saturating_sub(1))).rev().find(|&i| p[i] == cell)
    }

    /// Whether the robots can stand at the indices `at` by carrying the plan out in its order:
    /// each entry into a new cell up to every robot's index came after the visit of that cell
    /// before it had ended (that robot has moved past it). Robots that were late, and the ones
    /// behind them, stand at such indices; from them the order goes on as from the start (no
    /// two robots on one cell, no rotation to wait on). Robots that left the order (one went
    /// through a cell before a late robot it should have let pass) do not.
    pub fn reachable(&self, at: &[usize]) -> bool {
        at.len() == self.paths.len()
            && at.iter().enumerate().all(|(r, &i)| {
                let end = i.min(self.paths[r].len().saturating_sub(1));
                self.before[r].iter().take(end + 1).skip(1).flatten().all(|b| {
                    let b_robot = b.robot as usize;
                    b_robot == r || at[b_robot] > b.last as usize
                })
            })
    }

    /// The robots that, standing at the indices `at`, entered a cell before the robot the plan
    /// sends through it first had left it (they left the plan's order; see
    /// [`OrderedPlan::reachable`]).
    pub fn out_of_order(&self, at: &[usize]) -> Vec<usize> {
        (0..at.len().min(self.paths.len()))
            .filter(|&r| {
                let end = at[r].min(self.paths[r].len().saturating_sub(1));
                self.before[r].iter().take(end + 1).skip(1).flatten().any(|b| {
                    let b_robot = b.robot as usize;
                    b_robot != r && at.get(b_robot).is_some_and(|&i| i <= b.last as usize)
                })
            })
            .collect()
    }

    /// Every robot at the end of its path.
    pub fn done(&self, at: &[usize]) -> bool {
        at.iter().zip(&self.paths).all(|(&i, p)| i + 1 >= p.len())
    }

    /// Whether robot `r`, at index `at[r]`, may take its next step now.
    fn may_advance(&self, r: usize, at: &[usize]) -> bool {
        let i = at[r] + 1;
        if i >= self.paths[r].len() {
            return false;
        }
        match self.before[r][i] {
            None => true,
            Some(b) => b.robot as usize == r || at[b.robot as usize] > b.last as usize,
        }
    }

    /// The cost of carrying the plan out in its order from `at`, per robot: the number of
    /// ticks after which it stands on `goals[r]` for good (0 if it never leaves it), the
    /// lacam3 cost of what it does. `None` when the robots
    /// stop short of the end (a rotation).
    pub fn executed_costs(&self, at: &[usize], goals: &[Pos]) -> Option<Vec<u64>> {
        let mut at = at.to_vec();
        // Per robot: one more than the last tick at which it stands off its goal.
        let mut away: Vec<u64> = (0..at.len()).map(|r| u64::from(self.cell(r, at[r]) != goals[r])).collect();
        let mut tick = 0;
        while !self.done(&at) {
            if !self.tick(&mut at) {
                return None;
            }
            tick += 1;
            for (r, a) in away.iter_mut().enumerate() {
                if self.cell(r, at[r]) != goals[r] {
                    *a = tick + 1;
                }
            }
        }
        Some(away)
    }

    /// One tick: every robot that may advance does (decided from the indices at the tick's
    /// start, so the order of robots does not matter). Returns whether any robot moved on.
    pub fn tick(&self, at: &mut [usize]) -> bool {
        let go: Vec<bool> = (0..at.len()).map(|r| self.may_advance(r, at)).collect();
        let mut any = false;
        for (i, g) in at.iter_mut().zip(go) {
            if g {
                *i += 1;
                any = true;
            }
        }
        any
    }

    /// The plan carried out in its order from the indices `at` until every robot is at the end
    /// of its path: the robots' cells tick by tick, every path as long. No robot in it enters a
    /// cell another stood on at the tick before. `None` when the robots stop short (a rotation).
    pub fn carried_out(&self, at: &[usize]) -> Option<Vec<Vec<Pos>>> {
        let mut at = at.to_vec();
        let mut out: Vec<Vec<Pos>> = (0..at.len()).map(|r| vec![self.cell(r, at[r])]).collect();
        while !self.done(&at) {
            if !self.tick(&mut at) {
                return None;
            }
            for (r, path) in out.iter_mut().enumerate() {
                path.push(self.cell(r, at[r]));
            }
        }
        Some(out)
    }

    /// `steps` ticks from `at` (advanced): the robots' cells at each tick, as per-robot paths
    /// of `steps + 1` cells.
    pub fn steps(&self, at: &mut [usize], steps: usize) -> Vec<Vec<Pos>> {
        let mut out: Vec<Vec<Pos>> = (0..at.len()).map(|r| vec![self.cell(r, at[r])]).collect();
        for _ in 0..steps {
            self.tick(at);
            for (r, path) in out.iter_mut().enumerate() {
                path.push(self.cell(r, at[r]));
            }
        }
        out
    }
}

/// The first `steps` moves of a window's `paths` as robots that follow the coordinator can
/// carry them out: such a robot never enters a cell another robot stood on at the tick before
/// (that robot may not leave it: its plan may be lost or late), so a robot a plan sends in
/// right behind another waits a tick, as do the robots behind it. A robot goes on along its
/// path when its next cell was empty at the tick before and no robot less far along (then
/// lower in the list) enters it at the same tick; else it stays. So nobody ever enters a cell
/// anyone stood on at the tick before: no vertex conflict, no swap, no following, and only
/// cells of the given (checked) paths. Less far along goes first because, the paths being
/// conflict-free, a robot waits only for robots at most as far along as itself: only a
/// rotation (robots entering each other's cells all at once) can stop them all. Every returned
/// path is `steps + 1` cells.
pub fn without_following(paths: &[Vec<Pos>], steps: usize) -> Vec<Vec<Pos>> {
    let mut at = vec![0; paths.len()];
    let mut out: Vec<Vec<Pos>> = paths.iter().map(|p| p.first().copied().into_iter().collect()).collect();
    let mut order: Vec<usize> = (0..paths.len()).collect();
    for _ in 0..steps {
        let here: Vec<Option<Pos>> = out.iter().map(|o| o.last().copied()).collect();
        let occupied: HashSet<Pos> = here.iter().flatten().copied().collect();
        let mut entered = HashSet::new();
        order.sort_by_key(|&r| (at[r], r));
        for &r in &order {
            let Some(cur) = here[r] else { continue };
            let next = paths[r].get(at[r] + 1).copied();
            let goes = next.is_some_and(|c| c == cur || (!occupied.contains(&c) && entered.insert(c)));
            if goes {
                at[r] += 1;
            }
            out[r].push(if goes { next.unwrap_or(cur) } else { cur });
        }
    }
    out
}

/// Finds rotations in a step: robots on a cycle of three or more, each entering the cell the
/// next one leaves (a swap, the cycle of two, PIBT never makes).
pub(crate) struct RotationCheck {
    /// Per cell: the robot standing on it before the step, or [`NONE`].
    occupant: Vec<u32>,
    /// Per robot: the walk that visited it (0: none yet).
    seen: Vec<u32>,
}

impl RotationCheck {
    pub(crate) fn new(cells: usize) -> Self {
        RotationCheck { occupant: vec![NONE; cells], seen: Vec::new() }
    }

    /// Whether the step `from` -> `to` (cell indices per robot) has a rotation.
    pub(crate) fn found(&mut self, from: &[u32], to: &[u32]) -> bool {
        for (r, &c) in from.iter().enumerate() {
            self.occupant[c as usize] = r as u32;
        }
        self.seen.clear();
        self.seen.resize(from.len(), 0);
        let mut rotation = false;
        'walks: for start in 0..from.len() {
            if self.seen[start] != 0 {
                continue;
            }
            // Follow "enters the cell of": each robot enters at most one occupied cell and each
            // cell is entered by at most one robot, so the walk is a chain or a cycle.
            let walk = start as u32 + 1;
            let mut r = start;
            loop {
                self.seen[r] = walk;
                if to[r] == from[r] {
                    break;
                }
                let next = self.occupant[to[r] as usize];
                if next == NONE {
                    break;
                }
                let next = next as usize;
                if self.seen[next] == walk {
                    rotation = true;
                    break 'walks;
                }
                if self.seen[next] != 0 {
                    break;
                }
                r = next;
            }
        }
        for &c in from {
            self.occupant[c as usize] = NONE;
        }
        rotation
    }
}

/// Whether some step of `paths` (a plan on `grid`, all paths of one length) is a rotation.
pub fn has_rotation(grid: &Grid, paths: &[Vec<Pos>]) -> bool {
    let len = paths.iter().map(Vec::len).min().unwrap_or(0);
    if len < 2 {
        return false;
    }
    let mut check = RotationCheck::new(grid.cell_count());
    let cells = |t: usize| -> Vec<u32> { paths.iter().map(|p| grid.index(p[t]) as u32).collect() };
    let mut before = cells(0);
    (1..len).any(|t| {
        let after = cells(t);
        let found = check.found(&before, &after);
        before = after;
        found
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checker::check_window;

    fn p(x: u32, y: u32) -> Pos {
        Pos::new(x, y)
    }

    #[test]
    fn a_train_goes_one_cell_apart_and_keeps_its_order() {
        // Robot 1 follows robot 0 along a row, a cell behind: the plan's timing has it enter
        // each cell as robot 0 leaves it, which a cautious robot may not do.
        let plan = OrderedPlan::new(vec![
            vec![p(1, 0), p(2, 0), p(3, 0), p(4, 0)],
            vec![p(0, 0), p(1, 0), p(2, 0), p(3, 0)],
        ]);
        let mut at = vec![0, 0];
        let out = plan.steps(&mut at, 5);
        assert_eq!(out[0], [p(1, 0), p(2, 0), p(3, 0), p(4, 0), p(4, 0), p(4, 0)]);
        assert_eq!(out[1], [p(0, 0), p(0, 0), p(1, 0), p(2, 0), p(3, 0), p(3, 0)]);
        assert!(plan.done(&at));
        assert!(check_window(&Grid::open(5, 1), &out).feasible);
    }

    #[test]
    fn a_late_robot_holds_back_the_robot_planned_through_its_cell_after_it() {
        // Robot 0 crosses (1,1) first, robot 1 after it.
        let plan = OrderedPlan::new(vec![
            vec![p(0, 1), p(1, 1), p(2, 1), p(2, 1)],
            vec![p(1, 0), p(1, 0), p(1, 0), p(1, 1)],
        ]);
        // Robot 0 is two steps late: it still stands at its start while robot 1 has waited.
        let mut at = vec![0, 2];
        assert!(plan.tick(&mut at));
        assert_eq!(at, [1, 2], "robot 1 waits: robot 0 has not passed (1,1) yet");
        plan.tick(&mut at);
        assert_eq!(at, [2, 2], "robot 0 leaves (1,1); robot 1 may not enter it at the same tick");
        plan.tick(&mut at);
        assert_eq!(at, [3, 3]);
        assert!(plan.done(&at));
    }

    #[test]
    fn late_robots_stand_where_the_order_can_take_them_and_others_do_not() {
        // Robot 0 crosses (1,1) first (leaving it at index 1), robot 1 after it (entering at 3).
        let plan = OrderedPlan::new(vec![
            vec![p(0, 1), p(1, 1), p(2, 1), p(2, 1)],
            vec![p(1, 0), p(1, 0), p(1, 0), p(1, 1)],
        ]);
        assert!(plan.reachable(&[0, 2]), "robot 0 late, robot 1 waiting for it");
        assert!(plan.reachable(&[2, 3]), "robot 0 passed, robot 1 went in after it");
        assert!(!plan.reachable(&[0, 3]), "robot 1 went in before robot 0 passed");
        assert!(!plan.reachable(&[1, 3]), "robot 1 went in while robot 0 stood there");
        assert!(!plan.reachable(&[0]), "one index per robot");
        assert_eq!(plan.index_at(1, p(1, 0), 3), Some(2), "the latest index on the cell");
        assert_eq!(plan.index_at(1, p(1, 0), 1), Some(1));
        assert_eq!(plan.index_at(0, p(2, 1), 1), None, "not that far on");
    }

    #[test]
    fn a_rotation_cannot_start() {
        // Four robots going round a 2x2 block at once: each waits for the next.
        let plan = OrderedPlan::new(vec![
            vec![p(0, 0), p(1, 0)],
            vec![p(1, 0), p(1, 1)],
            vec![p(1, 1), p(0, 1)],
            vec![p(0, 1), p(0, 0)],
        ]);
        let mut at = vec![0; 4];
        assert!(!plan.tick(&mut at));
        assert_eq!(at, [0; 4]);
        assert!(has_rotation(&Grid::open(2, 2), plan.paths()));
        let train = [vec![p(1, 0), p(2, 0)], vec![p(0, 0), p(1, 0)]];
        assert!(!has_rotation(&Grid::open(3, 1), &train), "following is not a rotation");
    }
}
