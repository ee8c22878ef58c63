//! SVG drawings of a map with each robot's path (QUBO sparsity plots live in `qubo::spy`).

use crate::grid::{Grid, Pos};
use svg::Document;
use svg::node::element::{Circle, Polyline, Rectangle, Title};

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

/// The map (free cells white, obstacles dark) with each path as a polyline, its start as a
/// hollow circle and its goal as a filled one. `labels[r]` names robot `r` in the tooltip.
pub fn paths_document(grid: &Grid, paths: &[Vec<Pos>], labels: &[String]) -> Document {
    let (w, h) = (f64::from(grid.width()) * CELL, f64::from(grid.height()) * CELL);
    let mut doc = Document::new().set("viewBox", (0.0, 0.0, w, h)).set("width", w).set("height", h);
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
}
