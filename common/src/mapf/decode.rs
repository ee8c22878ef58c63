//! Reading robots' paths back from a 0/1 sample; a broken one-hot is resolved by continuity.

use super::encode::EncodedWindow;
use crate::grid::{CellId, Grid};

/// Paths (`W + 1` cells, step 0 the start) for every robot of `window`. Where a step has several
/// cells set, the one continuing from the previous step (and, if possible, into the next) wins;
/// where it has none, a kept cell bridging the neighbours is used, else the robot waits. The
/// result may still be invalid (a jump or a collision): the caller validates it.
pub fn decode_paths(window: &EncodedWindow, grid: &Grid, starts: &[CellId], x: &[u8]) -> Vec<Vec<CellId>> {
    window.index.iter().zip(starts).map(|(layers, &start)| decode_robot(layers, grid, start, x)).collect()
}

fn decode_robot(layers: &[Vec<(CellId, usize)>], grid: &Grid, start: CellId, x: &[u8]) -> Vec<CellId> {
    let chosen: Vec<Vec<CellId>> =
        layers.iter().map(|l| l.iter().filter(|&&(_, v)| x[v] != 0).map(|&(c, _)| c).collect()).collect();
    let mut path = vec![start];
    for t in 1..layers.len() {
        let prev = path[t - 1];
        let step = |c: &CellId| grid.pos(prev).is_step_to(grid.pos(*c));
        let leads_on = |c: &CellId| {
            chosen.get(t + 1).is_none_or(|next| {
                next.is_empty() || next.iter().any(|n| grid.pos(*c).is_step_to(grid.pos(*n)))
            })
        };
        let kept: Vec<CellId> = layers[t].iter().map(|&(c, _)| c).collect();
        let pick = chosen[t]
            .iter()
            .find(|c| step(c) && leads_on(c))
            .or_else(|| chosen[t].iter().find(|c| step(c)))
            .or_else(|| {
                kept.iter().find(|c| step(c) && leads_on(c) && !chosen.get(t + 1).is_none_or(Vec::is_empty))
            })
            .copied()
            .or_else(|| kept.contains(&prev).then_some(prev))
            .or_else(|| chosen[t].first().copied())
            .unwrap_or(prev);
        path.push(pick);
    }
    path
}
