//! A lifelong fleet run's errands as the robots did them: rebuilt from each robot's own states
//! (its `errand` and `errand_done`), checked against the executed trajectories with
//! `qfleet_common::lifelong`'s errand check, measured with its measures, and written as JSON
//! lines (`--errands-out`).
//!
//! An errand's `assigned_tick` is the first tick a robot's state names it (the tick it took
//! it), its `done_tick` the first tick a state names it done. Its distance, for the free-flow
//! bound, is the BFS distance from the robot's previous errand cell (or its start) to its cell.

use qfleet_common::Pos;
use qfleet_common::distance::{DistanceTable, UNREACHABLE};
use qfleet_common::grid::Grid;
use qfleet_common::lifelong::{self, ErrandMeasures, ErrandRecord};
use qfleet_common::wire::{StateMsg, from_wire_pos};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

/// What the report says of a lifelong run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LifelongReport {
    /// Ticks the fleet ran.
    pub ticks: u64,
    #[serde(flatten)]
    pub measures: ErrandMeasures,
    /// Ids below the highest one taken that no robot took and that the last coordinator did
    /// not still hold (queued, or sent and not yet taken) when the run ended: sent by a
    /// coordinator that died before any robot took them (see the coordinator's errand book).
    pub errands_skipped: u64,
    /// Why the errands fail their check (one taken by two robots or done twice, done off its
    /// cell, handed to a robot that had one open), when they do.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub errand_violation: Option<String>,
    /// Per robot id: ticks without an errand.
    pub idle_ticks: BTreeMap<u32, u32>,
    /// The run cut at its faults' ticks: the errands done in each stretch, from the start to
    /// the first fault, between faults, and from the last fault to the end (one stretch when
    /// there were none).
    #[serde(default)]
    pub phases: Vec<Phase>,
    /// Ticks after the last fault until the errands done in [`RECOVERY_SPAN`] ticks first
    /// reach the rate of the stretch before the first fault (`None`: never, or no faults).
    #[serde(default)]
    pub recovery_ticks: Option<u64>,
}

/// Errands done in one stretch of a lifelong run (see [`LifelongReport::phases`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Phase {
    /// What began it: `start`, or the fault applied at `from_tick`.
    pub began_with: String,
    pub from_tick: u64,
    pub to_tick: u64,
    pub errands_done: u64,
    /// Errands done per tick in it.
    pub throughput: f64,
}

/// Ticks over which the rate after the last fault is compared with the rate before the first.
pub const RECOVERY_SPAN: u64 = 20;

/// The stretches of a run of `ticks` ticks cut at the `faults` (tick, action), with the
/// errands done in each, and the recovery after the last fault (see [`LifelongReport`]).
pub fn phases(errands: &[ErrandRecord], ticks: u64, faults: &[(u64, String)]) -> (Vec<Phase>, Option<u64>) {
    let mut cuts: Vec<(u64, String)> = faults.iter().filter(|(t, _)| *t > 0 && *t < ticks).cloned().collect();
    cuts.sort_by_key(|(t, _)| *t);
    let done: Vec<u64> = errands.iter().filter_map(|e| e.done_tick.map(u64::from)).collect();
    let count = |from: u64, to: u64| done.iter().filter(|&&d| d > from && d <= to).count() as u64;
    let mut out = Vec::new();
    let mut from = (0, "start".to_string());
    for (tick, action) in cuts.iter().cloned().chain([(ticks, String::new())]) {
        if tick > from.0 {
            let n = count(from.0, tick);
            out.push(Phase {
                began_with: from.1.clone(),
                from_tick: from.0,
                to_tick: tick,
                errands_done: n,
                throughput: (n as f64 / (tick - from.0) as f64 * 1e3).round() / 1e3,
            });
        }
        from = (tick, if action.is_empty() { from.1 } else { format!("{action}@{tick}") });
    }
    let recovery = match (cuts.first(), cuts.last(), out.first()) {
        (Some(_), Some(&(last, _)), Some(before)) => (last..ticks.saturating_sub(RECOVERY_SPAN))
            .find(|&t| count(t, t + RECOVERY_SPAN) as f64 >= before.throughput * RECOVERY_SPAN as f64)
            .map(|t| t - last),
        _ => None,
    };
    (out, recovery)
}

