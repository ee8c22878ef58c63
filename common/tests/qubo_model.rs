//! The QUBO model and its COO files: energies against a brute-force sum of the raw terms, exact
//! COO round trips, and clear errors for malformed files.

use proptest::prelude::*;
use qfleet_common::qubo::coo::{self, CooError};
use qfleet_common::qubo::{Qubo, QuboBuilder};

/// Raw terms `(i, j, value)`, duplicates and both orders allowed, `i == j` meaning linear.
type Terms = Vec<(usize, usize, f64)>;

fn build(n: usize, terms: &Terms, offset: f64) -> Qubo {
    let mut b = QuboBuilder::new(n);
    for &(i, j, v) in terms {
        b.add_quadratic(i, j, v);
    }
    b.add_offset(offset);
    b.build()
}

/// The energy straight from the definition: every raw term whose variables are all 1.
fn brute_force(terms: &Terms, offset: f64, x: &[u8]) -> f64 {
    offset + terms.iter().filter(|(i, j, _)| x[*i] == 1 && x[*j] == 1).map(|t| t.2).sum::<f64>()
}

fn terms_strategy() -> impl Strategy<Value = (usize, Terms, f64)> {
    (1usize..12).prop_flat_map(|n| {
        let term = (0..n, 0..n, -100i32..100).prop_map(|(i, j, v)| (i, j, v as f64 / 8.0));
        (Just(n), prop::collection::vec(term, 0..40), -50i32..50).prop_map(|(n, t, o)| (n, t, o as f64 / 4.0))
    })
}

proptest! {
    #[test]
    fn energies_match_the_sum_of_the_terms((n, terms, offset) in terms_strategy(), mask in any::<u32>()) {
        let q = build(n, &terms, offset);
        let x: Vec<u8> = (0..n).map(|i| (mask >> i & 1) as u8).collect();
        // Eighths sum exactly in f64, so the two must agree to the bit.
        prop_assert_eq!(q.energy(&x), brute_force(&terms, offset, &x));
        for i in 0..n {
            let mut y = x.clone();
            y[i] ^= 1;
            prop_assert_eq!(q.delta(&x, i), q.energy(&y) - q.energy(&x));
        }
    }

    #[test]
    fn coo_round_trip_is_exact(n in 1usize..30, seed in any::<u64>()) {
        let q = random_real_qubo(n, seed);
        let text = coo::to_string(&q);
        let back = coo::parse(&text, "mem.coo").unwrap();
        prop_assert_eq!(back.num_vars(), q.num_vars());
        prop_assert_eq!(back.offset().to_bits(), q.offset().to_bits());
        prop_assert_eq!(back.linear(), q.linear());
        prop_assert_eq!(back.upper_terms().collect::<Vec<_>>(), q.upper_terms().collect::<Vec<_>>());
        prop_assert_eq!(coo::to_string(&back), text);
    }
}

/// Full-precision coefficients over many magnitudes, so the text must carry every digit.
fn random_real_qubo(n: usize, seed: u64) -> Qubo {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
    let value = |rng: &mut rand_xoshiro::Xoshiro256PlusPlus| {
        rng.random_range(-1.0..1.0) * 10f64.powi(rng.random_range(-12..12))
    };
    let mut b = QuboBuilder::new(n);
    for i in 0..n {
        if rng.random_bool(0.7) {
            let v = value(&mut rng);
            b.add_linear(i, v);
        }
        for j in i + 1..n {
            if rng.random_bool(0.3) {
                let v = value(&mut rng);
                b.add_quadratic(i, j, v);
            }
        }
    }
    let v = value(&mut rng);
    b.add_offset(v);
    b.build()
}

#[test]
fn written_file_has_the_dimod_layout() {
    let mut b = QuboBuilder::new(4);
    b.add_linear(0, -1.0);
    b.add_quadratic(2, 1, 0.1 + 0.2);
    b.add_quadratic(0, 3, 1e-20);
    b.add_offset(2.5);
    let text = coo::to_string(&b.build());
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# vartype=BINARY");
    assert!(lines.contains(&"# offset=2.5"));
    assert!(lines.contains(&"0 0 -1"));
    assert!(lines.contains(&"1 2 0.30000000000000004"));
    assert!(lines.contains(&"0 3 0.00000000000000000001"));
    assert!(text.lines().filter(|l| !l.starts_with('#')).all(|l| !l.contains('e')));
}

