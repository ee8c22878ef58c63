//! The agent's tick clock and how heartbeats move it.
//!
//! A message never arrives before it is sent, so a heartbeat read early (its tick began sooner
//! than the agent's clock says) is the only evidence that the clock is wrong; one read late is
//! what delay and a starved process look like, and moves nothing. A heartbeat never moves the
//! running clock by more than [`MAX_CLOCK_STEP_TICKS`] ticks, and only [`AHEAD_TO_RESYNC`] in a
//! row, agreeing with each other, that say the clock is behind set it anew: then the clock was
//! taken from a heartbeat read late. A clock from the origin hint (`clock_origin_ms`, read on
//! this machine's clock) is a guess: the first trusted heartbeat sets it, however far off.
//! Refusing late heartbeats kept an agent whose loop lagged in
//! fallback for good, refusing every heartbeat of the coordinator it was waiting for.

use qfleet_net::clock::Clock;
use std::time::Duration;

/// The most a heartbeat may move the running tick clock, in ticks.
pub const MAX_CLOCK_STEP_TICKS: u32 = 2;
/// Heartbeats in a row, agreeing with each other, that must say the clock is behind by more
/// than [`MAX_CLOCK_STEP_TICKS`] before the agent takes theirs.
pub const AHEAD_TO_RESYNC: u32 = 3;

/// What one heartbeat's tick, read now, says about the agent's tick clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockEvidence {
    /// Within the bound: taken (the clock moves to it when it is the least delayed or new).
    Taken,
    /// The last of [`AHEAD_TO_RESYNC`] early heartbeats in a row: the clock was set anew.
    Resynced,
    /// Read later than the bound allows, but within `silence`: the clock stays.
    Late,
    /// Read more than `silence` late: it does not show the coordinator at work now.
    Stale,
    /// Read earlier than its tick could have begun by the bound: a clock this far ahead is not
    /// taken, unless [`AHEAD_TO_RESYNC`] heartbeats in a row say so.
    Ahead,
}

/// Heartbeats of one epoch in a row read earlier than the clock allows.
#[derive(Clone, Copy, Debug)]
struct AheadStreak {
    epoch: u64,
    count: u32,
    earliest: Duration,
    latest: Duration,
}

/// The tick clock of one agent.
#[derive(Clone, Debug)]
pub struct ClockSync {
    tick: Duration,
    clock: Option<Clock>,
    /// The origin the clock was anchored at (first heartbeat of an epoch, or the command line).
    anchor: Option<Duration>,
    ahead: Option<AheadStreak>,
    /// The clock came from `--clock-origin-ms`, not from a coordinator.
    from_origin: bool,
}

impl ClockSync {
    /// A clock of ticks of `tick`, running from `origin_ms` (unix ms of tick 0) when given, else
    /// stopped until the first heartbeat.
    pub fn new(origin_ms: Option<u64>, tick: Duration) -> Self {
        let clock = origin_ms.map(|ms| Clock::from_unix_origin(ms, tick));
        ClockSync {
            tick,
            clock,
            anchor: clock.map(|c| c.origin()),
            ahead: None,
            from_origin: clock.is_some(),
        }
    }

    /// The running clock, if any.
    pub fn clock(&self) -> Option<Clock> {
        self.clock
    }

    /// The tick running at `now`, if the clock runs and `now` is past its origin.
    pub fn tick_at(&self, now: Duration) -> Option<u64> {
        self.clock.and_then(|c| c.tick_at(now))
    }

    /// The clock runs from the command line's origin, no coordinator heard yet.
    pub fn runs_from_origin(&self) -> bool {
        self.from_origin
    }

    /// A heartbeat was taken: the clock is the coordinator's from now on.
    pub fn coordinator_heard(&mut self) {
        self.from_origin = false;
    }

    /// A message of `tick` read at `now` cannot have been sent yet: it is more than
    /// [`MAX_CLOCK_STEP_TICKS`] ahead of the running clock (peers and coordinator keep one
    /// clock to within that). Taken, a far-future state (forged with a copied token id, or
    /// broken) would outrank every true state to come, since an older state never replaces a
    /// newer one.
    pub fn is_from_the_future(&self, now: Duration, tick: u64) -> bool {
        self.tick_at(now).is_some_and(|t| tick > t + u64::from(MAX_CLOCK_STEP_TICKS))
    }

    /// Take the clock a heartbeat of `epoch` implies (its tick 0 at `origin`), within bounds,
    /// and say what the heartbeat shows. `silence` is the fleet's: a heartbeat later than that
    /// is [`ClockEvidence::Stale`].
    pub fn observe(
        &mut self,
        origin: Duration,
        epoch: u64,
        new_epoch: bool,
        silence: Duration,
    ) -> ClockEvidence {
        let bound = self.tick * MAX_CLOCK_STEP_TICKS;
        // A clock from the origin hint was read on this machine's clock, which may be off the
        // coordinator's by any amount: the first trusted heartbeat sets it, however far off.
        let (Some(clock), Some(anchor), false) = (self.clock, self.anchor, self.from_origin) else {
            self.set(origin);
            return ClockEvidence::Taken;
        };
        let current = clock.origin();
        if origin + bound < current {
            if !self.ahead_for_sure(origin, epoch, bound) {
                return ClockEvidence::Ahead;
            }
            // The clock itself came from a heartbeat read late (a process starting under load):
            // the coordinator's steady word wins over it.
            let earliest = self.ahead.take().map_or(origin, |s| s.earliest);
            self.set(earliest);
            return ClockEvidence::Resynced;
        }
        self.ahead = None;
        if origin > current + bound {
            let lateness = origin - current;
            return if lateness > silence { ClockEvidence::Stale } else { ClockEvidence::Late };
        }
        if new_epoch {
            // A new coordinator: its clock, within the bound, becomes the reference.
            self.set(origin);
        } else if origin < current && anchor.saturating_sub(origin) <= bound {
            // The least delayed heartbeat is the best estimate, as long as it stays near the anchor.
            self.clock = Some(Clock::new(origin, self.tick));
        }
        ClockEvidence::Taken
    }

