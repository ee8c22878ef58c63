//! Grid maps: the 4-connected occupancy grid every planner works on.
//!
//! Coordinates are `(x, y)` = (column, row) with `(0, 0)` top-left, exactly as in the MovingAI
//! benchmark. Cells are also addressed by a dense index `y * width + x`, which is what the hot
//! loops (BFS, encodings) use. A robot may move to one of the four neighbours or wait in place.
//! Loading maps from files and inline text lives in [`crate::mapfile`].

use serde::{Deserialize, Serialize};

/// A cell position: `x` is the column, `y` the row, `(0, 0)` the top-left corner.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Pos {
    pub x: u32,
    pub y: u32,
}

impl Pos {
    pub const fn new(x: u32, y: u32) -> Self {
        Pos { x, y }
    }

    /// Manhattan (4-connected, obstacle-free) distance, saturating at `u32::MAX` (positions
    /// from a file or the network may be anywhere in `u32`; a wrapped sum would call a jump
    /// across the whole range a single step).
    pub fn manhattan(self, other: Pos) -> u32 {
        self.x.abs_diff(other.x).saturating_add(self.y.abs_diff(other.y))
    }

    /// True when `other` is this cell or one of its four neighbours: a legal single step.
    pub fn is_step_to(self, other: Pos) -> bool {
        self.manhattan(other) <= 1
    }
}

impl std::fmt::Display for Pos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({},{})", self.x, self.y)
    }
}

/// Dense cell index `y * width + x`.
pub type CellId = usize;

/// A rectangular 4-connected grid of free and blocked cells.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grid {
    width: u32,
    height: u32,
    free: Vec<bool>,
}

impl Grid {
    /// A grid from row-major free flags (`free.len()` must be `width * height`).
    ///
    /// # Panics
    /// When the flag count does not match the size: that is a programming error, not bad input
    /// (the file loaders check sizes and report them as errors first).
    pub fn from_free(width: u32, height: u32, free: Vec<bool>) -> Self {
        assert_eq!(free.len(), width as usize * height as usize, "grid size mismatch");
        Grid { width, height, free }
    }

    /// An obstacle-free grid.
    pub fn open(width: u32, height: u32) -> Self {
        Self::from_free(width, height, vec![true; width as usize * height as usize])
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Number of cells, free or not.
    pub fn cell_count(&self) -> usize {
        self.free.len()
    }

    /// Number of free cells.
    pub fn free_count(&self) -> usize {
        self.free.iter().filter(|f| **f).count()
    }

    pub fn in_bounds(&self, p: Pos) -> bool {
        p.x < self.width && p.y < self.height
    }

    /// True when `p` is inside the map and not an obstacle.
    pub fn is_free(&self, p: Pos) -> bool {
        self.in_bounds(p) && self.free[self.index(p)]
    }

    pub fn is_free_id(&self, c: CellId) -> bool {
        self.free[c]
    }

    /// Dense index of an in-bounds position.
    pub fn index(&self, p: Pos) -> CellId {
        p.y as usize * self.width as usize + p.x as usize
    }

    /// Position of a dense index.
    pub fn pos(&self, c: CellId) -> Pos {
        let w = self.width as usize;
        Pos::new((c % w) as u32, (c / w) as u32)
    }

    /// Free 4-neighbours of a cell (waiting is not included).
    pub fn neighbors(&self, c: CellId) -> impl Iterator<Item = CellId> + '_ {
        let p = self.pos(c);
        let w = self.width as usize;
        let candidates = [
            (p.y > 0).then(|| c - w),
            (p.x + 1 < self.width).then(|| c + 1),
            (p.y + 1 < self.height).then(|| c + w),
            (p.x > 0).then(|| c - 1),
        ];
        candidates.into_iter().flatten().filter(|&n| self.free[n])
    }

    /// Free 4-neighbours plus the cell itself (wait): every legal next cell.
    pub fn moves(&self, c: CellId) -> impl Iterator<Item = CellId> + '_ {
        std::iter::once(c).chain(self.neighbors(c))
    }

    /// Set a cell's state (used by loaders and tests).
    pub fn set_free(&mut self, p: Pos, free: bool) {
        let i = self.index(p);
        self.free[i] = free;
    }

    /// The map as rows of `.` (free) and `@` (blocked), MovingAI style.
    pub fn to_rows(&self) -> Vec<String> {
        (0..self.height)
            .map(|y| (0..self.width).map(|x| if self.is_free(Pos::new(x, y)) { '.' } else { '@' }).collect())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_across_the_whole_range_saturate_instead_of_wrapping() {
        let far = Pos::new(u32::MAX, 2);
        assert_eq!(Pos::new(0, 0).manhattan(far), u32::MAX);
        assert!(!Pos::new(0, 0).is_step_to(far));
        assert!(!Pos::new(0, 1).is_step_to(Pos::new(u32::MAX, 0)));
    }

    #[test]
    fn index_and_pos_round_trip() {
        let g = Grid::open(5, 3);
        for c in 0..g.cell_count() {
            assert_eq!(g.index(g.pos(c)), c);
        }
        assert_eq!(g.pos(7), Pos::new(2, 1));
    }

    #[test]
    fn neighbors_respect_walls_and_edges() {
        let mut g = Grid::open(3, 3);
        g.set_free(Pos::new(1, 0), false);
        let corner: Vec<_> = g.neighbors(g.index(Pos::new(0, 0))).map(|c| g.pos(c)).collect();
        assert_eq!(corner, vec![Pos::new(0, 1)]);
        let centre: Vec<_> = g.neighbors(g.index(Pos::new(1, 1))).collect();
        assert_eq!(centre.len(), 3);
        assert_eq!(g.moves(4).count(), 4);
    }
}
