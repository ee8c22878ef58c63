//! Shortest path for one robot against a [`PathTable`]: the path to the goal (cost = arrival
//! tick at the goal for good) that collides with nobody recorded in the table. Two searches
//! with the same answer: space-time A* over (cell, tick) and SIPP (safe-interval path planning,
//! Phillips and Likhachev 2011) over (cell, free interval of that cell), which folds every wait
//! into one state and is the one large-neighbourhood search uses.

use super::table::PathTable;
use crate::classical::pibt::{Adjacency, NONE};
use crate::distance::{DistanceTable, UNREACHABLE};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};
use std::time::Instant;

/// A multiplicative hasher for the `u64` state keys (std's default is far slower here).
#[derive(Clone, Default)]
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
type KeyMap = HashMap<u64, u32, BuildHasherDefault<KeyHasher>>;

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
    /// Give up at this instant (checked every [`DEADLINE_EVERY`] expansions): a search that
    /// fails explores up to `max_expansions` nodes, so without it a refinement iteration could
    /// run on past the window's deadline (by a few milliseconds at 100 robots: bench
    /// `refine_deadline`).
    pub deadline: Option<Instant>,
}

/// Expansions between two looks at the clock.
pub const DEADLINE_EVERY: usize = 512;

impl Query<'_> {
    /// Out of expansions or out of time after `expansions` of them.
    fn exhausted(&self, expansions: usize) -> bool {
        expansions > self.max_expansions
            || (expansions.is_multiple_of(DEADLINE_EVERY)
                && self.deadline.is_some_and(|d| Instant::now() >= d))
    }
}

/// Flag of SIPP's open-list markers that stand for the later intervals of a neighbour.
const LATER: u32 = 1 << 31;

/// Open-list entry: (packed order, node id).
type Entry = Reverse<(u64, u32)>;

/// The open list's order as one integer: lowest `f`, then lowest `h`, then lowest `tie`
/// (saturated to their fields: 21, 20 and 23 bits, far above any map here).
fn order(f: u32, h: u32, tie: u32) -> u64 {
    (u64::from(f.min((1 << 21) - 1)) << 43)
        | (u64::from(h.min((1 << 20) - 1)) << 23)
        | u64::from(tie.min((1 << 23) - 1))
}

/// The `tie` field that puts later ticks first.
fn later_first(t: u32) -> u32 {
    ((1u32 << 23) - 1).saturating_sub(t)
}

/// The buffers of the search, kept between calls so that an LNS iteration allocates nothing
/// but the paths it returns.
#[derive(Clone, Default)]
pub struct Searcher {
    open: BinaryHeap<Entry>,
    /// cell, tick, parent
    nodes: Vec<(u32, u32, u32)>,
    /// (cell, tick) pairs already generated.
    seen: KeySet,
    /// SIPP: cell, arrival tick, end of its free interval, parent.
    interval_nodes: Vec<(u32, u32, u32, u32)>,
    /// SIPP: earliest arrival generated per (cell, interval end).
    arrival: KeyMap,
    /// SIPP: later intervals not generated yet: (parent node, neighbour, first departure).
    later: Vec<(u32, u32, u32)>,
    /// Expansions of the last search.
    pub expansions: usize,
}

impl Searcher {
    /// The path from tick `t0` (its first cell is `start`), or `None` when none was found.
    ///
    /// Every move costs one tick, so every route to a state (cell, tick) has the same cost and
    /// a state is kept the first time it is generated. Ties of `f` go to the state nearer the
    /// goal, then to the later tick: with the goal still visited by someone later (`f` held up
    /// by `goal_free`), the search walks to the goal's doorstep and waits there instead of
    /// filling the whole space-time volume.
    pub fn plan(&mut self, q: &Query) -> Option<Vec<u32>> {
        self.expansions = 0;
        let h = |c: u32| q.dist.get(c as usize);
        if h(q.start) == UNREACHABLE {
            return None;
        }
        let goal_free = q.table.goal_free_from(q.goal);
        if goal_free == u32::MAX {
            return None;
        }
        let horizon = q.table.horizon() as u32;
        let cells = q.adj.cells() as u64;
        let max_t = horizon + cells as u32 + q.t0 + 1;
        let key = |c: u32, t: u32| u64::from(t) * cells + u64::from(c);
        let f = |c: u32, t: u32| (t + h(c)).max(goal_free);
        self.open.clear();
        self.nodes.clear();
        self.seen.clear();
        self.nodes.push((q.start, q.t0, u32::MAX));
        self.seen.insert(key(q.start, q.t0));
        self.open.push(Reverse((order(f(q.start, q.t0), h(q.start), later_first(q.t0)), 0)));
        while let Some(Reverse((_, id))) = self.open.pop() {
            let (cell, t, _) = self.nodes[id as usize];
            if cell == q.goal && q.table.free_from(cell, t) {
                let mut path = Vec::with_capacity((t - q.t0) as usize + 1);
                let mut at = id;
                while at != u32::MAX {
                    let (c, _, p) = self.nodes[at as usize];
                    path.push(c);
                    at = p;
                }
                path.reverse();
                return Some(path);
            }
            self.expansions += 1;
            if q.exhausted(self.expansions) {
                return None;
            }
            if t >= max_t {
                continue;
            }
            let nt = t + 1;
            for next in q.adj.of(cell).iter().copied().chain(std::iter::once(cell)) {
                let hn = h(next);
                if hn == UNREACHABLE {
                    continue;
                }
                // past the horizon the world is static: waiting only helps before a goal frees up
                if next == cell && t >= horizon && cell != q.goal {
                    continue;
                }
                // a swap blocks only this move into the state, so test before marking it seen
                if q.table.blocked(cell, next, t) || !self.seen.insert(key(next, nt)) {
                    continue;
                }
                self.nodes.push((next, nt, id));
                self.open
                    .push(Reverse((order(f(next, nt), hn, later_first(nt)), self.nodes.len() as u32 - 1)));
            }
        }
        None
    }
}

