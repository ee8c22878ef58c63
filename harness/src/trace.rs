//! The run trace: every message the runner saw, stamped with the runner's own clock, as JSON
//! lines; and the executed trajectories rebuilt from it (one cell per robot per tick).
//!
//! The trace is the single source of truth for what the fleet did: the report, the solution
//! file and the checker all work from it, never from what the processes say about themselves.

use qfleet_common::Pos;
use qfleet_common::wire::{HeartbeatMsg, IntentMsg, Mode, PlanMsg, StateMsg, from_wire_pos};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{BufRead, BufWriter, Write};
use std::path::Path;

/// One line of the trace: what happened and when the runner saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceLine {
    /// Milliseconds since the runner started the run, on the runner's monotonic clock.
    pub t_ms: f64,
    #[serde(flatten)]
    pub event: TraceEvent,
}

/// What a trace line records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum TraceEvent {
    /// A robot's `state`.
    State(StateMsg),
    /// A coordinator `plan` for one robot.
    Plan(PlanMsg),
    /// A fallback agent's `intent`.
    Intent(IntentMsg),
    /// A coordinator heartbeat.
    Heartbeat(HeartbeatMsg),
    /// A fault the runner applied (`action` in the scenario spelling), and when on the wall
    /// clock (ms since the unix epoch), to set against the agents' own stamps.
    Fault {
        action: String,
        tick: u64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        unix_ms: Option<u64>,
    },
    /// A message under the fleet prefix that did not decode.
    Malformed { key: String, reason: String },
}

/// Writes trace lines as JSONL.
pub struct TraceWriter<W: Write> {
    out: BufWriter<W>,
}

impl<W: Write> TraceWriter<W> {
    pub fn new(out: W) -> Self {
        TraceWriter { out: BufWriter::new(out) }
    }

    pub fn write(&mut self, line: &TraceLine) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, line)?;
        self.out.write_all(b"\n")
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Reads a JSONL trace; a bad line is an error naming the file and line.
pub fn read_trace(path: &Path) -> Result<Vec<TraceLine>, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = Vec::new();
    for (n, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| format!("{}:{}: {e}", path.display(), n + 1))?;
        if line.trim().is_empty() {
            continue;
        }
        let parsed = serde_json::from_str(&line)
            .map_err(|e| format!("{}:{}: not a trace line: {e}", path.display(), n + 1))?;
        lines.push(parsed);
    }
    Ok(lines)
}

/// A robot of the run, as the trajectory rebuild needs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackedRobot {
    pub id: u32,
    pub start: Pos,
}

/// The executed run: `paths[r][t]` and `modes[r][t]` for robot `r` (scenario order) at tick `t`,
/// all padded to the same length by staying in the last cell.
#[derive(Clone, Debug, PartialEq)]
pub struct Executed {
    pub paths: Vec<Vec<Pos>>,
    pub modes: Vec<Vec<Mode>>,
    /// Ticks for which a robot published no state and its previous cell was assumed.
    pub gaps: usize,
    /// The same per robot (in `robots` order).
    pub missed_ticks: Vec<usize>,
    /// The last tick any robot reported.
    pub last_tick: u64,
}

