//! The study: every scenario under every mode (centralized, coordinator faults, no
//! coordinator) and seed, run for real, summarised per scenario and mode (median and quartiles
//! over the seeds) as a Markdown table and a CSV, with a CSV of every run and an SVG plot
//! comparing the modes.

pub mod lifelong;

use crate::faults::Mode;
use crate::instances;
use crate::report::Report;
use crate::runner::{self, RunOptions, Source};
use crate::summary::{Spread, text_or_dash};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;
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
    /// Wall-clock seconds the run took (set-up, fleet, teardown).
    pub wall_s: f64,
    /// The report, or why the run could not be made.
    pub result: Result<Report, String>,
}

/// Runs the matrix, seed by seed (seeds `--seed` on, 1 on by default; a study stopped early
/// has whole seeds), and after every run rewrites `results.md`, `cells.csv`, `results.csv` and
/// `results.svg` (and, for lifelong fleets, `lifelong.md`, `lifelong.csv` and `errands.svg`,
/// see [`lifelong`]); one report and
/// work folder per run go under `runs/`, each seed's scenario file under `instances/`.
/// Returns the Markdown table.
pub fn run(opts: &StudyOptions) -> Result<String, String> {
    let runs_dir = opts.out.join("runs");
    let instances_dir = opts.out.join("instances");
    std::fs::create_dir_all(&runs_dir).map_err(|e| format!("{}: {e}", runs_dir.display()))?;
    let total = opts.scenarios.len() as u64 * opts.modes.len() as u64 * opts.seeds;
    let bar = study_bar(total);
    let started = Instant::now();
    let mut runs = Vec::new();
    let first = opts.base.seed.unwrap_or(1);
    for seed in first..first.saturating_add(opts.seeds) {
        for path in &opts.scenarios {
            let scenario = scenario_name(path);
            let instance = instances::for_seed(path, seed, &instances_dir);
            for mode in &opts.modes {
                if runner::INTERRUPTED.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(format!("interrupted after {} of {total} runs", runs.len()));
                }
                let label = format!("{scenario}-{}-{seed}", sanitize(&mode.name));
                bar.set_message(label.clone());
                let run_opts = RunOptions {
                    faults: Some(mode.faults.clone()),
                    seed: Some(seed),
                    work_dir: Some(runs_dir.join(&label)),
                    progress: false,
                    ..opts.base.clone()
                };
                let at = Instant::now();
                let result = match &instance {
                    Ok((file, _)) => runner::run(&Source::Toml(file.clone()), &run_opts).map(|o| o.report),
                    Err(err) => Err(err.clone()),
                };
                let wall_s = at.elapsed().as_secs_f64();
                match &result {
                    Ok(report) => {
                        let json = serde_json::to_string_pretty(report).map_err(|e| e.to_string())?;
                        let file = runs_dir.join(format!("{label}.json"));
                        std::fs::write(&file, json).map_err(|e| format!("{}: {e}", file.display()))?;
                    }
                    Err(err) => tracing::warn!("study: {label} failed: {err}"),
                }
                runs.push(StudyRun {
                    scenario: scenario.clone(),
                    mode: mode.name.clone(),
                    seed,
                    wall_s,
                    result,
                });
                bar.inc(1);
                let done = runs.len() as u64;
                let eta = started.elapsed().as_secs_f64() / done as f64 * (total - done) as f64;
                tracing::info!(
                    "study: {done}/{total} {label} {} in {wall_s:.1} s, about {:.0} min left",
                    outcome_word(&runs[runs.len() - 1].result),
                    eta / 60.0
                );
                write_all(&opts.out, &runs)?;
            }
        }
    }
    bar.finish_and_clear();
    Ok(markdown(&runs))
}

/// The study's bar (runs done of all runs, elapsed, estimated time left), on a terminal only.
fn study_bar(total: u64) -> ProgressBar {
    let target = if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(total), target);
    let style =
        ProgressStyle::with_template("study {elapsed:>4} [{bar:30}] {pos}/{len} runs, ~{eta} left {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
    bar.set_style(style);
    bar
}