impl Searcher {
    /// The same path cost as [`Searcher::plan`], by SIPP: a state is a cell and one of its free
    /// intervals, reached at the earliest possible tick; waiting is folded into the moves out
    /// (leave at any tick of the interval). The goal is reached in its last, endless interval.
    pub fn plan_sipp(&mut self, q: &Query) -> Option<Vec<u32>> {
        self.expansions = 0;
        let h = |c: u32| q.dist.get(c as usize);
        if h(q.start) == UNREACHABLE || q.table.at(q.start, q.t0) != NONE {
            return None;
        }
        let goal_free = q.table.goal_free_from(q.goal);
        if goal_free == u32::MAX {
            return None;
        }
        let key = |c: u32, e: u32| (u64::from(e) << 32) | u64::from(c);
        let f = |c: u32, t: u32| (t + h(c)).max(goal_free);
        self.open.clear();
        self.interval_nodes.clear();
        self.arrival.clear();
        self.later.clear();
        let e0 = q.table.safe_end(q.start, q.t0);
        self.interval_nodes.push((q.start, q.t0, e0, u32::MAX));
        self.arrival.insert(key(q.start, e0), q.t0);
        // ties go to the earliest arrival here
        self.open.push(Reverse((order(f(q.start, q.t0), h(q.start), q.t0), 0)));
        while let Some(Reverse((_, id))) = self.open.pop() {
            if id & LATER != 0 {
                // a later interval of a neighbour, generated only now that its turn has come
                let (parent, next, d) = self.later[(id & !LATER) as usize];
                self.arrive(q, parent, next, d);
                continue;
            }
            let (cell, t, e, _) = self.interval_nodes[id as usize];
            if self.arrival.get(&key(cell, e)).is_some_and(|&a| a < t) {
                continue;
            }
            if cell == q.goal && e == u32::MAX {
                return Some(self.interval_path(id));
            }
            self.expansions += 1;
            if q.exhausted(self.expansions) {
                return None;
            }
            for &next in q.adj.of(cell) {
                if h(next) != UNREACHABLE {
                    self.arrive(q, id, next, t);
                }
            }
        }
        None
    }

    /// From node `parent`, the earliest arrival on `next` departing at tick `d` or later (while
    /// the parent's interval lasts): push that node, and a marker for the interval after it.
    fn arrive(&mut self, q: &Query, parent: u32, next: u32, mut d: u32) {
        let (cell, t, e, _) = self.interval_nodes[parent as usize];
        let h = |c: u32| q.dist.get(c as usize);
        let goal_free = q.table.goal_free_from(q.goal);
        let f = |c: u32, t: u32| (t + h(c)).max(goal_free);
        // from this tick on nothing moves any more: every free interval is endless
        let still = (q.table.horizon() as u32).max(q.t0) + 1;
        let last_departure = if e == u32::MAX { t.max(still) } else { e };
        while d <= last_departure {
            // skip the ticks at which `next` is taken in one go, then test the swap
            let free = q.table.next_free(next, d + 1);
            if free == u32::MAX {
                return;
            }
            if free > d + 1 {
                d = free - 1;
                continue;
            }
            if !q.table.blocked(cell, next, d) {
                break;
            }
            d += 1;
        }
        if d > last_departure {
            return;
        }
        let a = d + 1;
        let en = q.table.safe_end(next, a);
        let k = (u64::from(en) << 32) | u64::from(next);
        if self.arrival.get(&k).is_none_or(|&b| a < b) {
            self.arrival.insert(k, a);
            self.interval_nodes.push((next, a, en, parent));
            let nid = self.interval_nodes.len() as u32 - 1;
            self.open.push(Reverse((order(f(next, a), h(next), a), nid)));
        }
        // `en + 1` is taken: the next interval of `next` is entered at `en + 2` at the earliest
        if en != u32::MAX && en < last_departure {
            self.later.push((parent, next, en + 1));
            let lid = (self.later.len() as u32 - 1) | LATER;
            self.open.push(Reverse((order(f(next, en + 2), h(next), en + 2), lid)));
        }
    }

