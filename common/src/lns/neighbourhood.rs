//! Neighbourhoods of large-neighbourhood search (after MAPF-LNS, Li et al. 2021, and MAPF-LNS2,
//! 2022): which robots to free in one iteration, and the adaptive choice among the rules.
//!
//! - **random walk** around the most delayed robot: walk in space-time from a point of its path
//!   towards its goal and collect the robots met on the way (they are what delays it);
//! - **intersection**: robots that pass through the cells around a random junction of the map;
//! - **random**: robots drawn uniformly.
//!
//! The rule is drawn with probability proportional to its weight (and uniformly in a share of
//! the draws, so that no rule is locked out by an unlucky start); a rule's weight follows the
//! sum-of-costs gain per freed robot it produced (exponential smoothing), as in adaptive LNS.

use super::table::PathTable;
use crate::classical::pibt::{Adjacency, NONE};
use crate::distance::DistanceTable;
use rand::Rng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::{HashSet, VecDeque};
use std::sync::Arc;

/// A neighbourhood rule.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Rule {
    RandomWalk,
    Intersection,
    Random,
}

pub const RULES: [Rule; 3] = [Rule::RandomWalk, Rule::Intersection, Rule::Random];

/// Weights of an adaptive choice among a few arms (the rules, or the group sizes).
#[derive(Clone, Debug)]
pub struct Adaptive {
    weights: Vec<f64>,
    /// Smoothing factor of the weight update.
    pub reaction: f64,
    /// Share of picks drawn uniformly, so that an arm that was unlucky early is tried again.
    pub explore: f64,
}

impl Default for Adaptive {
    fn default() -> Self {
        Adaptive::new(RULES.len())
    }
}

impl Adaptive {
    /// `arms` equal weights.
    pub fn new(arms: usize) -> Self {
        Adaptive { weights: vec![1.0; arms.max(1)], reaction: 0.1, explore: 0.2 }
    }

    pub fn pick(&self, rng: &mut Xoshiro256PlusPlus) -> usize {
        if rng.random::<f64>() < self.explore {
            return rng.random_range(0..self.weights.len());
        }
        let total: f64 = self.weights.iter().sum();
        let mut x = rng.random::<f64>() * total;
        for (i, w) in self.weights.iter().enumerate() {
            if x < *w {
                return i;
            }
            x -= w;
        }
        self.weights.len() - 1
    }

    /// Record the reward (e.g. removed sum of costs, 0 when rejected) of arm `i`.
    pub fn update(&mut self, i: usize, reward: f64) {
        let w = &mut self.weights[i];
        *w = (self.reaction * reward + (1.0 - self.reaction) * *w).max(0.01);
    }

    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
}

/// What the rules look at.
pub struct Context<'a> {
    pub adj: &'a Adjacency,
    pub table: &'a PathTable,
    pub paths: &'a [Vec<u32>],
    pub dist: &'a [Arc<DistanceTable>],
    /// Cells with three or more free neighbours.
    pub junctions: &'a [u32],
}

/// Pick up to `size` robots with `rule`; `tabu` holds robots recently used as walk centres.
pub fn select(
    rule: Rule,
    ctx: &Context,
    size: usize,
    tabu: &mut HashSet<usize>,
    rng: &mut Xoshiro256PlusPlus,
) -> Vec<usize> {
    let n = ctx.paths.len();
    let size = size.min(n);
    let group = match rule {
        Rule::RandomWalk => random_walk(ctx, size, tabu, rng),
        Rule::Intersection => intersection(ctx, size, rng),
        Rule::Random => Vec::new(),
    };
    if group.len() >= 2.min(n) {
        return group;
    }
    let mut all: Vec<usize> = (0..n).collect();
    all.shuffle(rng);
    all.truncate(size);
    all
}

fn delay(ctx: &Context, r: usize) -> u64 {
    let path = &ctx.paths[r];
    let lb = ctx.dist[r].get(path[0] as usize) as u64;
    (path.len() as u64 - 1).saturating_sub(lb)
}

fn random_walk(
    ctx: &Context,
    size: usize,
    tabu: &mut HashSet<usize>,
    rng: &mut Xoshiro256PlusPlus,
) -> Vec<usize> {
    let n = ctx.paths.len();
    let mut centre = None;
    let mut best = 0;
    for r in 0..n {
        let d = delay(ctx, r);
        if d > best && !tabu.contains(&r) {
            best = d;
            centre = Some(r);
        }
    }
    let Some(a) = centre else {
        tabu.clear();
        return Vec::new();
    };
    tabu.insert(a);
    if tabu.len() * 2 > n {
        tabu.clear();
    }
    let mut group = vec![a];
    let mut seen: HashSet<usize> = HashSet::from([a]);
    let path = &ctx.paths[a];
    let dist = &ctx.dist[a];
    for _ in 0..10 {
        if group.len() >= size {
            break;
        }
        let t0 = rng.random_range(0..path.len());
        let (mut cell, mut t) = (path[t0], t0 as u32);
        // walk while a shorter arrival than the current one is still possible
        while group.len() < size && (t as u64 + dist.get(cell as usize) as u64) < path.len() as u64 - 1 {
            let around = ctx.adj.of(cell);
            let k = rng.random_range(0..=around.len());
            let next = if k < around.len() { around[k] } else { cell };
            t += 1;
            cell = next;
            let who = ctx.table.at(cell, t);
            if who != NONE && who as usize != a && seen.insert(who as usize) {
                group.push(who as usize);
            }
        }
    }
    group
}

fn intersection(ctx: &Context, size: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<usize> {
    let Some(&start) = ctx.junctions.get(rng.random_range(0..ctx.junctions.len().max(1))) else {
        return Vec::new();
    };
    let mut group = Vec::new();
    let mut seen_robots = HashSet::new();
    let mut seen_cells = HashSet::from([start]);
    let mut queue = VecDeque::from([start]);
    let mut visited = 0usize;
    while let Some(c) = queue.pop_front() {
        visited += 1;
        if visited > 4 * size + 64 {
            break;
        }
        let mut here: Vec<u32> = ctx.table.visitors(c).filter(|r| !seen_robots.contains(r)).collect();
        here.dedup();
        here.shuffle(rng);
        for r in here {
            if seen_robots.insert(r) {
                group.push(r as usize);
                if group.len() >= size {
                    return group;
                }
            }
        }
        for &nb in ctx.adj.of(c) {
            if seen_cells.insert(nb) {
                queue.push_back(nb);
            }
        }
    }
    group
}
