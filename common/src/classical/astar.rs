//! Space-time A*: one robot's shortest path around the reservations of others.
//!
//! States are `(cell, tick)`; each step moves to a free 4-neighbour or waits. Two searches share
//! one engine:
//! - [`space_time_astar`] reaches the goal at a tick after which nobody else ever uses the goal,
//!   so the robot can stay there for good (the lacam3 cost: arrival time of the final stay);
//! - [`space_time_astar_window`] plans exactly `H` steps and may end anywhere, minimising the
//!   steps spent off the goal plus the exact BFS cost-to-go from the last cell: the repair step
//!   of a windowed planner.
//!
//! The heuristic is the BFS distance to the goal (and, for the goal search, the wait until the
//! goal becomes free for good), which is consistent, so the first goal popped is optimal. Ties
//! are broken by fewer soft conflicts (CBS's conflict-avoidance table), then by deeper nodes.
//! After the last reservation the world is static, so later ticks are folded into one: this
//! bounds the search and proves unreachable goals quickly.

use crate::classical::Time;
use crate::classical::reservation::ReservationTable;
use crate::distance::{DistanceTable, UNREACHABLE};
use crate::grid::{CellId, Grid, Pos};
use std::cmp::Reverse;
use std::collections::hash_map::Entry;
use std::collections::{BinaryHeap, HashMap};

/// Bounds on one space-time search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SearchLimits {
    /// Latest tick a path may reach (absolute, like `start_time`); `None` means no bound other
    /// than the one the static-world folding gives.
    pub max_time: Option<Time>,
    /// Give up after expanding this many states.
    pub max_expansions: usize,
}

impl Default for SearchLimits {
    fn default() -> Self {
        SearchLimits { max_time: None, max_expansions: 1_000_000 }
    }
}

/// Soft costs of moves: how many other robots' cells or moves a move runs into. The search
/// only uses them to choose among equally short paths.
pub(crate) trait SoftCost {
    /// Conflicts of moving `from -> to` between `t` and `t + 1`.
    fn hits(&self, t: Time, from: CellId, to: CellId) -> u32;
    /// From this tick on the soft costs no longer change with time.
    fn static_from(&self) -> Time;
}

/// What the search is asked to end in.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Objective {
    /// Stand on `goal` at a tick `>= earliest_final`, free for good from then on.
    StayAtGoal { goal: CellId, earliest_final: Time },
    /// Stop at exactly `end` ticks, anywhere, paying the BFS distance from the last cell.
    Window { goal: CellId, end: Time },
}

/// Everything one search reads, bundled so the engine keeps a short signature.
pub(crate) struct SearchInput<'a> {
    pub grid: &'a Grid,
    pub dist: &'a DistanceTable,
    pub start: CellId,
    pub start_time: Time,
    pub hard: &'a ReservationTable,
    /// Soft reservations (other robots' current paths in CBS): only counted, for tie-breaking.
    pub soft: Option<&'a dyn SoftCost>,
    pub objective: Objective,
    pub limits: SearchLimits,
}

/// Outcome of one search, including the work it did.
#[derive(Clone, Debug)]
pub(crate) struct SearchOutput {
    pub path: Option<Vec<CellId>>,
    pub expansions: usize,
}

/// One search node in the arena.
struct Node {
    cell: CellId,
    time: Time,
    /// Cost from the start.
    g: u64,
    conflicts: u32,
    parent: u32,
}

const NO_PARENT: u32 = u32::MAX;

/// Open-list key: lowest `f`, then fewest conflicts, then deepest (latest) node, then the
/// earliest pushed (determinism).
type OpenKey = Reverse<(u64, u32, Reverse<Time>, u32)>;

/// Shortest path from `start` (at tick `start_time`) to `goal` that ends where the robot can stay
/// for good, avoiding every reservation. `dist_to_goal` must be the BFS table to `goal`.
///
/// Returns the cells from `start_time` to the arrival tick inclusive (`path[0] == start`), or
/// `None` when the goal cannot be reached within the limits (or another robot parks on it).
pub fn space_time_astar(
    grid: &Grid,
    dist_to_goal: &DistanceTable,
    start: Pos,
    goal: Pos,
    start_time: Time,
    reservations: &ReservationTable,
    limits: &SearchLimits,
) -> Option<Vec<Pos>> {
    let input = goal_search_input(grid, dist_to_goal, start, goal, start_time, reservations, None, limits)?;
    let out = search(&input);
    out.path.map(|cells| cells.into_iter().map(|c| grid.pos(c)).collect())
}

