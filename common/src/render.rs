//! SVG drawings of a map with each robot's path, static ([`paths_document`]) or animated over
//! time with the fallback periods marked ([`run_document`]). QUBO sparsity plots live in
//! `qubo::spy`.

use crate::grid::{Grid, Pos};
use svg::Document;
use svg::node::element::{Animate, Circle, Group, Line, Polyline, Rectangle, Text, Title};

/// Pixels per grid cell.
const CELL: f64 = 16.0;

/// A colour per robot, cycling through a fixed qualitative palette.
fn colour(r: usize) -> &'static str {
    const PALETTE: [&str; 10] = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
        "#17becf",
    ];
    PALETTE[r % PALETTE.len()]
}

fn centre(p: Pos) -> (f64, f64) {
    ((f64::from(p.x) + 0.5) * CELL, (f64::from(p.y) + 0.5) * CELL)
}

/// The map: free cells white, obstacles dark, `w` x `h` pixels.
fn map_layer(mut doc: Document, grid: &Grid) -> Document {
    let (w, h) = (f64::from(grid.width()) * CELL, f64::from(grid.height()) * CELL);
    doc = doc.add(Rectangle::new().set("width", w).set("height", h).set("fill", "#ffffff"));
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            if !grid.is_free(Pos::new(x, y)) {
                doc = doc.add(
                    Rectangle::new()
                        .set("x", f64::from(x) * CELL)
                        .set("y", f64::from(y) * CELL)
                        .set("width", CELL)
                        .set("height", CELL)
                        .set("fill", "#333333"),
                );
            }
        }
    }
    doc
}

/// The map (free cells white, obstacles dark) with each path as a polyline, its start as a
/// hollow circle and its goal as a filled one. `labels[r]` names robot `r` in the tooltip.
pub fn paths_document(grid: &Grid, paths: &[Vec<Pos>], labels: &[String]) -> Document {
    let (w, h) = (f64::from(grid.width()) * CELL, f64::from(grid.height()) * CELL);
    let mut doc = Document::new().set("viewBox", (0.0, 0.0, w, h)).set("width", w).set("height", h);
    doc = map_layer(doc, grid);
    for (r, path) in paths.iter().enumerate() {
        let (Some(&first), Some(&last)) = (path.first(), path.last()) else { continue };
        let points: Vec<String> = path
            .iter()
            .map(|&p| {
                let (cx, cy) = centre(p);
                format!("{cx},{cy}")
            })
            .collect();
        let label = labels.get(r).cloned().unwrap_or_else(|| format!("robot {r}"));
        let line = Polyline::new()
            .set("points", points.join(" "))
            .set("fill", "none")
            .set("stroke", colour(r))
            .set("stroke-width", 2.5)
            .set("stroke-opacity", 0.8)
            .add(Title::new(label.clone()));
        let (sx, sy) = centre(first);
        let (gx, gy) = centre(last);
        doc = doc
            .add(line)
            .add(
                Circle::new()
                    .set("cx", sx)
                    .set("cy", sy)
                    .set("r", CELL * 0.3)
                    .set("fill", "none")
                    .set("stroke", colour(r)),
            )
            .add(
                Circle::new()
                    .set("cx", gx)
                    .set("cy", gy)
                    .set("r", CELL * 0.25)
                    .set("fill", colour(r))
                    .add(Title::new(label)),
            );
    }
    doc
}

/// Write [`paths_document`] to `path`.
pub fn save_paths(
    path: &std::path::Path,
    grid: &Grid,
    paths: &[Vec<Pos>],
    labels: &[String],
) -> std::io::Result<()> {
    svg::save(path, &paths_document(grid, paths, labels))
}

/// Colour of the fallback periods (a robot planning on its own, the coordinator silent).
pub const FALLBACK_COLOUR: &str = "#e6007e";

