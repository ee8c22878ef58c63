//! PIBT under the fleet's rules: one step for every robot at once in which no robot enters a
//! cell that any robot stood on at the tick before.
//!
//! A fleet's robot may be late (its plan came late, its process was starved), so the robot
//! behind it may not count on it leaving: a plan it can carry out at any timing has nobody
//! follow anybody. Under that rule every robot may always wait (nobody can enter its cell), so
//! a step never fails and needs no backtracking, and priority inheritance becomes making way:
//! robots decide in priority order, each taking the cell nearest its goal among its own and
//! the neighbours that are empty now and not yet taken for the next tick (empty cells first
//! among equally near ones). When the nearest is occupied by a robot that has not decided, the
//! asker waits this tick and that robot is asked to leave: it moves to its nearest empty free
//! neighbour, or, having none, waits and passes the request on to the occupant of its nearest
//! neighbour. The asker enters a tick later, when it decides first again. A robot whose
//! nearest cell is being left by its robot waits for it rather than take a detour.
//!
//! A robot asked to leave that can neither move nor pass the request on (its neighbours are
//! all walls, held, or robots that have decided) blocks its asker for good if nothing changes,
//! as when two robots face each other at the end of a corridor. The step reports such a pair
//! ([`FleetPibt::donations`]), and the caller lifts the blocker above its asker until the
//! blocker's errand is done (priority donation): the blocker then asks the asker to leave,
//! walks out, and the asker follows.
//!
//! No robot enters an occupied cell and no two enter one cell, so a step has no vertex
//! conflict, no swap, no rotation and no following. Progress: the top-priority robot either
//! moves nearer its goal or has the robot in its way leave, so while the robots it asks have an
//! empty neighbour it gains a cell every two ticks at least.

use super::pibt::{Adjacency, NONE};
use crate::distance::DistanceTable;
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// Marker of a cell held by a static obstacle (a stopped robot): occupied, never leaving.
const HELD: u32 = u32::MAX - 1;

/// Reusable state of fleet-rule PIBT steps on one map.
pub struct FleetPibt {
    /// Per cell: the robot on it now, [`HELD`], or [`NONE`].
    occupied: Vec<u32>,
    /// Per cell: taken for the next tick.
    taken: Vec<bool>,
    decided: Vec<bool>,
    /// Candidate cells of the robot deciding, with their sort keys (on its asker's way,
    /// distance, occupied, random).
    candidates: Vec<(u32, bool, u32, bool, f32)>,
    /// The last step's (blocker, asker) pairs: the blocker was asked to leave and could
    /// neither move nor pass the request on.
    pub donations: Vec<(u32, u32)>,
}

impl FleetPibt {
    pub fn new(cells: usize) -> Self {
        FleetPibt {
            occupied: vec![NONE; cells],
            taken: vec![false; cells],
            decided: Vec::new(),
            candidates: Vec::new(),
            donations: Vec::new(),
        }
    }