    fn set(&mut self, origin: Duration) {
        self.clock = Some(Clock::new(origin, self.tick));
        self.anchor = Some(origin);
    }

    /// One more heartbeat of `epoch` read earlier than the clock allows; true once
    /// [`AHEAD_TO_RESYNC`] in a row agree with each other within `bound`. A single early
    /// heartbeat (a replay, a forgery past the token check, a coordinator's hiccup) moves
    /// nothing; a coordinator that keeps saying so is right, and the agent's clock, taken from
    /// a heartbeat it read late, is what is off.
    fn ahead_for_sure(&mut self, origin: Duration, epoch: u64, bound: Duration) -> bool {
        let streak = match self.ahead {
            Some(s) if s.epoch == epoch && origin.max(s.latest) - origin.min(s.earliest) <= bound => {
                AheadStreak {
                    epoch,
                    count: s.count + 1,
                    earliest: s.earliest.min(origin),
                    latest: s.latest.max(origin),
                }
            }
            _ => AheadStreak { epoch, count: 1, earliest: origin, latest: origin },
        };
        self.ahead = Some(streak);
        streak.count >= AHEAD_TO_RESYNC
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: Duration = Duration::from_millis(100);
    const SILENCE: Duration = Duration::from_millis(300);
    const T0: Duration = Duration::from_millis(1_700_000_000_000);

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn synced() -> ClockSync {
        let mut sync = ClockSync::new(None, TICK);
        assert_eq!(sync.observe(T0, 1, true, SILENCE), ClockEvidence::Taken);
        sync
    }

    #[test]
    fn the_first_heartbeat_starts_the_clock() {
        let sync = synced();
        assert_eq!(sync.tick_at(T0 + ms(250)), Some(2));
        assert!(!sync.runs_from_origin());
    }

    #[test]
    fn a_late_heartbeat_moves_nothing_and_a_very_late_one_is_stale() {
        let mut sync = synced();
        assert_eq!(sync.observe(T0 + ms(250), 1, false, SILENCE), ClockEvidence::Late);
        assert_eq!(sync.observe(T0 + ms(450), 1, false, SILENCE), ClockEvidence::Stale);
        assert_eq!(sync.clock().map(|c| c.origin()), Some(T0));
    }

    #[test]
    fn a_less_delayed_heartbeat_moves_the_clock_back_within_the_bound() {
        let mut sync = synced();
        assert_eq!(sync.observe(T0 - ms(150), 1, false, SILENCE), ClockEvidence::Taken);
        assert_eq!(sync.clock().map(|c| c.origin()), Some(T0 - ms(150)));
    }

    #[test]
    fn only_agreeing_early_heartbeats_in_a_row_set_the_clock_anew() {
        let mut sync = synced();
        let early = T0 - ms(500);
        assert_eq!(sync.observe(early, 1, false, SILENCE), ClockEvidence::Ahead);
        assert_eq!(sync.observe(early - ms(10), 1, false, SILENCE), ClockEvidence::Ahead);
        assert_eq!(sync.clock().map(|c| c.origin()), Some(T0));
        assert_eq!(sync.observe(early + ms(10), 1, false, SILENCE), ClockEvidence::Resynced);
        assert_eq!(sync.clock().map(|c| c.origin()), Some(early - ms(10)));
    }

    #[test]
    fn an_on_time_heartbeat_breaks_an_early_streak() {
        let mut sync = synced();
        let early = T0 - ms(500);
        sync.observe(early, 1, false, SILENCE);
        sync.observe(early, 1, false, SILENCE);
        assert_eq!(sync.observe(T0, 1, false, SILENCE), ClockEvidence::Taken);
        assert_eq!(sync.observe(early, 1, false, SILENCE), ClockEvidence::Ahead);
    }

    #[test]
    fn a_message_more_than_the_bound_ahead_is_from_the_future() {
        let sync = synced();
        let now = T0 + ms(550); // tick 5
        assert!(!sync.is_from_the_future(now, 7));
        assert!(sync.is_from_the_future(now, 8));
        assert!(!ClockSync::new(None, TICK).is_from_the_future(now, 1_000));
    }

    #[test]
    fn a_clock_from_the_origin_hint_yields_to_the_first_heartbeat_however_far_off() {
        for hint in [T0 - ms(900), T0 + ms(900)] {
            let mut sync = ClockSync::new(Some(hint.as_millis() as u64), TICK);
            assert_eq!(sync.observe(T0, 1, true, SILENCE), ClockEvidence::Taken);
            assert_eq!(sync.clock().map(|c| c.origin()), Some(T0));
        }
    }

    #[test]
    fn a_clock_from_the_command_line_runs_until_a_coordinator_is_heard() {
        let origin_ms = T0.as_millis() as u64;
        let mut sync = ClockSync::new(Some(origin_ms), TICK);
        assert!(sync.runs_from_origin());
        assert_eq!(sync.tick_at(T0 + ms(100)), Some(1));
        sync.coordinator_heard();
        assert!(!sync.runs_from_origin());
    }
}
