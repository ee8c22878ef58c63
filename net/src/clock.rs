//! The fleet's global clock: tick `t` starts at `origin + t * tick`.
//!
//! The coordinator fixes the origin when the fleet is ready, or adopts the agents' running clock
//! after a restart (estimated from their states). Agents take it from the coordinator's
//! heartbeats (the earliest origin they imply, which is the least delayed one) or, without a
//! coordinator, from `--clock-origin-ms` on the wall clock.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Copy, Clone, Debug)]
pub struct Clock {
    origin: Instant,
    tick: Duration,
}

/// Wall-clock time in milliseconds since the Unix epoch (0 if the clock is before it): epochs,
/// shared clock origins and trace stamps.
pub fn unix_ms_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
}

impl Clock {
    pub fn new(origin: Instant, tick: Duration) -> Self {
        Clock { origin, tick }
    }

    /// The clock whose tick 0 began at `unix_ms` on the wall clock.
    pub fn from_unix_origin(unix_ms: u64, tick: Duration) -> Self {
        let now_unix = unix_ms_now();
        let now = Instant::now();
        let origin = if unix_ms <= now_unix {
            now.checked_sub(Duration::from_millis(now_unix - unix_ms)).unwrap_or(now)
        } else {
            now + Duration::from_millis(unix_ms - now_unix)
        };
        Clock { origin, tick }
    }

    /// The origin implied by "tick `tick` was announced at `seen`".
    pub fn origin_from(seen: Instant, tick: u64, tick_len: Duration) -> Instant {
        let back = tick_len.saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX));
        seen.checked_sub(back).unwrap_or(seen)
    }

    /// Take a heartbeat: keep the earlier origin unless they disagree by more than a tick
    /// (then the coordinator's clock was reset and its new one wins).
    pub fn observe(&mut self, origin: Instant) {
        let gap = if origin > self.origin { origin - self.origin } else { self.origin - origin };
        if gap > self.tick || origin < self.origin {
            self.origin = origin;
        }
    }

    /// The tick running at `now`, or `None` before tick 0.
    pub fn tick_at(&self, now: Instant) -> Option<u64> {
        let elapsed = now.checked_duration_since(self.origin)?;
        Some((elapsed.as_nanos() / self.tick.as_nanos().max(1)) as u64)
    }

    /// The tick running at `now`, counting the time before tick 0 as tick 0.
    pub fn tick_at_or_zero(&self, now: Instant) -> u64 {
        self.tick_at(now).unwrap_or(0)
    }

    /// The instant tick `tick` begins.
    pub fn start_of(&self, tick: u64) -> Instant {
        self.origin + self.tick.saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_instants_agree() {
        let t0 = Instant::now();
        let c = Clock::new(t0, Duration::from_millis(100));
        assert_eq!(c.tick_at_or_zero(t0), 0);
        assert_eq!(c.tick_at_or_zero(t0 + Duration::from_millis(250)), 2);
        assert_eq!(c.start_of(3), t0 + Duration::from_millis(300));
        let seen = t0 + Duration::from_millis(1000);
        assert_eq!(Clock::origin_from(seen, 10, Duration::from_millis(100)), t0);
    }

    #[test]
    fn heartbeats_keep_the_least_delayed_origin() {
        let t0 = Instant::now();
        let tick = Duration::from_millis(100);
        let mut c = Clock::new(t0 + Duration::from_millis(5), tick);
        c.observe(t0 + Duration::from_millis(2));
        assert_eq!(c.start_of(0), t0 + Duration::from_millis(2));
        c.observe(t0 + Duration::from_millis(9));
        assert_eq!(c.start_of(0), t0 + Duration::from_millis(2), "a later estimate is a delayed one");
        c.observe(t0 + Duration::from_millis(900));
        assert_eq!(c.start_of(0), t0 + Duration::from_millis(900), "a reset clock wins");
        assert_eq!(c.tick_at(t0), None);
    }

    #[test]
    fn a_unix_origin_in_the_future_is_not_started() {
        let now_ms = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_millis() as u64;
        let c = Clock::from_unix_origin(now_ms + 10_000, Duration::from_millis(100));
        assert_eq!(c.tick_at(Instant::now()), None);
        let c = Clock::from_unix_origin(now_ms - 1_000, Duration::from_millis(100));
        assert!(matches!(c.tick_at(Instant::now()), Some(9..=11)));
    }
}