/// Each robot's errands from its states, in id order. `ids[i]` is the robot of `paths[i]`;
/// states of other robots are ignored. An errand two robots name, one done twice, or one a
/// robot stops naming without having done it and never names again (lost), is an error naming
/// it.
pub fn from_states(
    grid: &Grid,
    ids: &[u32],
    starts: &[Pos],
    states: &[StateMsg],
) -> Result<Vec<ErrandRecord>, String> {
    let index: HashMap<u32, usize> = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let mut by_robot: Vec<BTreeMap<u64, &StateMsg>> = vec![BTreeMap::new(); ids.len()];
    for s in states {
        if let Some(&i) = index.get(&s.robot) {
            by_robot[i].insert(s.tick, s);
        }
    }
    let mut records: BTreeMap<u64, ErrandRecord> = BTreeMap::new();
    let mut dropped: BTreeMap<u64, (usize, u32)> = BTreeMap::new();
    for (r, states) in by_robot.iter().enumerate() {
        let (mut on, mut done): (Option<u64>, Option<u64>) = (None, None);
        for (&tick, s) in states {
            let tick =
                u32::try_from(tick).map_err(|_| format!("robot {}: tick {tick} out of range", ids[r]))?;
            if let Some(k) = on
                && s.errand != on
                && s.errand_done != Some(k)
            {
                // Its agent restarted and forgot it: lost unless the robot takes it again.
                dropped.insert(k, (r, tick));
                on = None;
            }
            if s.errand.is_some() && s.errand != on {
                let id = s.errand.unwrap_or_default();
                if dropped.get(&id).is_some_and(|d| d.0 == r) {
                    dropped.remove(&id);
                } else {
                    take(&mut records, id, r, from_wire_pos(s.goal), tick, ids)?;
                }
                on = s.errand;
            }
            if s.errand_done.is_some() && s.errand_done != done {
                let id = s.errand_done.unwrap_or_default();
                if on != Some(id) {
                    // Taken and done between two states: it was on its cell then.
                    take(&mut records, id, r, from_wire_pos(s.pos), tick, ids)?;
                }
                if let Some(e) = records.get_mut(&id) {
                    if e.done_tick.is_some() {
                        return Err(format!("errand {id} is done twice (robot {})", ids[r]));
                    }
                    e.done_tick = Some(tick);
                }
                done = s.errand_done;
                on = s.errand.filter(|&k| k != id);
            }
        }
    }
    if let Some((k, (r, tick))) = dropped.into_iter().next() {
        return Err(format!("errand {k} was lost: robot {} dropped it at tick {tick} undone", ids[r]));
    }
    let mut list: Vec<ErrandRecord> = records.into_values().collect();
    set_distances(grid, starts, &mut list);
    Ok(list)
}

fn take(
    records: &mut BTreeMap<u64, ErrandRecord>,
    id: u64,
    robot: usize,
    cell: Pos,
    tick: u32,
    ids: &[u32],
) -> Result<(), String> {
    if let Some(e) = records.get(&id) {
        return Err(format!(
            "errand {id} was taken twice: by robot {} and robot {}",
            ids[e.robot], ids[robot]
        ));
    }
    records.insert(id, ErrandRecord { id, robot, cell, assigned_tick: tick, done_tick: None, distance: 0 });
    Ok(())
}

