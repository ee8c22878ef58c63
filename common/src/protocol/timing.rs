//! The fleet's timing: tick, lead, silence and the numbers derived from them (grace, hold-out,
//! staleness), resolved once from the defaults, the scenario's `[run]` section and the command
//! line. The coordinator, every agent, the fleet runner and the simulator take their numbers
//! from a [`FleetTiming`]; nothing else derives them, so the coordinator's idea of when its
//! agents give up on it is the agents' own rule.

use crate::scenario::Scenario;
use std::time::Duration;

/// Tick length when neither the command line nor the scenario gives one, in milliseconds.
pub const DEFAULT_TICK_MS: u64 = 100;
/// Default silence, in ticks: heartbeats missed before an agent starts to doubt its coordinator.
pub const SILENCE_TICKS: u32 = 3;
/// The grace is this many silences...
pub const GRACE_SILENCES: u32 = 3;
/// ...at most this long.
pub const MAX_GRACE: Duration = Duration::from_secs(2);
/// Default lead: a window goes out this fraction of a tick (1/LEAD_DIVISOR) before it starts.
pub const LEAD_DIVISOR: u32 = 5;
/// A robot silent for this many ticks...
pub const STALE_TICKS: u32 = 10;
/// ...and at least this long becomes an obstacle at its last cell for the coordinator.
pub const MIN_STALENESS: Duration = Duration::from_secs(1);

/// The timing values given explicitly (command-line flags); `None` falls back to the
/// scenario's `[run]` section, then to the defaults.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TimingFlags {
    pub tick_ms: Option<u64>,
    pub lead_ms: Option<u64>,
    pub silence_ms: Option<u64>,
}

/// The fleet's timing, the same for every member of a fleet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FleetTiming {
    /// Length of one tick of the global clock.
    pub tick: Duration,
    /// How long before its start the coordinator publishes a window.
    pub lead: Duration,
    /// Heartbeat silence after which an agent starts to count its coordinator as gone (see
    /// [`FleetTiming::hold_out`] for a coordinator whose token stays up).
    pub silence: Duration,
}

/// A timing value that cannot run a fleet, named by where it came from.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{origin} must be at least 1")]
pub struct TimingError {
    /// The flag (`--tick-ms`) or the scenario file and key (`fleet.toml: [run] tick_ms`) that
    /// gave the value.
    pub origin: String,
}

impl FleetTiming {
    /// The default timing for a tick: lead a fifth of it (in whole milliseconds), silence three
    /// ticks.
    pub fn with_tick(tick: Duration) -> Self {
        let lead_ms = u64::try_from((tick / LEAD_DIVISOR).as_millis()).unwrap_or(u64::MAX);
        FleetTiming { tick, lead: Duration::from_millis(lead_ms), silence: tick * SILENCE_TICKS }
    }

    /// Flags first, then the scenario's `[run]` section (when there is a scenario), then the
    /// defaults. A tick or a silence of 0 is refused, naming the flag or the file and key it
    /// came from.
    pub fn resolve(scenario: Option<&Scenario>, flags: &TimingFlags) -> Result<Self, TimingError> {
        let run = scenario.map(|s| &s.run);
        let pick = |flag: Option<u64>, key: Option<u64>, name: &str| -> Option<(u64, String)> {
            match (flag, key, scenario) {
                (Some(v), _, _) => Some((v, format!("--{}", name.replace('_', "-")))),
                (None, Some(v), Some(sc)) => Some((v, format!("{}: [run] {name}", sc.source.display()))),
                _ => None,
            }
        };
        let positive = |picked: Option<(u64, String)>| match picked {
            Some((0, origin)) => Err(TimingError { origin }),
            Some((v, _)) => Ok(Some(Duration::from_millis(v))),
            None => Ok(None),
        };
        let tick = positive(pick(flags.tick_ms, run.and_then(|r| r.tick_ms), "tick_ms"))?
            .unwrap_or(Duration::from_millis(DEFAULT_TICK_MS));
        let silence = positive(pick(flags.silence_ms, run.and_then(|r| r.silence_ms), "silence_ms"))?;
        let lead = pick(flags.lead_ms, run.and_then(|r| r.lead_ms), "lead_ms");
        let default = Self::with_tick(tick);
        Ok(FleetTiming {
            tick,
            lead: lead.map_or(default.lead, |(ms, _)| Duration::from_millis(ms)),
            silence: silence.unwrap_or(default.silence),
        })
    }