/// Like [`space_time_astar`] for a planning window: exactly `horizon` steps from `start_time`,
/// ending anywhere. Minimises the number of steps that are not a wait on the goal plus the exact
/// BFS distance from the last cell to the goal (`dist_to_goal` is the table to the goal).
///
/// Returns exactly `horizon + 1` cells (`path[0] == start`), or `None` when every path of that
/// length hits a reservation (or the expansion limit is reached). The window's end takes the
/// place of `limits.max_time`; only `limits.max_expansions` is read.
pub fn space_time_astar_window(
    grid: &Grid,
    dist_to_goal: &DistanceTable,
    start: Pos,
    start_time: Time,
    horizon: Time,
    reservations: &ReservationTable,
    limits: &SearchLimits,
) -> Option<Vec<Pos>> {
    if !grid.is_free(start) {
        return None;
    }
    let input = SearchInput {
        grid,
        dist: dist_to_goal,
        start: grid.index(start),
        start_time,
        hard: reservations,
        soft: None,
        objective: Objective::Window { goal: dist_to_goal.target(), end: start_time + horizon },
        limits: *limits,
    };
    search(&input).path.map(|cells| cells.into_iter().map(|c| grid.pos(c)).collect())
}

/// Build the input of a goal search, or `None` when it is hopeless from the start (blocked
/// cells, unreachable goal, or a goal someone else parks on).
#[allow(clippy::too_many_arguments)]
pub(crate) fn goal_search_input<'a>(
    grid: &'a Grid,
    dist: &'a DistanceTable,
    start: Pos,
    goal: Pos,
    start_time: Time,
    hard: &'a ReservationTable,
    soft: Option<&'a dyn SoftCost>,
    limits: &SearchLimits,
) -> Option<SearchInput<'a>> {
    if !grid.is_free(start) || !grid.is_free(goal) {
        return None;
    }
    let goal_id = grid.index(goal);
    let earliest_final = hard.earliest_stay(goal_id)?.max(start_time);
    Some(SearchInput {
        grid,
        dist,
        start: grid.index(start),
        start_time,
        hard,
        soft,
        objective: Objective::StayAtGoal { goal: goal_id, earliest_final },
        limits: *limits,
    })
}

/// The A* engine shared by both objectives.
pub(crate) fn search(input: &SearchInput) -> SearchOutput {
    let mut engine = Engine::new(input);
    let path = engine.run();
    SearchOutput { path, expansions: engine.expansions }
}

struct Engine<'i, 'a> {
    input: &'i SearchInput<'a>,
    nodes: Vec<Node>,
    open: BinaryHeap<(OpenKey, u32)>,
    /// Best (fewest conflicts) node seen per folded state, and whether it was expanded.
    seen: HashMap<(CellId, Time), (u32, bool)>,
    fold_from: Time,
    max_time: Time,
    expansions: usize,
    pushes: u32,
}

impl<'i, 'a> Engine<'i, 'a> {
    fn new(input: &'i SearchInput<'a>) -> Self {
        let soft_static = input.soft.map_or(0, |s| s.static_from());
        let fold_from = match input.objective {
            // Past every reservation the world no longer changes: one state per cell.
            Objective::StayAtGoal { earliest_final, .. } => {
                input.hard.static_from().max(soft_static).max(earliest_final).max(input.start_time)
            }
            Objective::Window { .. } => Time::MAX,
        };
        let max_time = match input.objective {
            Objective::StayAtGoal { .. } => input.limits.max_time.unwrap_or(Time::MAX),
            Objective::Window { end, .. } => end,
        };
        Engine {
            input,
            nodes: Vec::new(),
            open: BinaryHeap::new(),
            seen: HashMap::new(),
            fold_from,
            max_time,
            expansions: 0,
            pushes: 0,
        }
    }

