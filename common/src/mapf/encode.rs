//! One QUBO for a set of robots' window domains: variables, hard penalties, objective.
//!
//! Variables: `x[r,t,c]` for every kept `(t, c)` of robot `r`, `t >= 1` (step 0 is the fixed
//! start), then auxiliary move variables `y = x[r,t,a] * x[r,t+1,b]` for the swap constraint.
//!
//! Hard terms (weight `P`, zero exactly on valid joint plans):
//! - one-hot `2P (1 - sum_c x[r,t,c])^2` per robot and step,
//! - adjacency `P x[r,t,a] (1 - sum_{b in moves(a)} x[r,t+1,b])` (sparse: only real moves are
//!   coupled). Together with the doubled one-hot weight the sum of both is at least `P` on any
//!   state that breaks one of them (see docs/qubo.md for the argument),
//! - vertex `P x[r1,t,c] x[r2,t,c]`,
//! - swap: for each pair of opposite moves `r1: a -> b`, `r2: b -> a` at the same step, a
//!   Rosenberg penalty `P (3y + x1 x2 - 2 x1 y - 2 x2 y)` ties each move variable to its product,
//!   and `P y z` forbids both. At step 0 the start is fixed, so the move variable is `x[r,1,b]`.
//!
//! Soft terms: per step not at the goal `step_cost`, at the last step `cost_to_go * dist(c, goal)`,
//! plus the paper's optional terms. Linear soft costs are shifted per layer so the cheapest kept
//! cell costs 0 (the shift goes into the offset, so a valid plan's energy is its true cost).
//! `P` is derived so that any broken hard constraint costs more than the soft terms can save.

use super::domain::RobotDomain;
use super::penalties::{HardWeights, Penalties};
use crate::distance::DistanceTable;
use crate::grid::{CellId, Grid};
use crate::qubo::{Qubo, QuboBuilder};
use std::collections::HashMap;

/// One robot as the encoder sees it.
#[derive(Clone, Copy, Debug)]
pub struct EncodeRobot<'a> {
    pub domain: &'a RobotDomain,
    pub to_goal: &'a DistanceTable,
    /// Cells visited in earlier windows (softened backtracking; only the paper's terms use it).
    pub history: &'a [CellId],
    /// Extra cost per step off the goal (a robot that has arrived loses its arrival time when
    /// pushed away: in sum of costs that is worth the time it has been parked).
    pub off_goal_cost: f64,
}

/// What a variable stands for.
#[derive(Copy, Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub enum VarKind {
    /// Robot at `cell` at step `t`.
    Position,
    /// Robot moves from `cell` at step `t` to `to` at step `t + 1` (swap auxiliary).
    Move { to: CellId },
}

/// Meaning of one QUBO variable; `robot` indexes the encoder's robot slice.
#[derive(Copy, Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct VarInfo {
    pub robot: usize,
    pub t: usize,
    pub cell: CellId,
    pub kind: VarKind,
}

/// An encoded window: the model, what each variable means, and the weights used.
#[derive(Clone, Debug)]
pub struct EncodedWindow {
    pub qubo: Qubo,
    pub vars: Vec<VarInfo>,
    /// `index[r][t]`: `(cell, var)` sorted by cell, for `t >= 1` (`index[r][0]` is empty).
    pub index: Vec<Vec<Vec<(CellId, usize)>>>,
    pub position_vars: usize,
    pub aux_vars: usize,
    /// The hard weight `P` (for fixed weights: the collision weight).
    pub hard_weight: f64,
    /// Coefficient scale applied by normalisation (1 when none).
    pub scale: f64,
    /// The warm-start paths as a state, when they fit the domains.
    pub warm_state: Option<Vec<u8>>,
}

impl EncodedWindow {
    /// Variable of robot `r` at `(t, c)`, if kept.
    pub fn var(&self, r: usize, t: usize, c: CellId) -> Option<usize> {
        let layer = self.index.get(r)?.get(t)?;
        layer.binary_search_by_key(&c, |&(cell, _)| cell).ok().map(|i| layer[i].1)
    }

