//! A timed path the robot can follow: a coordinator plan or its own fallback intent.

use qfleet_common::grid::Pos;

/// `path[i]` is the cell at tick `start_tick + i`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Track {
    pub start_tick: u64,
    pub path: Vec<Pos>,
}

impl Track {
    /// The cell at `tick`, if the track covers it.
    pub fn cell_at(&self, tick: u64) -> Option<Pos> {
        let i = usize::try_from(tick.checked_sub(self.start_tick)?).ok()?;
        self.path.get(i).copied()
    }

    /// The last tick the track covers.
    pub fn end_tick(&self) -> u64 {
        self.start_tick + self.path.len().saturating_sub(1) as u64
    }

    /// Where to be at `tick` when at `pos` at `tick - 1`, if this track covers that move and
    /// the robot is on it.
    pub fn step(&self, tick: u64, pos: Pos) -> Option<Pos> {
        if tick == 0 || self.cell_at(tick - 1) != Some(pos) {
            return None;
        }
        self.cell_at(tick)
    }

    /// The part from `tick` on (empty when the track has ended).
    pub fn rest_from(&self, tick: u64) -> Track {
        let skip = usize::try_from(tick.saturating_sub(self.start_tick)).unwrap_or(usize::MAX);
        Track { start_tick: tick.max(self.start_tick), path: self.path.iter().skip(skip).copied().collect() }
    }

    /// True when the two robots' tracks put them on one cell at one tick, or swap them, from
    /// `from_tick` on. A track that has ended keeps its robot on its last cell.
    pub fn conflicts_with(&self, other: &Track, from_tick: u64) -> bool {
        let end = self.end_tick().max(other.end_tick());
        let at = |t: &Track, tick: u64| {
            t.cell_at(tick).or_else(|| t.path.last().copied().filter(|_| tick > t.end_tick()))
        };
        for tick in from_tick..=end {
            let (a, b) = (at(self, tick), at(other, tick));
            if a.is_some() && a == b {
                return true;
            }
            let (a1, b1) = (at(self, tick + 1), at(other, tick + 1));
            if a.is_some() && b.is_some() && a != a1 && a == b1 && b == a1 {
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(start: u64, cells: &[(u32, u32)]) -> Track {
        Track { start_tick: start, path: cells.iter().map(|&(x, y)| Pos::new(x, y)).collect() }
    }

    #[test]
    fn steps_only_when_on_track() {
        let a = t(5, &[(0, 0), (1, 0), (2, 0)]);
        assert_eq!(a.step(6, Pos::new(0, 0)), Some(Pos::new(1, 0)));
        assert_eq!(a.step(6, Pos::new(0, 1)), None);
        assert_eq!(a.step(5, Pos::new(0, 0)), None, "the move into the start is not this track's");
        assert_eq!(a.step(8, Pos::new(2, 0)), None);
        assert_eq!(a.end_tick(), 7);
        assert_eq!(a.rest_from(6), t(6, &[(1, 0), (2, 0)]));
    }

    #[test]
    fn conflicts_cover_vertex_swap_and_parking() {
        let a = t(0, &[(0, 0), (1, 0), (2, 0)]);
        assert!(a.conflicts_with(&t(0, &[(2, 0), (1, 0)]), 0), "vertex");
        assert!(a.conflicts_with(&t(0, &[(1, 0), (0, 0)]), 0), "swap");
        assert!(a.conflicts_with(&t(0, &[(3, 0), (2, 0)]), 0), "parked at its end");
        assert!(!a.conflicts_with(&t(0, &[(0, 1), (0, 2)]), 0));
    }
}