    fn run(&mut self) -> Option<Vec<CellId>> {
        let input = self.input;
        if !input.hard.is_vertex_free(input.start_time, input.start)
            || self.heuristic(input.start, input.start_time).is_none()
        {
            return None;
        }
        self.push(input.start, input.start_time, 0, NO_PARENT);
        while let Some((_, id)) = self.open.pop() {
            let (cell, time) = (self.nodes[id as usize].cell, self.nodes[id as usize].time);
            let key = (cell, time.min(self.fold_from));
            match self.seen.get_mut(&key) {
                Some((best, expanded)) if *best == id && !*expanded => *expanded = true,
                _ => continue,
            }
            if self.is_final(cell, time) {
                return Some(self.trace(id));
            }
            self.expansions += 1;
            if self.expansions > input.limits.max_expansions {
                return None;
            }
            self.expand(id);
        }
        None
    }

    fn expand(&mut self, id: u32) {
        let input = self.input;
        let (cell, time, conflicts) = {
            let n = &self.nodes[id as usize];
            (n.cell, n.time, n.conflicts)
        };
        if time >= self.max_time {
            return;
        }
        for next in input.grid.moves(cell) {
            if !input.hard.is_vertex_free(time + 1, next) || !input.hard.is_move_free(time, cell, next) {
                continue;
            }
            let extra = input.soft.map_or(0, |s| s.hits(time, cell, next));
            self.push(next, time + 1, conflicts + extra, id);
        }
    }

    /// Admissible, consistent estimate of the remaining cost; `None` when the goal is
    /// unreachable from `cell`.
    fn heuristic(&self, cell: CellId, time: Time) -> Option<u64> {
        let d = self.input.dist.get(cell);
        if d == UNREACHABLE {
            return None;
        }
        Some(match self.input.objective {
            Objective::StayAtGoal { earliest_final, .. } => {
                u64::from(d.max(earliest_final.saturating_sub(time)))
            }
            Objective::Window { .. } => u64::from(d),
        })
    }

    /// Cost from the start to a child of `parent` on `cell`: one per step, except that a wait on
    /// the goal is free inside a window (the robot has arrived).
    fn cost_so_far(&self, parent: u32, cell: CellId) -> u64 {
        let Some(p) = self.nodes.get(parent as usize) else { return 0 };
        let step = match self.input.objective {
            Objective::Window { goal, .. } if p.cell == goal && cell == goal => 0,
            _ => 1,
        };
        p.g + step
    }

    fn push(&mut self, cell: CellId, time: Time, conflicts: u32, parent: u32) {
        let Some(h) = self.heuristic(cell, time) else { return };
        let g = self.cost_so_far(parent, cell);
        let key = (cell, time.min(self.fold_from));
        let id = self.nodes.len() as u32;
        match self.seen.entry(key) {
            Entry::Occupied(mut e) => {
                let (best, expanded) = *e.get();
                let old = &self.nodes[best as usize];
                if expanded || (old.g, old.conflicts) <= (g, conflicts) {
                    return;
                }
                e.insert((id, false));
            }
            Entry::Vacant(e) => {
                e.insert((id, false));
            }
        }
        self.nodes.push(Node { cell, time, g, conflicts, parent });
        self.pushes += 1;
        self.open.push((Reverse((g + h, conflicts, Reverse(time), self.pushes)), id));
    }

    fn is_final(&self, cell: CellId, time: Time) -> bool {
        match self.input.objective {
            Objective::StayAtGoal { goal, earliest_final } => cell == goal && time >= earliest_final,
            Objective::Window { end, .. } => time == end,
        }
    }

    fn trace(&self, mut id: u32) -> Vec<CellId> {
        let mut cells = Vec::new();
        while id != NO_PARENT {
            let n = &self.nodes[id as usize];
            cells.push(n.cell);
            id = n.parent;
        }
        cells.reverse();
        cells
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(width: u32) -> Grid {
        Grid::open(width, 1)
    }

    fn cells(xs: &[u32]) -> Vec<Pos> {
        xs.iter().map(|&x| Pos::new(x, 0)).collect()
    }

    #[test]
    fn free_corridor_is_straight() {
        let g = row(5);
        let d = DistanceTable::from_target(&g, 4);
        let table = ReservationTable::new(&g);
        let path =
            space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(4, 0), 0, &table, &SearchLimits::default());
        assert_eq!(path, Some(cells(&[0, 1, 2, 3, 4])));
    }

