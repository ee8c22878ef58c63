//! The reservation table: which space-time cells and moves other robots already use.
//!
//! Space-time search plans one robot against everything recorded here:
//! - **vertex reservations** `(t, cell)`: another robot stands on `cell` at tick `t`;
//! - **move reservations**: another robot moves `a -> b` between `t` and `t + 1`, so the move
//!   `b -> a` in that same step would be a swap and is forbidden (following into `a` is fine);
//! - **parked cells**: a robot that has arrived at its goal stays there for good, so the cell is
//!   reserved from its arrival tick on, for every later tick;
//! - **blocked cells**: reserved at every tick (e.g. a robot known to stand still).
//!
//! Reservations are sparse, so they are kept in hash sets; the per-cell facts (parked from,
//! last reserved tick, blocked) are dense vectors indexed by [`CellId`].

use crate::classical::Time;
use crate::grid::{CellId, Grid, Pos};
use std::collections::HashSet;

/// Marker for "never" in the per-cell `parked_from` vector.
const NEVER: Time = Time::MAX;

/// Vertex, move, parked and blocked reservations over one grid.
#[derive(Clone, Debug)]
pub struct ReservationTable {
    width: u32,
    height: u32,
    vertices: HashSet<(Time, CellId)>,
    /// Forbidden moves `(t, from, to)`: moving `from -> to` between `t` and `t + 1` would swap
    /// with (or, for constraints, is explicitly banned for) the planned robot.
    forbidden_moves: HashSet<(Time, CellId, CellId)>,
    parked_from: Vec<Time>,
    blocked: Vec<bool>,
    /// Latest tick with a vertex reservation on each cell (parking excluded).
    last_vertex: Vec<Option<Time>>,
    /// Every reservation lies before this tick; from here on the world only changes by parking,
    /// which is permanent, so it is static.
    static_from: Time,
}

impl ReservationTable {
    /// An empty table for `grid`.
    pub fn new(grid: &Grid) -> Self {
        let cells = grid.cell_count();
        ReservationTable {
            width: grid.width(),
            height: grid.height(),
            vertices: HashSet::new(),
            forbidden_moves: HashSet::new(),
            parked_from: vec![NEVER; cells],
            blocked: vec![false; cells],
            last_vertex: vec![None; cells],
            static_from: 0,
        }
    }

    /// Dense index of `p`, `None` outside the map: no robot can stand there, so reserving such a
    /// cell is a no-op (positions may come from the network; they never panic here).
    fn id(&self, p: Pos) -> Option<CellId> {
        (p.x < self.width && p.y < self.height).then(|| p.y as usize * self.width as usize + p.x as usize)
    }

    fn touch(&mut self, t: Time) {
        self.static_from = self.static_from.max(t.saturating_add(1));
    }

    /// Reserve `cell` at tick `t`.
    pub fn reserve_vertex(&mut self, t: Time, cell: Pos) {
        if let Some(c) = self.id(cell) {
            self.reserve_vertex_id(t, c);
        }
    }

    pub(crate) fn reserve_vertex_id(&mut self, t: Time, c: CellId) {
        self.vertices.insert((t, c));
        self.last_vertex[c] = Some(self.last_vertex[c].map_or(t, |last| last.max(t)));
        self.touch(t);
    }

    /// Another robot moves `from -> to` between `t` and `t + 1`: forbid the swap `to -> from`.
    pub fn reserve_move(&mut self, t: Time, from: Pos, to: Pos) {
        if let (Some(a), Some(b)) = (self.id(from), self.id(to))
            && a != b
        {
            self.forbid_move_id(t, b, a);
        }
    }

    /// Forbid the planned robot itself to move `from -> to` between `t` and `t + 1` (a CBS edge
    /// constraint).
    pub fn forbid_move(&mut self, t: Time, from: Pos, to: Pos) {
        if let (Some(a), Some(b)) = (self.id(from), self.id(to)) {
            self.forbid_move_id(t, a, b);
        }
    }

    pub(crate) fn forbid_move_id(&mut self, t: Time, from: CellId, to: CellId) {
        self.forbidden_moves.insert((t, from, to));
        self.touch(t);
    }

    /// A robot parks on `cell` from tick `t` on, for good.
    pub fn park(&mut self, cell: Pos, t: Time) {
        if let Some(c) = self.id(cell) {
            self.park_id(c, t);
        }
    }

