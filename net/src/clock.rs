//! The fleet's global clock: tick `t` starts at `origin + t * tick`.
//!
//! Times are [`Duration`]s since the unix epoch as the process sees it (a monotonic clock
//! anchored once to the wall clock, see [`Timebase`]), so the same arithmetic serves the Zenoh
//! drivers and the deterministic simulator. The coordinator fixes the origin when the fleet is
//! ready, or adopts the agents' running clock after a restart (estimated from their states).
//! Agents take it from the coordinator's heartbeats or, without a coordinator, from
//! `--clock-origin-ms`.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Clock {
    origin: Duration,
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
    pub fn new(origin: Duration, tick: Duration) -> Self {
        Clock { origin, tick }
    }

    /// The clock whose tick 0 began at `unix_ms`.
    pub fn from_unix_origin(unix_ms: u64, tick: Duration) -> Self {
        Clock { origin: Duration::from_millis(unix_ms), tick }
    }

    /// The origin implied by "tick `tick` was announced at `seen`".
    pub fn origin_from(seen: Duration, tick: u64, tick_len: Duration) -> Duration {
        let back = tick_len.saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX));
        seen.saturating_sub(back)
    }

    pub fn origin(&self) -> Duration {
        self.origin
    }

    pub fn tick_len(&self) -> Duration {
        self.tick
    }

    /// The tick running at `now`, or `None` before tick 0.
    pub fn tick_at(&self, now: Duration) -> Option<u64> {
        let elapsed = now.checked_sub(self.origin)?;
        Some((elapsed.as_nanos() / self.tick.as_nanos().max(1)) as u64)
    }

    /// The tick running at `now`, counting the time before tick 0 as tick 0.
    pub fn tick_at_or_zero(&self, now: Duration) -> u64 {
        self.tick_at(now).unwrap_or(0)
    }

    /// The time tick `tick` begins.
    pub fn start_of(&self, tick: u64) -> Duration {
        self.origin + self.tick.saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX))
    }
}

/// A monotonic clock read as time since the unix epoch: anchored to the wall clock once, then
/// advanced by [`Instant`], so it never jumps when the wall clock is set.
#[derive(Copy, Clone, Debug)]
pub struct Timebase {
    anchor: Instant,
    anchor_unix: Duration,
}

impl Timebase {
    pub fn new() -> Self {
        let anchor_unix = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
        Timebase { anchor: Instant::now(), anchor_unix }
    }

    /// Now, as time since the unix epoch.
    pub fn now(&self) -> Duration {
        self.anchor_unix + self.anchor.elapsed()
    }

    /// The [`Instant`] at which [`Timebase::now`] reads `at` (now, if `at` is past).
    pub fn instant(&self, at: Duration) -> Instant {
        self.anchor + at.saturating_sub(self.anchor_unix)
    }
}

impl Default for Timebase {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_times_agree() {
        let t0 = Duration::from_secs(1_000);
        let c = Clock::new(t0, Duration::from_millis(100));
        assert_eq!(c.tick_at_or_zero(t0), 0);
        assert_eq!(c.tick_at(t0 - Duration::from_millis(1)), None);
        assert_eq!(c.tick_at_or_zero(t0 + Duration::from_millis(250)), 2);
        assert_eq!(c.start_of(3), t0 + Duration::from_millis(300));
        let seen = t0 + Duration::from_millis(1000);
        assert_eq!(Clock::origin_from(seen, 10, Duration::from_millis(100)), t0);
    }

    #[test]
    fn the_timebase_is_monotonic_and_maps_back() {
        let tb = Timebase::new();
        let a = tb.now();
        let b = tb.now();
        assert!(b >= a);
        let later = a + Duration::from_millis(50);
        assert!(tb.instant(later) >= tb.instant(a));
    }
}
