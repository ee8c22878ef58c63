//! Classical MAPF planners: space-time A*, prioritised planning, conflict-based search, PIBT and LaCAM.
//!
//! These are the yardstick and the safety net of the QUBO planner: [`reservation`] records what
//! other robots use, [`astar`] plans one robot around it (to its goal, or over one window),
//! [`prioritized`] plans robots one after another, and [`cbs`] finds plans optimal in sum of
//! costs for small instances. [`pibt`] moves every robot one step at once ([`fleet_pibt`] under
//! the fleet's rules, nobody following anybody), and [`lacam`] searches
//! over such steps: complete, and fast on hundreds of robots. [`ordered`] carries a plan out in
//! its order rather than its timing, for robots that may be late.
//!
//! Paths are `Vec<Pos>` indexed by tick from the path's start time. A robot's cost is the lacam3
//! one: the tick after which it stays at its goal for good.

pub mod astar;
pub mod cbs;
pub mod fleet_pibt;
pub mod lacam;
pub mod ordered;
pub mod pibt;
pub mod prioritized;
pub mod reservation;

pub use astar::{SearchLimits, space_time_astar, space_time_astar_window};
pub use cbs::{CbsLimits, CbsResult, CbsSolution, GiveUpReason, cbs, cbs_with_start_times};
pub use lacam::{LacamLimits, LacamResult, LacamSolution, lacam, lacam_with_start_times};
pub use ordered::OrderedPlan;
pub use prioritized::{PlanResult, PriorityOrder, prioritized, prioritized_with_start_times};
pub use reservation::ReservationTable;

use crate::grid::Pos;

/// A tick on the planning clock.
pub type Time = u32;

/// The lacam3 cost of one path: the tick after which it stays on `goal` for good, or the path
/// length when it does not end there.
pub fn path_cost(path: &[Pos], goal: Pos) -> u64 {
    let stays_from = path.iter().rposition(|&p| p != goal).map_or(0, |i| i + 1);
    if path.last() == Some(&goal) { stays_from as u64 } else { path.len() as u64 }
}

/// Sum of costs and makespan (the largest cost) of a plan.
pub fn sum_of_costs(paths: &[Vec<Pos>], goals: &[Pos]) -> (u64, u64) {
    let costs = paths.iter().zip(goals).map(|(p, &g)| path_cost(p, g));
    costs.fold((0, 0), |(soc, makespan), c| (soc + c, makespan.max(c)))
}

/// Pad every path to the longest one by staying on its last cell.
pub fn pad_paths(paths: &mut [Vec<Pos>]) {
    let len = paths.iter().map(Vec::len).max().unwrap_or(0);
    for path in paths.iter_mut() {
        if let Some(&last) = path.last() {
            path.resize(len, last);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_is_the_start_of_the_final_stay() {
        let (a, b, c) = (Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0));
        assert_eq!(path_cost(&[a, b, c, c], c), 2);
        assert_eq!(path_cost(&[c, b, c, c], c), 2);
        assert_eq!(path_cost(&[c, c], c), 0);
        assert_eq!(path_cost(&[a, b], c), 2);
        assert_eq!(sum_of_costs(&[vec![a, b, c], vec![c, c]], &[c, c]), (2, 2));
    }
}
