//! The study of lifelong fleets (`study --lifelong T`): per scenario and mode, the throughput
//! over the seeds, before the first fault and after the last, and how long the fleet took to
//! get back to its pace (`lifelong.md`, `lifelong.csv`); and the errands done over time, one
//! line per mode, one panel per scenario (`errands.svg`).

use super::{StudyRun, by_cell};
use crate::summary::{Spread, text_or_dash};
use crate::throughput::SAMPLE_TICKS;
use std::fmt::Write as _;
use svg::Document;
use svg::node::element::{Group, Line, Polyline, Rectangle, Text};

const COLOURS: [&str; 6] = ["#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860"];

/// One scenario and mode of a lifelong study over its seeds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LifelongCell {
    pub scenario: String,
    pub mode: String,
    pub runs: usize,
    pub successes: usize,
    pub errands_done: Option<Spread>,
    /// Errands per tick over the whole run.
    pub throughput: Option<Spread>,
    pub throughput_over_bound: Option<Spread>,
    /// Errands per tick before the first fault, and after the last (runs with faults).
    pub before_faults: Option<Spread>,
    pub after_faults: Option<Spread>,
    /// Ticks from the last fault until the fleet worked at its pace before the first (see
    /// [`crate::throughput::Profile::recovered_after_ticks`]).
    pub recovered_after_ticks: Option<Spread>,
    /// Runs with faults whose fleet never got back to that pace.
    pub never_recovered: usize,
    pub conflicts: Option<Spread>,
    /// Per sample of [`SAMPLE_TICKS`]: the median over the seeds of the errands done by then.
    pub done_by_tick: Vec<f64>,
}

/// The runs that were lifelong runs.
fn lifelong_runs(runs: &[StudyRun]) -> impl Iterator<Item = &StudyRun> {
    runs.iter().filter(|r| r.result.as_ref().is_ok_and(|rep| rep.lifelong.is_some()))
}

/// True when the study ran lifelong fleets.
pub fn any(runs: &[StudyRun]) -> bool {
    lifelong_runs(runs).next().is_some()
}

/// Groups the lifelong runs by (scenario, mode) in first-seen order.
pub fn aggregate(runs: &[StudyRun]) -> Vec<LifelongCell> {
    by_cell(runs)
        .into_iter()
        .map(|(scenario, mode, cell_runs)| {
            let reports: Vec<_> = cell_runs
                .iter()
                .filter_map(|r| r.result.as_ref().ok())
                .filter_map(|rep| Some((rep, rep.lifelong.as_ref()?)))
                .collect();
            let spread = |f: &dyn Fn(&crate::errands::LifelongReport) -> Option<f64>| {
                Spread::of(&reports.iter().filter_map(|(_, l)| f(l)).collect::<Vec<f64>>())
            };
            let faulted = |l: &crate::errands::LifelongReport| l.over_time.stretches.len() > 1;
            let samples = reports.iter().map(|(_, l)| l.over_time.done_by_tick.len()).max().unwrap_or(0);
            let done_by_tick = (0..samples)
                .map(|i| {
                    let at: Vec<f64> = reports
                        .iter()
                        .filter_map(|(_, l)| l.over_time.done_by_tick.get(i))
                        .map(|&n| n as f64)
                        .collect();
                    Spread::of(&at).map_or(0.0, |s| s.median)
                })
                .collect();
            LifelongCell {
                scenario: scenario.to_string(),
                mode: mode.to_string(),
                runs: cell_runs.len(),
                successes: reports.iter().filter(|(r, _)| r.success).count(),
                errands_done: spread(&|l| Some(l.measures.errands_done as f64)),
                throughput: spread(&|l| Some(l.measures.throughput)),
                throughput_over_bound: spread(&|l| Some(l.measures.throughput_over_bound)),
                before_faults: spread(&|l| faulted(l).then(|| l.over_time.stretches[0].throughput)),
                after_faults: spread(&|l| {
                    faulted(l).then(|| l.over_time.stretches.last().map_or(0.0, |s| s.throughput))
                }),
                recovered_after_ticks: spread(&|l| l.over_time.recovered_after_ticks.map(|t| t as f64)),
                never_recovered: reports
                    .iter()
                    .filter(|(_, l)| faulted(l) && l.over_time.recovered_after_ticks.is_none())
                    .count(),
                conflicts: Spread::of(
                    &reports
                        .iter()
                        .map(|(r, _)| (r.conflicts.vertex + r.conflicts.swap) as f64)
                        .collect::<Vec<f64>>(),
                ),
                done_by_tick,
            }
        })
        .collect()
}