fn outcome_word(result: &Result<Report, String>) -> &'static str {
    match result {
        Ok(r) if r.success => "succeeded",
        Ok(_) => "did not succeed",
        Err(_) => "could not run",
    }
}

fn write_all(out: &Path, runs: &[StudyRun]) -> Result<(), String> {
    write(&out.join("results.md"), &markdown(runs))?;
    write(&out.join("cells.csv"), &cells_csv(runs))?;
    write(&out.join("results.csv"), &csv(runs))?;
    write(&out.join("results.svg"), &plot(runs).to_string())?;
    if lifelong::any(runs) {
        write(&out.join("lifelong.md"), &lifelong::markdown(runs))?;
        write(&out.join("lifelong.csv"), &lifelong::csv(runs))?;
        write(&out.join("errands.svg"), &lifelong::plot(runs).to_string())?;
    }
    Ok(())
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

/// One scenario and mode over its seeds: counts, and the spread of each measure over the runs
/// that have it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cell {
    pub scenario: String,
    pub mode: String,
    pub runs: usize,
    pub errors: usize,
    pub successes: usize,
    /// Sum of costs over its lower bound, over the runs in which every robot arrived.
    pub soc_ratio: Option<Spread>,
    pub makespan: Option<Spread>,
    /// Vertex + swap conflicts of a run.
    pub conflicts: Option<Spread>,
    pub conflicts_centralized: usize,
    pub conflicts_fallback: usize,
    /// Robot-ticks in fallback of a run.
    pub fallback_ticks: Option<Spread>,
    /// A run's longest fault-to-fallback time (runs with a kill or freeze).
    pub detection_ms: Option<Spread>,
    /// A run's longest restart-to-centralized time (runs where robots rejoined).
    pub rejoin_ms: Option<Spread>,
    /// The same two on the agents' own clocks (without the way to the recorder).
    pub detection_agents_ms: Option<Spread>,
    pub rejoin_agents_ms: Option<Spread>,
    /// A run's window plan p99 over the coordinators that wrote statistics.
    pub plan_ms_p99: Option<Spread>,
    pub stalls: Option<Spread>,
}

/// The runs of each (scenario, mode), in first-seen order.
pub(crate) fn by_cell(runs: &[StudyRun]) -> Vec<(&str, &str, Vec<&StudyRun>)> {
    let mut keys: Vec<(&str, &str)> = Vec::new();
    for run in runs {
        if !keys.contains(&(run.scenario.as_str(), run.mode.as_str())) {
            keys.push((run.scenario.as_str(), run.mode.as_str()));
        }
    }
    keys.into_iter()
        .map(|(scenario, mode)| {
            (scenario, mode, runs.iter().filter(|r| r.scenario == scenario && r.mode == mode).collect())
        })
        .collect()
}

/// Groups runs by (scenario, mode) in first-seen order.
pub fn aggregate(runs: &[StudyRun]) -> Vec<Cell> {
    by_cell(runs)
        .into_iter()
        .map(|(scenario, mode, cell_runs)| {
            let reports: Vec<&Report> = cell_runs.iter().filter_map(|r| r.result.as_ref().ok()).collect();
            let spread = |f: &dyn Fn(&Report) -> Option<f64>| {
                Spread::of(&reports.iter().filter_map(|r| f(r)).collect::<Vec<f64>>())
            };
            Cell {
                scenario: scenario.to_string(),
                mode: mode.to_string(),
                runs: cell_runs.len(),
                errors: cell_runs.len() - reports.len(),
                successes: reports.iter().filter(|r| r.success).count(),
                soc_ratio: spread(&|r| {
                    (r.arrived == r.agents && r.soc_lb > 0).then(|| r.soc as f64 / r.soc_lb as f64)
                }),
                makespan: spread(&|r| (r.arrived == r.agents).then_some(r.makespan as f64)),
                conflicts: spread(&|r| Some((r.conflicts.vertex + r.conflicts.swap) as f64)),
                conflicts_centralized: reports
                    .iter()
                    .map(|r| r.conflicts.by_mode.centralized.vertex + r.conflicts.by_mode.centralized.swap)
                    .sum(),
                conflicts_fallback: reports
                    .iter()
                    .map(|r| r.conflicts.by_mode.fallback.vertex + r.conflicts.by_mode.fallback.swap)
                    .sum(),
                fallback_ticks: spread(&|r| Some(r.fallback.ticks_in_fallback as f64)),
                detection_ms: spread(&|r| r.fallback.detection_ms_max),
                rejoin_ms: spread(&|r| r.fallback.rejoin_ms_max),
                detection_agents_ms: spread(&|r| r.fallback.detection_ms_agents_max),
                rejoin_agents_ms: spread(&|r| r.fallback.rejoin_ms_agents_max),
                plan_ms_p99: spread(&|r| r.windows.plan_ms_p99),
                stalls: spread(&|r| Some(r.stalls as f64)),
            }
        })
        .collect()
}

