//! One fuzz target per decoder that reads network or file input: what it feeds the decoder,
//! which properties an accepted input must keep, its seed corpus, its dictionary and a
//! structure-aware generator of well-formed (and nearly well-formed) inputs.
//!
//! A target returns `Ok(())` when the decoder accepted the input and every property held,
//! `Err(reason)` when the decoder rejected it; a panic (from the decoder or from a broken
//! property) is a bug.

use qfleet_common::checker;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::mapfile;
use qfleet_common::qubo::coo;
use qfleet_common::scenario::{file, movingai};
use qfleet_common::solution::Solution;
use qfleet_common::wire::{
    self, Encoding, HeartbeatMsg, IntentMsg, MapMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, WireMessage,
};
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A decoder under test.
pub struct Target {
    pub name: &'static str,
    /// Decode one input and check what was decoded.
    pub run: fn(&[u8]) -> Result<(), String>,
    /// Valid inputs to start from.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// A structure-aware generator.
    pub generate: fn(&mut Xoshiro256PlusPlus) -> Vec<u8>,
    /// Tokens of the format for the mutator.
    pub dict: &'static [&'static [u8]],
    /// Most bytes an input may make the decoder hold at once, beyond 64 per input byte.
    pub budget: usize,
}

const MIB: usize = 1 << 20;

/// Every target, in the order the driver runs them.
pub fn all() -> Vec<Target> {
    vec![
        Target {
            name: "wire-bincode",
            run: |b| wire_target(b, Encoding::Bincode),
            seeds: || wire_seeds(Encoding::Bincode),
            generate: |r| wire_generate(r, Encoding::Bincode),
            dict: WIRE_BINCODE_DICT,
            budget: 64 * MIB,
        },
        Target {
            name: "wire-json",
            run: |b| wire_target(b, Encoding::Json),
            seeds: || wire_seeds(Encoding::Json),
            generate: |r| wire_generate(r, Encoding::Json),
            dict: WIRE_JSON_DICT,
            budget: 64 * MIB,
        },
        Target {
            name: "scenario-toml",
            run: scenario_target,
            seeds: scenario_seeds,
            generate: scenario_generate,
            dict: TOML_DICT,
            budget: 64 * MIB,
        },
        Target {
            name: "movingai-map",
            run: map_target,
            seeds: || corpus_files("data/mapf", "map"),
            generate: map_generate,
            dict: MAP_DICT,
            budget: 64 * MIB,
        },
        Target {
            name: "movingai-scen",
            run: scen_target,
            seeds: || corpus_files("data/mapf", "scen"),
            generate: scen_generate,
            dict: SCEN_DICT,
            budget: 64 * MIB,
        },
        Target {
            name: "coo",
            run: coo_target,
            seeds: coo_seeds,
            generate: coo_generate,
            dict: COO_DICT,
            // A file may declare up to coo::MAX_VARIABLES variables, about 16 bytes each; the
            // target holds the model and its read-back copy.
            budget: 64 * MIB + 40 * coo::MAX_VARIABLES,
        },
        Target {
            name: "solution",
            run: solution_target,
            seeds: solution_seeds,
            generate: solution_generate,
            dict: SOLUTION_DICT,
            budget: 64 * MIB,
        },
    ]
}

