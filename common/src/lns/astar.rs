//! Space-time A* for one robot against a [`PathTable`]: the shortest path to the goal (cost =
//! arrival tick at the goal for good) that collides with nobody recorded in the table.

use super::table::PathTable;
use crate::classical::pibt::Adjacency;
use crate::distance::{DistanceTable, UNREACHABLE};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// A multiplicative hasher for the `u64` state keys (std's default is far slower here).
#[derive(Default)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (v ^ (v >> 31)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

type KeySet = HashSet<u64, BuildHasherDefault<KeyHasher>>;

/// One search: from `start` at tick `t0` to `goal`.
pub struct Query<'a> {
    pub table: &'a PathTable,
    pub adj: &'a Adjacency,
    pub dist: &'a DistanceTable,
    pub start: u32,
    pub goal: u32,
    pub t0: u32,
    /// Give up after this many expansions.
    pub max_expansions: usize,
}

/// The path from tick `t0` (its first cell is `start`), or `None` when none was found.
pub fn plan(q: &Query) -> Option<Vec<u32>> {
    let h = |c: u32| q.dist.get(c as usize);
    if h(q.start) == UNREACHABLE {
        return None;
    }
    let horizon = q.table.horizon() as u32;
    if goal_free_never(q) {
        return None;
    }
    let cells = q.dist_len();
    let max_t = horizon + cells as u32 + q.t0 + 1;
    let key = |c: u32, t: u32| u64::from(t) * cells as u64 + u64::from(c);
    // the goal is free for good only after its last visit by someone else: no arrival counts
    // before, so the estimate is at least that tick (ties go deepest first, towards the goal)
    let goal_free = q.table.goal_free_from(q.goal);
    let f = |c: u32, t: u32| (t + h(c)).max(goal_free);
    // (f, Reverse(g)) ordering: lowest f, then deepest g
    let mut open: BinaryHeap<Reverse<(u32, Reverse<u32>, u32)>> = BinaryHeap::new();
    let mut nodes: Vec<(u32, u32, u32)> = Vec::new(); // cell, t, parent
    let mut closed = KeySet::default();
    nodes.push((q.start, q.t0, u32::MAX));
    open.push(Reverse((f(q.start, q.t0), Reverse(q.t0), 0)));
    let mut expansions = 0;
    while let Some(Reverse((_, Reverse(t), id))) = open.pop() {
        let (cell, _, _) = nodes[id as usize];
        if !closed.insert(key(cell, t)) {
            continue;
        }
        if cell == q.goal && q.table.free_from(cell, t) {
            let mut path = Vec::new();
            let mut at = id;
            while at != u32::MAX {
                let (c, _, p) = nodes[at as usize];
                path.push(c);
                at = p;
            }
            path.reverse();
            return Some(path);
        }
        expansions += 1;
        if expansions > q.max_expansions || t >= max_t {
            if expansions > q.max_expansions {
                return None;
            }
            continue;
        }
        let nt = t + 1;
        for next in q.adj.of(cell).iter().copied().chain(std::iter::once(cell)) {
            let hn = h(next);
            if hn == UNREACHABLE || q.table.blocked(cell, next, t) {
                continue;
            }
            // past the horizon the world is static: waiting only helps before a goal frees up
            if next == cell && t >= horizon && cell != q.goal {
                continue;
            }
            if closed.contains(&key(next, nt)) {
                continue;
            }
            nodes.push((next, nt, id));
            open.push(Reverse((f(next, nt), Reverse(nt), nodes.len() as u32 - 1)));
        }
    }
    None
}

fn goal_free_never(q: &Query) -> bool {
    q.table.goal_free_from(q.goal) == u32::MAX
}

impl Query<'_> {
    fn dist_len(&self) -> usize {
        self.adj.cells()
    }
}
