//! Injected network impairment (`--net-delay-ms MEAN[,JITTER]`, `--net-loss P`): every sample
//! a process receives passes through a seeded relay that drops it with probability P or hands
//! it on after a delay drawn uniformly from MEAN ± JITTER, before the process's state machine
//! sees it. Each sample waits on its own timer, so jitter reorders them, as a real network does.
//!
//! Liveliness changes are delayed like data but never dropped and never reordered among
//! themselves: Zenoh delivers declarations reliably and in order, and losing one, or handing
//! a token's "gone" on after its "back" (a reconnection after a stall sends both within a few
//! milliseconds), would not be a network impairment but a different protocol: the process
//! would take a live peer for gone for good.

use qfleet_common::scenario::run::Impairment;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};

use crate::clock::Timebase;

/// The flags every fleet process accepts for an injected impairment.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ImpairArgs {
    /// Delay every received sample by MEAN ms, uniformly ± JITTER ms (reordering them): a
    /// simulated network. Seeded from --seed and the robot id.
    #[arg(long = "net-delay-ms", value_name = "MEAN[,JITTER]", value_parser = Impairment::parse_delay)]
    pub delay: Option<(u64, u64)>,
    /// Drop every received sample with probability P (0 to 1; liveliness changes are kept).
    #[arg(long = "net-loss", value_name = "P", value_parser = Impairment::parse_loss)]
    pub loss: Option<f64>,
}

impl ImpairArgs {
    /// The impairment the flags ask for (none by default).
    pub fn impairment(&self) -> Impairment {
        let (delay_ms, jitter_ms) = self.delay.unwrap_or((0, 0));
        Impairment { delay_ms, jitter_ms, loss: self.loss.unwrap_or(0.0) }
    }
}

/// What the relay did, for the process's statistics.
#[derive(Debug, Default)]
pub struct Counters {
    pub delayed: AtomicU64,
    pub dropped: AtomicU64,
}

/// Inserts the impairment between the subscriptions' sender and the state machine's receiver.
///
/// Returns the sender the subscriptions should use; what they send reaches `to` after the
/// impairment, re-stamped with its (later) arrival time. `droppable` says which events loss
/// applies to; the others (liveliness changes) are never dropped and keep their order. With no
/// impairment the returned sender is `to` itself.
pub fn relay<I: Send + 'static>(
    impairment: Impairment,
    seed: u64,
    time: Timebase,
    to: UnboundedSender<(Duration, I)>,
    droppable: fn(&I) -> bool,
    counters: Arc<Counters>,
) -> UnboundedSender<(Duration, I)> {
    if impairment.is_none() {
        return to;
    }
    let (tx, rx) = unbounded_channel();
    let rng = Arc::new(Mutex::new(Xoshiro256PlusPlus::seed_from_u64(seed)));
    tokio::spawn(run(impairment, rng, time, rx, to, droppable, counters));
    tx
}

/// A seed for one process of a run: the run's seed and the robot id (or any other member id).
pub fn process_seed(run_seed: u64, member: u64) -> u64 {
    run_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ member.wrapping_add(0x5851_F42D_4C95_7F2D).rotate_left(17)
}

