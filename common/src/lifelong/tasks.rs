//! Task streams: the errands of a lifelong run, handed out one at a time, each with its own id.
//!
//! A stream is either the goal columns of a MovingAI `.scen` file in file order (finite: when
//! it runs dry, robots that free up stay idle), or a seeded, endless stream of uniformly random
//! free cells of the robots' part of the map. Ids count from 0 in the order errands are handed
//! out, and [`TaskStream::next`] never returns an errand twice.

use crate::error::{InputError, Location, display, read_text};
use crate::grid::{Grid, Pos};
use crate::scenario::movingai;
use crate::scenario::tasks::TaskSource;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::Path;

/// One errand: go to `cell`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Errand {
    pub id: u64,
    pub cell: Pos,
}

enum Cells {
    Random { rng: Xoshiro256PlusPlus, region: Vec<Pos> },
    List { cells: Vec<Pos>, next: usize },
}

/// A stream of errands.
pub struct TaskStream {
    cells: Cells,
    handed: u64,
    label: String,
}

impl TaskStream {
    /// Uniformly random cells of `region` (the free cells the robots can reach), seeded.
    pub fn random(grid: &Grid, region: &[bool], seed: u64) -> Self {
        let region: Vec<Pos> = (0..grid.cell_count()).filter(|&c| region[c]).map(|c| grid.pos(c)).collect();
        let rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7461_736b_735f_7365);
        TaskStream { cells: Cells::Random { rng, region }, handed: 0, label: format!("random (seed {seed})") }
    }

    /// The cells given, in order.
    pub fn from_cells(cells: Vec<Pos>, label: &str) -> Self {
        TaskStream { cells: Cells::List { cells, next: 0 }, handed: 0, label: label.to_string() }
    }

    /// The goal columns of a `.scen` file. Every goal must lie in `region` (free and reachable
    /// from the robots); a row that does not is an error naming its line.
    pub fn from_scen(grid: &Grid, region: &[bool], path: &Path) -> Result<Self, InputError> {
        let file = display(path);
        let rows = movingai::parse_scen(&read_text(path)?, &file)?;
        if rows.is_empty() {
            let message =
                "the file has no rows, so no errands: add rows, or leave out the file for a random stream"
                    .into();
            return Err(InputError::Scen { at: Location::file(file), message });
        }
        let mut cells = Vec::with_capacity(rows.len());
        for row in &rows {
            let at = Location::line(file.clone(), row.line);
            if (row.width, row.height) != (grid.width(), grid.height()) {
                return Err(InputError::ScenMapSize {
                    at,
                    found_width: row.width,
                    found_height: row.height,
                    map_width: grid.width(),
                    map_height: grid.height(),
                });
            }
            let g = row.goal;
            let message = if !grid.in_bounds(g) {
                Some(format!("errand cell {g} (goal_x, goal_y) is outside the map"))
            } else if !grid.is_free(g) {
                Some(format!("errand cell {g} (goal_x, goal_y) is on an obstacle"))
            } else if !region[grid.index(g)] {
                Some(format!(
                    "errand cell {g} (goal_x, goal_y) cannot be reached from the robots' starts (walls separate them)"
                ))
            } else {
                None
            };
            if let Some(message) = message {
                return Err(InputError::Scen { at, message });
            }
            cells.push(g);
        }
        Ok(Self::from_cells(cells, &file))
    }

    /// The stream a [`TaskSource`] names; `seed` seeds a random source that has none.
    pub fn from_source(
        source: &TaskSource,
        grid: &Grid,
        region: &[bool],
        seed: u64,
    ) -> Result<Self, InputError> {
        match source {
            TaskSource::Random { seed: own } => Ok(Self::random(grid, region, own.unwrap_or(seed))),
            TaskSource::Scen(path) => Self::from_scen(grid, region, path),
        }
    }

    /// Errands handed out so far.
    pub fn handed(&self) -> u64 {
        self.handed
    }

    /// What the stream is, for reports.
    pub fn label(&self) -> &str {
        &self.label
    }
}

/// Errands in the order they are handed out.
impl Iterator for TaskStream {
    type Item = Errand;

