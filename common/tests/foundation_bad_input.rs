//! Every kind of bad input gives an error naming the file and the line or field, and saying
//! what is wrong.

use qfleet_common::error::InputError;
use qfleet_common::mapfile::{load_map, parse_map};
use qfleet_common::scenario::Scenario;
use qfleet_common::solution::Solution;
use std::path::{Path, PathBuf};
use tempfile::TempDir;

fn write(dir: &TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn scenario_err(text: &str) -> (InputError, String) {
    let dir = TempDir::new().unwrap();
    let path = write(&dir, "bad.toml", text);
    let err = Scenario::load(&path).expect_err("the scenario must be rejected");
    let message = err.to_string();
    assert!(message.contains("bad.toml"), "message must name the file: {message}");
    (err, message)
}

const ROBOTS_OK: &str = "[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [2, 0]\n";

fn with_rows(robots: &str) -> String {
    format!("name = \"t\"\n[map]\nrows = [\n  \"...\",\n  \".@.\",\n  \"...\",\n]\n{robots}")
}

#[test]
fn missing_file() {
    let err = load_map(Path::new("no/such/file.map")).unwrap_err();
    assert!(matches!(err, InputError::Io { .. }));
    assert!(err.to_string().contains("no/such/file.map"), "{err}");
    let err = Scenario::load(Path::new("nope.toml")).unwrap_err();
    assert!(err.to_string().starts_with("nope.toml: cannot read"), "{err}");
}

#[test]
fn bad_map_header() {
    let err = parse_map("type octile\nheight x\nwidth 3\nmap\n...\n", "m.map").unwrap_err();
    assert!(matches!(err, InputError::MapHeader { .. }), "{err}");
    assert!(err.to_string().starts_with("m.map:2: bad map header"), "{err}");
    let err = parse_map("octile\n", "m.map").unwrap_err();
    assert!(err.to_string().starts_with("m.map:1:"), "{err}");
    let err = parse_map("type octile\nheight 1\nmap\n...\n", "m.map").unwrap_err();
    assert!(err.to_string().contains("width"), "{err}");
}

#[test]
fn map_row_of_wrong_width_and_wrong_row_count() {
    let err = parse_map("type octile\nheight 3\nwidth 3\nmap\n...\n....\n...\n", "m.map").unwrap_err();
    assert!(matches!(err, InputError::RowWidth { found: 4, expected: 3, .. }), "{err}");
    assert!(err.to_string().starts_with("m.map:6: map row has 4 cells, expected 3"), "{err}");
    let err = parse_map("type octile\nheight 3\nwidth 3\nmap\n...\n...\n", "m.map").unwrap_err();
    assert!(matches!(err, InputError::RowCount { found: 2, expected: 3, .. }), "{err}");
    let (err, msg) = scenario_err("[map]\nrows = [\"...\", \"..\"]\n");
    assert!(matches!(err, InputError::RowWidth { .. }), "{msg}");
    assert!(msg.contains("bad.toml:2 (map.rows[1])"), "{msg}");
}

#[test]
fn unknown_map_character() {
    let err = parse_map("type octile\nheight 2\nwidth 3\nmap\n...\n.?.\n", "m.map").unwrap_err();
    assert!(err.to_string().starts_with("m.map:6:2: unknown map character '?'"), "{err}");
    let (err, msg) = scenario_err(&format!("[map]\nrows = [\n  \"...\",\n  \"..x\",\n]\n{ROBOTS_OK}"));
    assert!(matches!(err, InputError::MapChar { ch: 'x', .. }), "{msg}");
    assert!(msg.contains("bad.toml:4:3 (map.rows[1])"), "{msg}");
}

#[test]
fn start_or_goal_out_of_bounds() {
    let (err, msg) = scenario_err(&with_rows("[[robots]]\nid = 7\nstart = [3, 0]\ngoal = [2, 0]\n"));
    assert!(matches!(err, InputError::OutOfBounds { robot: 7, what: "start", .. }), "{msg}");
    assert!(msg.contains("bad.toml:10 (robots[0].start)"), "{msg}");
    assert!(msg.contains("outside the 3x3 map"), "{msg}");
    let (err, msg) = scenario_err(&with_rows("[[robots]]\nid = 7\nstart = [0, 0]\ngoal = [0, 9]\n"));
    assert!(matches!(err, InputError::OutOfBounds { what: "goal", .. }), "{msg}");
    assert!(msg.contains("bad.toml:11 (robots[0].goal)"), "{msg}");
}

#[test]
fn start_or_goal_on_an_obstacle() {
    let (err, msg) = scenario_err(&with_rows("[[robots]]\nid = 1\nstart = [1, 1]\ngoal = [2, 0]\n"));
    assert!(matches!(err, InputError::OnObstacle { what: "start", .. }), "{msg}");
    assert!(msg.contains("(robots[0].start)") && msg.contains("(1,1) is on an obstacle"), "{msg}");
    let (err, msg) = scenario_err(&with_rows("[[robots]]\nid = 1\nstart = [0, 0]\ngoal = [1, 1]\n"));
    assert!(matches!(err, InputError::OnObstacle { what: "goal", .. }), "{msg}");
}

#[test]
fn start_time_beyond_the_limit() {
    let (err, msg) = scenario_err(&with_rows(
        "[[robots]]\nid = 4\nstart = [0, 0]\ngoal = [2, 0]\nstart_time = 1000000000000\n",
    ));
    assert!(matches!(err, InputError::StartTooLate { robot: 4, .. }), "{msg}");
    assert!(msg.contains("start_time"), "message must name the field: {msg}");
}

#[test]
fn two_robots_with_one_start_or_one_goal_or_one_id() {
    let second = |id: u32, start: &str, goal: &str| {
        with_rows(&format!("{ROBOTS_OK}[[robots]]\nid = {id}\nstart = {start}\ngoal = {goal}\n"))
    };
    let (err, msg) = scenario_err(&second(2, "[0, 0]", "[0, 2]"));
    assert!(matches!(err, InputError::DuplicateCell { what: "start", robot: 2, other: 1, .. }), "{msg}");
    assert!(msg.contains("bad.toml:14 (robots[1].start)"), "{msg}");
    let (err, msg) = scenario_err(&second(2, "[0, 2]", "[2, 0]"));
    assert!(matches!(err, InputError::DuplicateCell { what: "goal", .. }), "{msg}");
    assert!(msg.contains("(robots[1].goal)"), "{msg}");
    let (err, msg) = scenario_err(&second(1, "[0, 2]", "[2, 2]"));
    assert!(matches!(err, InputError::DuplicateId { robot: 1, .. }), "{msg}");
    assert!(msg.contains("bad.toml:13 (robots[1].id)"), "{msg}");
}

#[test]
fn unreachable_goal() {
    let text =
        "[map]\nrows = [\".@.\", \".@.\", \".@.\"]\n[[robots]]\nid = 4\nstart = [0, 0]\ngoal = [2, 2]\n";
    let (err, msg) = scenario_err(text);
    assert!(matches!(err, InputError::Unreachable { robot: 4, .. }), "{msg}");
    assert!(msg.contains("bad.toml:6 (robots[0].goal)") && msg.contains("cannot be reached"), "{msg}");
}

#[test]
fn zero_robots() {
    let (err, msg) = scenario_err(&with_rows(""));
    assert!(matches!(err, InputError::NoRobots { .. }), "{msg}");
    assert!(msg.contains("(robots)"), "{msg}");
    let dir = mapf_data();
    let err = Scenario::from_movingai(
        &dir.join("random-32-32-10.map"),
        &dir.join("random-32-32-10-random-1.scen"),
        0,
    )
    .unwrap_err();
    assert!(matches!(err, InputError::NoRobots { .. }), "{err}");
}

#[test]
fn unknown_toml_keys_anywhere() {
    for (text, key, line) in [
        (format!("nmae = \"x\"\n{}", with_rows(ROBOTS_OK)), "nmae", 1),
        (with_rows(&format!("{ROBOTS_OK}colour = \"red\"\n")), "colour", 12),
        (format!("{}[planner]\nwindw = 4\n", with_rows(ROBOTS_OK)), "windw", 13),
        (format!("{}[run]\ntick = 4\n", with_rows(ROBOTS_OK)), "tick", 13),
        (
            format!("{}[[faults]]\naction = \"kill-coordinator\"\ntick = 3\nat = 1\n", with_rows(ROBOTS_OK)),
            "at",
            15,
        ),
        ("[map]\nrows = [\"..\"]\nfiles = \"x.map\"\n".to_string(), "files", 3),
    ] {
        let (err, msg) = scenario_err(&text);
        assert!(matches!(err, InputError::Toml { .. }), "{msg}");
        assert!(msg.contains(&format!("unknown field `{key}`")), "{msg}");
        assert!(msg.contains(&format!("bad.toml:{line}:")), "{msg}");
    }
}

#[test]
fn wrong_value_types_name_the_line() {
    let (err, msg) = scenario_err(&with_rows("[[robots]]\nid = 1\nstart = [-1, 0]\ngoal = [2, 0]\n"));
    assert!(matches!(err, InputError::Toml { .. }), "{msg}");
    assert!(msg.contains("bad.toml:10:"), "{msg}");
    let (_, msg) = scenario_err(&with_rows("[[robots]]\nid = 1\nstart = [1]\ngoal = [2, 0]\n"));
    assert!(msg.contains("bad.toml:10:"), "{msg}");
    let (_, msg) = scenario_err(&with_rows("[[robots]]\nid = 1\ngoal = [2, 0]\n"));
    assert!(msg.contains("missing field `start`"), "{msg}");
    let (_, msg) = scenario_err("[map]\nrows = []\n");
    assert!(msg.contains("(map.rows)"), "{msg}");
}

#[test]
fn a_lying_header_is_an_error_not_an_allocation() {
    let err = parse_map("type octile\nheight 1\nwidth 4000000000\nmap\n...\n", "m.map").unwrap_err();
    assert!(matches!(err, InputError::RowWidth { found: 3, .. }), "{err}");
    let err = parse_map("type octile\nheight 4000000000\nwidth 3\nmap\n...\n", "m.map").unwrap_err();
    assert!(matches!(err, InputError::RowCount { found: 1, .. }), "{err}");
}

#[test]
fn map_section_needs_exactly_one_source() {
    let (err, msg) = scenario_err(&format!("[map]\n{ROBOTS_OK}"));
    assert!(matches!(err, InputError::MapSection { .. }), "{msg}");
    assert!(msg.contains("(map)") && msg.contains("needs `file"), "{msg}");
    let dir = TempDir::new().unwrap();
    let path = write(&dir, "bad.toml", "[map]\nfile = \"missing.map\"\n");
    let msg = Scenario::load(&path).unwrap_err().to_string();
    assert!(msg.contains("missing.map: cannot read"), "the map path is resolved next to the scenario: {msg}");
    assert!(msg.contains(&dir.path().display().to_string()), "{msg}");
}

fn mapf_data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/mapf")
}