    /// The robots' next cells from `from` into `to`: `order` lists the robots by priority
    /// (highest first; robots not in it only move when asked), `dist[r]` is the BFS table to
    /// robot `r`'s target, `held` cells nobody may enter. Never fails: every robot may wait.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        adj: &Adjacency,
        dist: &[Arc<DistanceTable>],
        from: &[u32],
        held: &[u32],
        order: &[u32],
        rng: &mut Xoshiro256PlusPlus,
        to: &mut [u32],
    ) {
        let n = from.len();
        self.donations.clear();
        self.decided.clear();
        self.decided.resize(n, false);
        for &c in held {
            self.occupied[c as usize] = HELD;
        }
        for (r, &c) in from.iter().enumerate() {
            self.occupied[c as usize] = r as u32;
        }
        to.copy_from_slice(from);
        for &r in order {
            if !self.decided[r as usize] {
                self.decide(adj, dist, from, r as usize, rng, to);
            }
        }
        for (r, &c) in from.iter().enumerate() {
            if !self.decided[r] {
                self.settle(r, c, to);
            }
        }
        for &c in from.iter().chain(held) {
            self.occupied[c as usize] = NONE;
        }
        for &c in to.iter() {
            self.taken[c as usize] = false;
        }
    }

    fn settle(&mut self, r: usize, cell: u32, to: &mut [u32]) {
        self.decided[r] = true;
        self.taken[cell as usize] = true;
        to[r] = cell;
    }

    /// Whether the robot on `c` moves off it this step (so `c` is free a tick later).
    fn is_left(&self, c: u32, to: &[u32]) -> bool {
        let k = self.occupied[c as usize];
        k != NONE && k != HELD && self.decided[k as usize] && to[k as usize] != c
    }

    /// Whether `c` may be entered now: empty at this tick and not taken for the next.
    fn enterable(&self, c: u32) -> bool {
        self.occupied[c as usize] == NONE && !self.taken[c as usize]
    }

    /// Sort a robot's candidates (its neighbours, and its own cell with `stay`) by distance to
    /// its target, empty cells first among equals, then at random. A robot asked to make way
    /// (`asker`: the asker's table) ranks first the cells that do not bring the asker nearer
    /// its target than the robot's own cell: stepping aside, into a pocket, rather than
    /// retreating along the asker's way with the asker pushing behind.
    fn rank(
        &mut self,
        adj: &Adjacency,
        table: &DistanceTable,
        asker: Option<&DistanceTable>,
        here: u32,
        stay: bool,
        rng: &mut Xoshiro256PlusPlus,
    ) {
        self.candidates.clear();
        let cells = adj.of(here).iter().copied().chain(stay.then_some(here));
        let mine = asker.map_or(0, |a| a.get(here as usize));
        for c in cells {
            let blocked = c != here && self.occupied[c as usize] != NONE;
            let on_way = asker.is_some_and(|a| a.get(c as usize) < mine);
            self.candidates.push((c, on_way, table.get(c as usize), blocked, rng.random::<f32>()));
        }
        self.candidates
            .sort_by(|a, b| a.1.cmp(&b.1).then(a.2.cmp(&b.2)).then(a.3.cmp(&b.3)).then(a.4.total_cmp(&b.4)));
    }

    /// Robot `r` decides by its own preference (see the module doc).
    fn decide(
        &mut self,
        adj: &Adjacency,
        dist: &[Arc<DistanceTable>],
        from: &[u32],
        r: usize,
        rng: &mut Xoshiro256PlusPlus,
        to: &mut [u32],
    ) {
        let here = from[r];
        self.rank(adj, &dist[r], None, here, true, rng);
        for k in 0..self.candidates.len() {
            let c = self.candidates[k].0;
            if c == here {
                break;
            }
            if self.taken[c as usize] {
                continue;
            }
            match self.occupied[c as usize] {
                NONE => return self.settle(r, c, to),
                HELD => continue,
                j if !self.decided[j as usize] => {
                    self.settle(r, here, to);
                    if !self.make_way(adj, dist, from, r, j as usize, rng, to) {
                        self.donations.push((j, r as u32));
                    }
                    return;
                }
                // its robot leaves: the cell is free a tick later, sooner than any detour
                j if to[j as usize] != c => break,
                _ => continue,
            }
        }
        self.settle(r, here, to);
    }

    /// Robot `j` is asked to leave its cell: it moves to its nearest enterable neighbour, or
    /// waits and passes the request on to the undecided occupant of its nearest neighbour.
    /// False when `j` could do neither.
    #[allow(clippy::too_many_arguments)]
    fn make_way(
        &mut self,
        adj: &Adjacency,
        dist: &[Arc<DistanceTable>],
        from: &[u32],
        mut asker: usize,
        mut j: usize,
        rng: &mut Xoshiro256PlusPlus,
        to: &mut [u32],
    ) -> bool {
        let first = j;
        loop {
            let here = from[j];
            self.rank(adj, &dist[j], Some(&dist[asker]), here, false, rng);
            let free = self.candidates.iter().map(|&(c, ..)| c).find(|&c| self.enterable(c));
            if let Some(c) = free {
                self.settle(j, c, to);
                return true;
            }
            let next = self.candidates.iter().find_map(|&(c, ..)| {
                let k = self.occupied[c as usize];
                (k != NONE && k != HELD && !self.decided[k as usize]).then_some(k as usize)
            });
            self.settle(j, here, to);
            match next {
                Some(k) => (asker, j) = (j, k),
                // stuck only when no neighbour is being left either
                None => return j != first || self.candidates.iter().any(|&(c, ..)| self.is_left(c, to)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checker::{check_window, following};
    use crate::grid::{Grid, Pos};
    use crate::lifelong::step::StepPlanner;
    use crate::lns::Rules;

    /// `ticks` fleet-rule steps from `starts` to `goals` with PIBT's iterated-goal priorities
    /// (ticks away from the goal) and the donations applied: the paths and the last cells.
    fn play(grid: &Grid, starts: &[Pos], goals: &[Pos], held: &[Pos], ticks: usize) -> Vec<Vec<Pos>> {
        let dist: Vec<Arc<DistanceTable>> =
            goals.iter().map(|&g| Arc::new(DistanceTable::from_target(grid, grid.index(g)))).collect();
        let goal_ids: Vec<u32> = goals.iter().map(|&g| grid.index(g) as u32).collect();
        let mut planner = StepPlanner::new(grid, starts.len(), 3, Rules::NoFollowing);
        planner.held = held.iter().map(|&p| grid.index(p) as u32).collect();
        let mut at: Vec<u32> = starts.iter().map(|&p| grid.index(p) as u32).collect();
        let mut paths: Vec<Vec<Pos>> = starts.iter().map(|&p| vec![p]).collect();
        let mut age = vec![1u32; starts.len()];
        for _ in 0..ticks {
            at = planner.step(grid, &at, &goal_ids, &dist, &age);
            for (r, path) in paths.iter_mut().enumerate() {
                path.push(grid.pos(at[r] as usize));
                age[r] = if at[r] == goal_ids[r] { 0 } else { age[r] + 1 };
            }
        }
        paths
    }

    fn ends(paths: &[Vec<Pos>]) -> Vec<Pos> {
        paths.iter().filter_map(|p| p.last().copied()).collect()
    }

    /// Steps of a busy open map: no conflict, no following, and every robot home.
    #[test]
    fn steps_keep_the_fleets_rules_and_bring_robots_home() {
        let grid = Grid::open(8, 8);
        let starts: Vec<Pos> = (0..16).map(|i| Pos::new(i % 8, 2 * (i / 8))).collect();
        let goals: Vec<Pos> = (0..16).map(|i| Pos::new(7 - i % 8, 7 - 2 * (i / 8))).collect();
        let paths = play(&grid, &starts, &goals, &[], 80);
        assert!(check_window(&grid, &paths).feasible);
        assert!(following(&paths).is_empty(), "{:?}", following(&paths));
        assert_eq!(ends(&paths), goals);
    }

    /// Two robots facing each other at the end of a corridor with one side pocket: the one at
    /// the end cannot make way, is lifted above its asker, and both get through; a held cell
    /// is never entered.
    #[test]
    fn a_robot_that_cannot_make_way_gets_its_askers_priority() {
        let mut grid = Grid::open(7, 2);
        for x in [0, 1, 2, 4, 5, 6] {
            grid.set_free(Pos::new(x, 1), false);
        }
        let starts = [Pos::new(1, 0), Pos::new(5, 0)];
        let goals = [Pos::new(6, 0), Pos::new(1, 0)];
        let paths = play(&grid, &starts, &goals, &[Pos::new(0, 0)], 40);
        assert!(check_window(&grid, &paths).feasible);
        assert!(following(&paths).is_empty());
        assert!(paths.iter().flatten().all(|&p| p != Pos::new(0, 0)));
        assert_eq!(ends(&paths), goals);
    }
}
