//! The fleet's global clock: tick `t` starts at `origin + t * tick`.
//!
//! The coordinator fixes the origin when the fleet is ready, or adopts the agents' running clock
//! after a restart (estimated from their states, which they publish at each tick boundary).

use std::time::{Duration, Instant};

/// A tick clock anchored at the instant tick 0 began.
#[derive(Copy, Clone, Debug)]
pub struct Clock {
    origin: Instant,
    tick: Duration,
}

impl Clock {
    pub fn new(origin: Instant, tick: Duration) -> Self {
        Clock { origin, tick }
    }

    /// The origin implied by "tick `tick` was observed at `seen`" (never later than `seen`).
    pub fn origin_from(seen: Instant, tick: u64, tick_len: Duration) -> Instant {
        let back = tick_len.saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX));
        seen.checked_sub(back).unwrap_or(seen)
    }

    /// The tick running at `now` (0 before the origin).
    pub fn tick_at(&self, now: Instant) -> u64 {
        let elapsed = now.saturating_duration_since(self.origin);
        (elapsed.as_nanos() / self.tick.as_nanos().max(1)) as u64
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
        assert_eq!(c.tick_at(t0), 0);
        assert_eq!(c.tick_at(t0 + Duration::from_millis(250)), 2);
        assert_eq!(c.start_of(3), t0 + Duration::from_millis(300));
        let seen = t0 + Duration::from_millis(1000);
        assert_eq!(Clock::origin_from(seen, 10, Duration::from_millis(100)), t0);
    }
}