/// The Markdown summary table, one row per scenario and mode: counts, then `median [Q1, Q3]`
/// over the seeds of every measure.
pub fn markdown(runs: &[StudyRun]) -> String {
    let mut out = String::from(
        "| scenario | mode | success | SoC/LB | makespan | conflicts per run | conflicts centr./fallback (all seeds) \
         | fallback robot-ticks | detection ms | rejoin ms | detection ms (agents) | rejoin ms (agents) \
         | plan p99 ms | stalls |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in aggregate(runs) {
        let errors = if c.errors > 0 { format!(" ({} errors)", c.errors) } else { String::new() };
        let _ = writeln!(
            out,
            "| {} | {} | {}/{}{} | {} | {} | {} | {}/{} | {} | {} | {} | {} | {} | {} | {} |",
            c.scenario,
            c.mode,
            c.successes,
            c.runs,
            errors,
            text_or_dash(&c.soc_ratio, 3),
            text_or_dash(&c.makespan, 0),
            text_or_dash(&c.conflicts, 0),
            c.conflicts_centralized,
            c.conflicts_fallback,
            text_or_dash(&c.fallback_ticks, 0),
            text_or_dash(&c.detection_ms, 0),
            text_or_dash(&c.rejoin_ms, 0),
            text_or_dash(&c.detection_agents_ms, 0),
            text_or_dash(&c.rejoin_agents_ms, 0),
            text_or_dash(&c.plan_ms_p99, 1),
            text_or_dash(&c.stalls, 0),
        );
    }
    out
}

/// How a cell's summary of one measure is read.
type CellMeasure = fn(&Cell) -> &Option<Spread>;

/// One row of `cells.csv`: a cell's counts and, per measure, n, min, q1, median, q3, max.
pub fn cells_csv(runs: &[StudyRun]) -> String {
    let measures: [(&str, CellMeasure); 10] = [
        ("soc_ratio", |c| &c.soc_ratio),
        ("makespan", |c| &c.makespan),
        ("conflicts", |c| &c.conflicts),
        ("fallback_ticks", |c| &c.fallback_ticks),
        ("detection_ms", |c| &c.detection_ms),
        ("rejoin_ms", |c| &c.rejoin_ms),
        ("detection_agents_ms", |c| &c.detection_agents_ms),
        ("rejoin_agents_ms", |c| &c.rejoin_agents_ms),
        ("plan_ms_p99", |c| &c.plan_ms_p99),
        ("stalls", |c| &c.stalls),
    ];
    let mut out = ::csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> =
        ["scenario", "mode", "runs", "errors", "successes"].iter().map(|s| s.to_string()).collect();
    for (name, _) in &measures {
        for stat in ["n", "min", "q1", "median", "q3", "max"] {
            header.push(format!("{name}_{stat}"));
        }
    }
    let _ = out.write_record(&header);
    for c in aggregate(runs) {
        let mut row = vec![c.scenario.clone(), c.mode.clone(), c.runs.to_string(), c.errors.to_string()];
        row.push(c.successes.to_string());
        for (_, get) in &measures {
            match get(&c) {
                Some(s) => {
                    row.push(s.n.to_string());
                    for v in [s.min, s.q1, s.median, s.q3, s.max] {
                        row.push(format!("{}", (v * 1000.0).round() / 1000.0));
                    }
                }
                None => row.extend(std::iter::repeat_n(String::new(), 6)),
            }
        }
        if let Err(err) = out.write_record(&row) {
            tracing::warn!("study cells CSV: row {} {} not written: {err}", c.scenario, c.mode);
        }
    }
    out.into_inner().map(|bytes| String::from_utf8_lossy(&bytes).into_owned()).unwrap_or_default()
}

