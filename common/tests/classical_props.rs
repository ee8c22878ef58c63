//! Property tests of the classical planners against brute force on tiny random instances:
//! CBS's sum of costs equals an exhaustive joint-state search, the window A* equals the best of
//! all paths of the window's length, and prioritised planning is valid whenever it says solved.

mod classical_util;

use classical_util::violations;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use qfleet_common::classical::{
    CbsLimits, CbsResult, LacamLimits, LacamResult, PriorityOrder, ReservationTable, SearchLimits, Time, cbs,
    lacam, prioritized, space_time_astar, space_time_astar_window,
};
use qfleet_common::distance::{DistanceCache, DistanceTable, UNREACHABLE};
use qfleet_common::{CellId, Grid, Pos};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

/// A random grid from a bit pattern, plus distinct free starts and goals picked by index.
#[derive(Clone, Debug)]
struct Instance {
    grid: Grid,
    starts: Vec<Pos>,
    goals: Vec<Pos>,
}

fn instance(width: u32, height: u32, robots: usize) -> impl Strategy<Value = Option<Instance>> {
    let cells = (width * height) as usize;
    (prop::collection::vec(prop::bool::weighted(0.2), cells), prop::collection::vec(any::<u32>(), 2 * robots))
        .prop_map(move |(blocked, picks)| {
            let free: Vec<bool> = blocked.iter().map(|b| !b).collect();
            let grid = Grid::from_free(width, height, free);
            let free_cells: Vec<CellId> = (0..cells).filter(|&c| grid.is_free_id(c)).collect();
            let pick = |taken: &mut Vec<CellId>, seed: u32| -> Option<Pos> {
                let options: Vec<CellId> =
                    free_cells.iter().copied().filter(|c| !taken.contains(c)).collect();
                let c = *options.get(seed as usize % options.len().max(1))?;
                taken.push(c);
                Some(grid.pos(c))
            };
            let (mut used_starts, mut used_goals) = (Vec::new(), Vec::new());
            let mut starts = Vec::new();
            let mut goals = Vec::new();
            for r in 0..robots {
                starts.push(pick(&mut used_starts, picks[2 * r])?);
                goals.push(pick(&mut used_goals, picks[2 * r + 1])?);
            }
            Some(Instance { grid, starts, goals })
        })
}

/// Optimal sum of costs by Dijkstra over joint states. Each robot also carries a "settled" flag:
/// a robot on its goal may settle (free, irrevocable), after which it never moves again; each
/// step costs one per unsettled robot. A robot's cost is then exactly the tick it settles, i.e.
/// the tick after which it stays on its goal for good. `None` when no joint plan exists.
fn brute_force_soc(inst: &Instance) -> Option<u64> {
    let g = &inst.grid;
    let goals: Vec<CellId> = inst.goals.iter().map(|&p| g.index(p)).collect();
    type State = (Vec<CellId>, Vec<bool>);
    let start: State = (inst.starts.iter().map(|&p| g.index(p)).collect(), vec![false; goals.len()]);
    let mut best: HashMap<State, u64> = HashMap::new();
    let mut open = BinaryHeap::new();
    best.insert(start.clone(), 0);
    open.push(Reverse((0u64, start)));
    while let Some(Reverse((cost, state))) = open.pop() {
        if best.get(&state).is_some_and(|&b| b < cost) {
            continue;
        }
        let (cells, settled) = &state;
        if settled.iter().all(|&s| s) {
            return Some(cost);
        }
        let mut relax = |next: State, c: u64, open: &mut BinaryHeap<Reverse<(u64, State)>>| {
            if best.get(&next).is_none_or(|&b| c < b) {
                best.insert(next.clone(), c);
                open.push(Reverse((c, next)));
            }
        };
        for r in 0..cells.len() {
            if !settled[r] && cells[r] == goals[r] {
                let mut s = settled.clone();
                s[r] = true;
                relax((cells.clone(), s), cost, &mut open);
            }
        }
        let unsettled = settled.iter().filter(|&&s| !s).count() as u64;
        for next in joint_moves(g, cells, settled) {
            relax((next, settled.clone()), cost + unsettled, &mut open);
        }
    }
    None
}

/// Every collision-free joint step (settled robots stay put).
fn joint_moves(g: &Grid, cells: &[CellId], settled: &[bool]) -> Vec<Vec<CellId>> {
    let mut out = Vec::new();
    let mut current = Vec::with_capacity(cells.len());
    extend_moves(g, cells, settled, &mut current, &mut out);
    out
}

fn extend_moves(
    g: &Grid,
    cells: &[CellId],
    settled: &[bool],
    current: &mut Vec<CellId>,
    out: &mut Vec<Vec<CellId>>,
) {
    let r = current.len();
    if r == cells.len() {
        out.push(current.clone());
        return;
    }
    let options: Vec<CellId> = if settled[r] { vec![cells[r]] } else { g.moves(cells[r]).collect() };
    for next in options {
        let clash = (0..r).any(|q| current[q] == next || (current[q] == cells[r] && cells[q] == next));
        if !clash {
            current.push(next);
            extend_moves(g, cells, settled, current, out);
            current.pop();
        }
    }
}