#[test]
fn scen_row_naming_another_map_size() {
    let dir = TempDir::new().unwrap();
    let scen =
        write(&dir, "x.scen", "version 1\n0\tm.map\t8\t8\t0\t0\t1\t1\t2\n0\tm.map\t32\t32\t0\t0\t1\t1\t2\n");
    let map = mapf_data().join("empty-8-8.map");
    let err = Scenario::from_movingai(&map, &scen, 2).unwrap_err();
    assert!(matches!(err, InputError::ScenMapSize { found_width: 32, map_width: 8, .. }), "{err}");
    assert!(err.to_string().contains("x.scen:3:"), "{err}");
    // Only one row asked for: the bad second row is never reached.
    assert_eq!(Scenario::from_movingai(&map, &scen, 1).unwrap().robots.len(), 1);
}

#[test]
fn malformed_scen_rows_and_too_few_agents() {
    let dir = TempDir::new().unwrap();
    let map = mapf_data().join("empty-8-8.map");
    let scen = write(&dir, "y.scen", "version 1\n0\tm.map\t8\t8\t0\tz\t1\t1\t2\n");
    let err = Scenario::from_movingai(&map, &scen, 1).unwrap_err();
    assert!(err.to_string().contains("y.scen:2: bad .scen file: field 6 (start_y)"), "{err}");
    let scen = write(&dir, "z.scen", "0\tm.map\t8\t8\t0\t0\t1\t1\t2\n");
    assert!(Scenario::from_movingai(&map, &scen, 1).unwrap_err().to_string().contains("z.scen:1:"));
    let scen = write(&dir, "w.scen", "version 1\n0\tm.map\t8\t8\t0\t0\t1\t1\t2\n");
    let err = Scenario::from_movingai(&map, &scen, 5).unwrap_err();
    assert!(matches!(err, InputError::TooFewAgents { requested: 5, available: 1, .. }), "{err}");
}

