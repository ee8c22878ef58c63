//! Five-number summaries of a study cell's samples (one value per seed): minimum, quartiles
//! with linear interpolation between order statistics (the "type 7" definition of R and
//! NumPy's default), median and maximum.

/// Minimum, first quartile, median, third quartile and maximum of a sample, and its size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub n: usize,
    pub min: f64,
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub max: f64,
}

impl Spread {
    /// The summary of `values` (any order); `None` for an empty sample or one with a NaN.
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() || values.iter().any(|v| v.is_nan()) {
            return None;
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        Some(Spread {
            n,
            min: sorted[0],
            q1: quantile(&sorted, 0.25),
            median: quantile(&sorted, 0.5),
            q3: quantile(&sorted, 0.75),
            max: sorted[n - 1],
        })
    }

    /// `median [q1, q3]` with `decimals` decimals, e.g. `1.04 [1.02, 1.07]`; a sample of one
    /// is just its value.
    pub fn text(&self, decimals: usize) -> String {
        if self.n == 1 {
            return format!("{:.decimals$}", self.median);
        }
        format!("{:.decimals$} [{:.decimals$}, {:.decimals$}]", self.median, self.q1, self.q3)
    }
}

/// The `p` quantile (0..=1) of a sorted, non-empty sample: position `p * (n - 1)`, linearly
/// interpolated between its two neighbours.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let h = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// `spread.text(decimals)`, or `-` when there is no sample.
pub fn text_or_dash(spread: &Option<Spread>, decimals: usize) -> String {
    spread.as_ref().map_or_else(|| "-".into(), |s| s.text(decimals))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_interpolate_between_order_statistics() {
        // Four values: positions 0.75, 1.5 and 2.25 of the sorted sample.
        let s = Spread::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((s.n, s.min, s.q1, s.median, s.q3, s.max), (4, 1.0, 1.75, 2.5, 3.25, 4.0));
        // Five values: the quartiles fall on order statistics.
        let s = Spread::of(&[10.0, 50.0, 20.0, 40.0, 30.0]).unwrap();
        assert_eq!((s.q1, s.median, s.q3), (20.0, 30.0, 40.0));
        // Ten values 1..=10 (the study's seeds): q1 = 3.25, median = 5.5, q3 = 7.75.
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        let s = Spread::of(&ten).unwrap();
        assert_eq!((s.q1, s.median, s.q3), (3.25, 5.5, 7.75));
    }

    #[test]
    fn degenerate_samples() {
        assert_eq!(Spread::of(&[]), None);
        assert_eq!(Spread::of(&[1.0, f64::NAN]), None);
        let one = Spread::of(&[7.0]).unwrap();
        assert_eq!((one.min, one.q1, one.median, one.q3, one.max), (7.0, 7.0, 7.0, 7.0, 7.0));
        assert_eq!(one.text(1), "7.0");
        let same = Spread::of(&[2.0; 3]).unwrap();
        assert_eq!((same.q1, same.q3), (2.0, 2.0));
    }

    #[test]
    fn text_shows_median_and_quartiles() {
        let s = Spread::of(&[1.0, 1.1, 1.2, 1.3, 1.4]).unwrap();
        assert_eq!(s.text(2), "1.20 [1.10, 1.30]");
        assert_eq!(text_or_dash(&Some(s), 0), "1 [1, 1]");
        assert_eq!(text_or_dash(&None, 2), "-");
    }
}