/// One row of `results.csv`: a run, or (with `error`) a run that could not be made.
#[derive(Default, serde::Serialize)]
struct CsvRow<'a> {
    scenario: &'a str,
    mode: &'a str,
    seed: u64,
    wall_s: f64,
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
    detection_ms_agents_max: Option<f64>,
    rejoin_ms_agents_max: Option<f64>,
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
        let base = CsvRow {
            scenario: &run.scenario,
            mode: &run.mode,
            seed: run.seed,
            wall_s: (run.wall_s * 10.0).round() / 10.0,
            ..CsvRow::default()
        };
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
                    detection_ms_agents_max: round(r.fallback.detection_ms_agents_max),
                    rejoin_ms_agents_max: round(r.fallback.rejoin_ms_agents_max),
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

/// What a panel draws for one cell: a bar (a rate), or a box plot of the seeds' values
/// (whiskers from minimum to maximum, the box from Q1 to Q3, a line at the median).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Glyph {
    Bar(f64),
    Box(Spread),
}

impl Glyph {
    fn range(&self) -> (f64, f64) {
        match self {
            Glyph::Bar(v) => (*v, *v),
            Glyph::Box(s) => (s.min, s.max),
        }
    }

    fn label_value(&self) -> f64 {
        match self {
            Glyph::Bar(v) => *v,
            Glyph::Box(s) => s.median,
        }
    }
}

/// One measure of the plot: its title, its y-axis label, how to read it off a cell, and whether
/// its axis starts at zero (a ratio such as SOC / lower bound does not: 1.0 is its floor).
struct Measure {
    title: &'static str,
    axis: &'static str,
    value: fn(&Cell) -> Option<Glyph>,
    from_zero: bool,
}

