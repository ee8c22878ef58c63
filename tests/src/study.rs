//! The study: every scenario under every mode (centralized, coordinator faults, no
//! coordinator) and seed, run for real, summarised as a Markdown table, a CSV of every run, and
//! an SVG plot comparing the modes.

use crate::faults::Mode;
use crate::report::Report;
use crate::runner::{self, RunOptions, Source};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use svg::Document;
use svg::node::element::{Group, Line, Rectangle, Text};

/// What to study.
pub struct StudyOptions {
    pub scenarios: Vec<PathBuf>,
    pub modes: Vec<Mode>,
    pub seeds: u64,
    /// Settings shared by every run (tick length, ...); faults and seed are set per run.
    pub base: RunOptions,
    pub out: PathBuf,
}

/// One run of the matrix.
#[derive(Clone, Debug)]
pub struct StudyRun {
    pub scenario: String,
    pub mode: String,
    pub seed: u64,
    /// The report, or why the run could not be made.
    pub result: Result<Report, String>,
}

/// Runs the matrix and writes `results.md`, `results.csv`, `results.svg` and one report per
/// run under `runs/`; returns the Markdown table.
pub fn run(opts: &StudyOptions) -> Result<String, String> {
    let runs_dir = opts.out.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(|e| format!("{}: {e}", runs_dir.display()))?;
    let mut runs = Vec::new();
    for path in &opts.scenarios {
        let scenario = scenario_name(path);
        for mode in &opts.modes {
            for seed in 1..=opts.seeds {
                let label = format!("{scenario}-{}-{seed}", sanitize(&mode.name));
                tracing::info!("study: {label}");
                let run_opts = RunOptions {
                    faults: Some(mode.faults.clone()),
                    seed: Some(seed),
                    work_dir: Some(runs_dir.join(&label)),
                    progress: false,
                    ..opts.base.clone()
                };
                let result = runner::run(&Source::Toml(path.clone()), &run_opts).map(|o| o.report);
                if let Ok(report) = &result {
                    let json = serde_json::to_string_pretty(report).map_err(|e| e.to_string())?;
                    let file = runs_dir.join(format!("{label}.json"));
                    std::fs::write(&file, json).map_err(|e| format!("{}: {e}", file.display()))?;
                }
                if let Err(err) = &result {
                    tracing::warn!("study: {label} failed: {err}");
                }
                runs.push(StudyRun { scenario: scenario.clone(), mode: mode.name.clone(), seed, result });
            }
        }
    }
    let table = markdown(&runs);
    write(&opts.out.join("results.md"), &table)?;
    write(&opts.out.join("results.csv"), &csv(&runs))?;
    write(&opts.out.join("results.svg"), &plot(&runs).to_string())?;
    Ok(table)
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

fn scenario_name(path: &Path) -> String {
    path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

fn sanitize(text: &str) -> String {
    text.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// Aggregates over the seeds of one scenario and mode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cell {
    pub scenario: String,
    pub mode: String,
    pub runs: usize,
    pub errors: usize,
    pub successes: usize,
    pub soc_mean: f64,
    pub soc_lb: usize,
    pub conflicts_centralized: usize,
    pub conflicts_fallback: usize,
    pub fallback_ticks_mean: f64,
    pub detection_ms_max: Option<f64>,
    pub rejoin_ms_max: Option<f64>,
    pub plan_ms_p99_max: Option<f64>,
    pub stalls_mean: f64,
}

fn max_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.max(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Groups runs by (scenario, mode) in first-seen order.
pub fn aggregate(runs: &[StudyRun]) -> Vec<Cell> {
    let mut cells: Vec<Cell> = Vec::new();
    for run in runs {
        let index = match cells.iter().position(|c| c.scenario == run.scenario && c.mode == run.mode) {
            Some(i) => i,
            None => {
                cells.push(Cell {
                    scenario: run.scenario.clone(),
                    mode: run.mode.clone(),
                    ..Cell::default()
                });
                cells.len() - 1
            }
        };
        let cell = &mut cells[index];
        cell.runs += 1;
        let Ok(r) = &run.result else {
            cell.errors += 1;
            continue;
        };
        let done = (cell.runs - cell.errors - 1) as f64;
        let mean = |old: f64, new: f64| (old * done + new) / (done + 1.0);
        cell.successes += usize::from(r.success);
        cell.soc_mean = mean(cell.soc_mean, r.soc as f64);
        cell.soc_lb = r.soc_lb;
        let by = &r.conflicts.by_mode;
        cell.conflicts_centralized += by.centralized.vertex + by.centralized.swap;
        cell.conflicts_fallback += by.fallback.vertex + by.fallback.swap;
        cell.fallback_ticks_mean = mean(cell.fallback_ticks_mean, r.fallback.ticks_in_fallback as f64);
        cell.detection_ms_max = max_opt(cell.detection_ms_max, r.fallback.detection_ms_max);
        cell.rejoin_ms_max = max_opt(cell.rejoin_ms_max, r.fallback.rejoin_ms_max);
        cell.plan_ms_p99_max = max_opt(cell.plan_ms_p99_max, r.windows.plan_ms_p99);
        cell.stalls_mean = mean(cell.stalls_mean, r.stalls as f64);
    }
    cells
}

fn opt_ms(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.0}"))
}

/// The Markdown summary table, one row per scenario and mode.
pub fn markdown(runs: &[StudyRun]) -> String {
    let mut out = String::from(
        "| scenario | mode | success | SOC (mean) | SOC LB | conflicts centr. | conflicts fallback \
         | fallback robot-ticks (mean) | detection ms (max) | rejoin ms (max) | plan p99 ms (max) \
         | stalls (mean) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in aggregate(runs) {
        let errors = if c.errors > 0 { format!(" ({} errors)", c.errors) } else { String::new() };
        let _ = writeln!(
            out,
            "| {} | {} | {}/{}{} | {:.1} | {} | {} | {} | {:.1} | {} | {} | {} | {:.1} |",
            c.scenario,
            c.mode,
            c.successes,
            c.runs,
            errors,
            c.soc_mean,
            c.soc_lb,
            c.conflicts_centralized,
            c.conflicts_fallback,
            c.fallback_ticks_mean,
            opt_ms(c.detection_ms_max),
            opt_ms(c.rejoin_ms_max),
            c.plan_ms_p99_max.map_or_else(|| "-".into(), |v| format!("{v:.1}")),
            c.stalls_mean
        );
    }
    out
}

/// One row of `results.csv`: a run, or (with `error`) a run that could not be made.
#[derive(Default, serde::Serialize)]
struct CsvRow<'a> {
    scenario: &'a str,
    mode: &'a str,
    seed: u64,
    error: Option<&'a str>,
    success: Option<bool>,
    agents: Option<usize>,
    arrived: Option<usize>,
    makespan: Option<usize>,
    soc: Option<usize>,
    soc_lb: Option<usize>,
    vertex: Option<usize>,
    swap: Option<usize>,
    centralized_vertex: Option<usize>,
    centralized_swap: Option<usize>,
    fallback_vertex: Option<usize>,
    fallback_swap: Option<usize>,
    agents_switched: Option<usize>,
    detection_ms_max: Option<f64>,
    rejoin_ms_max: Option<f64>,
    ticks_in_fallback: Option<usize>,
    windows_planned: Option<u64>,
    missed_deadline: Option<u64>,
    repaired: Option<u64>,
    plan_ms_p50: Option<f64>,
    plan_ms_p99: Option<f64>,
    messages_sent: Option<u64>,
    malformed_dropped: Option<u64>,
    stalls: Option<u64>,
}

/// One CSV row per run (written with the `csv` crate: quoting and empty fields are its job).
pub fn csv(runs: &[StudyRun]) -> String {
    let mut out = ::csv::Writer::from_writer(Vec::new());
    let round = |v: Option<f64>| v.map(|v| (v * 1000.0).round() / 1000.0);
    for run in runs {
        let base = CsvRow { scenario: &run.scenario, mode: &run.mode, seed: run.seed, ..CsvRow::default() };
        let row = match &run.result {
            Err(err) => CsvRow { error: Some(err), ..base },
            Ok(r) => {
                let c = &r.conflicts;
                CsvRow {
                    success: Some(r.success),
                    agents: Some(r.agents),
                    arrived: Some(r.arrived),
                    makespan: Some(r.makespan),
                    soc: Some(r.soc),
                    soc_lb: Some(r.soc_lb),
                    vertex: Some(c.vertex),
                    swap: Some(c.swap),
                    centralized_vertex: Some(c.by_mode.centralized.vertex),
                    centralized_swap: Some(c.by_mode.centralized.swap),
                    fallback_vertex: Some(c.by_mode.fallback.vertex),
                    fallback_swap: Some(c.by_mode.fallback.swap),
                    agents_switched: Some(r.fallback.agents_switched),
                    detection_ms_max: round(r.fallback.detection_ms_max),
                    rejoin_ms_max: round(r.fallback.rejoin_ms_max),
                    ticks_in_fallback: Some(r.fallback.ticks_in_fallback),
                    windows_planned: Some(r.windows.planned),
                    missed_deadline: Some(r.windows.missed_deadline),
                    repaired: Some(r.windows.repaired),
                    plan_ms_p50: round(r.windows.plan_ms_p50),
                    plan_ms_p99: round(r.windows.plan_ms_p99),
                    messages_sent: Some(r.messages.sent),
                    malformed_dropped: Some(r.messages.malformed_dropped),
                    stalls: Some(r.stalls),
                    ..base
                }
            }
        };
        if let Err(err) = out.serialize(&row) {
            tracing::warn!("study CSV: row {} {} {} not written: {err}", run.scenario, run.mode, run.seed);
        }
    }
    out.into_inner().map(|bytes| String::from_utf8_lossy(&bytes).into_owned()).unwrap_or_default()
}

const COLOURS: [&str; 6] = ["#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860"];

/// One measure of the plot: its title, its y-axis label, how to read it off a cell, and whether
/// its axis starts at zero (a ratio such as SOC / lower bound does not: 1.0 is its floor).
struct Measure {
    title: &'static str,
    axis: &'static str,
    value: fn(&Cell) -> Option<f64>,
    from_zero: bool,
}

const MEASURES: [Measure; 4] = [
    Measure {
        title: "Success rate",
        axis: "runs with every robot at its goal",
        value: |c| (c.runs > 0).then(|| c.successes as f64 / c.runs as f64),
        from_zero: true,
    },
    Measure {
        title: "Solution quality",
        axis: "sum of costs / lower bound",
        value: |c| (c.soc_lb > 0 && c.runs > c.errors).then(|| c.soc_mean / c.soc_lb as f64),
        from_zero: false,
    },
    Measure {
        title: "Conflicts in the executed run",
        axis: "vertex + swap conflicts (all seeds)",
        value: |c| (c.runs > c.errors).then(|| (c.conflicts_centralized + c.conflicts_fallback) as f64),
        from_zero: true,
    },
    Measure {
        title: "Time in fallback",
        axis: "robot-ticks in fallback (mean)",
        value: |c| (c.runs > c.errors).then_some(c.fallback_ticks_mean),
        from_zero: true,
    },
];

/// Axis ticks: a round step giving about `n` intervals over `[lo, hi]`, and the first and last
/// tick enclosing the range.
fn axis_ticks(lo: f64, hi: f64, n: usize) -> (f64, f64, f64) {
    let span = (hi - lo).max(1e-9);
    let raw = span / n.max(1) as f64;
    let power = 10f64.powf(raw.log10().floor());
    let step =
        [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * power).find(|s| *s >= raw).unwrap_or(10.0 * power);
    ((lo / step + 1e-9).floor() * step, (hi / step - 1e-9).ceil() * step, step)
}

/// `v` with as many decimals as `step` needs (0.25 -> 2, 0.2 -> 1, 5 -> 0).
fn tick_label(v: f64, step: f64) -> String {
    let digits = (0..4usize)
        .find(|&d| {
            let scaled = step * 10f64.powi(d as i32);
            (scaled - scaled.round()).abs() < 1e-6
        })
        .unwrap_or(4);
    format!("{v:.digits$}")
}

/// One panel per measure, stacked: grouped bars (one group per scenario, one bar per mode,
/// the value written above each bar), a y axis with ticks and gridlines, the scenario names
/// under their groups and the mode legend on top.
pub fn plot(runs: &[StudyRun]) -> Document {
    let cells = aggregate(runs);
    let mut scenarios: Vec<String> = Vec::new();
    let mut modes: Vec<String> = Vec::new();
    for c in &cells {
        if !scenarios.contains(&c.scenario) {
            scenarios.push(c.scenario.clone());
        }
        if !modes.contains(&c.mode) {
            modes.push(c.mode.clone());
        }
    }
    let bar_w = 26.0;
    let group_w = bar_w * modes.len().max(1) as f64 + 30.0;
    let (left, right) = (78.0, 20.0);
    let width = (left + right + group_w * scenarios.len().max(1) as f64).max(560.0);
    // Legend columns as wide as the longest label (12 px sans-serif, about 7 px a character).
    let longest = modes.iter().map(|m| m.to_string().chars().count() + 5).max().unwrap_or(8);
    let col_w = (longest as f64 * 7.0 + 30.0).max(170.0);
    let per_row = (((width - left) / col_w).floor() as usize).max(1);
    let legend_h = 20.0 + 18.0 * modes.len().div_ceil(per_row) as f64;
    let panel_h = 230.0;
    let height = legend_h + panel_h * MEASURES.len() as f64;
    let mut doc = Document::new()
        .set("viewBox", (0, 0, width, height))
        .set("width", width)
        .set("height", height)
        .set("font-family", "sans-serif")
        .set("font-size", 12);
    doc = doc.add(Rectangle::new().set("width", width).set("height", height).set("fill", "white"));
    for (m, mode) in modes.iter().enumerate() {
        let (x, y) = (left + (m % per_row) as f64 * col_w, 8.0 + (m / per_row) as f64 * 18.0);
        doc = doc
            .add(
                Rectangle::new()
                    .set("x", x)
                    .set("y", y)
                    .set("width", 12)
                    .set("height", 12)
                    .set("fill", COLOURS[m % COLOURS.len()]),
            )
            .add(Text::new(format!("mode {mode}")).set("x", x + 17.0).set("y", y + 11.0));
    }
    let layout = Layout { left, width: width - left - right, group_w, bar_w };
    for (i, measure) in MEASURES.iter().enumerate() {
        let y0 = legend_h + i as f64 * panel_h;
        doc = doc.add(panel(measure, &cells, &scenarios, &modes, &layout, y0, panel_h));
    }
    doc
}

struct Layout {
    left: f64,
    width: f64,
    group_w: f64,
    bar_w: f64,
}

fn panel(
    measure: &Measure,
    cells: &[Cell],
    scenarios: &[String],
    modes: &[String],
    l: &Layout,
    y0: f64,
    h: f64,
) -> Group {
    let (top, plot_h) = (y0 + 34.0, h - 34.0 - 40.0);
    let base_y = top + plot_h;
    let values: Vec<f64> = cells.iter().filter_map(measure.value).collect();
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let mut g = Group::new().add(
        Text::new(measure.title)
            .set("x", l.left)
            .set("y", y0 + 22.0)
            .set("font-weight", "bold")
            .set("font-size", 14),
    );
    let (lo, hi, step) = if values.is_empty() {
        (0.0, 1.0, 0.25)
    } else if measure.from_zero {
        axis_ticks(0.0, max.max(if max <= 0.0 { 1.0 } else { max }), 5)
    } else {
        let pad = ((max - min) * 0.15).max(0.02);
        axis_ticks((min - pad).max(0.0), max + pad, 5)
    };
    let y_of = |v: f64| base_y - plot_h * ((v - lo) / (hi - lo).max(1e-12)).clamp(0.0, 1.0);
    let mut tick = lo;
    while tick <= hi + step * 1e-6 {
        let y = y_of(tick);
        g = g
            .add(
                Line::new()
                    .set("x1", l.left)
                    .set("x2", l.left + l.width)
                    .set("y1", y)
                    .set("y2", y)
                    .set("stroke", "#e0e0e0"),
            )
            .add(
                Line::new()
                    .set("x1", l.left - 4.0)
                    .set("x2", l.left)
                    .set("y1", y)
                    .set("y2", y)
                    .set("stroke", "black"),
            )
            .add(
                Text::new(tick_label(tick, step))
                    .set("x", l.left - 7.0)
                    .set("y", y + 4.0)
                    .set("text-anchor", "end")
                    .set("font-size", 11),
            );
        tick += step;
    }
    let axis_x = 16.0;
    let axis_y = top + plot_h / 2.0;
    g = g
        .add(
            Text::new(measure.axis)
                .set("x", axis_x)
                .set("y", axis_y)
                .set("text-anchor", "middle")
                .set("font-size", 10)
                .set("transform", format!("rotate(-90 {axis_x} {axis_y})")),
        )
        .add(
            Line::new()
                .set("x1", l.left)
                .set("x2", l.left)
                .set("y1", top)
                .set("y2", base_y)
                .set("stroke", "black"),
        )
        .add(
            Line::new()
                .set("x1", l.left)
                .set("x2", l.left + l.width)
                .set("y1", base_y)
                .set("y2", base_y)
                .set("stroke", "black"),
        );
    if !measure.from_zero && lo > 0.0 {
        g = g.add(
            Text::new(format!("axis starts at {}", tick_label(lo, step)))
                .set("x", l.left + l.width)
                .set("y", y0 + 22.0)
                .set("text-anchor", "end")
                .set("font-size", 10)
                .set("fill", "#555555"),
        );
    }
    if values.iter().all(|v| *v == 0.0) && !values.is_empty() {
        g = g.add(
            Text::new("0 in every run")
                .set("x", l.left + l.width / 2.0)
                .set("y", top + plot_h / 2.0)
                .set("text-anchor", "middle")
                .set("fill", "#555555"),
        );
    }
    for (s, scenario) in scenarios.iter().enumerate() {
        let gx = l.left + s as f64 * l.group_w + 15.0;
        for (m, mode) in modes.iter().enumerate() {
            let Some(cell) = cells.iter().find(|c| &c.scenario == scenario && &c.mode == mode) else {
                continue;
            };
            let x = gx + m as f64 * l.bar_w;
            let Some(value) = (measure.value)(cell) else {
                g = g.add(
                    Text::new("n/a")
                        .set("x", x + l.bar_w * 0.45)
                        .set("y", base_y - 4.0)
                        .set("text-anchor", "middle")
                        .set("font-size", 9),
                );
                continue;
            };
            let y = y_of(value);
            g = g
                .add(
                    Rectangle::new()
                        .set("x", x)
                        .set("y", y)
                        .set("width", l.bar_w * 0.9)
                        .set("height", (base_y - y).max(0.0))
                        .set("fill", COLOURS[m % COLOURS.len()])
                        .add(svg::node::element::Title::new(format!("{scenario}, {mode}: {value:.3}"))),
                )
                .add(
                    Text::new(tick_label(value, step / 10.0))
                        .set("x", x + l.bar_w * 0.45)
                        .set("y", y - 3.0)
                        .set("text-anchor", "middle")
                        .set("font-size", 9),
                );
        }
        g = g.add(
            Text::new(scenario.as_str())
                .set("x", gx + l.bar_w * modes.len() as f64 / 2.0)
                .set("y", base_y + 16.0)
                .set("text-anchor", "middle")
                .set("font-size", 11),
        );
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{
        ConflictCount, Conflicts, ConflictsByMode, FallbackReport, MessagesReport, WindowsReport,
    };

    fn report(success: bool, soc: usize, fallback_conflicts: usize) -> Report {
        Report {
            success,
            agents: 4,
            arrived: 4,
            makespan: 10,
            soc,
            soc_lb: 20,
            conflicts: Conflicts {
                vertex: fallback_conflicts,
                swap: 0,
                by_mode: ConflictsByMode {
                    centralized: ConflictCount::default(),
                    fallback: ConflictCount { vertex: fallback_conflicts, swap: 0 },
                },
            },
            fallback: FallbackReport {
                agents_switched: 4,
                detection_ms_max: Some(12.0),
                rejoin_ms_max: None,
                ticks_in_fallback: 8,
            },
            windows: WindowsReport { planned: 3, plan_ms_p99: Some(4.5), ..Default::default() },
            messages: MessagesReport { sent: 100, malformed_dropped: 0 },
            stalls: 2,
            ..Default::default()
        }
    }

    fn runs() -> Vec<StudyRun> {
        let mk =
            |mode: &str, seed, result| StudyRun { scenario: "s".into(), mode: mode.into(), seed, result };
        vec![
            mk("centralized", 1, Ok(report(true, 22, 0))),
            mk("centralized", 2, Ok(report(true, 24, 0))),
            mk("kill@5", 1, Ok(report(false, 30, 1))),
            mk("kill@5", 2, Err("coordinator exited".into())),
        ]
    }

    #[test]
    fn cells_average_over_seeds_and_count_errors() {
        let cells = aggregate(&runs());
        assert_eq!(cells.len(), 2);
        assert_eq!((cells[0].runs, cells[0].successes), (2, 2));
        assert_eq!(cells[0].soc_mean, 23.0);
        assert_eq!((cells[1].runs, cells[1].errors, cells[1].successes), (2, 1, 0));
        assert_eq!(cells[1].conflicts_fallback, 1);
        assert_eq!(cells[1].detection_ms_max, Some(12.0));
    }

    #[test]
    fn outputs_have_a_row_per_cell_or_run() {
        let runs = runs();
        let md = markdown(&runs);
        assert_eq!(md.lines().count(), 2 + 2);
        assert!(md.contains("| s | kill@5 | 0/2 (1 errors) |"), "{md}");
        let text = csv(&runs);
        let mut reader = ::csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().unwrap().clone();
        assert_eq!(&header[0], "scenario");
        let rows: Vec<::csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 4);
        assert!(rows.iter().all(|r| r.len() == header.len()));
        let error_col = header.iter().position(|h| h == "error").unwrap();
        assert_eq!(&rows[3][error_col], "coordinator exited");
        let svg = plot(&runs).to_string();
        assert!(svg.starts_with("<svg"));
        assert!(svg.contains("Success rate") && svg.contains("kill@5"));
        assert!(svg.matches("<rect").count() > 4 * 2);
        // The SOC ratio (1.1 and 1.5 here) gets an axis that does not start at zero.
        assert!(svg.contains("axis starts at 1"), "{svg}");
    }

    #[test]
    fn axis_ticks_are_round_and_enclose_the_range() {
        assert_eq!(axis_ticks(0.0, 1.0, 5), (0.0, 1.0, 0.2));
        let (lo, hi, step) = axis_ticks(1.02, 1.43, 5);
        assert_eq!(step, 0.1);
        assert!((lo - 1.0).abs() < 1e-9 && (hi - 1.5).abs() < 1e-9, "{lo} {hi}");
        assert_eq!(tick_label(1.25, 0.05), "1.25");
        assert_eq!(tick_label(3.0, 1.0), "3");
        assert_eq!(tick_label(0.4, 0.2), "0.4");
    }
}
