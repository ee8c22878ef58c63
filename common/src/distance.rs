//! Shortest 4-connected distances: BFS tables to a goal, computed once per goal and shared.
//!
//! Every planner needs "how far is this cell from robot r's goal". A [`DistanceTable`] answers
//! that in O(1) after one BFS from the goal; [`DistanceCache`] hands out one shared table per
//! goal so many robots, windows and threads never repeat the BFS.

use crate::grid::{CellId, Grid, Pos};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Marker for cells that cannot reach the goal (or are blocked).
pub const UNREACHABLE: u32 = u32::MAX;

/// BFS distances from every cell to one target cell.
#[derive(Clone, Debug)]
pub struct DistanceTable {
    target: CellId,
    dist: Vec<u32>,
}

impl DistanceTable {
    /// Breadth-first search outward from `target` (distances are symmetric on a 4-grid).
    pub fn from_target(grid: &Grid, target: CellId) -> Self {
        let cells = grid.cell_count();
        let mut dist = vec![UNREACHABLE; cells];
        // every cell enters the queue at most once: a plain vector with a read index
        let mut queue: Vec<u32> = Vec::with_capacity(cells);
        if target < cells && grid.is_free_id(target) {
            dist[target] = 0;
            queue.push(target as u32);
        }
        let w = grid.width() as usize;
        let mut head = 0;
        while let Some(&c) = queue.get(head) {
            head += 1;
            let c = c as usize;
            let next = dist[c] + 1;
            let x = c % w;
            let around = [
                (c >= w).then(|| c.wrapping_sub(w)),
                (x + 1 < w).then_some(c + 1),
                (c + w < cells).then_some(c + w),
                (x > 0).then(|| c.wrapping_sub(1)),
            ];
            for n in around.into_iter().flatten() {
                if dist[n] == UNREACHABLE && grid.is_free_id(n) {
                    dist[n] = next;
                    queue.push(n as u32);
                }
            }
        }
        DistanceTable { target, dist }
    }

    pub fn target(&self) -> CellId {
        self.target
    }

    /// Distance from `c` to the target, or [`UNREACHABLE`].
    pub fn get(&self, c: CellId) -> u32 {
        self.dist[c]
    }

    /// Distance from `c` to the target, `None` when unreachable.
    pub fn distance(&self, c: CellId) -> Option<u32> {
        let d = self.dist[c];
        (d != UNREACHABLE).then_some(d)
    }
}

/// One shared [`DistanceTable`] per goal cell, safe to use from many threads.
#[derive(Debug, Default)]
pub struct DistanceCache {
    tables: Mutex<HashMap<CellId, Arc<DistanceTable>>>,
}

impl DistanceCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// The table to `goal`, computed on first use.
    pub fn to_goal(&self, grid: &Grid, goal: Pos) -> Arc<DistanceTable> {
        let target = grid.index(goal);
        let mut tables = self.tables.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        tables.entry(target).or_insert_with(|| Arc::new(DistanceTable::from_target(grid, target))).clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bfs_goes_around_a_wall() {
        // . @ .
        // . @ .
        // . . .
        let mut g = Grid::open(3, 3);
        g.set_free(Pos::new(1, 0), false);
        g.set_free(Pos::new(1, 1), false);
        let t = DistanceTable::from_target(&g, g.index(Pos::new(2, 0)));
        assert_eq!(t.get(g.index(Pos::new(0, 0))), 6);
        assert_eq!(t.get(g.index(Pos::new(1, 2))), 3);
        assert_eq!(t.distance(g.index(Pos::new(1, 0))), None);
    }

    #[test]
    fn cache_shares_tables() {
        let g = Grid::open(4, 4);
        let cache = DistanceCache::new();
        let a = cache.to_goal(&g, Pos::new(3, 3));
        let b = cache.to_goal(&g, Pos::new(3, 3));
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(a.get(0), 6);
    }
}