/// The Markdown table of a lifelong study, `median [Q1, Q3]` over the seeds.
pub fn markdown(runs: &[StudyRun]) -> String {
    let mut out = String::from(
        "| scenario | mode | success | errands done | per tick | of free-flow | per tick before the faults \
         | per tick after the last fault | back to its pace after (ticks) | never back | conflicts |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in aggregate(runs) {
        let _ = writeln!(
            out,
            "| {} | {} | {}/{} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.scenario,
            c.mode,
            c.successes,
            c.runs,
            text_or_dash(&c.errands_done, 0),
            text_or_dash(&c.throughput, 3),
            text_or_dash(&c.throughput_over_bound, 3),
            text_or_dash(&c.before_faults, 3),
            text_or_dash(&c.after_faults, 3),
            text_or_dash(&c.recovered_after_ticks, 0),
            c.never_recovered,
            text_or_dash(&c.conflicts, 0),
        );
    }
    out
}

/// One CSV row per lifelong cell: counts, and the median of each measure.
pub fn csv(runs: &[StudyRun]) -> String {
    let mut out = ::csv::Writer::from_writer(Vec::new());
    let _ = out.write_record([
        "scenario",
        "mode",
        "runs",
        "successes",
        "errands_done",
        "throughput",
        "throughput_over_bound",
        "before_faults",
        "after_faults",
        "recovered_after_ticks",
        "never_recovered",
        "conflicts",
    ]);
    let median = |s: &Option<Spread>| {
        s.as_ref().map_or(String::new(), |s| format!("{}", (s.median * 1000.0).round() / 1000.0))
    };
    for c in aggregate(runs) {
        let row = [
            c.scenario.clone(),
            c.mode.clone(),
            c.runs.to_string(),
            c.successes.to_string(),
            median(&c.errands_done),
            median(&c.throughput),
            median(&c.throughput_over_bound),
            median(&c.before_faults),
            median(&c.after_faults),
            median(&c.recovered_after_ticks),
            c.never_recovered.to_string(),
            median(&c.conflicts),
        ];
        if let Err(err) = out.write_record(&row) {
            tracing::warn!("lifelong study CSV: row {} {} not written: {err}", c.scenario, c.mode);
        }
    }
    out.into_inner().map(|bytes| String::from_utf8_lossy(&bytes).into_owned()).unwrap_or_default()
}

/// Errands done over time: one panel per scenario, one line per mode (the median over the
/// seeds at every sample), with the mode legend on top.
pub fn plot(runs: &[StudyRun]) -> Document {
    let cells = aggregate(runs);
    let mut scenarios: Vec<&str> = Vec::new();
    let mut modes: Vec<&str> = Vec::new();
    for c in &cells {
        if !scenarios.contains(&c.scenario.as_str()) {
            scenarios.push(&c.scenario);
        }
        if !modes.contains(&c.mode.as_str()) {
            modes.push(&c.mode);
        }
    }
    let (width, left, right, panel_h) = (720.0, 70.0, 20.0, 260.0);
    let legend_h = 20.0 + 18.0 * modes.len() as f64;
    let height = legend_h + panel_h * scenarios.len().max(1) as f64;
    let mut doc = Document::new()
        .set("viewBox", (0, 0, width, height))
        .set("width", width)
        .set("height", height)
        .set("font-family", "sans-serif")
        .set("font-size", 12)
        .add(Rectangle::new().set("width", width).set("height", height).set("fill", "white"));
    for (m, mode) in modes.iter().enumerate() {
        let y = 8.0 + m as f64 * 18.0;
        doc = doc
            .add(
                Rectangle::new()
                    .set("x", left)
                    .set("y", y)
                    .set("width", 12)
                    .set("height", 12)
                    .set("fill", COLOURS[m % COLOURS.len()]),
            )
            .add(Text::new(format!("mode {mode}")).set("x", left + 17.0).set("y", y + 11.0));
    }
    let frame = Frame { left, width: width - left - right, height: panel_h };
    for (s, scenario) in scenarios.iter().enumerate() {
        let lines: Vec<(usize, &LifelongCell)> = modes
            .iter()
            .enumerate()
            .filter_map(|(m, mode)| {
                Some((m, cells.iter().find(|c| c.scenario == *scenario && c.mode == *mode)?))
            })
            .collect();
        doc = doc.add(panel(scenario, &lines, &frame, legend_h + s as f64 * panel_h));
    }
    doc
}

struct Frame {
    left: f64,
    width: f64,
    height: f64,
}