async fn run<I: Send + 'static>(
    impairment: Impairment,
    rng: Arc<Mutex<Xoshiro256PlusPlus>>,
    time: Timebase,
    mut rx: UnboundedReceiver<(Duration, I)>,
    to: UnboundedSender<(Duration, I)>,
    droppable: fn(&I) -> bool,
    counters: Arc<Counters>,
) {
    // Events that may not be dropped (liveliness changes) keep their order: each is handed on
    // at its drawn time or just after the one before it, whichever is later, by one task.
    let (ordered, mut in_order) = unbounded_channel::<(tokio::time::Instant, I)>();
    let to_ordered = to.clone();
    tokio::spawn(async move {
        while let Some((at, event)) = in_order.recv().await {
            tokio::time::sleep_until(at).await;
            let _ = to_ordered.send((time.now(), event));
        }
    });
    let mut ordered_until = tokio::time::Instant::now();
    while let Some((_, event)) = rx.recv().await {
        let (lost, delay) = {
            let mut rng = rng.lock().unwrap_or_else(PoisonError::into_inner);
            draw(&impairment, &mut *rng)
        };
        let kept = !droppable(&event);
        if lost && !kept {
            counters.dropped.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        if kept {
            counters.delayed.fetch_add(u64::from(!delay.is_zero()), Ordering::Relaxed);
            ordered_until = ordered_until.max(tokio::time::Instant::now() + delay);
            let _ = ordered.send((ordered_until, event));
            continue;
        }
        if delay.is_zero() {
            let _ = to.send((time.now(), event));
            continue;
        }
        counters.delayed.fetch_add(1, Ordering::Relaxed);
        let to = to.clone();
        tokio::spawn(async move {
            tokio::time::sleep(delay).await;
            let _ = to.send((time.now(), event));
        });
    }
}

/// One sample's fate: lost or not, and its delay (`delay_ms ± jitter_ms`, at least 0).
pub fn draw(impairment: &Impairment, rng: &mut impl Rng) -> (bool, Duration) {
    let lost = impairment.loss > 0.0 && rng.random::<f64>() < impairment.loss;
    let mean = impairment.delay_ms as f64;
    let jitter = impairment.jitter_ms as f64;
    let ms = if jitter > 0.0 { mean + rng.random_range(-jitter..=jitter) } else { mean };
    (lost, Duration::from_secs_f64(ms.max(0.0) / 1000.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_the_band_and_lose_about_the_asked_share() {
        let imp = Impairment { delay_ms: 40, jitter_ms: 40, loss: 0.2 };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let draws: Vec<(bool, Duration)> = (0..10_000).map(|_| draw(&imp, &mut rng)).collect();
        assert!(draws.iter().all(|(_, d)| *d <= Duration::from_millis(80)));
        assert!(draws.iter().any(|(_, d)| *d < Duration::from_millis(10)));
        assert!(draws.iter().any(|(_, d)| *d > Duration::from_millis(70)));
        let lost = draws.iter().filter(|(l, _)| *l).count();
        assert!((1_700..2_300).contains(&lost), "{lost} of 10000 lost at p = 0.2");
        let mut again = Xoshiro256PlusPlus::seed_from_u64(7);
        assert_eq!(draw(&imp, &mut again), draws[0], "the same seed gives the same draws");
        assert_ne!(process_seed(1, 2), process_seed(1, 3));
    }

    #[tokio::test]
    async fn the_relay_delays_reorders_and_drops_only_what_may_be_dropped() {
        let time = Timebase::new();
        let (to, mut out) = unbounded_channel::<(Duration, (u32, bool))>();
        let counters = Arc::new(Counters::default());
        let imp = Impairment { delay_ms: 20, jitter_ms: 20, loss: 0.5 };
        let tx = relay(imp, 3, time, to, |e: &(u32, bool)| e.1, counters.clone());
        for i in 0..200 {
            tx.send((time.now(), (i, i % 2 == 0))).unwrap();
        }
        drop(tx);
        let mut got = Vec::new();
        while let Ok(Some((_, e))) = tokio::time::timeout(Duration::from_millis(500), out.recv()).await {
            got.push(e.0);
        }
        // Every odd (not droppable) event arrives, in the order sent; some even ones were lost.
        let kept: Vec<u32> = got.iter().copied().filter(|i| i % 2 == 1).collect();
        assert_eq!(kept, (1..200).step_by(2).collect::<Vec<u32>>(), "{got:?}");
        let dropped = counters.dropped.load(Ordering::Relaxed) as usize;
        assert!(dropped > 0 && got.len() == 200 - dropped);
        assert!(got.windows(2).any(|w| w[0] > w[1]), "jitter reorders: {got:?}");
    }

    #[test]
    fn no_impairment_is_the_plain_channel() {
        let imp = ImpairArgs::default().impairment();
        assert!(imp.is_none());
        let args = ImpairArgs { delay: Some((40, 10)), loss: Some(0.05) };
        assert_eq!(args.impairment(), Impairment { delay_ms: 40, jitter_ms: 10, loss: 0.05 });
    }
}
