//! PIBT (Okumura et al., 2019): one collision-free step for every robot at once, by priority
//! inheritance, with the swap technique of LaCAM3 for corridors. LaCAM's configuration generator.
//!
//! Given where every robot stands now, robots pick their next cell in priority order, each
//! preferring cells closer to its goal (ties broken at random). A robot that wants a cell
//! occupied by a robot that has not decided yet makes that robot decide first ("inherits" its
//! priority) and takes the cell only when the other one could move away. Some robots may be
//! constrained beforehand (LaCAM's lazy constraints); the step fails when a constraint clashes
//! or the top-priority call cannot be satisfied.
//!
//! Swap: when two robots face each other in a corridor where neither can let the other pass,
//! plain PIBT pushes forever. The swap rule detects that (following the corridor until a cell
//! with a side exit) and instead makes the pusher step back, pulling the other behind it,
//! until they reach a place where they can pass.
//!
//! Memory: per-cell occupancy and tie-breaker arrays plus the adjacency list, all linear in the
//! map size; nothing per robot and cell.

use crate::distance::DistanceTable;
use crate::grid::{CellId, Grid};
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// Marker for "no robot" / "not decided".
pub const NONE: u32 = u32::MAX;

/// The 4-connected adjacency of a grid as fixed arrays (hot loops avoid the iterator).
#[derive(Clone, Debug)]
pub struct Adjacency {
    neighbours: Vec<[u32; 4]>,
    degree: Vec<u8>,
}

impl Adjacency {
    pub fn new(grid: &Grid) -> Self {
        let cells = grid.cell_count();
        let mut neighbours = vec![[NONE; 4]; cells];
        let mut degree = vec![0u8; cells];
        for c in 0..cells {
            if !grid.is_free_id(c) {
                continue;
            }
            for (k, n) in grid.neighbors(c).enumerate() {
                neighbours[c][k] = n as u32;
                degree[c] = k as u8 + 1;
            }
        }
        Adjacency { neighbours, degree }
    }

    /// Free neighbours of `c` (no wait).
    pub fn of(&self, c: u32) -> &[u32] {
        &self.neighbours[c as usize][..self.degree[c as usize] as usize]
    }

    /// Number of cells of the grid (free or not).
    pub fn cells(&self) -> usize {
        self.degree.len()
    }

    pub fn degree(&self, c: u32) -> usize {
        self.degree[c as usize] as usize
    }
}

/// Reusable PIBT state for one instance.
pub struct Pibt<'a> {
    adj: &'a Adjacency,
    dist: &'a [Arc<DistanceTable>],
    goals: &'a [u32],
    occupied_now: Vec<u32>,
    occupied_next: Vec<u32>,
    tie: Vec<f32>,
    /// Use the swap technique.
    pub swap: bool,
}

impl<'a> Pibt<'a> {
    /// `dist[r]` is the BFS table to robot `r`'s goal `goals[r]`.
    pub fn new(grid: &Grid, adj: &'a Adjacency, dist: &'a [Arc<DistanceTable>], goals: &'a [u32]) -> Self {
        let cells = grid.cell_count();
        Pibt {
            adj,
            dist,
            goals,
            occupied_now: vec![NONE; cells],
            occupied_next: vec![NONE; cells],
            tie: vec![0.0; cells],
            swap: true,
        }
    }

    fn d(&self, r: u32, c: u32) -> u32 {
        self.dist[r as usize].get(c as usize)
    }

    /// One step from `from`. `to` holds the constrained robots' next cells (others [`NONE`]);
    /// on success every entry is set. `order` lists the robots by decreasing priority.
    pub fn step(
        &mut self,
        from: &[u32],
        to: &mut [u32],
        order: &[u32],
        rng: &mut Xoshiro256PlusPlus,
    ) -> bool {
        for (r, &c) in from.iter().enumerate() {
            self.occupied_now[c as usize] = r as u32;
        }
        let ok = self.apply_constraints(from, to) && self.plan_all(from, to, order, rng);
        for (r, &c) in from.iter().enumerate() {
            self.occupied_now[c as usize] = NONE;
            if to[r] != NONE {
                self.occupied_next[to[r] as usize] = NONE;
            }
        }
        ok
    }

    fn apply_constraints(&mut self, from: &[u32], to: &[u32]) -> bool {
        for (r, &c) in to.iter().enumerate() {
            if c == NONE {
                continue;
            }
            if self.occupied_next[c as usize] != NONE {
                return false;
            }
            let j = self.occupied_now[c as usize];
            if j != NONE && j != r as u32 && to[j as usize] == from[r] {
                return false;
            }
            self.occupied_next[c as usize] = r as u32;
        }
        true
    }

    fn plan_all(
        &mut self,
        from: &[u32],
        to: &mut [u32],
        order: &[u32],
        rng: &mut Xoshiro256PlusPlus,
    ) -> bool {
        for &r in order {
            if to[r as usize] == NONE && !self.plan_one(r, from, to, rng) {
                return false;
            }
        }
        true
    }