#[test]
fn trailing_variables_without_terms_survive() {
    let mut b = QuboBuilder::new(6);
    b.add_linear(1, 2.0);
    let back = coo::parse(&coo::to_string(&b.build()), "t.coo").unwrap();
    assert_eq!(back.num_vars(), 6);
}

#[test]
fn files_read_from_disk_and_duplicates_are_summed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dup.coo");
    std::fs::write(&path, "# vartype=BINARY\n0 1 1.5\n1 0 .5\n  2 2 -3  \n\n# a comment\n").unwrap();
    let q = coo::read(&path).unwrap();
    assert_eq!(q.num_vars(), 3);
    assert_eq!(q.energy(&[1, 1, 1]), 2.0 - 3.0);
}

fn parse_error(text: &str) -> (usize, String) {
    match coo::parse(text, "bad.coo") {
        Err(CooError::Parse { file, line, message }) => {
            assert_eq!(file, "bad.coo");
            let shown = CooError::Parse { file, line, message: message.clone() }.to_string();
            assert!(shown.starts_with(&format!("bad.coo:{line}: ")), "{shown}");
            (line, message)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn malformed_files_name_the_line_and_the_problem() {
    let (line, msg) = parse_error("# vartype=BINARY\n0 1 2.0\n0 1\n");
    assert_eq!(line, 3);
    assert!(msg.contains("expected `i j value`"), "{msg}");

    let (line, msg) = parse_error("0 0 1\n1 x 2\n");
    assert_eq!(line, 2);
    assert!(msg.contains("\"x\""), "{msg}");

    let (line, msg) = parse_error("0 1 NaN\n");
    assert_eq!(line, 1);
    assert!(msg.contains("not finite"), "{msg}");

    let (_, msg) = parse_error("0 1 inf\n");
    assert!(msg.contains("not finite"), "{msg}");

    let (_, msg) = parse_error("0 1 1e-3\n");
    assert!(msg.contains("exponent"), "{msg}");

    let (line, msg) = parse_error("# vartype=BINARY\n# variables=3\n0 2 1.0\n0 3 1.0\n");
    assert_eq!(line, 4);
    assert!(msg.contains("out of range") && msg.contains("below 3"), "{msg}");

    let (_, msg) = parse_error("99999999999999999999999 0 1.0\n");
    assert!(msg.contains("out of range"), "{msg}");

    let (_, msg) = parse_error("-1 0 1.0\n");
    assert!(msg.contains("not a non-negative integer"), "{msg}");

    let (line, msg) = parse_error("# vartype=SPIN\n0 1 1\n");
    assert_eq!(line, 1);
    assert!(msg.contains("BINARY"), "{msg}");

    let (_, msg) = parse_error("# offset=abc\n");
    assert!(msg.contains("offset"), "{msg}");
}

#[test]
fn missing_file_names_the_file() {
    let err = coo::read(std::path::Path::new("no/such/file.coo")).unwrap_err();
    assert!(err.to_string().starts_with("no/such/file.coo: "), "{err}");
}

#[test]
fn stats_and_normalisation() {
    let q = build(4, &vec![(0, 1, 2.0), (1, 2, -6.0), (3, 3, 1.5)], 3.0);
    let s = q.stats();
    assert_eq!((s.variables, s.terms, s.couplings, s.max_degree), (4, 3, 2, 2));
    assert_eq!(s.max_abs_coefficient, 6.0);
    assert!((s.density - 2.0 / 6.0).abs() < 1e-12);
    let norm = q.normalized(2.0);
    assert_eq!(norm.max_abs_coefficient(), 2.0);
    for mask in 0..16u32 {
        let x: Vec<u8> = (0..4).map(|i| (mask >> i & 1) as u8).collect();
        assert!((norm.energy(&x) - q.energy(&x) / 3.0).abs() < 1e-12);
    }
}

#[test]
fn spy_plot_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("spy.svg");
    let q = random_real_qubo(50, 4);
    qfleet_common::qubo::spy::write_spy(&path, &q).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("<rect"));
    let big = random_real_qubo(900, 5);
    let cells = qfleet_common::qubo::spy::spy_document(&big).to_string().matches("<rect").count();
    assert!(cells > 1 && cells <= 800 * 800 + 1);
}

#[test]
fn empty_and_offset_only_models_round_trip() {
    let mut b = QuboBuilder::new(0);
    b.add_offset(-3.25);
    let q = b.build();
    let back = coo::parse(&coo::to_string(&q), "empty.coo").unwrap();
    assert_eq!((back.num_vars(), back.offset()), (0, -3.25));
    assert_eq!(back.energy(&[]), -3.25);
}
