//! Progress display: a live bar with the tick, arrivals, fallback count and the last fault on
//! a terminal; nothing at all when stderr is not a terminal (CI logs get the final table only).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// The live view of one run.
pub struct Progress {
    bar: ProgressBar,
}

/// What the live line shows.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Snapshot {
    pub tick: u64,
    pub arrived: usize,
    pub agents: usize,
    pub in_fallback: usize,
    pub last_fault: Option<String>,
}

impl Snapshot {
    /// The compact text after the bar.
    pub fn line(&self) -> String {
        let mut line = format!("arrived {}/{}", self.arrived, self.agents);
        if self.in_fallback > 0 {
            line.push_str(&format!(", {} in fallback", self.in_fallback));
        }
        if let Some(fault) = &self.last_fault {
            line.push_str(&format!(", last fault {fault}"));
        }
        line
    }
}

impl Progress {
    /// A bar over `max_ticks`, drawn only when stderr is a terminal and `enabled`.
    pub fn new(name: &str, max_ticks: u64, enabled: bool) -> Self {
        let target = if enabled && std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        let bar = ProgressBar::with_draw_target(Some(max_ticks), target);
        let style = ProgressStyle::with_template("{prefix} {elapsed:>4} [{bar:24}] tick {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(name.to_string());
        Progress { bar }
    }

    pub fn update(&self, snapshot: &Snapshot) {
        self.bar.set_position(snapshot.tick);
        self.bar.set_message(snapshot.line());
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_mentions_only_what_is_happening() {
        let mut s = Snapshot { tick: 3, arrived: 1, agents: 4, ..Default::default() };
        assert_eq!(s.line(), "arrived 1/4");
        s.in_fallback = 2;
        s.last_fault = Some("kill-coordinator@3".into());
        assert_eq!(s.line(), "arrived 1/4, 2 in fallback, last fault kill-coordinator@3");
    }

    #[test]
    fn the_bar_follows_the_snapshot_and_stays_hidden_when_disabled() {
        let s = Snapshot { tick: 7, arrived: 2, agents: 4, in_fallback: 1, last_fault: None };
        let p = Progress::new("t", 10, false);
        assert!(p.bar.is_hidden(), "a disabled bar must not draw");
        assert_eq!(p.bar.length(), Some(10));
        assert_eq!(p.bar.prefix(), "t");
        p.update(&s);
        assert_eq!(p.bar.position(), 7);
        assert_eq!(p.bar.message(), s.line());
        assert!(!p.bar.is_finished());
        p.finish();
        assert!(p.bar.is_finished());
    }
}