    /// Candidates of `r` sorted by goal distance with random ties: up to four moves and the wait.
    fn candidates(&mut self, r: u32, here: u32, rng: &mut Xoshiro256PlusPlus) -> ([u32; 5], usize) {
        let mut cand = [here; 5];
        let nbrs = self.adj.of(here);
        cand[..nbrs.len()].copy_from_slice(nbrs);
        let k = nbrs.len() + 1;
        cand[k - 1] = here;
        for &c in &cand[..k] {
            self.tie[c as usize] = rng.random::<f32>();
        }
        let key = |s: &Self, c: u32| s.d(r, c) as f32 + s.tie[c as usize];
        // insertion sort: at most five entries
        for i in 1..k {
            let mut j = i;
            while j > 0 && key(self, cand[j]) < key(self, cand[j - 1]) {
                cand.swap(j, j - 1);
                j -= 1;
            }
        }
        (cand, k)
    }

    fn plan_one(&mut self, r: u32, from: &[u32], to: &mut [u32], rng: &mut Xoshiro256PlusPlus) -> bool {
        let here = from[r as usize];
        let (mut cand, k) = self.candidates(r, here, rng);
        let swap_with = if self.swap { self.swap_partner(r, from, to, cand[0]) } else { NONE };
        if swap_with != NONE {
            cand[..k].reverse();
        }
        for (idx, &u) in cand[..k].iter().enumerate() {
            if self.occupied_next[u as usize] != NONE {
                continue;
            }
            let j = self.occupied_now[u as usize];
            if j != NONE && to[j as usize] == here {
                continue;
            }
            self.occupied_next[u as usize] = r;
            to[r as usize] = u;
            if j != NONE && u != here && to[j as usize] == NONE && !self.plan_one(j, from, to, rng) {
                continue;
            }
            if idx == 0
                && swap_with != NONE
                && to[swap_with as usize] == NONE
                && self.occupied_next[here as usize] == NONE
            {
                to[swap_with as usize] = here;
                self.occupied_next[here as usize] = swap_with;
            }
            return true;
        }
        // nothing free: stay (the caller learns that the push failed)
        self.occupied_next[here as usize] = r;
        to[r as usize] = here;
        false
    }

    /// The robot `r` should swap with, or [`NONE`]: the robot on its preferred cell when they
    /// face each other in a corridor, or a neighbour that needs to pass through `r`'s cell.
    fn swap_partner(&self, r: u32, from: &[u32], to: &[u32], preferred: u32) -> u32 {
        let here = from[r as usize];
        if preferred == here {
            return NONE;
        }
        let j = self.occupied_now[preferred as usize];
        if j != NONE
            && j != r
            && to[j as usize] == NONE
            && self.swap_required(r, j, here, preferred)
            && self.swap_possible(preferred, here)
        {
            return j;
        }
        for &u in self.adj.of(here) {
            let k = self.occupied_now[u as usize];
            if k != NONE
                && preferred != from[k as usize]
                && self.swap_required(k, r, here, preferred)
                && self.swap_possible(preferred, here)
            {
                return k;
            }
        }
        NONE
    }

    /// The cells next to `puller` other than `pusher` that a robot could step aside into (a
    /// dead-end goal with its robot on it does not count): their count and one of them.
    fn exits(&self, pusher: u32, puller: u32) -> (usize, u32) {
        let mut n = 0;
        let mut other = NONE;
        for &u in self.adj.of(puller) {
            let i = self.occupied_now[u as usize];
            let settled_dead_end = self.adj.degree(u) == 1 && i != NONE && self.goals[i as usize] == u;
            if u != pusher && !settled_dead_end {
                n += 1;
                other = u;
            }
        }
        (n, other)
    }

    /// Robot `pusher` at `v_pusher` wants to go through `puller` at `v_puller`: true when they
    /// are in a corridor (no side exit before `pusher` gets where it wants) and swapping
    /// helps both.
    fn swap_required(&self, pusher: u32, puller: u32, v_pusher0: u32, v_puller0: u32) -> bool {
        let (mut v_pusher, mut v_puller) = (v_pusher0, v_puller0);
        let mut guard = self.occupied_now.len();
        while self.d(pusher, v_puller) < self.d(pusher, v_pusher) && guard > 0 {
            guard -= 1;
            let (n, next) = self.exits(v_pusher, v_puller);
            if n >= 2 {
                return false;
            }
            if n == 0 {
                break;
            }
            v_pusher = v_puller;
            v_puller = next;
        }
        self.d(puller, v_pusher) < self.d(puller, v_puller)
            && (self.d(pusher, v_pusher) == 0 || self.d(pusher, v_puller) < self.d(pusher, v_pusher))
    }

    /// Pulling from `v_puller` away from `v_pusher` reaches a cell with a side exit.
    fn swap_possible(&self, v_pusher0: u32, v_puller0: u32) -> bool {
        let (mut v_pusher, mut v_puller) = (v_pusher0, v_puller0);
        let mut guard = self.occupied_now.len();
        while v_puller != v_pusher0 && guard > 0 {
            guard -= 1;
            let (n, next) = self.exits(v_pusher, v_puller);
            if n >= 2 {
                return true;
            }
            if n == 0 {
                return false;
            }
            v_pusher = v_puller;
            v_puller = next;
        }
        false
    }
}

/// Dense cell ids of robots, as LaCAM stores them.
pub fn cell_ids(grid: &Grid, cells: &[crate::grid::Pos]) -> Vec<u32> {
    cells.iter().map(|&p| grid.index(p) as CellId as u32).collect()
}