/// Rebuilds the per-tick trajectories from the states in the trace. For a tick with several
/// states of one robot (a mode change is published at once), the last one received wins; a
/// state older than the robot's newest one is ignored (a restarted agent's pre-clock states); a
/// tick without a state repeats the previous cell (counted in `gaps`), and before its first
/// state a robot is at its start.
pub fn rebuild(trace: &[TraceLine], robots: &[TrackedRobot]) -> Executed {
    let index: BTreeMap<u32, usize> = robots.iter().enumerate().map(|(i, r)| (r.id, i)).collect();
    let mut seen: Vec<BTreeMap<u64, (Pos, Mode)>> = vec![BTreeMap::new(); robots.len()];
    for line in trace {
        if let TraceEvent::State(state) = &line.event
            && let Some(&r) = index.get(&state.robot)
        {
            // A restarted agent reports tick 0 until it has the clock: never go back in time.
            let newest = seen[r].keys().next_back().copied().unwrap_or(0);
            if state.tick >= newest {
                seen[r].insert(state.tick, (from_wire_pos(state.pos), state.mode));
            }
        }
    }
    let last_tick = seen.iter().filter_map(|s| s.keys().next_back().copied()).max().unwrap_or(0);
    let mut gaps = 0;
    let mut missed_ticks = Vec::with_capacity(robots.len());
    let mut paths = Vec::with_capacity(robots.len());
    let mut modes = Vec::with_capacity(robots.len());
    for (robot, states) in robots.iter().zip(&seen) {
        let first_mode = states.values().next().map_or(Mode::Centralized, |s| s.1);
        let mut current = (robot.start, first_mode);
        let own_last = states.keys().next_back().copied().unwrap_or(0);
        let (mut path, mut mode, mut missed) = (Vec::new(), Vec::new(), 0);
        for t in 0..=last_tick {
            match states.get(&t) {
                Some(&s) => current = s,
                None if t > 0 && t <= own_last => missed += 1,
                None => {}
            }
            path.push(current.0);
            mode.push(current.1);
        }
        paths.push(path);
        modes.push(mode);
        gaps += missed;
        missed_ticks.push(missed);
    }
    Executed { paths, modes, gaps, missed_ticks, last_tick }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use qfleet_common::wire::WIRE_VERSION;

    pub(crate) fn state(t_ms: f64, robot: u32, tick: u64, pos: [u32; 2], mode: Mode) -> TraceLine {
        TraceLine {
            t_ms,
            event: TraceEvent::State(StateMsg {
                v: WIRE_VERSION,
                robot,
                tick,
                pos,
                goal: [9, 9],
                mode,
                plan_window: None,
                agent: String::new(),
                intent_start: None,
                errand: None,
                errand_done: None,
            }),
        }
    }

    #[test]
    fn lines_round_trip_through_jsonl() {
        let lines = vec![
            state(1.5, 0, 0, [0, 0], Mode::Centralized),
            TraceLine {
                t_ms: 2.0,
                event: TraceEvent::Fault { action: "kill-coordinator".into(), tick: 3, unix_ms: None },
            },
            TraceLine {
                t_ms: 2.5,
                event: TraceEvent::Heartbeat(HeartbeatMsg {
                    v: 1,
                    tick: 4,
                    epoch: 7,
                    robots: 2,
                    coordinator: String::new(),
                }),
            },
            TraceLine {
                t_ms: 3.0,
                event: TraceEvent::Malformed { key: "qfleet/f/robot/1/state".into(), reason: "x".into() },
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.jsonl");
        let mut w = TraceWriter::new(std::fs::File::create(&path).unwrap());
        for l in &lines {
            w.write(l).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.lines().next().unwrap().contains(r#""kind":"state""#), "{text}");
        assert_eq!(read_trace(&path).unwrap(), lines);
        std::fs::write(&path, "{\"t_ms\":1}\n").unwrap();
        let err = read_trace(&path).unwrap_err();
        assert!(err.contains(":1:"), "{err}");
    }

    #[test]
    fn rebuild_fills_gaps_and_pads_to_the_last_tick() {
        let robots =
            [TrackedRobot { id: 5, start: Pos::new(0, 0) }, TrackedRobot { id: 7, start: Pos::new(3, 3) }];
        let trace = vec![
            state(0.0, 5, 0, [0, 0], Mode::Centralized),
            state(1.0, 5, 1, [1, 0], Mode::Centralized),
            // tick 2 missing for robot 5
            state(3.0, 5, 3, [1, 0], Mode::Fallback),
            state(3.1, 7, 0, [3, 3], Mode::Centralized),
            state(3.2, 7, 4, [3, 3], Mode::Arrived),
            // a mode change re-published for the same tick: the last one wins
            state(3.3, 5, 3, [1, 0], Mode::Arrived),
            state(3.4, 99, 9, [1, 1], Mode::Arrived), // unknown robot: ignored
            state(3.5, 7, 0, [2, 2], Mode::Centralized), // restarted agent before the clock: ignored
        ];
        let run = rebuild(&trace, &robots);
        assert_eq!(run.last_tick, 4);
        assert_eq!(
            run.paths[0],
            vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(1, 0), Pos::new(1, 0), Pos::new(1, 0)]
        );
        assert_eq!(run.modes[0][3], Mode::Arrived);
        assert_eq!(run.paths[1], vec![Pos::new(3, 3); 5]);
        // robot 5 misses tick 2, robot 7 ticks 1..=3
        assert_eq!(run.gaps, 4);
    }
}
