//! One step of the whole fleet: PIBT with lifelong priorities over shared BFS tables.
//!
//! Every tick each robot picks its next cell by PIBT ([`crate::classical::pibt`], with LaCAM3's
//! swap rule), robots ordered by how long their errand has been open, ties broken by a random
//! number fixed per robot. A robot's priority grows every tick until it reaches its errand and
//! drops back to the bottom when it gets its next one: this is PIBT's own rule for iterated
//! goals (Okumura et al., AIJ 2022), under which the oldest errand's robot is never blocked for
//! good, so on a map where every pair of neighbouring cells lies on a cycle every errand is
//! reached in bounded time. A robot with no errand (the stream ran dry) has the lowest
//! priority and only moves out of the way.
//!
//! A step that PIBT cannot complete (possible only with the swap rule) is tried again without
//! it, and failing that every robot waits: a lost tick, never a collision.
//!
//! Under the fleet's rules ([`Rules::NoFollowing`]: no robot enters a cell occupied at the tick
//! before, so a late robot never causes a collision) the step is [`FleetPibt`]'s, which never
//! fails. A robot asked to make way that can neither move nor pass the request on is lifted
//! above its asker until its own errand is done (see [`FleetPibt::donations`]).

use crate::classical::fleet_pibt::FleetPibt;
use crate::classical::pibt::{Adjacency, NONE, Pibt};
use crate::distance::DistanceTable;
use crate::grid::Grid;
use crate::lns::Rules;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::HashMap;
use std::sync::Arc;

/// The per-step planner of a lifelong run.
pub struct StepPlanner {
    adj: Adjacency,
    tie: Vec<f32>,
    rng: Xoshiro256PlusPlus,
    order: Vec<u32>,
    rules: Rules,
    fleet: FleetPibt,
    /// Per robot: priority lifted above its age (donated by a robot it blocked), and the age it
    /// had at the last step (a lower one means a new errand, which ends the donation).
    boost: Vec<u32>,
    last_age: Vec<u32>,
    /// Cells nobody may enter (fleet rules only).
    pub held: Vec<u32>,
    /// Steps PIBT could only complete without the swap rule.
    pub retries: u64,
    /// Steps in which every robot waited because PIBT found no step.
    pub stalls: u64,
    /// Priority donations (fleet rules): a robot asked to make way could not.
    pub donations: u64,
}

impl StepPlanner {
    pub fn new(grid: &Grid, robots: usize, seed: u64, rules: Rules) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6c69_6665_6c6f_6e67);
        let tie = (0..robots).map(|_| rng.random::<f32>()).collect();
        Self::with_ties(grid, tie, rng, rules)
    }

    /// A planner whose robots break priority ties by `tie` (the caller keeps them fixed per
    /// robot) and draw their random choices from `rng`.
    pub fn with_ties(grid: &Grid, tie: Vec<f32>, rng: Xoshiro256PlusPlus, rules: Rules) -> Self {
        let n = tie.len();
        StepPlanner {
            adj: Adjacency::new(grid),
            tie,
            rng,
            order: (0..n as u32).collect(),
            rules,
            fleet: FleetPibt::new(grid.cell_count()),
            boost: vec![0; n],
            last_age: vec![0; n],
            held: Vec::new(),
            retries: 0,
            stalls: 0,
            donations: 0,
        }
    }

    /// Per robot, the priority donated to it on top of its age (see [`FleetPibt::donations`]).
    pub fn boosts(&self) -> &[u32] {
        &self.boost
    }

    /// Start from donations kept from before (the rolling planner carries them across windows).
    pub fn set_boosts(&mut self, boost: Vec<u32>) {
        if boost.len() == self.boost.len() {
            self.boost = boost;
        }
    }

    /// The fleet's next cells from `from`. `goals[r]` is robot r's target cell, `dist[r]` the
    /// BFS table to it, and `age[r]` its priority (ticks its errand has been open; 0 for a
    /// robot without one).
    pub fn step(
        &mut self,
        grid: &Grid,
        from: &[u32],
        goals: &[u32],
        dist: &[Arc<DistanceTable>],
        age: &[u32],
    ) -> Vec<u32> {
        for (r, (b, last)) in self.boost.iter_mut().zip(&mut self.last_age).enumerate() {
            if age[r] < *last {
                *b = 0;
            }
            *last = age[r];
        }
        let key: Vec<u32> = age.iter().zip(&self.boost).map(|(&a, &b)| a.saturating_add(b)).collect();
        let tie = &self.tie;
        self.order.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            key[b].cmp(&key[a]).then(tie[b].total_cmp(&tie[a])).then(a.cmp(&b))
        });
        if self.rules == Rules::NoFollowing {
            let mut to = vec![NONE; from.len()];
            self.fleet.step(&self.adj, dist, from, &self.held, &self.order, &mut self.rng, &mut to);
            for &(blocker, asker) in &self.fleet.donations {
                let (j, i) = (blocker as usize, asker as usize);
                let above = key[i].saturating_add(1).saturating_sub(age[j]);
                self.boost[j] = self.boost[j].max(above);
                self.donations += 1;
            }
            return to;
        }
        let mut pibt = Pibt::new(grid, &self.adj, dist, goals);
        let mut to = vec![NONE; from.len()];
        if pibt.step(from, &mut to, &self.order, &mut self.rng) {
            return to;
        }
        pibt.swap = false;
        to.fill(NONE);
        if pibt.step(from, &mut to, &self.order, &mut self.rng) {
            self.retries += 1;
            return to;
        }
        self.stalls += 1;
        from.to_vec()
    }
}

/// BFS tables to the cells robots are heading for, shared between robots with the same target
/// and dropped once no robot needs them (a long run visits most cells of the map).
#[derive(Default)]
pub struct Tables {
    by_cell: HashMap<u32, Arc<DistanceTable>>,
}

impl Tables {
    /// The table to `cell`, computed on first use.
    pub fn to(&mut self, grid: &Grid, cell: u32) -> Arc<DistanceTable> {
        self.by_cell
            .entry(cell)
            .or_insert_with(|| Arc::new(DistanceTable::from_target(grid, cell as usize)))
            .clone()
    }

    /// Forget the tables nobody else holds.
    pub fn evict_unused(&mut self) {
        self.by_cell.retain(|_, t| Arc::strong_count(t) > 1);
    }

    pub fn len(&self) -> usize {
        self.by_cell.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_cell.is_empty()
    }
}