    /// The next errand, or `None` when a finite stream is exhausted.
    fn next(&mut self) -> Option<Errand> {
        let cell = match &mut self.cells {
            Cells::Random { rng, region } => {
                (!region.is_empty()).then(|| region[rng.random_range(0..region.len())])
            }
            Cells::List { cells, next } => {
                let c = cells.get(*next).copied();
                *next += usize::from(c.is_some());
                c
            }
        }?;
        let id = self.handed;
        self.handed += 1;
        Some(Errand { id, cell })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region(grid: &Grid) -> Vec<bool> {
        (0..grid.cell_count()).map(|c| grid.is_free_id(c)).collect()
    }

    #[test]
    fn a_seeded_random_stream_is_repeatable_numbers_every_errand_and_stays_on_free_cells() {
        let mut grid = Grid::open(6, 4);
        grid.set_free(Pos::new(2, 1), false);
        let free = region(&grid);
        let a: Vec<Errand> = TaskStream::random(&grid, &free, 3).take(200).collect();
        let b: Vec<Errand> = TaskStream::random(&grid, &free, 3).take(200).collect();
        let c: Vec<Errand> = TaskStream::random(&grid, &free, 4).take(200).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().enumerate().all(|(i, e)| e.id == i as u64 && grid.is_free(e.cell)));
        let cells: std::collections::HashSet<Pos> = a.iter().map(|e| e.cell).collect();
        assert_eq!(cells.len(), grid.free_count(), "200 draws over 23 cells reach every cell");
    }

    #[test]
    fn a_list_stream_hands_out_its_cells_in_order_then_runs_dry() {
        let cells = vec![Pos::new(1, 1), Pos::new(0, 0), Pos::new(1, 1)];
        let mut s = TaskStream::from_cells(cells.clone(), "list");
        let got: Vec<Errand> = s.by_ref().collect();
        assert_eq!(got.iter().map(|e| e.cell).collect::<Vec<_>>(), cells);
        assert_eq!(got.iter().map(|e| e.id).collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!((s.next(), s.handed()), (None, 3));
    }

    fn scen_file(rows: &[&str]) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap_or_else(|e| panic!("{e}"));
        let mut text = String::from("version 1\n");
        for r in rows {
            text.push_str(r);
            text.push('\n');
        }
        std::io::Write::write_all(&mut f, text.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
        f
    }

    #[test]
    fn a_scen_stream_takes_the_goal_columns_in_order() {
        let grid = Grid::open(4, 4);
        let f = scen_file(&["0\tm.map\t4\t4\t0\t0\t3\t3\t6", "0\tm.map\t4\t4\t3\t3\t1\t2\t3"]);
        let s = TaskStream::from_scen(&grid, &region(&grid), f.path()).unwrap_or_else(|e| panic!("{e}"));
        let cells: Vec<Pos> = s.map(|e| e.cell).collect();
        assert_eq!(cells, [Pos::new(3, 3), Pos::new(1, 2)]);
    }

    #[test]
    fn bad_errand_rows_name_the_file_and_line() {
        let mut grid = Grid::open(4, 4);
        grid.set_free(Pos::new(2, 2), false);
        let mut reach = region(&grid);
        reach[grid.index(Pos::new(3, 0))] = false;
        for (row, says) in [
            ("0\tm.map\t4\t4\t0\t0\t2\t2\t4", "on an obstacle"),
            ("0\tm.map\t4\t4\t0\t0\t9\t1\t4", "outside the map"),
            ("0\tm.map\t4\t4\t0\t0\t3\t0\t3", "cannot be reached"),
            ("0\tm.map\t5\t4\t0\t0\t1\t1\t2", "5x4 map"),
            ("0\tm.map\t4\t4\t0\t0\tx\t1\t2", "goal_x"),
        ] {
            let f = scen_file(&["0\tm.map\t4\t4\t0\t0\t1\t1\t2", row]);
            let err = match TaskStream::from_scen(&grid, &reach, f.path()) {
                Ok(_) => panic!("{row} accepted"),
                Err(e) => e.to_string(),
            };
            let file = f.path().display().to_string();
            assert!(err.starts_with(&format!("{file}:3")), "{err}");
            assert!(err.contains(says), "{err}");
        }
        let empty = scen_file(&[]);
        let err = TaskStream::from_scen(&grid, &reach, empty.path()).err().map(|e| e.to_string());
        assert!(err.is_some_and(|e| e.contains("no rows")));
    }
}