    /// The extra silence an agent tolerates while the coordinator's liveliness token is still
    /// up: [`GRACE_SILENCES`] silences, at most [`MAX_GRACE`]. With the token up the
    /// coordinator's process is linked and at work as far as Zenoh can tell, so a long silence
    /// there is a loaded machine far more often than a frozen process (a hundred processes on
    /// two cores held heartbeats up for more than 600 ms, and with a grace of one silence every
    /// agent fell back with no fault, whose traffic then sank the fleet); a frozen process
    /// still loses its token within a link lease, which ends the wait at once.
    pub fn grace(&self) -> Duration {
        (self.silence * GRACE_SILENCES).min(MAX_GRACE)
    }

    /// How long agents keep following a coordinator whose heartbeats stopped while its token
    /// stays up: the silence plus the grace. A coordinator whose loop stood still for longer
    /// was frozen: its robots have fallen back, so it starts a new epoch and gathers them.
    pub fn hold_out(&self) -> Duration {
        self.silence + self.grace()
    }

    /// How long the coordinator waits for a robot's state before taking the robot for stopped
    /// at its last cell: [`STALE_TICKS`] ticks, at least [`MIN_STALENESS`].
    pub fn staleness(&self) -> Duration {
        (self.tick * STALE_TICKS).max(MIN_STALENESS)
    }

    /// How often a machine may ask the network again for one member's liveliness tokens while
    /// its messages name none held ([`super::TokenAsks`]): once a silence, the time in which a
    /// member's absence starts to count.
    pub fn token_ask_interval(&self) -> Duration {
        self.silence
    }

    /// Whole ticks in the lead.
    pub fn lead_ticks(&self) -> u64 {
        (self.lead.as_nanos() / self.tick.as_nanos().max(1)) as u64
    }

    /// The tick in whole milliseconds.
    pub fn tick_ms(&self) -> u64 {
        u64::try_from(self.tick.as_millis()).unwrap_or(u64::MAX)
    }
}

impl Default for FleetTiming {
    fn default() -> Self {
        Self::with_tick(Duration::from_millis(DEFAULT_TICK_MS))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::scenario::run::RunSection;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// A scenario of no robots with this `[run]` section, read from `fleet.toml`.
    fn scenario(run: RunSection) -> Scenario {
        Scenario {
            name: "t".into(),
            grid: Grid::open(2, 2),
            map: crate::scenario::MapSource::Inline,
            robots: Vec::new(),
            planner: Default::default(),
            run,
            faults: Vec::new(),
            tasks: None,
            source: "fleet.toml".into(),
        }
    }

    #[test]
    fn the_defaults_follow_the_tick() {
        let t = FleetTiming::resolve(None, &TimingFlags::default()).unwrap();
        assert_eq!((t.tick, t.lead, t.silence), (ms(100), ms(20), ms(300)));
        assert_eq!(t.grace(), ms(900));
        assert_eq!(t.hold_out(), ms(1200));
        assert_eq!(t.staleness(), ms(1000));
        let slow = FleetTiming::with_tick(ms(1000));
        assert_eq!((slow.grace(), slow.hold_out(), slow.staleness()), (ms(2000), ms(5000), ms(10_000)));
    }

    #[test]
    fn flags_win_over_the_scenario_which_wins_over_the_defaults() {
        let run = RunSection { tick_ms: Some(50), silence_ms: Some(400), ..RunSection::default() };
        let t = FleetTiming::resolve(Some(&scenario(run.clone())), &TimingFlags::default()).unwrap();
        assert_eq!((t.tick, t.lead, t.silence), (ms(50), ms(10), ms(400)));
        let flags = TimingFlags { tick_ms: Some(200), lead_ms: Some(30), silence_ms: None };
        let t = FleetTiming::resolve(Some(&scenario(run.clone())), &flags).unwrap();
        assert_eq!((t.tick, t.lead, t.silence), (ms(200), ms(30), ms(400)));
    }

    #[test]
    fn a_non_default_silence_moves_the_grace_and_the_hold_out() {
        let flags = TimingFlags { silence_ms: Some(150), ..TimingFlags::default() };
        let t = FleetTiming::resolve(None, &flags).unwrap();
        assert_eq!((t.grace(), t.hold_out()), (ms(450), ms(600)));
        let long = FleetTiming { silence: ms(1500), ..t };
        assert_eq!(long.hold_out(), ms(1500) + MAX_GRACE);
    }

    #[test]
    fn zero_is_refused_naming_where_it_came_from() {
        let flags = TimingFlags { tick_ms: Some(0), ..TimingFlags::default() };
        let err = FleetTiming::resolve(None, &flags).unwrap_err();
        assert_eq!(err.to_string(), "--tick-ms must be at least 1");
        let run = RunSection { silence_ms: Some(0), ..RunSection::default() };
        let err = FleetTiming::resolve(Some(&scenario(run.clone())), &TimingFlags::default()).unwrap_err();
        assert_eq!(err.to_string(), "fleet.toml: [run] silence_ms must be at least 1");
    }
}