/// The repository root (the workspace folder above `common/`).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn corpus_files(folder: &str, ext: &str) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(repo_root().join(folder))
        .map(|dir| dir.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    paths.retain(|p| p.extension().is_some_and(|e| e == ext));
    paths.sort();
    paths.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn text(bytes: &[u8]) -> Result<&str, String> {
    // The file loaders read with `read_to_string`, which refuses invalid UTF-8 the same way.
    std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8: {e}"))
}

// ---------------------------------------------------------------- wire messages

/// The first byte picks the message type (as the key expression does on the network), the
/// rest is the payload.
fn wire_target(bytes: &[u8], enc: Encoding) -> Result<(), String> {
    let Some((&kind, payload)) = bytes.split_first() else { return Err("empty input".into()) };
    match kind % 5 {
        0 => round_trip::<StateMsg>(payload, enc).map(drop),
        1 => round_trip::<PlanMsg>(payload, enc).map(drop),
        2 => round_trip::<IntentMsg>(payload, enc).map(drop),
        3 => round_trip::<HeartbeatMsg>(payload, enc).map(drop),
        _ => {
            let map = round_trip::<MapMsg>(payload, enc)?;
            // What an agent does with the map it fetched.
            let rows: Vec<&str> = map.rows.iter().map(String::as_str).collect();
            let width = usize::try_from(map.width).ok();
            mapfile::grid_from_rows(&rows, width, |row| {
                qfleet_common::error::Location::file("map").with_field(format!("rows[{row}]"))
            })
            .map(drop)
            .map_err(|e| e.to_string())
        }
    }
}

fn round_trip<T: WireMessage + PartialEq + std::fmt::Debug>(
    payload: &[u8],
    enc: Encoding,
) -> Result<T, String> {
    let msg: T = wire::decode(payload, enc).map_err(|e| e.to_string())?;
    assert_eq!(msg.version(), WIRE_VERSION, "decode let another schema version through");
    let bytes = wire::encode(&msg, enc);
    if enc == Encoding::Bincode {
        // bincode writes the shortest varints; JSON may grow (an absent optional field).
        assert!(
            bytes.len() <= payload.len(),
            "re-encoding grew from {} to {} bytes",
            payload.len(),
            bytes.len()
        );
    }
    let again: T = wire::decode(&bytes, enc).unwrap_or_else(|e| panic!("re-encoded {} fails: {e}", T::KIND));
    assert_eq!(again, msg, "round trip changed the message");
    Ok(msg)
}

fn pick_u64(r: &mut Xoshiro256PlusPlus) -> u64 {
    match r.random_range(0..4) {
        0 => r.random_range(0..300),
        1 => u64::MAX - r.random_range(0..3),
        2 => 1 << r.random_range(0..64),
        _ => r.random(),
    }
}

fn pick_u32(r: &mut Xoshiro256PlusPlus) -> u32 {
    match r.random_range(0..3) {
        0 => r.random_range(0..64),
        1 => u32::MAX - r.random_range(0..3),
        _ => r.random(),
    }
}

fn path(r: &mut Xoshiro256PlusPlus) -> Vec<[u32; 2]> {
    let n = r.random_range(0..12);
    (0..n).map(|_| [pick_u32(r), pick_u32(r)]).collect()
}

fn version(r: &mut Xoshiro256PlusPlus) -> u32 {
    if r.random_bool(0.9) { WIRE_VERSION } else { pick_u32(r) }
}

/// One random message of a random type, with the type byte in front.
fn wire_generate(r: &mut Xoshiro256PlusPlus, enc: Encoding) -> Vec<u8> {
    let kind: u8 = r.random_range(0..5);
    let payload = match kind {
        0 => {
            let mode = [Mode::Centralized, Mode::Fallback, Mode::Arrived][r.random_range(0..3)];
            let plan_window = if r.random_bool(0.5) { Some(pick_u64(r)) } else { None };
            let msg = StateMsg {
                v: version(r),
                robot: pick_u32(r),
                tick: pick_u64(r),
                pos: [pick_u32(r), pick_u32(r)],
                goal: [pick_u32(r), pick_u32(r)],
                mode,
                plan_window,
                agent: String::new(),
                intent_start: None,
                errand: None,
                errand_done: None,
            };
            wire::encode(&msg, enc)
        }
        1 => {
            let msg = PlanMsg {
                v: version(r),
                robot: pick_u32(r),
                window: pick_u64(r),
                epoch: pick_u64(r),
                coordinator: String::new(),
                start_tick: pick_u64(r),
                path: path(r),
            };
            wire::encode(&msg, enc)
        }
        2 => wire::encode(
            &IntentMsg {
                v: version(r),
                robot: pick_u32(r),
                start_tick: pick_u64(r),
                path: path(r),
                agent: String::new(),
                priority: pick_u64(r),
            },
            enc,
        ),
        3 => wire::encode(
            &HeartbeatMsg {
                v: version(r),
                tick: pick_u64(r),
                epoch: pick_u64(r),
                robots: pick_u32(r),
                coordinator: String::new(),
            },
            enc,
        ),
        _ => {
            let (w, h) = (r.random_range(0..6), r.random_range(0..6));
            let rows = (0..h)
                .map(|_| (0..w).map(|_| if r.random_bool(0.8) { '.' } else { '@' }).collect())
                .collect();
            let width = if r.random_bool(0.9) { w } else { pick_u32(r) };
            wire::encode(&MapMsg { v: version(r), width, height: h, rows }, enc)
        }
    };
    [vec![kind], payload].concat()
}

fn wire_seeds(enc: Encoding) -> Vec<Vec<u8>> {
    let path = vec![[1, 2], [1, 3], [2, 3]];
    let grid = mapfile::load_map(&repo_root().join("data/mapf/empty-8-8.map")).ok();
    let rows = grid.map(|g| g.to_rows()).unwrap_or_else(|| vec!["..@".into()]);
    let width = rows.first().map_or(0, |r| r.len() as u32);
    let state = StateMsg {
        v: WIRE_VERSION,
        robot: 3,
        tick: 42,
        pos: [1, 2],
        goal: [7, 9],
        mode: Mode::Centralized,
        plan_window: Some(5),
        agent: "a1".into(),
        intent_start: None,
        errand: Some(2),
        errand_done: Some(1),
    };
    let plan = PlanMsg {
        v: WIRE_VERSION,
        robot: 3,
        window: 5,
        epoch: 1_700_000_000_000,
        coordinator: "c1".into(),
        start_tick: 40,
        path: path.clone(),
    };
    let intent =
        IntentMsg { v: WIRE_VERSION, robot: 2, start_tick: 9, path, agent: "a2".into(), priority: 3 };
    let hb = HeartbeatMsg { v: WIRE_VERSION, tick: 7, epoch: 99, robots: 4, coordinator: "c1".into() };
    let map = MapMsg { v: WIRE_VERSION, width, height: rows.len() as u32, rows };
    vec![
        [vec![0], wire::encode(&state, enc)].concat(),
        [vec![1], wire::encode(&plan, enc)].concat(),
        [vec![2], wire::encode(&intent, enc)].concat(),
        [vec![3], wire::encode(&hb, enc)].concat(),
        [vec![4], wire::encode(&map, enc)].concat(),
    ]
}

const WIRE_BINCODE_DICT: &[&[u8]] = &[
    &[0xfb, 0xff, 0xff],
    &[0xfc, 0xff, 0xff, 0xff, 0xff],
    &[0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f],
    &[0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
    &[0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
    &[0xfc, 0x00, 0x00, 0x10, 0x00],
    &[0x01],
    &[0x00],
    &[0x02],
    &[0x03],
];

const WIRE_JSON_DICT: &[&[u8]] = &[
    b"\"v\":1,",
    b"\"v\":",
    b"\"robot\":",
    b"\"tick\":",
    b"\"epoch\":",
    b"\"window\":",
    b"\"start_tick\":",
    b"\"path\":[[0,0],[0,1]]",
    b"\"pos\":",
    b"\"goal\":",
    b"\"mode\":\"fallback\"",
    b"\"plan_window\":null",
    b"\"rows\":[\"..\",\"@.\"]",
    b"\"width\":",
    b"\"height\":",
    b"\"robots\":",
    b"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
    b"{\"a\":{\"a\":{\"a\":{\"a\":{\"a\":{",
    b"\\u0000",
    b"\\ud800",
    b"1e999",
    b"-0",
    b"18446744073709551616",
    b"null",
    b"true",
];

// ---------------------------------------------------------------- scenario TOML

/// Where the fuzzed scenario text claims to live: `scenarios/`, so relative map and `.scen`
/// paths reach the real files.
fn scenario_path() -> PathBuf {
    repo_root().join("scenarios").join("fuzz.toml")
}

fn scenario_target(bytes: &[u8]) -> Result<(), String> {
    let text = text(bytes)?;
    let scenario = file::parse(text, &scenario_path()).map_err(|e| e.to_string())?;
    // What a validated scenario promises every planner.
    for robot in &scenario.robots {
        assert!(
            scenario.grid.is_free(robot.start) && scenario.grid.is_free(robot.goal),
            "validated robot off the map"
        );
    }
    Ok(())
}

fn scenario_seeds() -> Vec<Vec<u8>> {
    let mut seeds = corpus_files("scenarios", "toml");
    seeds.extend(corpus_files("scenarios/paper", "toml"));
    seeds
}

fn scenario_generate(r: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let mut out = String::new();
    let _ = writeln!(out, "name = \"gen-{}\"", r.random::<u16>());
    if r.random_bool(0.2) {
        out.push_str("[map]\nfile = \"../data/mapf/random-32-32-10.map\"\nscen = \"../data/mapf/random-32-32-10-random-1.scen\"\n");
        let agents =
            if r.random_bool(0.8) { r.random_range(0..40).to_string() } else { pick_u64(r).to_string() };
        let _ = writeln!(out, "agents = {agents}");
    } else {
        let (w, h) = (r.random_range(1..9), r.random_range(1..9));
        out.push_str("[map]\nrows = [\n");
        for _ in 0..h {
            let row: String = (0..w).map(|_| if r.random_bool(0.8) { '.' } else { '@' }).collect();
            let _ = writeln!(out, "  \"{row}\",");
        }
        out.push_str("]\n");
        for id in 0..r.random_range(0..5) {
            let mut cell = || if r.random_bool(0.95) { r.random_range(0..9u32) } else { pick_u32(r) };
            let (sx, sy, gx, gy) = (cell(), cell(), cell(), cell());
            let _ = writeln!(out, "[[robots]]\nid = {id}\nstart = [{sx}, {sy}]\ngoal = [{gx}, {gy}]");
            if r.random_bool(0.3) {
                let _ = writeln!(out, "start_time = {}", pick_u64(r) % 20);
            }
        }
    }
    if r.random_bool(0.3) {
        let _ = writeln!(
            out,
            "[planner]\nsolver = \"pp\"\nwindow = {}\nseed = {}",
            r.random_range(0..9),
            pick_u64(r)
        );
    }
    if r.random_bool(0.3) {
        let _ = writeln!(out, "[run]\ntick_ms = {}\nmax_ticks = {}", pick_u64(r), pick_u64(r));
    }
    if r.random_bool(0.2) {
        let _ = writeln!(out, "[[faults]]\naction = \"kill-coordinator\"\ntick = {}", pick_u64(r));
    }
    out.into_bytes()
}

const TOML_DICT: &[&[u8]] = &[
    b"[map]\n",
    b"[[robots]]\n",
    b"[planner]\n",
    b"[run]\n",
    b"[[faults]]\n",
    b"rows = [\"..\", \"..\"]\n",
    b"file = \"../data/mapf/empty-8-8.map\"\n",
    b"file = \"../data/mapf/random-32-32-10.map\"\n",
    b"scen = \"../data/mapf/random-32-32-10-random-1.scen\"\n",
    b"scen = \"../data/mapf/empty-16-16-random-1.scen\"\n",
    b"agents = ",
    b"agents = 18446744073709551615\n",
    b"agents = 1000000000000\n",
    b"id = ",
    b"start = [0, 0]\n",
    b"goal = [1, 1]\n",
    b"start_time = ",
    b"name = ",
    b"solver = \"qubo\"\n",
    b"window = ",
    b"commit = ",
    b"seed = ",
    b"max_ticks = ",
    b"tick_ms = ",
    b"action = \"kill-coordinator\"\n",
    b"tick = ",
    b"\"\"\"",
    b"'''",
    b"\\u0000",
    b" = ",
    b"[",
    b"]",
    b"{",
    b"}",
    b"\"",
    b"#",
    b"\n",
    b".",
    b"@",
];

// ---------------------------------------------------------------- MovingAI .map and .scen

fn map_target(bytes: &[u8]) -> Result<(), String> {
    let grid = mapfile::parse_map(text(bytes)?, "fuzz.map").map_err(|e| e.to_string())?;
    let again = mapfile::parse_map(&mapfile::to_movingai(&grid), "again.map")
        .unwrap_or_else(|e| panic!("a written map does not read back: {e}"));
    assert_eq!(again, grid, "map round trip changed the grid");
    Ok(())
}

fn map_generate(r: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let (w, h) = (r.random_range(1..40u32), r.random_range(1..40u32));
    let lie = |r: &mut Xoshiro256PlusPlus, n: u32| {
        if r.random_bool(0.9) { n.to_string() } else { pick_u64(r).to_string() }
    };
    let mut out = String::from("type octile\n");
    let (hl, wl) = (format!("height {}\n", lie(r, h)), format!("width {}\n", lie(r, w)));
    if r.random_bool(0.5) {
        out.push_str(&hl);
        out.push_str(&wl);
    } else {
        out.push_str(&wl);
        out.push_str(&hl);
    }
    out.push_str("map\n");
    const CHARS: &[char] = &['.', '.', '.', 'G', '@', 'T', 'O', 'S', 'W'];
    for _ in 0..h {
        let row: String = (0..w)
            .map(|_| if r.random_bool(0.001) { 'x' } else { CHARS[r.random_range(0..CHARS.len())] })
            .collect();
        out.push_str(&row);
        if r.random_bool(0.1) {
            out.push('\r');
        }
        out.push('\n');
    }
    out.into_bytes()
}

const MAP_DICT: &[&[u8]] = &[
    b"type octile\n",
    b"height ",
    b"width ",
    b"map\n",
    b"height 4294967295\n",
    b"width 4294967296\n",
    b"\r\n",
    b"\n\n",
    b"....",
    b"@@@@",
    b"\xc3\xa9",
];

/// The maps of the corpus by size, to place `.scen` rows on.
fn grids() -> &'static HashMap<(u32, u32), Grid> {
    static GRIDS: OnceLock<HashMap<(u32, u32), Grid>> = OnceLock::new();
    GRIDS.get_or_init(|| {
        let mut out = HashMap::new();
        for bytes in corpus_files("data/mapf", "map") {
            if let Ok(g) = std::str::from_utf8(&bytes)
                .map_err(drop)
                .and_then(|t| mapfile::parse_map(t, "m").map_err(drop))
            {
                out.entry((g.width(), g.height())).or_insert(g);
            }
        }
        out
    })
}

/// Parse the rows, then take robots from them as a scenario's `scen` + `agents` does, on the
/// corpus map of the size the first row names (or the 8x8 map when none has that size).
fn scen_target(bytes: &[u8]) -> Result<(), String> {
    let rows = movingai::parse_scen(text(bytes)?, "fuzz.scen").map_err(|e| e.to_string())?;
    let size = rows.first().map_or((8, 8), |r| (r.width, r.height));
    let grid = grids().get(&size).or_else(|| grids().get(&(8, 8))).ok_or("no corpus maps")?;
    let n = rows.len().clamp(1, 16);
    let robots = movingai::robots_from_rows(grid, &rows, n, "fuzz.scen").map_err(|e| e.to_string())?;
    assert_eq!(robots.len(), n, "asked for {n} robots");
    Ok(())
}

fn scen_generate(r: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let sizes: Vec<(u32, u32)> = {
        let mut s: Vec<_> = grids().keys().copied().collect();
        s.sort();
        s
    };
    let (w, h) = sizes.get(r.random_range(0..sizes.len().max(1))).copied().unwrap_or((8, 8));
    let mut out = String::from("version 1\n");
    for i in 0..r.random_range(0..20) {
        let mut c = |n: u32| if r.random_bool(0.97) { r.random_range(0..n) } else { pick_u32(r) };
        let (sx, sy, gx, gy) = (c(w), c(h), c(w), c(h));
        let sep = if r.random_bool(0.8) { "\t" } else { " " };
        let fields = [
            i.to_string(),
            "m.map".into(),
            w.to_string(),
            h.to_string(),
            sx.to_string(),
            sy.to_string(),
            gx.to_string(),
            gy.to_string(),
            "12.5".into(),
        ];
        out.push_str(&fields.join(sep));
        out.push('\n');
    }
    out.into_bytes()
}

const SCEN_DICT: &[&[u8]] =
    &[b"version 1\n", b"\t", b"\n", b"random-32-32-10.map", b"4294967295", b"\t32\t32\t"];

// ---------------------------------------------------------------- COO

fn coo_target(bytes: &[u8]) -> Result<(), String> {
    let model = coo::parse(text(bytes)?, "fuzz.coo").map_err(|e| e.to_string())?;
    let written = coo::to_string(&model);
    let back =
        coo::parse(&written, "again.coo").unwrap_or_else(|e| panic!("a written COO does not read back: {e}"));
    assert_eq!(coo::to_string(&back), written, "COO round trip changed the model");
    Ok(())
}

fn coo_seeds() -> Vec<Vec<u8>> {
    vec![
        b"# vartype=BINARY\n# variables=3\n# offset=1.5\n0 0 -1\n0 1 2\n1 2 -0.25\n2 2 3\n".to_vec(),
        b"# vartype=BINARY\n0 1 1.0\n".to_vec(),
        b"0 0 1\n".to_vec(),
        b"# variables=0\n".to_vec(),
    ]
}

fn coo_generate(r: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let n = r.random_range(1..30usize);
    let mut out = String::from("# vartype=BINARY\n");
    if r.random_bool(0.7) {
        let _ = writeln!(out, "# variables={n}");
    }
    if r.random_bool(0.5) {
        let _ = writeln!(out, "# offset={}", r.random_range(-100..100) as f64 / 4.0);
    }
    for _ in 0..r.random_range(0..40) {
        let i = r.random_range(0..n + 1);
        let j = r.random_range(0..n + 1);
        let v = r.random_range(-1000..1000) as f64 / 8.0;
        let _ = writeln!(out, "{i} {j} {v}");
    }
    out.into_bytes()
}

const COO_DICT: &[&[u8]] = &[
    b"# vartype=BINARY\n",
    b"# vartype=SPIN\n",
    b"# variables=",
    b"# variables=67108864\n",
    b"# offset=",
    b" 0.5\n",
    b"1e5",
    b"\n",
    b" ",
    b"-",
    b".",
];

// ---------------------------------------------------------------- lacam3 solutions

/// Parse, then what `qfleet-coordinator validate` does: check the paths on a map and write
/// the file again, which must read back to the same plan.
fn solution_target(bytes: &[u8]) -> Result<(), String> {
    let solution = Solution::parse(text(bytes)?, "fuzz.txt").map_err(|e| e.to_string())?;
    let grid = grids().get(&(32, 32)).or_else(|| grids().values().next()).ok_or("no corpus maps")?;
    let report = checker::check(grid, &solution.starts, &solution.goals, &solution.paths);
    let _ = report.feasible;
    if solution.paths.iter().all(|p| !p.is_empty()) {
        let back = Solution::parse(&solution.to_text(grid), "again.txt")
            .unwrap_or_else(|e| panic!("a written solution does not read back: {e}"));
        assert_eq!(
            (&back.starts, &back.goals, &back.paths, &back.map_file),
            (&solution.starts, &solution.goals, &solution.paths, &solution.map_file),
            "solution round trip changed the plan"
        );
    }
    Ok(())
}

fn solution_seeds() -> Vec<Vec<u8>> {
    let s = Solution::new(
        "random-32-32-10.map",
        "pp",
        vec![Pos::new(0, 0), Pos::new(5, 1)],
        vec![Pos::new(2, 0), Pos::new(3, 1)],
        vec![
            vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)],
            vec![Pos::new(5, 1), Pos::new(4, 1), Pos::new(3, 1)],
        ],
    );
    let text = match grids().get(&(32, 32)) {
        Some(grid) => s.to_text(grid),
        None => String::new(),
    };
    vec![
        text.into_bytes(),
        b"agents=1\nmap_file=x.map\nsolver=lacam3\nsolved=1\nstarts=(0,0),\ngoals=(0,1),\nsolution=\n0:(0,0),\n1:(0,1),\n".to_vec(),
        b"agents=0\nstarts=\ngoals=\n".to_vec(),
    ]
}

