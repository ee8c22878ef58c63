//! The simulated network's model: per seed a base latency, jitter, loss and duplication; per
//! message the copies that get through and when each is due, with the faults counted as they
//! happen (a message lost, duplicated, delayed past the base latency, or due before one sent
//! earlier on its link). Partitions, region routing and liveliness are the world's: this is
//! what one link does to one message. All draws come from the world's generator, in the order
//! the world sends.

use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::BTreeMap;
use std::time::Duration;

/// The network's behaviour for one seed.
#[derive(Clone, Debug)]
pub struct NetModel {
    pub base_ms: u64,
    pub jitter_ms: u64,
    pub loss: f64,
    pub duplicate: f64,
}

impl NetModel {
    /// A clean network: 5 ms, nothing lost.
    pub const CLEAN: NetModel = NetModel { base_ms: 5, jitter_ms: 0, loss: 0.0, duplicate: 0.0 };

    /// The network of a seed: 1-10 ms latency; jitter up to 60 ms on half of the seeds, loss
    /// below 8% on 40%, duplication below 10% on 30%.
    pub fn random(rng: &mut Xoshiro256PlusPlus) -> Self {
        NetModel {
            base_ms: rng.random_range(1..=10),
            jitter_ms: if rng.random_bool(0.5) { rng.random_range(0..=60) } else { 0 },
            loss: if rng.random_bool(0.4) { rng.random_range(0.0..0.08) } else { 0.0 },
            duplicate: if rng.random_bool(0.3) { rng.random_range(0.0..0.1) } else { 0.0 },
        }
    }
}

/// The network of a run: its model and, per link, when the latest message on it is due.
pub struct Network<L> {
    pub model: NetModel,
    latest: BTreeMap<L, Duration>,
}

impl<L: Ord + Copy> Network<L> {
    pub fn new(model: NetModel) -> Self {
        Network { model, latest: BTreeMap::new() }
    }

    /// The times the copies of a message sent at `now` on `link` are due (none: lost), and
    /// the faults that befell it, by kind.
    pub fn send(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
        now: Duration,
        link: L,
        faults: &mut impl FnMut(&'static str),
    ) -> Vec<Duration> {
        let m = &self.model;
        if m.loss > 0.0 && rng.random_bool(m.loss) {
            faults("loss");
            return Vec::new();
        }
        let copies = if m.duplicate > 0.0 && rng.random_bool(m.duplicate) { 2 } else { 1 };
        if copies > 1 {
            faults("duplicate");
        }
        (0..copies)
            .map(|_| {
                let jitter = if m.jitter_ms > 0 { rng.random_range(0..=m.jitter_ms) } else { 0 };
                if jitter > 0 {
                    faults("delay");
                }
                let at = now + Duration::from_millis(m.base_ms + jitter);
                // A message due before one sent earlier on the same link overtakes it.
                let latest = self.latest.entry(link).or_insert(at);
                if at < *latest {
                    faults("reorder");
                } else {
                    *latest = at;
                }
                at
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn faults_are_counted_as_they_happen() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let model = NetModel { base_ms: 5, jitter_ms: 50, loss: 0.2, duplicate: 0.2 };
        let mut net = Network::new(model);
        let mut counts: BTreeMap<&str, u64> = BTreeMap::new();
        let mut due = 0;
        for k in 0..1000u64 {
            let now = Duration::from_millis(k);
            due += net.send(&mut rng, now, (0, 1), &mut |f| *counts.entry(f).or_default() += 1).len();
        }
        let get = |k| counts.get(k).copied().unwrap_or(0);
        assert!((150..250).contains(&get("loss")), "{counts:?}");
        assert_eq!(due as u64, 1000 - get("loss") + get("duplicate"));
        assert!(get("reorder") > 0 && get("delay") > 0, "{counts:?}");
        let mut clean = Network::new(NetModel::CLEAN);
        let at = clean.send(&mut rng, Duration::ZERO, (0, 1), &mut |f| panic!("{f} on a clean network"));
        assert_eq!(at, [Duration::from_millis(5)]);
    }
}