/// Best window cost by enumerating every path of `horizon` steps: one per step that is not a
/// wait on the goal, plus the BFS distance from the last cell. `None` when every path collides.
fn brute_force_window(
    g: &Grid,
    dist: &DistanceTable,
    start: CellId,
    horizon: Time,
    table: &ReservationTable,
) -> Option<u64> {
    fn walk(
        g: &Grid,
        dist: &DistanceTable,
        cell: CellId,
        t: Time,
        horizon: Time,
        table: &ReservationTable,
        cost: u64,
    ) -> Option<u64> {
        if t == horizon {
            let d = dist.get(cell);
            return (d != UNREACHABLE).then_some(cost + u64::from(d));
        }
        let goal = dist.target();
        g.moves(cell)
            .filter(|&n| table.is_vertex_free(t + 1, n) && table.is_move_free(t, cell, n))
            .filter_map(|n| {
                walk(g, dist, n, t + 1, horizon, table, cost + u64::from(!(cell == goal && n == goal)))
            })
            .min()
    }
    walk(g, dist, start, 0, horizon, table, 0)
}

fn window_cost(path: &[Pos], g: &Grid, dist: &DistanceTable) -> u64 {
    let goal = g.pos(dist.target());
    let steps = path.windows(2).filter(|w| !(w[0] == goal && w[1] == goal)).count() as u64;
    steps + u64::from(dist.get(g.index(*path.last().expect("non-empty"))))
}

/// Reservations from random walks of other robots (avoiding the planned robot's start at 0).
fn random_walk_table(g: &Grid, seeds: &[u32], avoid: Pos, horizon: Time) -> ReservationTable {
    let mut table = ReservationTable::new(g);
    let free: Vec<CellId> = (0..g.cell_count()).filter(|&c| g.is_free_id(c) && g.pos(c) != avoid).collect();
    for chunk in seeds.chunks(horizon as usize + 1) {
        let Some(&first) = free.get(chunk[0] as usize % free.len().max(1)) else { continue };
        let mut path = vec![g.pos(first)];
        let mut cell = first;
        for &s in &chunk[1..] {
            let options: Vec<CellId> = g.moves(cell).collect();
            cell = options[s as usize % options.len()];
            path.push(g.pos(cell));
        }
        table.add_path(0, &path);
    }
    table
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn goal_astar_on_an_empty_table_is_bfs(inst in instance(6, 5, 1)) {
        let Some(inst) = inst else { return Ok(()) };
        let g = &inst.grid;
        let dist = DistanceTable::from_target(g, g.index(inst.goals[0]));
        let table = ReservationTable::new(g);
        let path = space_time_astar(g, &dist, inst.starts[0], inst.goals[0], 0, &table, &SearchLimits::default());
        let d = dist.get(g.index(inst.starts[0]));
        match path {
            Some(p) => prop_assert_eq!(p.len() as u32, d + 1),
            None => prop_assert_eq!(d, UNREACHABLE),
        }
    }

    #[test]
    fn window_astar_matches_brute_force(inst in instance(4, 4, 1), seeds in prop::collection::vec(any::<u32>(), 14)) {
        let Some(inst) = inst else { return Ok(()) };
        let g = &inst.grid;
        let horizon: Time = 6;
        let dist = DistanceTable::from_target(g, g.index(inst.goals[0]));
        if dist.get(g.index(inst.starts[0])) == UNREACHABLE {
            return Ok(());
        }
        let table = random_walk_table(g, &seeds, inst.starts[0], horizon);
        let expected = brute_force_window(g, &dist, g.index(inst.starts[0]), horizon, &table);
        let found = space_time_astar_window(g, &dist, inst.starts[0], 0, horizon, &table, &SearchLimits::default());
        match found {
            Some(path) => {
                prop_assert_eq!(path.len(), horizon as usize + 1);
                prop_assert_eq!(path[0], inst.starts[0]);
                for (t, w) in path.windows(2).enumerate() {
                    prop_assert!(w[0].is_step_to(w[1]) && g.is_free(w[1]));
                    prop_assert!(table.is_vertex_free(t as Time + 1, g.index(w[1])));
                    prop_assert!(table.is_move_free(t as Time, g.index(w[0]), g.index(w[1])));
                }
                prop_assert_eq!(Some(window_cost(&path, g, &dist)), expected);
            }
            None => prop_assert_eq!(expected, None),
        }
    }

    #[test]
    fn prioritised_plans_are_valid_when_solved(inst in instance(8, 8, 8)) {
        let Some(inst) = inst else { return Ok(()) };
        for order in [PriorityOrder::Input, PriorityOrder::LongestFirst] {
            let result = prioritized(&inst.grid, &DistanceCache::new(), &inst.starts, &inst.goals, order, &SearchLimits::default());
            if result.solved {
                prop_assert_eq!(violations(&inst.grid, &inst.starts, &inst.goals, &result.paths), Vec::<String>::new());
            } else {
                prop_assert!(result.failed_robot.is_some());
            }
        }
    }
}

