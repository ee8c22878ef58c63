//! Lifelong seeds: which seeds run as a lifelong fleet, and the errand stream their
//! coordinators hand out (a seeded stream of random free cells the robots can reach).
//!
//! The draw comes from a generator of its own, so a seed that is not lifelong runs as it did
//! before lifelong seeds came in, and a lifelong seed's map, network and faults are those of
//! its classic run. Every coordinator of a seed (a restarted one, a second one beside the
//! first) gets the same stream, so errand `k` is the same cell whoever hands it out, as the
//! coordinator's errand book expects.

use qfleet_common::grid::{Grid, Pos};
use qfleet_common::lifelong::{self, tasks::TaskStream};
use qfleet_coordinator::serve::errands::Errands;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// The share of seeds that run as a lifelong fleet.
const SHARE: f64 = 0.25;

/// Ticks a lifelong seed runs past its last fault: its settle bound, within which every errand
/// handed out before the last fault must be done. Routes on these small maps (at most 8x8)
/// are short, so this is several times an errand's route, and it keeps a lifelong seed short
/// enough for CI to run hundreds of them in a debug build.
pub const LIFELONG_SETTLE_TICKS: u64 = 50;

/// A lifelong seed's errands.
#[derive(Clone, Debug)]
pub struct Lifelong {
    /// Seeds the task stream.
    stream_seed: u64,
    /// The free cells the robots can reach.
    region: Vec<bool>,
}

impl Lifelong {
    /// Whether `seed` runs as a lifelong fleet of `starts` on `grid`, and its errands: one seed
    /// in four, when the robots share one connected part of the map (errands are cells every
    /// robot can reach).
    pub fn random(seed: u64, grid: &Grid, starts: &[Pos]) -> Option<Self> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6c69_6665_6c6f_6e67);
        if !rng.random_bool(SHARE) {
            return None;
        }
        let region = lifelong::region(grid, starts).ok()?;
        Some(Lifelong { stream_seed: rng.random(), region })
    }

    /// The errand book a coordinator of this seed starts with.
    pub fn errands(&self, grid: &Grid) -> Errands {
        Errands::new(TaskStream::random(grid, &self.region, self.stream_seed))
    }
}