/// Each errand's BFS distance from its robot's previous errand cell, or its start.
fn set_distances(grid: &Grid, starts: &[Pos], errands: &mut [ErrandRecord]) {
    let mut order: Vec<usize> = (0..errands.len()).collect();
    order.sort_by_key(|&k| (errands[k].robot, errands[k].assigned_tick));
    let mut tables: HashMap<Pos, DistanceTable> = HashMap::new();
    let mut from: Vec<Pos> = starts.to_vec();
    for k in order {
        let e = &mut errands[k];
        let table =
            tables.entry(e.cell).or_insert_with(|| DistanceTable::from_target(grid, grid.index(e.cell)));
        let d = table.get(grid.index(from[e.robot]));
        e.distance = if d == UNREACHABLE { 0 } else { d };
        from[e.robot] = e.cell;
    }
}

/// Check the errands against the trajectories, and measure them over `ticks` ticks; `held`:
/// the ids the last coordinator still held when it stopped.
pub fn report(
    ids: &[u32],
    paths: &[Vec<Pos>],
    errands: &[ErrandRecord],
    ticks: u64,
    held: &[u64],
) -> LifelongReport {
    let steps = u32::try_from(ticks).unwrap_or(u32::MAX);
    let idle = idle_ticks(paths.len(), errands, steps);
    let violation = lifelong::verify_errands(paths, errands).err();
    let highest = errands.iter().map(|e| e.id + 1).max().unwrap_or(0);
    LifelongReport {
        ticks,
        measures: lifelong::errand_measures(errands, paths.len(), steps, &idle),
        errands_skipped: highest.saturating_sub(errands.len() as u64).saturating_sub(
            held.iter().filter(|&&id| id < highest && !errands.iter().any(|e| e.id == id)).count() as u64,
        ),
        errand_violation: violation,
        idle_ticks: ids.iter().copied().zip(idle).collect(),
        phases: Vec::new(),
        recovery_ticks: None,
    }
}

/// Per robot: ticks in `0..steps` with no errand open.
fn idle_ticks(robots: usize, errands: &[ErrandRecord], steps: u32) -> Vec<u32> {
    let mut busy = vec![0u32; robots];
    for e in errands {
        let end = e.done_tick.unwrap_or(steps).min(steps);
        busy[e.robot] += end.saturating_sub(e.assigned_tick.min(steps));
    }
    busy.into_iter().map(|b| steps.saturating_sub(b)).collect()
}

/// One line of `--errands-out`.
#[derive(Serialize)]
struct Line {
    id: u64,
    robot: u32,
    cell: [u32; 2],
    assigned_tick: u32,
    done_tick: Option<u32>,
}