    /// A 0/1 state for paths (`paths[r][t]` cells); `None` when a cell is outside the domain.
    pub fn state_of(&self, paths: &[Vec<CellId>]) -> Option<Vec<u8>> {
        let mut x = vec![0u8; self.vars.len()];
        for (r, path) in paths.iter().enumerate() {
            for t in 1..self.index.get(r)?.len() {
                x[self.var(r, t, *path.get(t)?)?] = 1;
            }
        }
        for (i, v) in self.vars.iter().enumerate() {
            if let VarKind::Move { to } = v.kind {
                let path = &paths[v.robot];
                x[i] = u8::from(path[v.t] == v.cell && path[v.t + 1] == to);
            }
        }
        Some(x)
    }
}

/// Linear and quadratic terms gathered before the hard weight is known.
#[derive(Default)]
struct Terms {
    linear: Vec<f64>,
    quad: Vec<(usize, usize, f64)>,
    offset: f64,
}

impl Terms {
    fn energy(&self, x: &[u8]) -> f64 {
        let lin: f64 = self.linear.iter().zip(x).filter(|(_, xi)| **xi != 0).map(|(h, _)| h).sum();
        let quad: f64 = self.quad.iter().filter(|(i, j, _)| x[*i] != 0 && x[*j] != 0).map(|t| t.2).sum();
        self.offset + lin + quad
    }

    /// Lowest energy any 0/1 state can reach, bounded below term by term.
    fn lower_bound(&self) -> f64 {
        let neg_lin: f64 = self.linear.iter().filter(|v| **v < 0.0).sum();
        let neg_quad: f64 = self.quad.iter().filter(|t| t.2 < 0.0).map(|t| t.2).sum();
        self.offset + neg_lin + neg_quad
    }
}

/// Encode robots' domains into one QUBO. `forbidden(t, a, b)` removes the move `a -> b` between
/// steps `t` and `t + 1` (single-robot mode uses it for other robots' moves); `warm[r]` (cells,
/// one per step) is a known valid plan used for the hard weight and as a solver start.
pub fn encode_window(
    grid: &Grid,
    robots: &[EncodeRobot],
    penalties: &Penalties,
    forbidden: &dyn Fn(usize, CellId, CellId) -> bool,
    warm: Option<&[Vec<CellId>]>,
) -> EncodedWindow {
    let (mut vars, index) = position_variables(robots);
    let position_vars = vars.len();
    let soft = soft_terms(grid, robots, penalties, &vars, &index);
    let swaps =
        if penalties.swap { swap_pairs(grid, robots, &index, forbidden, &mut vars) } else { Vec::new() };
    let mut window = EncodedWindow {
        qubo: QuboBuilder::new(0).build(),
        aux_vars: vars.len() - position_vars,
        vars,
        index,
        position_vars,
        hard_weight: 0.0,
        scale: 1.0,
        warm_state: None,
    };
    window.warm_state = warm.and_then(|w| window.state_of(w));
    let (hot, adj, crash) = hard_weights(penalties, &soft, robots, window.warm_state.as_deref());
    window.hard_weight = crash;
    let mut terms = soft;
    terms.linear.resize(window.vars.len(), 0.0);
    add_one_hot(&mut terms, &window.index, hot);
    add_adjacency(&mut terms, grid, robots, &window.index, forbidden, adj);
    add_vertex(&mut terms, &window, crash);
    add_swaps(&mut terms, &swaps, crash);
    window.scale = normalisation(&terms, penalties.scale);
    window.qubo = build(&terms, window.scale);
    window
}

/// `index[r][t]`: the `(cell, var)` pairs of robot `r` at step `t`.
type VarIndex = Vec<Vec<Vec<(CellId, usize)>>>;

