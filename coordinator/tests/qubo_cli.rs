//! `qfleet-coordinator qubo`: solve prints one JSON line, energy evaluates a sample, spy writes
//! SVG, and bad input exits 2 with a message naming the problem.

use std::path::Path;
use std::process::{Command, Output};

fn qubo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qfleet-coordinator")).arg("qubo").args(args).output().unwrap()
}

fn write_model(dir: &Path) -> String {
    // 1 + x0 - 2 x1 + 3 x0 x1 + 0.5 x1 x2 - x2 (offset 1): the ground state is x = 011
    // (x0 = 0, x1 = 1, x2 = 1) with energy -1.5; see `energies_of_every_sample_match_the_model`.
    let path = dir.join("m.coo");
    std::fs::write(&path, "# vartype=BINARY\n# offset=1\n0 0 1\n1 1 -2\n0 1 3\n1 2 0.5\n2 2 -1\n").unwrap();
    path.display().to_string()
}

#[test]
fn solve_prints_one_json_line_for_each_solver() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_model(dir.path());
    for solver in ["sa", "exact", "qaoa"] {
        let out =
            qubo(&["solve", &file, "--solver", solver, "--reads", "8", "--sweeps", "50", "--threads", "1"]);
        assert!(out.status.success(), "{solver}: {}", String::from_utf8_lossy(&out.stderr));
        let stdout = String::from_utf8(out.stdout).unwrap();
        assert_eq!(stdout.lines().count(), 1);
        let line: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert_eq!(line["variables"], 3);
        assert_eq!(line["terms"], 5);
        assert_eq!(line["best_energy"], -1.5, "{solver}: {line}");
        assert_eq!(line["best_sample"], "011", "{solver}: {line}");
        assert!(line["mean_energy"].as_f64().unwrap() >= -1.5);
        assert!(line["seconds"].as_f64().unwrap() >= 0.0);
        assert_eq!(line["ns_per_update"].is_number(), solver == "sa");
    }
}

/// Every sample's energy, worked out by hand from the model in `write_model`.
const ENERGIES: [(&str, f64); 8] = [
    ("000", 1.0),
    ("100", 2.0),
    ("010", -1.0),
    ("110", 3.0),
    ("001", 0.0),
    ("101", 1.0),
    ("011", -1.5),
    ("111", 2.5),
];

#[test]
fn energies_of_every_sample_match_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_model(dir.path());
    for (sample, energy) in ENERGIES {
        let out = qubo(&["energy", &file, sample]);
        assert!(out.status.success(), "{sample}: {}", String::from_utf8_lossy(&out.stderr));
        let got: f64 = String::from_utf8(out.stdout).unwrap().trim().parse().unwrap();
        assert_eq!(got, energy, "sample {sample}");
    }
    // The ground state the solve test expects is the unique minimum.
    let lowest: Vec<&str> = ENERGIES.iter().filter(|(_, e)| *e == -1.5).map(|(s, _)| *s).collect();
    assert_eq!(lowest, vec!["011"]);
    assert!(ENERGIES.iter().all(|(_, e)| *e >= -1.5));
}

#[test]
fn energy_of_a_sample() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_model(dir.path());
    let out = qubo(&["energy", &file, "011"]);
    assert!(out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap().trim(), "-1.5");
    let out = qubo(&["energy", &file, "01"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("3 variables"));
    let out = qubo(&["energy", &file, "0a1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 0 or 1"));
}

#[test]
fn spy_writes_svg() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_model(dir.path());
    let svg = dir.path().join("m.svg");
    let out = qubo(&["spy", &file, "--svg", &svg.display().to_string()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::read_to_string(svg).unwrap().contains("<svg"));
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.coo");
    std::fs::write(&bad, "# vartype=BINARY\n0 1 nan\n").unwrap();
    let out = qubo(&["solve", &bad.display().to_string()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.coo:2:") && err.contains("not finite"), "{err}");

    let out = qubo(&["solve", "missing.coo"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.coo"));

    let big = dir.path().join("big.coo");
    let text: String = (0..31).map(|i| format!("{i} {i} -1\n")).collect();
    std::fs::write(&big, text).unwrap();
    let out = qubo(&["solve", &big.display().to_string(), "--solver", "exact"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("31 variables"));
    let out = qubo(&["solve", &big.display().to_string(), "--solver", "qaoa"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at most 24"));
}

#[test]
fn random_writes_a_loadable_model() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("r.coo").display().to_string();
    let out = qubo(&["random", "--variables", "50", "--degree", "4", "--qubo-out", &file]);
    assert!(out.status.success());
    let out = qubo(&["solve", &file, "--reads", "4", "--sweeps", "20"]);
    assert!(out.status.success());
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["variables"], 50);
}
