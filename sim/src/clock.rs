//! The nodes' clocks: each node reads its own clock, off the true (simulated) time by a fixed
//! offset and drifting from it at a fixed rate, as machines without a shared time source do.
//! The machines only ever see their node's local time; the event queue runs on true time.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Duration;

/// The largest clock offset drawn, each way: far beyond what NTP leaves, close to what a fleet
/// of machines that never synced shows in a day.
pub const MAX_OFFSET_MS: i64 = 2_000;
/// The largest drift drawn, each way, in parts per million (a cheap crystal runs 20-100 ppm
/// off; more stresses the tick clocks' re-syncing).
pub const MAX_DRIFT_PPM: i64 = 500;

/// One node's clock, against the true time since `origin`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeClock {
    pub offset_us: i64,
    pub drift_ppm: i64,
}

impl NodeClock {
    /// A clock that reads the true time.
    pub const TRUE: NodeClock = NodeClock { offset_us: 0, drift_ppm: 0 };

    /// True when this clock is off the true time at all.
    pub fn skewed(&self) -> bool {
        *self != Self::TRUE
    }

    /// What this clock reads at true time `t` (both since the unix epoch; the drift counts from
    /// `origin`).
    pub fn local(&self, origin: Duration, t: Duration) -> Duration {
        if !self.skewed() {
            return t;
        }
        let since = t.as_micros() as i64 - origin.as_micros() as i64;
        let local = origin.as_micros() as i64 + since + self.offset_us + since * self.drift_ppm / 1_000_000;
        Duration::from_micros(local.max(0) as u64)
    }

    /// The first true time at which this clock reads `local` or more (the inverse of
    /// [`NodeClock::local`], rounded up so a wake-up is never early by its own clock).
    pub fn true_time(&self, origin: Duration, local: Duration) -> Duration {
        if !self.skewed() {
            return local;
        }
        let since_local = local.as_micros() as i64 - origin.as_micros() as i64 - self.offset_us;
        let rate = 1_000_000 + self.drift_ppm;
        let since = (since_local * 1_000_000).div_euclid(rate);
        let mut t = Duration::from_micros((origin.as_micros() as i64 + since).max(0) as u64);
        while self.local(origin, t) < local {
            t += Duration::from_micros(1);
        }
        t
    }
}

/// Every node's clock of a seed: the true time for every node on most seeds; on the others,
/// each node's offset and drift drawn at random (and now and then one node's offset at the
/// extreme), from a generator of their own so the seed's other draws stay those of a run with
/// true clocks. `QFLEET_SIM_CLOCKS=true` gives every node the true time on every seed.
#[derive(Clone, Debug)]
pub struct Clocks {
    /// The coordinator's, and a second coordinator's if one is started (it runs on another
    /// machine).
    pub coordinators: [NodeClock; 2],
    pub agents: Vec<NodeClock>,
}

impl Clocks {
    pub fn exact(agents: usize) -> Self {
        Clocks { coordinators: [NodeClock::TRUE; 2], agents: vec![NodeClock::TRUE; agents] }
    }

    pub fn random(seed: u64, agents: usize) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x636c_6f63_6b73_2121);
        if rng.random_bool(0.5) || std::env::var_os("QFLEET_SIM_CLOCKS").is_some_and(|v| v == "true") {
            return Self::exact(agents);
        }
        let max_offset_us = if rng.random_bool(0.2) { MAX_OFFSET_MS * 1000 } else { 50_000 };
        let mut draw = || NodeClock {
            offset_us: rng.random_range(-max_offset_us..=max_offset_us),
            drift_ppm: rng.random_range(-MAX_DRIFT_PPM..=MAX_DRIFT_PPM),
        };
        let coordinator = draw();
        let agents = (0..agents).map(|_| draw()).collect();
        Clocks { coordinators: [coordinator, draw()], agents }
    }

    /// Coordinator `k`'s clock.
    pub fn coordinator(&self, k: usize) -> NodeClock {
        self.coordinators.get(k).copied().unwrap_or(NodeClock::TRUE)
    }

    /// How many nodes' clocks are off the true time: the first coordinator's and the agents'.
    pub fn skewed(&self) -> usize {
        usize::from(self.coordinators[0].skewed()) + self.agents.iter().filter(|c| c.skewed()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn true_time_inverts_local_time() {
        let origin = Duration::from_millis(1_700_000_000_000);
        for clock in [
            NodeClock { offset_us: 1_234_567, drift_ppm: 500 },
            NodeClock { offset_us: -2_000_000, drift_ppm: -500 },
            NodeClock { offset_us: 7, drift_ppm: 0 },
        ] {
            for since_ms in [0u64, 1, 99, 100, 12_345, 600_000] {
                let t = origin + Duration::from_millis(since_ms);
                let local = clock.local(origin, t);
                assert_ne!(local, t, "{clock:?} reads the true time");
                let back = clock.true_time(origin, local);
                assert!(clock.local(origin, back) >= local && back <= t, "{clock:?} at {since_ms}");
            }
        }
        let fast = NodeClock { offset_us: 0, drift_ppm: 500 };
        let ten_min = Duration::from_secs(600);
        assert_eq!(fast.local(origin, origin + ten_min) - (origin + ten_min), Duration::from_millis(300));
    }

    #[test]
    fn some_seeds_skew_every_clock_and_some_none() {
        let skews: Vec<usize> = (0..50).map(|s| Clocks::random(s, 4).skewed()).collect();
        assert!(skews.contains(&0) && skews.contains(&5), "{skews:?}");
    }
}