fn position_variables(robots: &[EncodeRobot]) -> (Vec<VarInfo>, VarIndex) {
    let mut vars = Vec::new();
    let mut index = Vec::with_capacity(robots.len());
    for (r, robot) in robots.iter().enumerate() {
        let mut layers = vec![Vec::new()];
        for (t, layer) in robot.domain.layers.iter().enumerate().skip(1) {
            let mut l = Vec::with_capacity(layer.len());
            for &cell in layer {
                l.push((cell, vars.len()));
                vars.push(VarInfo { robot: r, t, cell, kind: VarKind::Position });
            }
            layers.push(l);
        }
        index.push(layers);
    }
    (vars, index)
}

/// Objective terms, linear costs shifted so each layer's cheapest cell costs 0.
fn soft_terms(
    grid: &Grid,
    robots: &[EncodeRobot],
    p: &Penalties,
    vars: &[VarInfo],
    index: &[Vec<Vec<(CellId, usize)>>],
) -> Terms {
    let mut terms = Terms { linear: vec![0.0; vars.len()], ..Terms::default() };
    for (r, robot) in robots.iter().enumerate() {
        let w = robot.domain.layers.len() - 1;
        let goal = robot.domain.goal;
        let goal_pos = grid.pos(goal);
        let start_pos = grid.pos(robot.domain.start);
        let goal_in_reach = (robot.to_goal.get(robot.domain.start) as usize) <= w;
        for t in 1..=w {
            let frac = t as f64 / w as f64;
            for &(cell, v) in &index[r][t] {
                let at_goal = cell == goal;
                let mut h = if at_goal { 0.0 } else { p.step_cost + robot.off_goal_cost };
                if t == w {
                    h += p.cost_to_go * f64::from(robot.to_goal.get(cell));
                }
                if at_goal {
                    h -= p.k_goal * (1.0 + frac);
                    h += p.k_lock * f64::from(u8::from(t < w));
                    if (t as u32) < start_pos.manhattan(goal_pos) {
                        h += p.k_tp;
                    }
                } else if robot.history.contains(&cell) {
                    h += p.k_bt * p.bt_history_factor;
                }
                if !goal_in_reach && p.k_goal_approx != 0.0 {
                    let pos = grid.pos(cell);
                    let blocked_around = 4 - grid.neighbors(cell).count();
                    let field = f64::from(pos.manhattan(goal_pos)) + p.potential * blocked_around as f64;
                    h += p.k_goal_approx * frac * field;
                }
                terms.linear[v] += h;
            }
            if t < w && p.k_lock != 0.0 {
                let (here, next) = (&index[r][t], &index[r][t + 1]);
                if let (Some(a), Some(b)) = (find(here, goal), find(next, goal)) {
                    terms.quad.push((a, b, -p.k_lock));
                }
            }
            shift_layer(&mut terms, &index[r][t]);
        }
        if p.k_bt != 0.0 {
            add_backtracking(&mut terms, &index[r], goal, p.k_bt);
        }
    }
    terms
}

fn find(layer: &[(CellId, usize)], c: CellId) -> Option<usize> {
    layer.binary_search_by_key(&c, |&(cell, _)| cell).ok().map(|i| layer[i].1)
}

fn shift_layer(terms: &mut Terms, layer: &[(CellId, usize)]) {
    let min = layer.iter().map(|&(_, v)| terms.linear[v]).fold(f64::INFINITY, f64::min);
    if min.is_finite() && min != 0.0 {
        for &(_, v) in layer {
            terms.linear[v] -= min;
        }
        terms.offset += min;
    }
}

fn add_backtracking(terms: &mut Terms, layers: &[Vec<(CellId, usize)>], goal: CellId, k_bt: f64) {
    let mut by_cell: HashMap<CellId, Vec<usize>> = HashMap::new();
    for layer in layers.iter().skip(1) {
        for &(cell, v) in layer {
            if cell != goal {
                by_cell.entry(cell).or_default().push(v);
            }
        }
    }
    let mut cells: Vec<_> = by_cell.into_iter().collect();
    cells.sort_unstable_by_key(|(c, _)| *c);
    for (_, visits) in cells {
        for (i, &a) in visits.iter().enumerate() {
            for &b in &visits[i + 1..] {
                terms.quad.push((a, b, k_bt));
            }
        }
    }
}

