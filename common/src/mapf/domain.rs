//! The pruning rule: which space-time cells a robot may occupy inside one window.
//!
//! A cell `c` is kept at step `t` when
//! 1. it is reachable from the robot's cell in `t` steps with waits (forward BFS layer by layer),
//! 2. `dist(c, goal) <= max(dist(start, goal) - t, 0) + K`: the robot is at most `K` steps behind
//!    a shortest path. Once the goal is within reach this becomes "within `K` of the goal", so
//!    robots that have arrived keep a small neighbourhood to step aside for others,
//! 3. it is not blocked at `t` (static obstacles, or space-time obstacles in single-robot mode),
//! 4. it has a kept successor at `t + 1` (a backward sweep drops dead ends).
//!
//! Waiting is always possible in principle (rule 2 allows it as long as slack remains), which the
//! paper's exact-distance pruning forbids.

use crate::distance::{DistanceTable, UNREACHABLE};
use crate::grid::{CellId, Grid};

/// Size limits of a domain.
#[derive(Copy, Clone, Debug)]
pub struct DomainLimits {
    /// Window steps W.
    pub window: usize,
    /// Detour slack K.
    pub slack: usize,
}

/// The kept space-time cells of one robot: `layers[t]` sorted, `layers[0] == [start]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RobotDomain {
    pub start: CellId,
    pub goal: CellId,
    pub layers: Vec<Vec<CellId>>,
}

impl RobotDomain {
    /// True when every layer still has a cell (a path through the window exists).
    pub fn is_feasible(&self) -> bool {
        self.layers.iter().all(|l| !l.is_empty())
    }

    /// Kept position variables (layer 0 is fixed and not a variable).
    pub fn variable_count(&self) -> usize {
        self.layers.iter().skip(1).map(Vec::len).sum()
    }

    /// True when `c` is kept at step `t`.
    pub fn contains(&self, t: usize, c: CellId) -> bool {
        self.layers.get(t).is_some_and(|l| l.binary_search(&c).is_ok())
    }

    /// Add a known path's cells (`path[t]`, step 0 the start) to the layers, so the path is
    /// representable in the encoding (a warm start always fits).
    pub fn include_path(&mut self, path: &[CellId]) {
        for (t, &c) in path.iter().enumerate().skip(1) {
            if let Some(layer) = self.layers.get_mut(t)
                && let Err(i) = layer.binary_search(&c)
            {
                layer.insert(i, c);
            }
        }
    }

    /// The robot's greedy window path inside the domain, ignoring every other robot: each step
    /// moves to the kept neighbour closest to the goal (waiting wins ties, then the lower cell).
    /// A cheap, solver-free initial state for the annealer; it may collide with other robots.
    pub fn greedy_path(&self, grid: &Grid, to_goal: &DistanceTable) -> Option<Vec<CellId>> {
        let mut path = vec![self.start];
        for layer in self.layers.iter().skip(1) {
            let here = *path.last()?;
            let rank = |n: CellId| (to_goal.get(n), n != here, n);
            let next =
                grid.moves(here).filter(|n| layer.binary_search(n).is_ok()).min_by_key(|&n| rank(n))?;
            path.push(next);
        }
        Some(path)
    }
}

/// Compute a robot's domain; `blocked(t, c)` removes cells taken at step `t >= 1`.
pub fn robot_domain(
    grid: &Grid,
    to_goal: &DistanceTable,
    start: CellId,
    limits: DomainLimits,
    blocked: impl Fn(usize, CellId) -> bool,
) -> RobotDomain {
    let start_dist = to_goal.get(start);
    let mut layers = vec![vec![start]];
    let mut stamp = vec![usize::MAX; grid.cell_count()];
    for t in 1..=limits.window {
        let budget = start_dist.saturating_sub(t as u32).saturating_add(limits.slack as u32);
        let mut layer = Vec::new();
        for &c in &layers[t - 1] {
            for n in grid.moves(c) {
                if stamp[n] == t {
                    continue;
                }
                stamp[n] = t;
                let d = to_goal.get(n);
                if d != UNREACHABLE && d <= budget && !blocked(t, n) {
                    layer.push(n);
                }
            }
        }
        layer.sort_unstable();
        layers.push(layer);
    }
    drop_dead_ends(grid, &mut layers);
    RobotDomain { start, goal: to_goal.target(), layers }
}

/// Remove cells without a kept successor, from the last step backwards.
fn drop_dead_ends(grid: &Grid, layers: &mut [Vec<CellId>]) {
    for t in (0..layers.len().saturating_sub(1)).rev() {
        let (head, tail) = layers.split_at_mut(t + 1);
        let next = &tail[0];
        head[t].retain(|&c| grid.moves(c).any(|n| next.binary_search(&n).is_ok()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Pos;

    #[test]
    fn greedy_path_walks_to_the_goal_and_waits_there() {
        let g = Grid::open(6, 6);
        let goal = g.index(Pos::new(2, 0));
        let table = DistanceTable::from_target(&g, goal);
        let start = g.index(Pos::new(0, 0));
        let d = robot_domain(&g, &table, start, DomainLimits { window: 4, slack: 1 }, |_, _| false);
        let path = d.greedy_path(&g, &table).unwrap_or_default();
        let cells: Vec<Pos> = path.iter().map(|&c| g.pos(c)).collect();
        assert_eq!(cells, [(0, 0), (1, 0), (2, 0), (2, 0), (2, 0)].map(|(x, y)| Pos::new(x, y)));
        assert!(path.iter().enumerate().all(|(t, &c)| d.contains(t, c)));
    }

    #[test]
    fn open_grid_keeps_the_shortest_path_band_and_waits() {
        let g = Grid::open(6, 6);
        let goal = g.index(Pos::new(5, 0));
        let table = DistanceTable::from_target(&g, goal);
        let start = g.index(Pos::new(0, 0));
        let d = robot_domain(&g, &table, start, DomainLimits { window: 4, slack: 1 }, |_, _| false);
        assert!(d.is_feasible());
        // step 2: on the shortest path (2,0) or one wait behind (1,0)
        assert_eq!(d.layers[2], vec![g.index(Pos::new(1, 0)), g.index(Pos::new(2, 0))]);
        // a parked robot keeps its goal and the neighbours within K
        let parked = robot_domain(&g, &table, goal, DomainLimits { window: 3, slack: 1 }, |_, _| false);
        assert_eq!(parked.layers[3].len(), 3);
    }

    #[test]
    fn blocked_cells_are_pruned_and_dead_ends_dropped() {
        let g = Grid::open(3, 1);
        let table = DistanceTable::from_target(&g, 2);
        let d = robot_domain(&g, &table, 0, DomainLimits { window: 2, slack: 0 }, |t, c| t == 1 && c == 1);
        assert!(!d.is_feasible());
    }
}