fn solution_generate(r: &mut Xoshiro256PlusPlus) -> Vec<u8> {
    let agents = r.random_range(0..5);
    let steps = r.random_range(0..8);
    let cell = |r: &mut Xoshiro256PlusPlus| {
        let c = |r: &mut Xoshiro256PlusPlus| {
            if r.random_bool(0.95) { r.random_range(0..34u32) } else { pick_u32(r) }
        };
        format!("({},{}),", c(r), c(r))
    };
    let line = |r: &mut Xoshiro256PlusPlus| (0..agents).map(|_| cell(r)).collect::<String>();
    let mut out =
        format!("agents={agents}\nmap_file=random-32-32-10.map\nsolver=gen\nsolved=1\ncomp_time=0.5\n");
    let (starts, goals) = (line(r), line(r));
    let _ = writeln!(out, "starts={starts}\ngoals={goals}\nsolution=");
    for t in 0..steps {
        let _ = writeln!(out, "{t}:{}", line(r));
    }
    out.into_bytes()
}

const SOLUTION_DICT: &[&[u8]] = &[
    b"agents=",
    b"agents=18446744073709551615\n",
    b"starts=",
    b"goals=",
    b"solution=\n",
    b"map_file=",
    b"solved=0\n",
    b"comp_time=NaN\n",
    b"seed=",
    b"(0,0),",
    b"(4294967295,4294967295),",
    b"0:",
    b"\n",
    b",",
    b"(",
    b")",
];