    #[test]
    fn waits_until_the_goal_is_free_for_good() {
        // Another robot passes over our goal (2,0) at tick 5: we must arrive after it.
        let g = Grid::open(3, 2);
        let d = DistanceTable::from_target(&g, 2);
        let mut table = ReservationTable::new(&g);
        table.reserve_vertex(5, Pos::new(2, 0));
        let path =
            space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(2, 0), 0, &table, &SearchLimits::default())
                .expect("a path exists");
        assert_eq!(path.len(), 7);
        assert_ne!(path[5], Pos::new(2, 0));
        assert_eq!(path.last(), Some(&Pos::new(2, 0)));
    }

    #[test]
    fn a_goal_someone_parks_on_is_unreachable() {
        let g = row(3);
        let d = DistanceTable::from_target(&g, 2);
        let mut table = ReservationTable::new(&g);
        table.park(Pos::new(2, 0), 10);
        let path =
            space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(2, 0), 0, &table, &SearchLimits::default());
        assert_eq!(path, None);
    }

    #[test]
    fn a_parked_robot_cannot_be_passed_in_a_corridor() {
        let g = row(4);
        let d = DistanceTable::from_target(&g, 3);
        let mut table = ReservationTable::new(&g);
        table.add_parked_path(0, &cells(&[2]));
        let path =
            space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(3, 0), 0, &table, &SearchLimits::default());
        assert_eq!(path, None, "the folding of static ticks must prove this quickly");
    }

    #[test]
    fn no_swap_in_a_corridor() {
        // The other robot walks 2 -> 1 -> 0 and parks; we start at 1 and want 2. Every way out
        // needs a head-on swap with it.
        let g = row(3);
        let d = DistanceTable::from_target(&g, 2);
        let mut table = ReservationTable::new(&g);
        table.add_parked_path(0, &cells(&[2, 1, 0]));
        let path =
            space_time_astar(&g, &d, Pos::new(1, 0), Pos::new(2, 0), 0, &table, &SearchLimits::default());
        assert_eq!(path, None, "moving 1 -> 2 while the other moves 2 -> 1 is a swap");
        // Without the swap ban the robot could slip past: prove the test can fail.
        let mut vertices_only = ReservationTable::new(&g);
        for (t, x) in [2, 1, 0].into_iter().enumerate() {
            vertices_only.reserve_vertex(t as Time, Pos::new(x, 0));
        }
        vertices_only.park(Pos::new(0, 0), 2);
        let slipped = space_time_astar(
            &g,
            &d,
            Pos::new(1, 0),
            Pos::new(2, 0),
            0,
            &vertices_only,
            &SearchLimits::default(),
        );
        assert_eq!(slipped, Some(cells(&[1, 2])));
    }

    #[test]
    fn max_time_bounds_the_search() {
        let g = row(6);
        let d = DistanceTable::from_target(&g, 5);
        let table = ReservationTable::new(&g);
        let limits = SearchLimits { max_time: Some(4), ..SearchLimits::default() };
        assert_eq!(space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(5, 0), 0, &table, &limits), None);
        let limits = SearchLimits { max_time: Some(5), ..SearchLimits::default() };
        assert!(space_time_astar(&g, &d, Pos::new(0, 0), Pos::new(5, 0), 0, &table, &limits).is_some());
    }

    #[test]
    fn window_path_has_exactly_horizon_plus_one_cells() {
        let g = row(10);
        let d = DistanceTable::from_target(&g, 9);
        let table = ReservationTable::new(&g);
        let short = space_time_astar_window(&g, &d, Pos::new(0, 0), 3, 4, &table, &SearchLimits::default());
        assert_eq!(short, Some(cells(&[0, 1, 2, 3, 4])));
        let long = space_time_astar_window(&g, &d, Pos::new(7, 0), 0, 4, &table, &SearchLimits::default());
        assert_eq!(long, Some(cells(&[7, 8, 9, 9, 9])));
    }

    #[test]
    fn window_path_steps_aside_and_returns() {
        // . . .      robot at (1,0) on its goal; another robot runs along row 0 from 0 to 2.
        // . . .      ours must step down to (1,1) and come back.
        let g = Grid::open(3, 2);
        let d = DistanceTable::from_target(&g, 1);
        let mut table = ReservationTable::new(&g);
        table.add_path(0, &cells(&[0, 0, 1, 2, 2]));
        let path = space_time_astar_window(&g, &d, Pos::new(1, 0), 0, 4, &table, &SearchLimits::default())
            .expect("stepping aside is possible");
        assert_eq!(path.len(), 5);
        assert_ne!(path[2], Pos::new(1, 0));
        assert_eq!(path[4], Pos::new(1, 0));
    }
}
