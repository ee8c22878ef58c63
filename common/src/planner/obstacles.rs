//! Space-time obstacles: cells and moves other robots are known to use, plus static cells.
//!
//! Ticks are offsets from the start of the plan being made (tick 0 = the robot's current cell).
//! A robot whose known path ends is assumed to wait at its last cell from then on, which is the
//! safe reading of a peer's intent.

use crate::classical::{ReservationTable, Time};
use crate::grid::{Grid, Pos};
use std::collections::{HashMap, HashSet};

/// Cells and moves a single robot must keep clear of.
#[derive(Clone, Debug, Default)]
pub struct SpaceTimeObstacles {
    cells: HashSet<(u32, Pos)>,
    moves: HashSet<(u32, Pos, Pos)>,
    parked_from: HashMap<Pos, u32>,
    statics: HashSet<Pos>,
}

impl SpaceTimeObstacles {
    pub fn new() -> Self {
        Self::default()
    }

    /// Another robot's path: `path[i]` is occupied at tick `start_offset + i`, the move
    /// `path[i] -> path[i+1]` happens between those ticks, and the last cell stays occupied.
    pub fn add_path(&mut self, start_offset: u32, path: &[Pos]) -> &mut Self {
        self.add_cells_and_moves(start_offset, path);
        if let Some(&last) = path.last() {
            let from = start_offset + path.len() as u32 - 1;
            let entry = self.parked_from.entry(last).or_insert(from);
            *entry = (*entry).min(from);
        }
        self
    }

    /// The cells and moves of `path` from `start_offset`, its end left to the caller.
    fn add_cells_and_moves(&mut self, start_offset: u32, path: &[Pos]) {
        for (i, &p) in path.iter().enumerate() {
            let tick = start_offset + i as u32;
            self.cells.insert((tick, p));
            if let Some(&next) = path.get(i + 1)
                && next != p
            {
                self.moves.insert((tick, p, next));
            }
        }
    }

    /// Another robot's path that it leaves again: as [`SpaceTimeObstacles::add_path`], but its
    /// last cell stays taken only `linger` ticks after the path ends. For a robot that gets
    /// out of the way of others once it stands idle, rather than parks for good.
    pub fn add_path_then_leave(&mut self, start_offset: u32, path: &[Pos], linger: u32) -> &mut Self {
        self.add_cells_and_moves(start_offset, path);
        if let Some(&last) = path.last() {
            let end = start_offset + path.len() as u32 - 1;
            for tick in end + 1..=end + linger {
                self.cells.insert((tick, last));
            }
        }
        self
    }

    /// A cell blocked at every tick.
    pub fn add_static(&mut self, pos: Pos) -> &mut Self {
        self.statics.insert(pos);
        self
    }

    /// A single occupied cell at one tick.
    pub fn add_cell(&mut self, tick: u32, pos: Pos) -> &mut Self {
        self.cells.insert((tick, pos));
        self
    }

    /// True when `pos` is taken at `tick`.
    pub fn blocks_cell(&self, tick: u32, pos: Pos) -> bool {
        self.statics.contains(&pos)
            || self.cells.contains(&(tick, pos))
            || self.parked_from.get(&pos).is_some_and(|&from| tick >= from)
    }

    /// True when moving `from -> to` between `tick` and `tick + 1` would swap with another robot
    /// or end on a taken cell.
    pub fn blocks_move(&self, tick: u32, from: Pos, to: Pos) -> bool {
        self.blocks_cell(tick + 1, to) || (from != to && self.moves.contains(&(tick, to, from)))
    }

    /// True when nothing is blocked at all.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty() && self.statics.is_empty() && self.parked_from.is_empty()
    }

    pub fn statics(&self) -> impl Iterator<Item = Pos> + '_ {
        self.statics.iter().copied()
    }

    /// True when `path` (starting at tick 0) never enters a taken cell or swaps with a move.
    pub fn path_is_clear(&self, path: &[Pos]) -> bool {
        path.windows(2).enumerate().all(|(t, step)| !self.blocks_move(t as u32, step[0], step[1]))
    }

    /// The same obstacles as a reservation table for space-time A*.
    pub fn to_reservations(&self, grid: &Grid) -> ReservationTable {
        let mut table = ReservationTable::new(grid);
        for &(t, p) in &self.cells {
            if grid.in_bounds(p) {
                table.reserve_vertex(t as Time, p);
            }
        }
        for &(t, from, to) in &self.moves {
            if grid.in_bounds(from) && grid.in_bounds(to) {
                table.reserve_move(t as Time, from, to);
            }
        }
        for (&p, &from) in &self.parked_from {
            if grid.in_bounds(p) {
                table.park(p, from as Time);
            }
        }
        for &p in &self.statics {
            if grid.in_bounds(p) {
                table.block(p);
            }
        }
        table
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_blocks_cells_moves_and_parks() {
        let mut o = SpaceTimeObstacles::new();
        o.add_path(1, &[Pos::new(0, 0), Pos::new(1, 0)]);
        assert!(o.blocks_cell(1, Pos::new(0, 0)));
        assert!(!o.blocks_cell(2, Pos::new(0, 0)));
        assert!(o.blocks_cell(2, Pos::new(1, 0)));
        assert!(o.blocks_cell(9, Pos::new(1, 0)), "parked after its path ends");
        assert!(o.blocks_move(1, Pos::new(1, 0), Pos::new(0, 0)) || o.blocks_cell(2, Pos::new(0, 0)));
        assert!(o.blocks_move(1, Pos::new(1, 0), Pos::new(0, 0)), "swap is blocked");
        assert!(!o.blocks_move(0, Pos::new(0, 1), Pos::new(0, 2)));
    }

    #[test]
    fn a_path_then_left_blocks_its_last_cell_only_while_it_lingers() {
        let mut o = SpaceTimeObstacles::new();
        o.add_path_then_leave(1, &[Pos::new(0, 0), Pos::new(1, 0)], 2);
        assert!(o.blocks_cell(1, Pos::new(0, 0)));
        assert!(o.blocks_move(1, Pos::new(1, 0), Pos::new(0, 0)), "swap is blocked");
        assert!(o.blocks_cell(4, Pos::new(1, 0)), "lingers two ticks after its path ends");
        assert!(!o.blocks_cell(5, Pos::new(1, 0)), "then it is gone");
    }
}