#[test]
fn bad_solution_files_name_the_line() {
    let header = "agents=2\nstarts=(0,0),(1,0),\ngoals=(0,1),(1,1),\nsolution=\n";
    let err = Solution::parse(&format!("{header}0:(0,0),(1,0),\n1:(0,1),\n"), "s.txt").unwrap_err();
    assert!(err.to_string().starts_with("s.txt:6: bad solution file: timestep has 1 cells"), "{err}");
    let err = Solution::parse(&format!("{header}0:(0,0),(1,0),\n2:(0,1),(1,1),\n"), "s.txt").unwrap_err();
    assert!(err.to_string().contains("s.txt:6:") && err.to_string().contains("expected timestep 1"), "{err}");
    let err = Solution::parse(&format!("{header}0:(0,0),(1,x),\n"), "s.txt").unwrap_err();
    assert!(err.to_string().contains("s.txt:5:"), "{err}");
    let err = Solution::parse("agents=2\nstarts=(0,0),\ngoals=(0,1),(1,1),\n", "s.txt").unwrap_err();
    assert!(err.to_string().contains("starts lists 1 cells"), "{err}");
    let err = Solution::parse("agents=2\nthis line is junk\n", "s.txt").unwrap_err();
    assert!(err.to_string().starts_with("s.txt:2:"), "{err}");
}