/// Write every errand as a JSON line: `id`, `robot` (its id), `cell`, `assigned_tick`,
/// `done_tick` (`null`: still open when the run ended).
pub fn write_jsonl(path: &Path, ids: &[u32], errands: &[ErrandRecord]) -> Result<(), String> {
    let fail = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(fail)?);
    for e in errands {
        let line = Line {
            id: e.id,
            robot: ids.get(e.robot).copied().unwrap_or(u32::MAX),
            cell: [e.cell.x, e.cell.y],
            assigned_tick: e.assigned_tick,
            done_tick: e.done_tick,
        };
        let text = serde_json::to_string(&line).map_err(|e| e.to_string())?;
        writeln!(out, "{text}").map_err(fail)?;
    }
    out.flush().map_err(fail)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(
        robot: u32,
        tick: u64,
        pos: [u32; 2],
        goal: [u32; 2],
        on: Option<u64>,
        done: Option<u64>,
    ) -> StateMsg {
        StateMsg { errand: on, errand_done: done, ..StateMsg::new(robot, tick, pos, goal) }
    }

    #[test]
    fn errands_are_rebuilt_from_the_states_and_checked_against_the_trajectories() {
        let grid = Grid::open(4, 1);
        let starts = [Pos::new(0, 0), Pos::new(3, 0)];
        let states = vec![
            state(7, 0, [0, 0], [2, 0], Some(0), None),
            state(7, 1, [1, 0], [2, 0], Some(0), None),
            state(7, 2, [2, 0], [2, 0], None, Some(0)),
            state(7, 3, [2, 0], [2, 0], None, Some(2)),
            state(9, 0, [3, 0], [3, 0], Some(1), None),
            state(9, 1, [3, 0], [3, 0], None, Some(1)),
        ];
        let errands = from_states(&grid, &[7, 9], &starts, &states).unwrap_or_else(|e| panic!("{e}"));
        let got: Vec<(u64, usize, Option<u32>, u32)> =
            errands.iter().map(|e| (e.id, e.robot, e.done_tick, e.distance)).collect();
        assert_eq!(got, [(0, 0, Some(2), 2), (1, 1, Some(1), 0), (2, 0, Some(3), 0)]);
        let paths = vec![
            vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0), Pos::new(2, 0)],
            vec![Pos::new(3, 0); 4],
        ];
        let r = report(&[7, 9], &paths, &errands, 3, &[]);
        assert_eq!((r.measures.errands_done, r.errands_skipped, r.errand_violation.clone()), (3, 0, None));
        assert_eq!(r.idle_ticks, BTreeMap::from([(7, 1), (9, 2)]));
        let mut moved = paths.clone();
        moved[0][2] = Pos::new(1, 0);
        assert!(
            report(&[7, 9], &moved, &errands, 3, &[])
                .errand_violation
                .is_some_and(|v| v.contains("off its cell"))
        );
    }

    #[test]
    fn a_run_is_cut_at_its_faults_and_the_recovery_is_measured() {
        let done = |ticks: &[u32]| -> Vec<ErrandRecord> {
            ticks
                .iter()
                .enumerate()
                .map(|(k, &d)| ErrandRecord {
                    id: k as u64,
                    robot: 0,
                    cell: Pos::new(0, 0),
                    assigned_tick: 0,
                    done_tick: Some(d),
                    distance: 1,
                })
                .collect()
        };
        // one errand a tick before tick 100, none from 100 to 150, one a tick from 160 on
        let ticks: Vec<u32> = (1..=100).chain(161..=300).collect();
        let faults = [(100, "kill-coordinator".to_string()), (150, "restart-coordinator".to_string())];
        let (phases, recovery) = phases(&done(&ticks), 300, &faults);
        let got: Vec<(&str, u64, u64, u64)> =
            phases.iter().map(|p| (p.began_with.as_str(), p.from_tick, p.to_tick, p.errands_done)).collect();
        assert_eq!(
            got,
            [
                ("start", 0, 100, 100),
                ("kill-coordinator@100", 100, 150, 0),
                ("restart-coordinator@150", 150, 300, 140)
            ]
        );
        assert_eq!(recovery, Some(10));
        let (one, none) = super::phases(&done(&ticks), 300, &[]);
        assert_eq!((one.len(), none), (1, None));
    }

    #[test]
    fn an_errand_two_robots_name_is_an_error() {
        let grid = Grid::open(4, 1);
        let states =
            vec![state(1, 0, [0, 0], [2, 0], Some(4), None), state(2, 0, [3, 0], [2, 0], Some(4), None)];
        let err = from_states(&grid, &[1, 2], &[Pos::new(0, 0), Pos::new(3, 0)], &states);
        assert!(err.is_err_and(|e| e.contains("taken twice")));
    }

    #[test]
    fn an_errand_dropped_undone_is_lost() {
        let grid = Grid::open(4, 1);
        let states =
            vec![state(1, 0, [0, 0], [2, 0], Some(4), None), state(1, 1, [0, 0], [2, 0], None, None)];
        let err = from_states(&grid, &[1], &[Pos::new(0, 0)], &states);
        assert!(err.is_err_and(|e| e.contains("errand 4 was lost")));
        // Taken again by the same robot (its agent restarted, the coordinator sent it again).
        let mut again = states.clone();
        again.push(state(1, 2, [0, 0], [2, 0], Some(4), None));
        again.push(state(1, 4, [2, 0], [2, 0], None, Some(4)));
        let errands = from_states(&grid, &[1], &[Pos::new(0, 0)], &again).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            errands.iter().map(|e| (e.id, e.assigned_tick, e.done_tick)).collect::<Vec<_>>(),
            [(4, 0, Some(4))]
        );
    }
}
