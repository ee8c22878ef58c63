//! Sparsity pattern ("spy plot") of a QUBO as an SVG picture.
//!
//! Row `i`, column `j` is coloured where the model has a term `(i, j)`: linear terms on the
//! diagonal, couplings in both triangles. Red is positive, blue negative, and the opacity grows
//! with the magnitude. Models wider than [`MAX_CELLS`] are binned so the picture stays small; a
//! bin shows the sum of its terms.

use super::Qubo;
use std::collections::BTreeMap;
use std::path::Path;
use svg::Document;
use svg::node::element::{Rectangle, Title};

/// Most rows and columns of bins drawn.
pub const MAX_CELLS: usize = 800;

/// Picture side in SVG user units.
const SIDE: f64 = 800.0;

/// The spy plot of `model` as an SVG document.
pub fn spy_document(model: &Qubo) -> Document {
    let n = model.num_vars().max(1);
    let per_bin = n.div_ceil(MAX_CELLS);
    let bins = n.div_ceil(per_bin);
    let cell = SIDE / bins as f64;
    let sums = binned_sums(model, per_bin);
    let max = sums.values().fold(0.0_f64, |m, v| m.max(v.abs()));
    let mut doc = Document::new()
        .set("viewBox", (0, 0, SIDE, SIDE))
        .set("width", SIDE)
        .set("height", SIDE)
        .add(Title::new(format!(
            "QUBO sparsity: {} variables, {} terms, {} per bin",
            model.num_vars(),
            model.stats().terms,
            per_bin
        )))
        .add(
            Rectangle::new()
                .set("width", SIDE)
                .set("height", SIDE)
                .set("fill", "white")
                .set("stroke", "#888"),
        );
    for (&(bi, bj), &v) in &sums {
        let opacity = if max > 0.0 { 0.25 + 0.75 * v.abs() / max } else { 1.0 };
        doc = doc.add(
            Rectangle::new()
                .set("x", bj as f64 * cell)
                .set("y", bi as f64 * cell)
                .set("width", cell)
                .set("height", cell)
                .set("fill", if v >= 0.0 { "#c0392b" } else { "#2e64b5" })
                .set("fill-opacity", format!("{opacity:.3}")),
        );
    }
    doc
}

/// Sum of the terms in each `(row bin, column bin)`, couplings in both triangles.
fn binned_sums(model: &Qubo, per_bin: usize) -> BTreeMap<(usize, usize), f64> {
    let mut sums = BTreeMap::new();
    for (i, &h) in model.linear().iter().enumerate() {
        if h != 0.0 {
            *sums.entry((i / per_bin, i / per_bin)).or_insert(0.0) += h;
        }
    }
    for i in 0..model.num_vars() {
        for (j, v) in model.neighbors(i) {
            *sums.entry((i / per_bin, j / per_bin)).or_insert(0.0) += v;
        }
    }
    sums
}

/// Write the spy plot of `model` to `path`.
pub fn write_spy(path: &Path, model: &Qubo) -> std::io::Result<()> {
    svg::save(path, &spy_document(model))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qubo::QuboBuilder;

    #[test]
    fn one_cell_per_term_for_small_models() {
        let mut b = QuboBuilder::new(3);
        b.add_linear(0, 1.0);
        b.add_quadratic(1, 2, -2.0);
        let svg = spy_document(&b.build()).to_string();
        // background + diagonal term + two mirrored coupling cells
        assert_eq!(svg.matches("<rect").count(), 4);
        assert!(svg.contains("#2e64b5") && svg.contains("#c0392b"));
    }
}