    pub(crate) fn park_id(&mut self, c: CellId, t: Time) {
        self.parked_from[c] = self.parked_from[c].min(t);
        self.touch(t);
    }

    /// Block `cell` at every tick.
    pub fn block(&mut self, cell: Pos) {
        if let Some(c) = self.id(cell) {
            self.blocked[c] = true;
        }
    }

    /// Reserve a path that starts at tick `start_time` (cells and moves), without parking at its
    /// end: what another robot does inside a planning window.
    pub fn add_path(&mut self, start_time: Time, path: &[Pos]) {
        for (i, &p) in path.iter().enumerate() {
            self.reserve_vertex(start_time + i as Time, p);
        }
        for (i, pair) in path.windows(2).enumerate() {
            self.reserve_move(start_time + i as Time, pair[0], pair[1]);
        }
    }

    /// Reserve a path and park its robot on the last cell from its arrival on, for good.
    pub fn add_parked_path(&mut self, start_time: Time, path: &[Pos]) {
        self.add_path(start_time, path);
        if let Some(&last) = path.last() {
            self.park(last, start_time + path.len() as Time - 1);
        }
    }

    /// True when the planned robot may stand on `c` at tick `t`.
    pub fn is_vertex_free(&self, t: Time, c: CellId) -> bool {
        !self.blocked[c] && t < self.parked_from[c] && !self.vertices.contains(&(t, c))
    }

    /// True when the planned robot may move `from -> to` between `t` and `t + 1` (waits always
    /// pass this test; their vertex is checked separately).
    pub fn is_move_free(&self, t: Time, from: CellId, to: CellId) -> bool {
        from == to || self.forbidden_moves.is_empty() || !self.forbidden_moves.contains(&(t, from, to))
    }

    /// Earliest tick from which the planned robot may stay on `c` for good, `None` when another
    /// robot parks there or it is blocked.
    pub fn earliest_stay(&self, c: CellId) -> Option<Time> {
        if self.blocked[c] || self.parked_from[c] != NEVER {
            return None;
        }
        Some(self.last_vertex[c].map_or(0, |t| t + 1))
    }

    /// From this tick on no reservation changes any more (only permanent parking and blocking
    /// remain), so space-time search may treat later ticks as one.
    pub fn static_from(&self) -> Time {
        self.static_from
    }

    /// True when nothing is reserved at all.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
            && self.forbidden_moves.is_empty()
            && self.parked_from.iter().all(|&t| t == NEVER)
            && !self.blocked.iter().any(|&b| b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_reserves_vertices_swaps_and_parking() {
        let g = Grid::open(4, 1);
        let mut table = ReservationTable::new(&g);
        table.add_parked_path(0, &[Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)]);
        assert!(!table.is_vertex_free(1, 1));
        assert!(table.is_vertex_free(2, 1));
        // Swap against 0 -> 1 in step 0 is forbidden, following is not.
        assert!(!table.is_move_free(0, 1, 0));
        assert!(table.is_move_free(1, 0, 1));
        // Parked at (2,0) from tick 2 on, for good.
        assert!(table.is_vertex_free(1, 2));
        assert!(!table.is_vertex_free(2, 2));
        assert!(!table.is_vertex_free(1000, 2));
        assert_eq!(table.earliest_stay(2), None);
        assert_eq!(table.earliest_stay(1), Some(2));
        assert_eq!(table.earliest_stay(3), Some(0));
        assert_eq!(table.static_from(), 3);
    }

    #[test]
    fn blocked_cells_are_reserved_forever() {
        let g = Grid::open(2, 2);
        let mut table = ReservationTable::new(&g);
        table.block(Pos::new(1, 1));
        assert!(!table.is_vertex_free(0, 3));
        assert!(!table.is_vertex_free(77, 3));
        assert_eq!(table.earliest_stay(3), None);
        assert!(!table.is_empty());
    }

    #[test]
    fn cells_outside_the_map_are_ignored() {
        let g = Grid::open(2, 2);
        let mut table = ReservationTable::new(&g);
        table.block(Pos::new(2, 0));
        table.park(Pos::new(0, 9), 0);
        table.add_parked_path(0, &[Pos::new(5, 5), Pos::new(1, 1)]);
        assert!(table.is_vertex_free(0, 2), "(2,0) must not wrap onto (0,1)");
        assert!(!table.is_vertex_free(1, 3));
        assert_eq!((0..4).filter(|&c| table.is_vertex_free(0, c)).count(), 4);
    }
}