/// What [`run_document`] draws: `paths[r][t]` is robot `r`'s cell at tick `t`, `fallback[r][t]`
/// whether it was in fallback then (may be empty: never), `labels[r]` its name.
pub struct RunDrawing<'a> {
    pub grid: &'a Grid,
    pub paths: &'a [Vec<Pos>],
    pub fallback: &'a [Vec<bool>],
    pub labels: &'a [String],
    /// Seconds of animation per tick.
    pub seconds_per_tick: f64,
    /// A title line above the map, e.g. the scenario name and the faults.
    pub title: String,
}

/// An animated drawing of an executed (or planned) run: the map; every robot's whole path as a
/// thin line in its colour, with the ticks it spent in fallback drawn over it in
/// [`FALLBACK_COLOUR`]; its start (hollow circle) and goal (small square); a dot per robot that
/// moves cell by cell over time (SVG SMIL animation, looping) and turns the fallback colour
/// while in fallback; and a timeline below with the fallback periods and a moving tick cursor.
/// A viewer without animation (or a PNG render) shows the first frame: every robot at its start.
pub fn run_document(d: &RunDrawing) -> Document {
    let (map_w, map_h) = (f64::from(d.grid.width()) * CELL, f64::from(d.grid.height()) * CELL);
    let width = map_w.max(360.0);
    let (title_h, timeline_h) = (22.0, 58.0);
    let height = title_h + map_h + timeline_h;
    let ticks = d.paths.iter().map(Vec::len).max().unwrap_or(1).max(1);
    let dur = format!("{:.3}s", (ticks as f64 * d.seconds_per_tick).max(0.1));
    let in_fallback = |r: usize, t: usize| d.fallback.get(r).and_then(|f| f.get(t)).copied().unwrap_or(false);
    let mut doc = Document::new()
        .set("viewBox", (0.0, 0.0, width, height))
        .set("width", width)
        .set("height", height)
        .set("font-family", "sans-serif")
        .set("font-size", 11);
    doc = doc.add(Rectangle::new().set("width", width).set("height", height).set("fill", "#ffffff"));
    let mut title = Text::new(d.title.as_str()).set("x", 4).set("y", 15).set("font-weight", "bold");
    // A title wider than the drawing (bold sans-serif is about 0.62 em a character) gets a
    // smaller font, so every renderer shows it whole.
    let em = (width - 8.0) / (d.title.chars().count().max(1) as f64 * 0.62);
    if em < 11.0 {
        title = title.set("font-size", format!("{:.1}", em.max(6.0)));
    }
    doc = doc.add(title);
    let mut map = map_layer(Document::new(), d.grid);
    for (r, path) in d.paths.iter().enumerate() {
        let (Some(&first), Some(&last)) = (path.first(), path.last()) else { continue };
        let label = d.labels.get(r).cloned().unwrap_or_else(|| format!("robot {r}"));
        let points = |cells: &[Pos]| -> String {
            cells
                .iter()
                .map(|&p| {
                    let (x, y) = centre(p);
                    format!("{x:.1},{y:.1}")
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        map = map.add(
            Polyline::new()
                .set("points", points(path))
                .set("fill", "none")
                .set("stroke", colour(r))
                .set("stroke-width", 2)
                .set("stroke-opacity", 0.75)
                .add(Title::new(label.clone())),
        );
        // Fallback stretches: ticks t..=u all in fallback, drawn as one line from cell t-1.
        let mut t = 0;
        while t < path.len() {
            if !in_fallback(r, t) {
                t += 1;
                continue;
            }
            let begin = t.saturating_sub(1);
            while t < path.len() && in_fallback(r, t) {
                t += 1;
            }
            map = map.add(
                Polyline::new()
                    .set("points", points(&path[begin..t]))
                    .set("fill", "none")
                    .set("stroke", FALLBACK_COLOUR)
                    .set("stroke-width", 3.5)
                    .set("stroke-dasharray", "4 2")
                    .set("stroke-linecap", "round")
                    .add(Title::new(format!("{label}: fallback, ticks {begin}-{}", t - 1))),
            );
        }
        let (sx, sy) = centre(first);
        let (gx, gy) = centre(last);
        map = map
            .add(
                Circle::new()
                    .set("cx", sx)
                    .set("cy", sy)
                    .set("r", CELL * 0.32)
                    .set("fill", "none")
                    .set("stroke", colour(r)),
            )
            .add(
                Rectangle::new()
                    .set("x", gx - CELL * 0.2)
                    .set("y", gy - CELL * 0.2)
                    .set("width", CELL * 0.4)
                    .set("height", CELL * 0.4)
                    .set("fill", colour(r)),
            );
    }
    // The moving robots go on top of every path.
    for (r, path) in d.paths.iter().enumerate() {
        let Some(&first) = path.first() else { continue };
        let (sx, sy) = centre(first);
        let cell_at = |t: usize| path.get(t).or(path.last()).copied().unwrap_or(first);
        let xs: Vec<String> = (0..ticks).map(|t| format!("{:.1}", centre(cell_at(t)).0)).collect();
        let ys: Vec<String> = (0..ticks).map(|t| format!("{:.1}", centre(cell_at(t)).1)).collect();
        let fills: Vec<&str> =
            (0..ticks).map(|t| if in_fallback(r, t) { FALLBACK_COLOUR } else { colour(r) }).collect();
        let animate = |attribute: &str, values: String, mode: &str| {
            Animate::new()
                .set("attributeName", attribute)
                .set("values", values)
                .set("dur", dur.clone())
                .set("repeatCount", "indefinite")
                .set("calcMode", mode)
        };
        let label = d.labels.get(r).cloned().unwrap_or_else(|| format!("robot {r}"));
        map = map.add(
            Circle::new()
                .set("cx", sx)
                .set("cy", sy)
                .set("r", CELL * 0.38)
                .set("fill", colour(r))
                .set("stroke", "#000000")
                .set("stroke-width", 0.8)
                .add(Title::new(label))
                .add(animate("cx", xs.join(";"), "linear"))
                .add(animate("cy", ys.join(";"), "linear"))
                .add(animate("fill", fills.join(";"), "discrete")),
        );
    }
    let offset = (width - map_w) / 2.0;
    doc = doc.add(Group::new().set("transform", format!("translate({offset:.1},{title_h})")).add(map));
    doc.add(timeline(d, ticks, &dur, width, title_h + map_h + 8.0))
}

/// The time axis below the map: a bar per tick range where any robot was in fallback, tick
/// labels at both ends and in between, and a cursor moving with the animation.
fn timeline(d: &RunDrawing, ticks: usize, dur: &str, width: f64, y: f64) -> Group {
    let (x0, x1) = (30.0, width - 30.0);
    let tick_x = |t: f64| x0 + (x1 - x0) * t / (ticks.max(2) - 1) as f64;
    let any_fallback = |t: usize| d.fallback.iter().any(|f| f.get(t).copied().unwrap_or(false));
    let mut g = Group::new().add(
        Rectangle::new()
            .set("x", x0)
            .set("y", y)
            .set("width", x1 - x0)
            .set("height", 10)
            .set("fill", "#dddddd"),
    );
    let mut t = 0;
    while t < ticks {
        if !any_fallback(t) {
            t += 1;
            continue;
        }
        let begin = t;
        while t < ticks && any_fallback(t) {
            t += 1;
        }
        let (bx, ex) = (tick_x(begin as f64), tick_x(t as f64 - 1.0).max(tick_x(begin as f64) + 2.0));
        g = g.add(
            Rectangle::new()
                .set("x", bx)
                .set("y", y)
                .set("width", ex - bx)
                .set("height", 10)
                .set("fill", FALLBACK_COLOUR)
                .add(Title::new(format!("fallback, ticks {begin}-{}", t - 1))),
        );
    }
    let step = nice_step(ticks);
    let mut label = 0;
    while label < ticks {
        let x = tick_x(label as f64);
        g = g
            .add(
                Line::new()
                    .set("x1", x)
                    .set("x2", x)
                    .set("y1", y + 10.0)
                    .set("y2", y + 14.0)
                    .set("stroke", "#000000"),
            )
            .add(Text::new(label.to_string()).set("x", x).set("y", y + 24.0).set("text-anchor", "middle"));
        label += step;
    }
    g.add(
        Line::new()
            .set("x1", x0)
            .set("x2", x0)
            .set("y1", y - 3.0)
            .set("y2", y + 13.0)
            .set("stroke", "#000000")
            .set("stroke-width", 2)
            .add(
                Animate::new()
                    .set("attributeName", "x1")
                    .set("values", format!("{x0};{x1}"))
                    .set("dur", dur)
                    .set("repeatCount", "indefinite"),
            )
            .add(
                Animate::new()
                    .set("attributeName", "x2")
                    .set("values", format!("{x0};{x1}"))
                    .set("dur", dur)
                    .set("repeatCount", "indefinite"),
            ),
    )
    .add(
        Text::new(format!(
            "tick (0-{}); robots move one cell per tick; magenta dashes: fallback (coordinator silent)",
            ticks - 1
        ))
        .set("x", x0)
        .set("y", y + 40.0)
        .set("font-size", 10),
    )
}

/// A label spacing of 1, 2 or 5 times a power of ten giving at most about ten labels.
fn nice_step(n: usize) -> usize {
    let mut base = 1;
    loop {
        for m in [1, 2, 5] {
            if n / (base * m) <= 10 {
                return base * m;
            }
        }
        base *= 10;
    }
}

/// Write [`run_document`] to `path`.
pub fn save_run(path: &std::path::Path, drawing: &RunDrawing) -> std::io::Result<()> {
    svg::save(path, &run_document(drawing))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_obstacles_and_paths() {
        let mut g = Grid::open(3, 2);
        g.set_free(Pos::new(1, 1), false);
        let text =
            paths_document(&g, &[vec![Pos::new(0, 0), Pos::new(1, 0)]], &["robot 7".into()]).to_string();
        assert!(text.contains("polyline"));
        assert!(text.contains("robot 7"));
        assert_eq!(text.matches("#333333").count(), 1);
    }

    #[test]
    fn run_drawings_animate_every_robot_and_mark_fallback() {
        let g = Grid::open(4, 3);
        let paths = vec![
            vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0), Pos::new(3, 0)],
            vec![Pos::new(0, 2), Pos::new(0, 2), Pos::new(1, 2), Pos::new(2, 2)],
        ];
        let fallback = vec![vec![false, false, true, true], vec![false; 4]];
        let labels = vec!["robot 1".to_string(), "robot 2".to_string()];
        let d = RunDrawing {
            grid: &g,
            paths: &paths,
            fallback: &fallback,
            labels: &labels,
            seconds_per_tick: 0.25,
            title: "demo".into(),
        };
        let text = run_document(&d).to_string();
        // Two robots x (cx, cy, fill) plus the cursor's x1 and x2.
        assert_eq!(text.matches("<animate").count(), 2 * 3 + 2);
        assert!(text.contains("dur=\"1.000s\""), "{text}");
        assert!(text.contains("fallback, ticks 1-3"), "{text}");
        assert!(text.contains(&format!("{FALLBACK_COLOUR};{FALLBACK_COLOUR}")));
        assert!(text.contains("values=\"8.0;24.0;40.0;56.0\""), "{text}");
    }

    #[test]
    fn label_steps_are_round() {
        assert_eq!(nice_step(5), 1);
        assert_eq!(nice_step(40), 5);
        assert_eq!(nice_step(400), 50);
    }
}