/// Opposite move pairs `(y, z)` as variable indices, creating move variables where needed.
fn swap_pairs(
    grid: &Grid,
    robots: &[EncodeRobot],
    index: &[Vec<Vec<(CellId, usize)>>],
    forbidden: &dyn Fn(usize, CellId, CellId) -> bool,
    vars: &mut Vec<VarInfo>,
) -> Vec<SwapPair> {
    if robots.len() < 2 {
        return Vec::new();
    }
    // every real move (t, from, to, robot)
    let mut moves: Vec<(usize, CellId, CellId, usize)> = Vec::new();
    for (r, robot) in robots.iter().enumerate() {
        let layers = &robot.domain.layers;
        for t in 0..layers.len() - 1 {
            for &a in &layers[t] {
                for b in grid.neighbors(a) {
                    if layers[t + 1].binary_search(&b).is_ok() && !forbidden(t, a, b) {
                        moves.push((t, a, b, r));
                    }
                }
            }
        }
    }
    moves.sort_unstable();
    let mut aux: HashMap<(usize, usize, CellId, CellId), MoveVar> = HashMap::new();
    let mut pairs = Vec::new();
    for &(t, a, b, r1) in &moves {
        if a > b {
            continue; // each unordered pair of opposite moves once, from its smaller cell
        }
        let lo = moves.partition_point(|m| (m.0, m.1, m.2) < (t, b, a));
        for &(_, _, _, r2) in moves[lo..].iter().take_while(|m| (m.0, m.1, m.2) == (t, b, a)) {
            if r2 == r1 {
                continue;
            }
            let y = move_var(&mut aux, vars, index, (r1, t, a, b));
            let z = move_var(&mut aux, vars, index, (r2, t, b, a));
            pairs.push(SwapPair { y, z });
        }
    }
    pairs
}

/// A move variable and, for auxiliaries, the two position variables it stands for.
#[derive(Copy, Clone, Debug)]
struct MoveVar {
    var: usize,
    product_of: Option<(usize, usize)>,
}

#[derive(Copy, Clone, Debug)]
struct SwapPair {
    y: MoveVar,
    z: MoveVar,
}

fn move_var(
    aux: &mut HashMap<(usize, usize, CellId, CellId), MoveVar>,
    vars: &mut Vec<VarInfo>,
    index: &[Vec<Vec<(CellId, usize)>>],
    (r, t, a, b): (usize, usize, CellId, CellId),
) -> MoveVar {
    let next = find(&index[r][t + 1], b).unwrap_or(usize::MAX);
    if t == 0 {
        return MoveVar { var: next, product_of: None };
    }
    *aux.entry((r, t, a, b)).or_insert_with(|| {
        let here = find(&index[r][t], a).unwrap_or(usize::MAX);
        vars.push(VarInfo { robot: r, t, cell: a, kind: VarKind::Move { to: b } });
        MoveVar { var: vars.len() - 1, product_of: Some((here, next)) }
    })
}

/// `(one-hot, adjacency, collision)` weights.
fn hard_weights(p: &Penalties, soft: &Terms, robots: &[EncodeRobot], warm: Option<&[u8]>) -> (f64, f64, f64) {
    match p.hard {
        HardWeights::Fixed { hot, adj, crash } => (hot, adj, crash),
        HardWeights::Derived { margin, factor } => {
            let valid_bound = match warm {
                Some(x) => soft.energy(x),
                None => valid_soft_upper_bound(soft, robots),
            };
            let w = factor * (margin + (valid_bound - soft.lower_bound()).max(0.0));
            (2.0 * w, w, w)
        }
    }
}

/// The most soft energy any valid plan can have: the dearest cell of every layer plus every
/// positive quadratic term.
fn valid_soft_upper_bound(soft: &Terms, robots: &[EncodeRobot]) -> f64 {
    let mut v = 0;
    let mut bound = soft.offset;
    for robot in robots {
        for layer in robot.domain.layers.iter().skip(1) {
            let worst = soft.linear[v..v + layer.len()].iter().copied().fold(0.0, f64::max);
            bound += worst;
            v += layer.len();
        }
    }
    bound + soft.quad.iter().filter(|t| t.2 > 0.0).map(|t| t.2).sum::<f64>()
}