const MEASURES: [Measure; 6] = [
    Measure {
        title: "Success rate (share of seeds in which every robot reached its goal with no violation)",
        axis: "share of runs",
        value: |c| (c.runs > 0).then(|| Glyph::Bar(c.successes as f64 / c.runs as f64)),
        from_zero: true,
    },
    Measure {
        title: "Solution quality: sum of costs / lower bound (runs where all arrived)",
        axis: "SoC / LB",
        value: |c| c.soc_ratio.map(Glyph::Box),
        from_zero: false,
    },
    Measure {
        title: "Conflicts in the executed run (vertex + swap, per run)",
        axis: "conflicts",
        value: |c| c.conflicts.map(Glyph::Box),
        from_zero: true,
    },
    Measure {
        title: "Time in fallback (robot-ticks per run)",
        axis: "robot-ticks",
        value: |c| c.fallback_ticks.map(Glyph::Box),
        from_zero: true,
    },
    Measure {
        title: "Detection: coordinator fault to an agent's fallback (longest per run)",
        axis: "ms",
        value: |c| c.detection_ms.map(Glyph::Box),
        from_zero: true,
    },
    Measure {
        title: "Rejoin: coordinator restart to centralized again (longest per run)",
        axis: "ms",
        value: |c| c.rejoin_ms.map(Glyph::Box),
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

/// One panel per measure, stacked: one group per scenario, one bar (success rate) or box plot
/// (every other measure, over the seeds) per mode with its value or median written above it, a y axis with ticks and gridlines, the scenario names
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
    let bar_w = 34.0;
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

fn line(x1: f64, y1: f64, x2: f64, y2: f64, colour: &str, width: f64) -> Line {
    Line::new()
        .set("x1", x1)
        .set("y1", y1)
        .set("x2", x2)
        .set("y2", y2)
        .set("stroke", colour)
        .set("stroke-width", width)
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
    let glyphs: Vec<Glyph> = cells.iter().filter_map(measure.value).collect();
    let values: Vec<f64> = glyphs.iter().flat_map(|g| [g.range().0, g.range().1]).collect();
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
            let Some(glyph) = (measure.value)(cell) else {
                g = g.add(
                    Text::new("n/a")
                        .set("x", x + l.bar_w * 0.45)
                        .set("y", base_y - 4.0)
                        .set("text-anchor", "middle")
                        .set("font-size", 9),
                );
                continue;
            };
            let colour = COLOURS[m % COLOURS.len()];
            let (cx, w) = (x + l.bar_w * 0.45, l.bar_w * 0.7);
            let top_y = match glyph {
                Glyph::Bar(value) => {
                    let y = y_of(value);
                    g = g.add(
                        Rectangle::new()
                            .set("x", x)
                            .set("y", y)
                            .set("width", l.bar_w * 0.9)
                            .set("height", (base_y - y).max(0.0))
                            .set("fill", colour)
                            .add(svg::node::element::Title::new(format!("{scenario}, {mode}: {value:.3}"))),
                    );
                    y
                }
                Glyph::Box(s) => {
                    let (y_min, y_max) = (y_of(s.min), y_of(s.max));
                    let (y_q1, y_q3, y_med) = (y_of(s.q1), y_of(s.q3), y_of(s.median));
                    let tip = format!(
                        "{scenario}, {mode}: median {:.3}, Q1 {:.3}, Q3 {:.3}, min {:.3}, max {:.3} ({} runs)",
                        s.median, s.q1, s.q3, s.min, s.max, s.n
                    );
                    g = g
                        .add(line(cx, y_min, cx, y_max, colour, 1.5))
                        .add(line(cx - w / 4.0, y_min, cx + w / 4.0, y_min, colour, 1.5))
                        .add(line(cx - w / 4.0, y_max, cx + w / 4.0, y_max, colour, 1.5))
                        .add(
                            Rectangle::new()
                                .set("x", cx - w / 2.0)
                                .set("y", y_q3)
                                .set("width", w)
                                .set("height", (y_q1 - y_q3).max(1.0))
                                .set("fill", colour)
                                .set("fill-opacity", 0.55)
                                .set("stroke", colour)
                                .add(svg::node::element::Title::new(tip)),
                        )
                        .add(line(cx - w / 2.0, y_med, cx + w / 2.0, y_med, "black", 2.0));
                    y_max
                }
            };
            g = g.add(
                Text::new(tick_label(glyph.label_value(), step / 10.0))
                    .set("x", cx)
                    .set("y", top_y - 3.0)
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
                detection_ticks_max: Some(0),
                rejoin_ticks_max: None,
                detection_ms_agents_max: Some(7.0),
                rejoin_ms_agents_max: None,
                ticks_in_fallback: 8,
            },
            windows: WindowsReport { planned: 3, plan_ms_p99: Some(4.5), ..Default::default() },
            messages: MessagesReport { sent: 100, malformed_dropped: 0 },
            stalls: 2,
            ..Default::default()
        }
    }

    fn runs() -> Vec<StudyRun> {
        let mk = |mode: &str, seed, result| StudyRun {
            scenario: "s".into(),
            mode: mode.into(),
            seed,
            wall_s: 1.5,
            result,
        };
        vec![
            mk("centralized", 1, Ok(report(true, 22, 0))),
            mk("centralized", 2, Ok(report(true, 24, 0))),
            mk("centralized", 3, Ok(report(true, 30, 0))),
            mk("centralized", 4, Ok(report(true, 26, 0))),
            mk("kill@5", 1, Ok(report(false, 30, 1))),
            mk("kill@5", 2, Err("coordinator exited".into())),
        ]
    }

    #[test]
    fn cells_summarise_the_seeds_with_median_and_quartiles() {
        let cells = aggregate(&runs());
        assert_eq!(cells.len(), 2);
        let c = &cells[0];
        assert_eq!((c.runs, c.errors, c.successes), (4, 0, 4));
        // SoC 22, 24, 26, 30 over LB 20: ratios 1.1, 1.2, 1.3, 1.5.
        let soc = c.soc_ratio.unwrap();
        assert_eq!(soc.n, 4);
        assert!((soc.median - 1.25).abs() < 1e-9, "{soc:?}");
        assert!((soc.q1 - 1.175).abs() < 1e-9 && (soc.q3 - 1.35).abs() < 1e-9, "{soc:?}");
        assert!((soc.min - 1.1).abs() < 1e-9 && (soc.max - 1.5).abs() < 1e-9, "{soc:?}");
        assert_eq!(c.conflicts.unwrap().max, 0.0);
        assert_eq!(c.detection_ms.unwrap().median, 12.0);
        assert_eq!(c.detection_agents_ms.unwrap().median, 7.0);
        assert_eq!(c.rejoin_ms, None);
        let k = &cells[1];
        assert_eq!((k.runs, k.errors, k.successes), (2, 1, 0));
        assert_eq!(k.conflicts_fallback, 1);
        assert_eq!(k.conflicts.unwrap().n, 1);
        assert_eq!(k.fallback_ticks.unwrap().median, 8.0);
    }

    #[test]
    fn outputs_have_a_row_per_cell_or_run() {
        let runs = runs();
        let md = markdown(&runs);
        assert_eq!(md.lines().count(), 2 + 2);
        let header: Vec<&str> = md.lines().next().unwrap().split('|').collect();
        assert!(md.lines().all(|l| l.split('|').count() == header.len()), "{md}");
        assert!(md.contains("| s | centralized | 4/4 | 1.250 [1.175, 1.350] | 10 [10, 10] |"), "{md}");
        assert!(md.contains("| s | kill@5 | 0/2 (1 errors) | 1.500 | 10 | 1 | 0/1 |"), "{md}");
        let text = csv(&runs);
        let mut reader = ::csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().unwrap().clone();
        assert_eq!(&header[0], "scenario");
        let rows: Vec<::csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 6);
        assert!(rows.iter().all(|r| r.len() == header.len()));
        let error_col = header.iter().position(|h| h == "error").unwrap();
        assert_eq!(&rows[5][error_col], "coordinator exited");
        let wall_col = header.iter().position(|h| h == "wall_s").unwrap();
        assert_eq!(&rows[0][wall_col], "1.5");

        let text = cells_csv(&runs);
        let mut reader = ::csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().unwrap().clone();
        let rows: Vec<::csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|r| r.len() == header.len()));
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        assert_eq!(&rows[0][col("soc_ratio_median")], "1.25");
        assert_eq!(&rows[0][col("soc_ratio_q1")], "1.175");
        assert_eq!(&rows[0][col("soc_ratio_q3")], "1.35");
        assert_eq!(&rows[0][col("successes")], "4");
        assert_eq!(&rows[1][col("rejoin_ms_n")], "");

        let svg = plot(&runs).to_string();
        assert!(svg.starts_with("<svg"));
        assert!(svg.contains("Success rate") && svg.contains("kill@5"));
        // A bar or box per cell and measure that has a value: rejoin has none in either cell.
        assert_eq!(svg.matches("<title>").count(), 2 * (MEASURES.len() - 1), "{svg}");
        assert!(svg.contains("median 1.250, Q1 1.175, Q3 1.350"), "{svg}");
        // The SOC ratio (1.1 to 1.5 here) gets an axis that does not start at zero.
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
