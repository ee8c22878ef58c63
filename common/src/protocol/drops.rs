//! What a fleet machine says about the messages it drops: a flood of malformed or untrusted
//! messages costs counters, not logs. Each kind of drop is logged at once the first time, then
//! summed up at most once per [`DROP_LOG_INTERVAL`] (how many since the last line, and the
//! last one's reason) while the drops go on; the machines' counters stay exact. A stranger who
//! sends garbage at a robot therefore neither fills its disk nor spends its CPU on logging.

use super::Level;
use std::collections::BTreeMap;
use std::time::Duration;

/// At most one line per kind of drop per this interval.
pub const DROP_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// The drops of one kind since its last line.
#[derive(Clone, Debug)]
struct Held {
    level: Level,
    /// When the last line of this kind went out.
    since: Duration,
    /// Drops since that line.
    count: u64,
    /// The latest of them.
    last: String,
}

/// The rate limiter of one machine's drop lines.
#[derive(Clone, Debug, Default)]
pub struct DropLog {
    kinds: BTreeMap<&'static str, Held>,
}

impl DropLog {
    /// One message of `kind` was dropped at `now` (`detail()`: what and why). Returns the line
    /// to log now, if one is due: the first drop of a quiet kind at once, then a summary once
    /// an interval has passed.
    pub fn note(
        &mut self,
        now: Duration,
        level: Level,
        kind: &'static str,
        detail: impl FnOnce() -> String,
    ) -> Option<(Level, String)> {
        let detail = detail();
        match self.kinds.get_mut(kind) {
            None => {
                self.kinds.insert(kind, Held { level, since: now, count: 0, last: String::new() });
                Some((level, detail))
            }
            Some(held) => {
                held.count += 1;
                held.last = detail;
                held.level = held.level.max(level);
                (now.saturating_sub(held.since) >= DROP_LOG_INTERVAL).then(|| summary(kind, held, now))
            }
        }
    }

    /// The summaries due at `now`: every kind with drops held back for an interval. A kind
    /// quiet for a whole interval is forgotten, so its next drop is logged at once.
    pub fn flush(&mut self, now: Duration) -> Vec<(Level, String)> {
        let mut lines = Vec::new();
        self.kinds.retain(|kind, held| {
            if now.saturating_sub(held.since) < DROP_LOG_INTERVAL {
                return true;
            }
            if held.count == 0 {
                return false;
            }
            lines.push(summary(kind, held, now));
            true
        });
        lines
    }
}

/// The line summing up `held`'s drops; the next interval starts at `now`.
fn summary(kind: &str, held: &mut Held, now: Duration) -> (Level, String) {
    let secs = now.saturating_sub(held.since).as_secs_f64();
    let line = format!("{} more {kind} in the last {secs:.0} s; the latest: {}", held.count, held.last);
    held.since = now;
    held.count = 0;
    (held.level, line)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn a_flood_makes_a_line_per_interval_and_the_summaries_add_up() {
        let mut log = DropLog::default();
        let mut lines = Vec::new();
        let n = 20_000u64;
        // 20 000 drops over 30 s, the machine stepped after each.
        for i in 0..n {
            let now = ms(i * 30_000 / n);
            lines.extend(log.note(now, Level::Warn, "malformed messages", || format!("garbage {i}")));
            lines.extend(log.flush(now));
        }
        lines.extend(log.flush(ms(40_000)));
        assert!(lines.len() <= 5, "{lines:#?}");
        assert_eq!(lines[0].1, "garbage 0");
        let summed: u64 = lines[1..]
            .iter()
            .map(|(_, l)| l.split(' ').next().and_then(|n| n.parse::<u64>().ok()).expect("a count"))
            .sum();
        assert_eq!(summed + 1, n, "{lines:#?}");
        assert!(lines.last().is_some_and(|(_, l)| l.ends_with("garbage 19999")), "{lines:#?}");
    }

    #[test]
    fn kinds_are_limited_apart_and_a_quiet_kind_logs_its_next_drop_at_once() {
        let mut log = DropLog::default();
        assert!(log.note(ms(0), Level::Warn, "a", || "a0".into()).is_some());
        assert!(log.note(ms(1), Level::Debug, "b", || "b0".into()).is_some());
        assert!(log.note(ms(2), Level::Warn, "a", || "a1".into()).is_none());
        let due = log.flush(ms(10_001));
        assert_eq!(due, vec![(Level::Warn, "1 more a in the last 10 s; the latest: a1".to_string())]);
        // "b" was quiet for an interval: forgotten, so its next drop goes out at once.
        assert!(log.flush(ms(10_002)).is_empty());
        assert_eq!(
            log.note(ms(10_003), Level::Debug, "b", || "b1".into()),
            Some((Level::Debug, "b1".into()))
        );
        // "a" logged at 10 001: held again until 20 001.
        assert!(log.note(ms(10_004), Level::Warn, "a", || "a2".into()).is_none());
        assert!(log.flush(ms(20_000)).is_empty());
        assert_eq!(log.flush(ms(20_001)).len(), 1);
    }
}