    fn interval_path(&self, id: u32) -> Vec<u32> {
        let mut chain = Vec::new();
        let mut at = id;
        while at != u32::MAX {
            let (c, a, _, p) = self.interval_nodes[at as usize];
            chain.push((c, a));
            at = p;
        }
        chain.reverse();
        let mut path = Vec::with_capacity((chain[chain.len() - 1].1 - chain[0].1) as usize + 1);
        for w in chain.windows(2) {
            let ((c, a), (_, b)) = (w[0], w[1]);
            path.extend(std::iter::repeat_n(c, (b - a) as usize));
        }
        path.push(chain[chain.len() - 1].0);
        path
    }
}

/// One search with fresh buffers (see [`Searcher::plan`]).
pub fn plan(q: &Query) -> Option<Vec<u32>> {
    Searcher::default().plan(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distance::DistanceTable;
    use crate::grid::Grid;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Robots parked for good on a ring round the start shut it in, so the search explores
    /// everything inside before it fails; with its deadline passed, it gives up at its first
    /// look at the clock.
    #[test]
    fn a_search_past_its_deadline_gives_up_at_once() {
        let grid = Grid::open(64, 64);
        let adj = Adjacency::new(&grid);
        let (start, goal) = (0, 64 * 64 - 1);
        let mut table = PathTable::new(64 * 64);
        let ring = (0..=30).map(|k| (30, k)).chain((0..30).map(|k| (k, 30)));
        for (robot, (x, y)) in ring.enumerate() {
            table.add(robot as u32, &[y * 64 + x], true);
        }
        let dist = DistanceTable::from_target(&grid, goal as usize);
        let query = |deadline| Query {
            table: &table,
            adj: &adj,
            dist: &dist,
            start,
            goal,
            t0: 0,
            max_expansions: 20_000,
            deadline,
        };
        for sipp in [false, true] {
            let run = |q: &Query| {
                let mut s = Searcher::default();
                let found = if sipp { s.plan_sipp(q) } else { s.plan(q) };
                (found, s.expansions)
            };
            let (found, all) = run(&query(None));
            assert!(found.is_none());
            assert!(all >= 900, "sipp {sipp}: every cell inside is expanded ({all})");
            let (found, cut) = run(&query(Some(Instant::now())));
            assert!(found.is_none());
            assert_eq!(cut, DEADLINE_EVERY, "sipp {sipp}: one look at the clock");
        }
    }

    /// Random walkers in the table (they need not avoid each other: only the searched robot
    /// must avoid them), then many start/goal queries: SIPP and space-time A* agree on whether a
    /// path exists and on its cost, and SIPP's path is a valid one against the table.
    #[test]
    fn sipp_and_space_time_astar_agree() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut checked = 0;
        for round in 0..40 {
            let free: Vec<bool> = (0..64).map(|_| rng.random::<f64>() >= 0.15).collect();
            let grid = Grid::from_free(8, 8, free);
            let adj = Adjacency::new(&grid);
            let cells: Vec<u32> = (0..64).filter(|&c| grid.is_free_id(c as usize)).collect();
            let mut table = PathTable::new(64);
            for w in 0..(2 + round % 6) {
                let mut c = cells[rng.random_range(0..cells.len())];
                let mut path = vec![c];
                for _ in 0..rng.random_range(1..20) {
                    let around = adj.of(c);
                    let k = rng.random_range(0..=around.len());
                    c = if k < around.len() { around[k] } else { c };
                    path.push(c);
                }
                table.add(w, &path, rng.random::<f64>() < 0.7);
            }
            for _ in 0..10 {
                let start = cells[rng.random_range(0..cells.len())];
                let goal = cells[rng.random_range(0..cells.len())];
                let t0 = rng.random_range(0..3);
                if table.at(start, t0) != NONE {
                    continue;
                }
                let dist = DistanceTable::from_target(&grid, goal as usize);
                let q = Query {
                    table: &table,
                    adj: &adj,
                    dist: &dist,
                    start,
                    goal,
                    t0,
                    max_expansions: 1_000_000,
                    deadline: None,
                };
                let mut s = Searcher::default();
                let a = s.plan(&q);
                let b = s.plan_sipp(&q);
                assert_eq!(
                    a.as_ref().map(Vec::len),
                    b.as_ref().map(Vec::len),
                    "round {round}: {start} -> {goal} from {t0}"
                );
                if let Some(p) = b {
                    assert_eq!(p[0], start);
                    assert_eq!(*p.last().unwrap_or(&NONE), goal);
                    for (k, w) in p.windows(2).enumerate() {
                        let t = t0 + k as u32;
                        assert!(w[0] == w[1] || adj.of(w[0]).contains(&w[1]), "not a move");
                        assert!(!table.blocked(w[0], w[1], t), "collision at tick {t}");
                    }
                    assert!(table.free_from(goal, t0 + p.len() as u32 - 1), "goal not free for good");
                    checked += 1;
                }
            }
        }
        assert!(checked > 100, "only {checked} paths compared");
    }
}
