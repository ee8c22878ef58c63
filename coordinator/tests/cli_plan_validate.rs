//! The `plan` and `validate` subcommands as a user runs them: the real binary, real files,
//! exit codes 0 / 1 / 2, one JSON line, and clear messages (never a panic) for bad input.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tempfile::TempDir;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn mapf_data(name: &str) -> PathBuf {
    root().join("data/mapf").join(name)
}

fn paper(name: &str) -> PathBuf {
    root().join("scenarios/paper").join(name)
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qfleet-coordinator")).args(args).output().expect("the binary runs")
}

fn code(out: &Output) -> i32 {
    out.status.code().expect("exited normally, not by a signal")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn json_line(out: &Output) -> Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1, "exactly one JSON line on stdout, got {text:?}");
    serde_json::from_str(lines[0]).expect("stdout is JSON")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn assert_no_panic(out: &Output) {
    let err = stderr(out);
    assert!(!err.contains("panicked"), "the binary panicked: {err}");
}

#[test]
fn plan_cbs_on_paper_scenario_then_validate_exits_0() {
    let dir = TempDir::new().unwrap();
    let sol = dir.path().join("hard.txt");
    let scenario = paper("10x10-hard-4.toml");
    // `--out` is the old spelling of `--solution-out`, kept as an alias.
    let out = run(&["plan", s(&scenario), "--solver", "cbs", "--out", s(&sol)]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let line = json_line(&out);
    for key in ["solved", "agents", "soc", "soc_lb", "makespan", "planning_ms", "conflicts"] {
        assert!(line.get(key).is_some(), "missing {key} in {line}");
    }
    assert_eq!(line["solved"], true);
    assert_eq!(line["agents"], 4);
    assert_eq!(line["soc"], 72);
    assert_eq!(line["soc_lb"], 72);
    assert_eq!(line["conflicts"], 0);
    let out = run(&["validate", s(&scenario), s(&sol)]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let report = json_line(&out);
    assert_eq!(report["feasible"], true);
    assert_eq!(report["metrics"]["soc"], 72);
    assert_eq!(report["robot_ids"], serde_json::json!([1, 2, 3, 4]));
}

#[test]
fn plan_pp_from_movingai_then_validate_with_map_and_with_scen() {
    let dir = TempDir::new().unwrap();
    let sol = dir.path().join("r.txt");
    let (map, scen) = (mapf_data("random-32-32-10.map"), mapf_data("random-32-32-10-random-1.scen"));
    let out = run(&[
        "plan",
        "--map",
        s(&map),
        "--scen",
        s(&scen),
        "--agents",
        "30",
        "--solver",
        "pp",
        "--order",
        "longest",
        "--solution-out",
        s(&sol),
    ]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let line = json_line(&out);
    assert_eq!(line["agents"], 30);
    assert!(line["soc"].as_u64().unwrap() >= line["soc_lb"].as_u64().unwrap());
    let text = std::fs::read_to_string(&sol).unwrap();
    assert!(text.starts_with("agents=30\nmap_file=random-32-32-10.map\nsolver=pp\nsolved=1\n"), "{text}");
    assert_eq!(code(&run(&["validate", s(&map), s(&sol)])), 0);
    let out = run(&["validate", s(&map), s(&sol), "--scen", s(&scen), "--agents", "30"]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
}

#[test]
fn validate_exits_1_on_an_infeasible_plan_and_lists_violations() {
    let dir = TempDir::new().unwrap();
    // Two robots swap cells on an open 8x8 map, and the second one jumps.
    let sol = dir.path().join("bad.txt");
    std::fs::write(
        &sol,
        "agents=2\nmap_file=empty-8-8.map\nsolver=x\nsolved=1\nstarts=(0,0),(1,0),\ngoals=(1,0),(3,0),\n\
         solution=\n0:(0,0),(1,0),\n1:(1,0),(0,0),\n2:(1,0),(3,0),\n",
    )
    .unwrap();
    let out = run(&["validate", s(&mapf_data("empty-8-8.map")), s(&sol)]);
    assert_eq!(code(&out), 1, "{}", stderr(&out));
    let report = json_line(&out);
    assert_eq!(report["feasible"], false);
    assert_eq!(report["counts"]["swap"], 1);
    assert_eq!(report["counts"]["jump"], 1);
    // A plan for another scenario: wrong starts against the paper scenario.
    let out = run(&["validate", s(&paper("5x5-easy-2.toml")), s(&sol)]);
    assert_eq!(code(&out), 1);
    assert!(json_line(&out)["counts"]["wrong_start"].as_u64().unwrap() >= 1);
}

#[test]
fn validate_exits_2_when_input_cannot_be_read() {
    let dir = TempDir::new().unwrap();
    let missing = dir.path().join("missing.txt");
    let out = run(&["validate", s(&mapf_data("empty-8-8.map")), s(&missing)]);
    assert_eq!(code(&out), 2);
    assert!(stderr(&out).contains("missing.txt: cannot read"), "{}", stderr(&out));
    let garbage = dir.path().join("garbage.txt");
    std::fs::write(&garbage, "agents=1\nstarts=(0,0),\ngoals=(1,0),\nsolution=\n0:(0,0)(\n").unwrap();
    let out = run(&["validate", s(&mapf_data("empty-8-8.map")), s(&garbage)]);
    assert_eq!(code(&out), 2);
    assert!(stderr(&out).contains("garbage.txt:5:"), "{}", stderr(&out));
    assert_no_panic(&out);
    assert!(out.stdout.is_empty(), "no report for unreadable input");
}

#[test]
fn bad_scenario_exits_2_with_file_line_and_field() {
    let dir = TempDir::new().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"b\"\n[map]\nrows = [\"...\", \".@.\"]\n[[robots]]\nid = 1\nstart = [1, 1]\ngoal = [0, 0]\n",
    )
    .unwrap();
    for sub in ["plan", "validate"] {
        let args: Vec<&str> =
            if sub == "plan" { vec!["plan", s(&bad)] } else { vec!["validate", s(&bad), "x.txt"] };
        let out = run(&args);
        assert_eq!(code(&out), 2, "{sub}");
        let err = stderr(&out);
        assert!(
            err.contains("bad.toml:6 (robots[0].start)") && err.contains("on an obstacle"),
            "{sub}: {err}"
        );
        assert_no_panic(&out);
    }
    std::fs::write(&bad, "[map]\nrows = [\"..\"]\nspeed = 3\n").unwrap();
    let out = run(&["plan", s(&bad)]);
    assert_eq!(code(&out), 2);
    assert!(stderr(&out).contains("unknown field `speed`"), "{}", stderr(&out));
}

#[test]
fn bad_movingai_input_exits_2() {
    let dir = TempDir::new().unwrap();
    let scen = dir.path().join("other.scen");
    std::fs::write(&scen, "version 1\n0\tx.map\t16\t16\t0\t0\t1\t1\t2\n").unwrap();
    let out = run(&["plan", "--map", s(&mapf_data("empty-8-8.map")), "--scen", s(&scen), "--agents", "1"]);
    assert_eq!(code(&out), 2);
    assert!(stderr(&out).contains("other.scen:2:") && stderr(&out).contains("16x16"), "{}", stderr(&out));
    assert_no_panic(&out);
    let out = run(&["plan", "--map", s(&mapf_data("empty-8-8.map"))]);
    assert_eq!(code(&out), 2, "missing --scen/--agents is a usage error");
}

#[test]
fn help_is_there_for_plan_and_validate() {
    for sub in ["plan", "validate"] {
        let out = run(&[sub, "--help"]);
        assert_eq!(code(&out), 0);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Usage"), "{text}");
    }
}

#[test]
fn plan_that_gives_up_exits_1_and_writes_an_unsolved_file() {
    let dir = TempDir::new().unwrap();
    let sol = dir.path().join("c.txt");
    let (map, scen) = (mapf_data("random-32-32-10.map"), mapf_data("random-32-32-10-random-1.scen"));
    let out = run(&[
        "plan",
        "--map",
        s(&map),
        "--scen",
        s(&scen),
        "--agents",
        "100",
        "--solver",
        "cbs",
        "--time-limit-ms",
        "1",
        "--solution-out",
        s(&sol),
    ]);
    assert_eq!(code(&out), 1, "{}", stderr(&out));
    let line = json_line(&out);
    assert_eq!(line["solved"], false);
    assert!(line["reason"].as_str().unwrap().contains("gave up"), "{line}");
    let text = std::fs::read_to_string(&sol).unwrap();
    assert!(text.contains("solved=0\n") && text.ends_with("solution=\n"), "{text}");
    // An unsolved file is readable, and not feasible.
    assert_eq!(code(&run(&["validate", s(&map), s(&sol)])), 1);
}

#[test]
fn bad_planner_settings_name_the_scenario_file_and_line() {
    let dir = TempDir::new().unwrap();
    let text = std::fs::read_to_string(paper("5x5-easy-1.toml")).unwrap();
    let text = format!("{}\n", text.trim_end());
    let line = text.lines().count() + 2;
    for (extra, what) in [
        ("[planner]\nannealer = \"annealing\"\n", "`sa`"),
        ("[planner]\nsolver = \"lp\"\n", "`cbs`"),
        ("[planner]\ncommit = 0\n", "commit = 0"),
    ] {
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, format!("{text}{extra}")).unwrap();
        // `plan` and `serve` resolve the settings the same way, before anything starts.
        for args in [vec!["plan", s(&path), "--solver", "window"], vec!["serve", s(&path)]] {
            let out = run(&args);
            assert_no_panic(&out);
            assert_eq!(code(&out), 2, "{args:?} {extra}: {}", stderr(&out));
            let err = stderr(&out);
            assert!(
                err.contains(&format!("bad.toml:{line}")) && err.contains(what),
                "{args:?} {extra}: {err}"
            );
        }
    }
}

#[test]
fn plan_svg_draws_the_checked_plan_animated_for_any_solver() {
    let dir = TempDir::new().unwrap();
    for solver in ["pp", "cbs"] {
        let svg = dir.path().join(format!("{solver}.svg"));
        let out = run(&["plan", s(&paper("10x10-hard-4.toml")), "--solver", solver, "--svg", s(&svg)]);
        assert_eq!(code(&out), 0, "{}", stderr(&out));
        let text = std::fs::read_to_string(&svg).unwrap();
        // Four robots, each with animated cx, cy and fill.
        assert_eq!(text.matches("attributeName=\"cx\"").count(), 4, "{solver}");
    }
}

#[test]
fn lacam_solves_the_tiny_hard_maps_and_validate_agrees() {
    let dir = TempDir::new().unwrap();
    for (name, agents) in [("tunnel", "3"), ("corners", "4"), ("tree", "3")] {
        let sol = dir.path().join(format!("{name}.txt"));
        let (map, scen) = (mapf_data(&format!("{name}.map")), mapf_data(&format!("{name}-random-1.scen")));
        let out = run(&[
            "plan",
            "--map",
            s(&map),
            "--scen",
            s(&scen),
            "--agents",
            agents,
            "--solver",
            "lacam",
            "--seed",
            "1",
            "--solution-out",
            s(&sol),
        ]);
        assert_eq!(code(&out), 0, "{name}: {}", stderr(&out));
        let line = json_line(&out);
        assert_eq!(line["solved"], true, "{name}: {line}");
        assert_eq!(line["soc"], line["soc_first"], "{name}: no refinement by default");
        assert_eq!(code(&run(&["validate", s(&map), s(&sol)])), 0, "{name}");
    }
}

#[test]
fn qubo_reaches_the_paper_optimum_and_reports_its_work() {
    for (name, optimum) in [("10x10-hard-4.toml", 72), ("5x5-hard-2.toml", 16)] {
        let out =
            run(&["plan", s(&paper(name)), "--solver", "qubo", "--seed", "1", "--time-limit-ms", "2000"]);
        assert_eq!(code(&out), 0, "{name}: {}", stderr(&out));
        let line = json_line(&out);
        assert_eq!(line["soc"], optimum, "{name}: {line}");
        for key in ["first_solution_ms", "soc_first", "lns_iterations", "lns_accepted", "qubo_improved_soc"] {
            assert!(line.get(key).is_some(), "{name}: missing {key} in {line}");
        }
        let (first, improved) =
            (line["soc_first"].as_u64().unwrap(), line["qubo_improved_soc"].as_u64().unwrap());
        assert_eq!(first - improved, optimum, "{name}: the QUBO moves account for the whole gain: {line}");
    }
}

#[test]
fn lacam_reports_an_unsolvable_instance_and_exits_1() {
    let dir = TempDir::new().unwrap();
    let swap = dir.path().join("swap.toml");
    std::fs::write(
        &swap,
        "name = \"swap\"\n[map]\nrows = [\"....\"]\n[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [3, 0]\n\
         [[robots]]\nid = 2\nstart = [3, 0]\ngoal = [0, 0]\n",
    )
    .unwrap();
    for solver in ["lacam", "qubo"] {
        let out = run(&["plan", s(&swap), "--solver", solver]);
        assert_eq!(code(&out), 1, "{solver}: {}", stderr(&out));
        let line = json_line(&out);
        assert_eq!(line["solved"], false);
        assert!(line["reason"].as_str().unwrap().contains("unsolvable"), "{solver}: {line}");
        assert_no_panic(&out);
    }
}

#[test]
fn a_flag_the_chosen_solver_would_ignore_is_an_error() {
    let scenario = paper("5x5-easy-1.toml");
    for (solver, flag, value) in [
        ("pp", "--window", Some("3")),
        ("cbs", "--order", Some("longest")),
        ("pp", "--time-limit-ms", Some("100")),
        ("cbs", "--refine", Some("pp")),
        ("lacam", "--annealer", Some("exact")),
        ("qubo", "--export-qubo", Some("x")),
        ("qubo", "--no-focus", None),
        ("lacam", "--lns-encoding", Some("cells")),
    ] {
        let mut args = vec!["plan", s(&scenario), "--solver", solver, flag];
        args.extend(value);
        let out = run(&args);
        assert_no_panic(&out);
        assert_eq!(code(&out), 2, "{args:?}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(err.contains(&format!("{flag} does nothing with --solver {solver}")), "{err}");
    }
    // The same flags where they apply are accepted.
    let out = run(&["plan", s(&scenario), "--solver", "lacam", "--refine", "qubo", "--annealer", "exact"]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
}

/// The space-time-cell refinement gives a checked plan, never worse than the first one, and
/// says which encoding ran in the JSON line.
#[test]
fn cell_encoding_refinement_gives_a_checked_plan() {
    let scenario = paper("10x10-hard-4.toml");
    let args = [
        "plan",
        s(&scenario),
        "--solver",
        "qubo",
        "--lns-encoding",
        "cells",
        "--time-limit-ms",
        "300",
        "--seed",
        "1",
    ];
    let out = run(&args);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let line = json_line(&out);
    assert_eq!(line["lns_encoding"], "cells", "{line}");
    assert_eq!((line["solved"].as_bool(), line["conflicts"].as_u64()), (Some(true), Some(0)), "{line}");
    assert!(line["soc"].as_u64() <= line["soc_first"].as_u64(), "{line}");
}

/// `plan --lifelong 120` of 30 robots of the random 32x32 map, seed 4, with `extra` flags.
fn lifelong_args<'a>(map: &'a Path, scen: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "plan",
        "--map",
        s(map),
        "--scen",
        s(scen),
        "--agents",
        "30",
        "--lifelong",
        "120",
        "--seed",
        "4",
    ];
    args.extend(extra);
    args
}

/// `plan --lifelong --rules fleet`: the steps keep the fleet's rules (the written trajectories
/// have no robot entering a cell occupied at the tick before), and the line names the rules.
#[test]
fn lifelong_runs_under_the_fleets_rules_follow_nobody() {
    let dir = TempDir::new().expect("temp dir");
    let (map, scen) = (mapf_data("random-32-32-10.map"), mapf_data("random-32-32-10-random-1.scen"));
    let sol = dir.path().join("s.txt");
    let out = run(&lifelong_args(&map, &scen, &["--rules", "fleet", "--solution-out", s(&sol)]));
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let line = json_line(&out);
    assert_eq!(
        (line["rules"].as_str(), line["solver"].as_str()),
        (Some("fleet"), Some("lifelong-pibt-fleet"))
    );
    assert!(line["errands_done"].as_u64().unwrap_or(0) > 0, "{line}");
    let solution = qfleet_common::solution::Solution::load(&sol).expect("solution");
    assert_eq!(solution.paths.len(), 30);
    assert!(qfleet_common::checker::following(&solution.paths).is_empty());
}

/// `plan --lifelong`: a checked run, its measures on stdout, every errand in --errands-out
/// and the executed trajectories in --solution-out; a bad errand file is exit 2 naming its line.
#[test]
fn lifelong_runs_are_checked_measured_and_written() {
    let dir = TempDir::new().expect("temp dir");
    let (map, scen) = (mapf_data("random-32-32-10.map"), mapf_data("random-32-32-10-random-1.scen"));
    let (errands, sol, report) =
        (dir.path().join("e.jsonl"), dir.path().join("s.txt"), dir.path().join("r.json"));
    let args = lifelong_args(
        &map,
        &scen,
        &["--errands-out", s(&errands), "--solution-out", s(&sol), "--report", s(&report)],
    );
    let out = run(&args);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let line = json_line(&out);
    assert_eq!((line["conflicts"].as_u64(), line["steps"].as_u64()), (Some(0), Some(120)));
    let done = line["errands_done"].as_u64().unwrap_or(0);
    assert!(done > 0 && line["throughput"].as_f64().unwrap_or(0.0) > 0.0, "{line}");
    let text = std::fs::read_to_string(&errands).expect("errands written");
    let rows: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    assert_eq!(rows.len() as u64, line["errands_handed"].as_u64().unwrap_or(0));
    assert_eq!(rows.iter().filter(|r| !r["done_tick"].is_null()).count() as u64, done);
    assert!(rows.iter().enumerate().all(|(i, r)| r["id"].as_u64() == Some(i as u64)));
    let valid = run(&["validate", s(&map), s(&sol)]);
    assert_eq!(code(&valid), 0, "{}", stderr(&valid));
    let full: Value = serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("JSON");
    assert_eq!(full["idle_ticks"].as_array().map(Vec::len), Some(30));
    assert_eq!(code(&run(&args)), 0);
    let again = std::fs::read_to_string(&errands).expect("errands written");
    assert_eq!(again, text, "the same seed, the same run");

    let bad = dir.path().join("bad.scen");
    std::fs::write(&bad, "version 1\n0\tm\t32\t32\t0\t0\t1\t1\t2\n0\tm\t32\t32\t0\t0\t999\t1\t2\n")
        .expect("write");
    let bad_file = format!("{}:3", bad.display());
    for (extra, says) in
        [(["--tasks", s(&bad)], bad_file.as_str()), (["--solver", "cbs"], "--solver does nothing")]
    {
        let mut args =
            vec!["plan", "--map", s(&map), "--scen", s(&scen), "--agents", "5", "--lifelong", "10"];
        args.extend(extra);
        let out = run(&args);
        assert_eq!(code(&out), 2);
        assert!(stderr(&out).contains(says), "{}", stderr(&out));
        assert_no_panic(&out);
    }
}