fn panel(scenario: &str, lines: &[(usize, &LifelongCell)], f: &Frame, y0: f64) -> Group {
    let (top, plot_h) = (y0 + 34.0, f.height - 34.0 - 40.0);
    let base_y = top + plot_h;
    let samples = lines.iter().map(|(_, c)| c.done_by_tick.len()).max().unwrap_or(0).max(2);
    let max_done = lines.iter().flat_map(|(_, c)| c.done_by_tick.iter().copied()).fold(1.0, f64::max);
    let max_tick = (samples - 1) as f64 * SAMPLE_TICKS as f64;
    let x_of = |tick: f64| f.left + f.width * tick / max_tick.max(1.0);
    let y_of = |done: f64| base_y - plot_h * done / max_done;
    let mut g = Group::new()
        .add(
            Text::new(format!("{scenario}: errands done"))
                .set("x", f.left)
                .set("y", y0 + 22.0)
                .set("font-weight", "bold")
                .set("font-size", 14),
        )
        .add(axis(f.left, top, f.left, base_y))
        .add(axis(f.left, base_y, f.left + f.width, base_y))
        .add(
            Text::new("tick")
                .set("x", f.left + f.width / 2.0)
                .set("y", base_y + 32.0)
                .set("text-anchor", "middle"),
        );
    for k in 0..=4 {
        let tick = max_tick * k as f64 / 4.0;
        let done = max_done * k as f64 / 4.0;
        g = g
            .add(
                Text::new(format!("{tick:.0}"))
                    .set("x", x_of(tick))
                    .set("y", base_y + 15.0)
                    .set("text-anchor", "middle")
                    .set("font-size", 11),
            )
            .add(
                Text::new(format!("{done:.0}"))
                    .set("x", f.left - 6.0)
                    .set("y", y_of(done) + 4.0)
                    .set("text-anchor", "end")
                    .set("font-size", 11),
            );
    }
    for (m, cell) in lines {
        let points: Vec<String> = cell
            .done_by_tick
            .iter()
            .enumerate()
            .map(|(i, &done)| format!("{:.1},{:.1}", x_of(i as f64 * SAMPLE_TICKS as f64), y_of(done)))
            .collect();
        g = g.add(
            Polyline::new()
                .set("points", points.join(" "))
                .set("fill", "none")
                .set("stroke", COLOURS[m % COLOURS.len()])
                .set("stroke-width", 2)
                .add(svg::node::element::Title::new(format!("{scenario}, {}", cell.mode))),
        );
    }
    g
}

fn axis(x1: f64, y1: f64, x2: f64, y2: f64) -> Line {
    Line::new().set("x1", x1).set("y1", y1).set("x2", x2).set("y2", y2).set("stroke", "black")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::errands::LifelongReport;
    use crate::report::Report;
    use crate::throughput;
    use qfleet_common::Pos;
    use qfleet_common::lifelong::{ErrandMeasures, ErrandRecord};

    /// A run of 200 ticks doing one errand every `every` ticks, but none from `gap.0` to `gap.1`.
    fn run(mode: &str, seed: u64, every: u32, gap: Option<(u32, u32)>) -> StudyRun {
        let done: Vec<u32> =
            (0..200).step_by(every as usize).filter(|t| gap.is_none_or(|(a, b)| *t < a || *t >= b)).collect();
        let errands: Vec<ErrandRecord> = done
            .iter()
            .enumerate()
            .map(|(id, &t)| ErrandRecord {
                id: id as u64,
                robot: 0,
                cell: Pos::new(0, 0),
                assigned_tick: 0,
                done_tick: Some(t),
                distance: 1,
            })
            .collect();
        let faults: Vec<(String, u64)> = gap
            .map(|(a, b)| {
                vec![("kill-coordinator".into(), a as u64), ("restart-coordinator".into(), b as u64)]
            })
            .unwrap_or_default();
        let lifelong = LifelongReport {
            ticks: 200,
            measures: ErrandMeasures {
                errands_done: errands.len(),
                throughput: errands.len() as f64 / 200.0,
                ..ErrandMeasures::default()
            },
            over_time: throughput::profile(&errands, 200, &faults),
            ..LifelongReport::default()
        };
        let report = Report { success: true, lifelong: Some(lifelong), ..Report::default() };
        StudyRun { scenario: "w".into(), mode: mode.into(), seed, wall_s: 1.0, result: Ok(report) }
    }

    #[test]
    fn a_cell_gives_the_throughput_around_its_faults_and_the_median_curve() {
        let runs = vec![
            run("centralized", 1, 1, None),
            run("centralized", 2, 2, None),
            run("kill+restart", 1, 1, Some((60, 100))),
        ];
        assert!(any(&runs));
        let cells = aggregate(&runs);
        assert_eq!(cells.len(), 2);
        let calm = &cells[0];
        assert_eq!(calm.throughput.as_ref().map(|s| s.median), Some(0.75));
        assert_eq!((calm.before_faults, calm.recovered_after_ticks), (None, None));
        assert_eq!(calm.done_by_tick.get(1), Some(&8.5), "median of 11 and 6 done by tick 10");
        let faulted = &cells[1];
        assert_eq!(faulted.before_faults.as_ref().map(|s| s.median), Some(1.0));
        assert_eq!(faulted.recovered_after_ticks.as_ref().map(|s| s.median), Some(0.0));
        assert_eq!(faulted.never_recovered, 0);
        let table = markdown(&runs);
        assert_eq!(table.lines().count(), 4, "{table}");
        assert!(table.contains("| w | kill+restart | 1/1 |"), "{table}");
        let svg = plot(&runs).to_string();
        assert_eq!(svg.matches("<polyline").count(), 2, "one line per mode");
        assert_eq!(csv(&runs).lines().count(), 3);
    }
}