/// CBS against exhaustive search on 200 fixed random 4x4 maps with three robots. CBS is complete
/// but its tree can blow up on instances that need long detours, so it may give up on a few;
/// whenever it answers, the answer must be right, and it must answer almost always.
#[test]
fn cbs_matches_brute_force_on_tiny_maps() {
    let mut runner =
        TestRunner::new_with_rng(Config::default(), TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let strategy = instance(4, 4, 3);
    let limits = CbsLimits { max_nodes: 5_000, time_limit: None, ..CbsLimits::default() };
    let (mut solvable, mut gave_up, mut split) = (0, 0, 0);
    for _ in 0..200 {
        let Some(inst) = strategy.new_tree(&mut runner).expect("instance").current() else { continue };
        let expected = brute_force_soc(&inst);
        solvable += usize::from(expected.is_some());
        match cbs(&inst.grid, &DistanceCache::new(), &inst.starts, &inst.goals, &limits) {
            CbsResult::Solved(sol) => {
                assert_eq!(
                    violations(&inst.grid, &inst.starts, &inst.goals, &sol.paths),
                    Vec::<String>::new()
                );
                assert_eq!(Some(sol.soc), expected, "CBS not optimal on {inst:?}");
                split += usize::from(sol.nodes_expanded > 0);
            }
            CbsResult::Infeasible { .. } => assert_eq!(expected, None, "CBS calls {inst:?} infeasible"),
            CbsResult::GaveUp { .. } => gave_up += 1,
        }
    }
    assert!(solvable >= 100, "too few solvable instances ({solvable}) to test anything");
    assert!(split >= 10, "too few instances needed a split ({split})");
    assert!(gave_up * 20 <= solvable, "CBS gave up on {gave_up} of {solvable} solvable instances");
}

#[test]
fn brute_force_knows_the_pocket_answer() {
    // The reference search itself, on the corridor with a middle pocket (optimum 6 + 5).
    let mut grid = Grid::open(5, 2);
    for x in [0, 1, 3, 4] {
        grid.set_free(Pos::new(x, 1), false);
    }
    let inst = Instance {
        grid,
        starts: vec![Pos::new(0, 0), Pos::new(4, 0)],
        goals: vec![Pos::new(4, 0), Pos::new(0, 0)],
    };
    assert_eq!(brute_force_soc(&inst), Some(11));
    let corridor = Instance {
        grid: Grid::open(3, 1),
        starts: vec![Pos::new(0, 0), Pos::new(2, 0)],
        goals: vec![Pos::new(2, 0), Pos::new(0, 0)],
    };
    assert_eq!(brute_force_soc(&corridor), None);
}

/// LaCAM against exhaustive search on the same kind of tiny maps: it solves exactly the
/// solvable instances (it is complete and reports exhausted search spaces), every plan is valid,
/// and no plan beats the optimum. CBS, where it answers, agrees on the optimum.
#[test]
fn lacam_is_complete_on_tiny_maps() {
    let mut runner =
        TestRunner::new_with_rng(Config::default(), TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let strategy = instance(4, 4, 3);
    let limits = LacamLimits { time_limit: None, max_nodes: None, seed: 3, swap: true, rotations: true };
    let cbs_limits = CbsLimits { max_nodes: 5_000, time_limit: None, ..CbsLimits::default() };
    let (mut solvable, mut unsolvable, mut optimal) = (0, 0, 0);
    for _ in 0..200 {
        let Some(inst) = strategy.new_tree(&mut runner).expect("instance").current() else { continue };
        let expected = brute_force_soc(&inst);
        let result = lacam(&inst.grid, &DistanceCache::new(), &inst.starts, &inst.goals, &limits);
        match (&result, expected) {
            (LacamResult::Solved(sol), Some(best)) => {
                solvable += 1;
                assert_eq!(
                    violations(&inst.grid, &inst.starts, &inst.goals, &sol.paths),
                    Vec::<String>::new()
                );
                assert!(sol.soc >= best, "LaCAM beat the optimum on {inst:?}");
                optimal += usize::from(sol.soc == best);
                if let CbsResult::Solved(c) =
                    cbs(&inst.grid, &DistanceCache::new(), &inst.starts, &inst.goals, &cbs_limits)
                {
                    assert!(c.soc <= sol.soc);
                }
            }
            (LacamResult::Unsolvable { .. }, None) => unsolvable += 1,
            (other, expected) => panic!("LaCAM {other:?} but the optimum is {expected:?} on {inst:?}"),
        }
    }
    assert!(solvable >= 100 && unsolvable >= 1, "too few cases: {solvable} solvable, {unsolvable} not");
    assert!(optimal >= solvable / 2, "LaCAM optimal on only {optimal} of {solvable}");
}