fn add_one_hot(terms: &mut Terms, index: &[Vec<Vec<(CellId, usize)>>], w: f64) {
    for layers in index {
        for layer in layers.iter().skip(1) {
            terms.offset += w;
            for (i, &(_, a)) in layer.iter().enumerate() {
                terms.linear[a] -= w;
                for &(_, b) in &layer[i + 1..] {
                    terms.quad.push((a, b, 2.0 * w));
                }
            }
        }
    }
}

fn add_adjacency(
    terms: &mut Terms,
    grid: &Grid,
    robots: &[EncodeRobot],
    index: &[Vec<Vec<(CellId, usize)>>],
    forbidden: &dyn Fn(usize, CellId, CellId) -> bool,
    w: f64,
) {
    for (r, robot) in robots.iter().enumerate() {
        let layers = &index[r];
        let steps = robot.domain.layers.len() - 1;
        // step 0 -> 1: the start is fixed at 1
        let start = robot.domain.start;
        terms.offset += w;
        for n in grid.moves(start) {
            if let Some(b) = find(&layers[1], n).filter(|_| n == start || !forbidden(0, start, n)) {
                terms.linear[b] -= w;
            }
        }
        for t in 1..steps {
            for &(a_cell, a) in &layers[t] {
                terms.linear[a] += w;
                for n in grid.moves(a_cell) {
                    if n != a_cell && forbidden(t, a_cell, n) {
                        continue;
                    }
                    if let Some(b) = find(&layers[t + 1], n) {
                        terms.quad.push((a, b, -w));
                    }
                }
            }
        }
    }
}

fn add_vertex(terms: &mut Terms, window: &EncodedWindow, w: f64) {
    if window.index.len() < 2 {
        return;
    }
    let mut cells: Vec<(usize, CellId, usize, usize)> = window.vars[..window.position_vars]
        .iter()
        .enumerate()
        .map(|(v, info)| (info.t, info.cell, info.robot, v))
        .collect();
    cells.sort_unstable();
    for group in cells.chunk_by(|a, b| (a.0, a.1) == (b.0, b.1)) {
        for (i, a) in group.iter().enumerate() {
            for b in &group[i + 1..] {
                terms.quad.push((a.3, b.3, w));
            }
        }
    }
}

fn add_swaps(terms: &mut Terms, pairs: &[SwapPair], w: f64) {
    let mut tied = std::collections::HashSet::new();
    for pair in pairs {
        for m in [pair.y, pair.z] {
            if let Some((x1, x2)) = m.product_of
                && tied.insert(m.var)
            {
                // Rosenberg: w (3y + x1 x2 - 2 x1 y - 2 x2 y), zero iff y == x1 x2
                terms.linear[m.var] += 3.0 * w;
                terms.quad.push((x1, x2, w));
                terms.quad.push((x1, m.var, -2.0 * w));
                terms.quad.push((x2, m.var, -2.0 * w));
            }
        }
        terms.quad.push((pair.y.var, pair.z.var, w));
    }
}

fn normalisation(terms: &Terms, scale: Option<f64>) -> f64 {
    let Some(target) = scale else { return 1.0 };
    let max = terms.linear.iter().chain(terms.quad.iter().map(|t| &t.2)).fold(0.0f64, |m, v| m.max(v.abs()));
    if max > 0.0 { target / max } else { 1.0 }
}

fn build(terms: &Terms, scale: f64) -> Qubo {
    let mut b = QuboBuilder::new(terms.linear.len());
    for (i, &h) in terms.linear.iter().enumerate() {
        if h != 0.0 {
            b.add_linear(i, h * scale);
        }
    }
    for &(i, j, v) in &terms.quad {
        b.add_quadratic(i, j, v * scale);
    }
    b.add_offset(terms.offset * scale);
    b.build()
}
