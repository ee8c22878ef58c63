//! Every MovingAI map and scenario in `data/mapf/` parses, and the paper scenarios load
//! with the cells the paper lists.

use qfleet_common::mapfile::load_map;
use qfleet_common::scenario::Scenario;
use qfleet_common::scenario::movingai::parse_scen;
use qfleet_common::{Grid, Pos};
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn mapf_data() -> PathBuf {
    root().join("data/mapf")
}

fn files_with(ext: &str, dir: &PathBuf) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    files.sort();
    files
}

#[test]
fn every_data_map_parses_with_its_header_size() {
    let maps = files_with("map", &mapf_data());
    assert!(maps.len() >= 5, "expected the MovingAI maps, found {maps:?}");
    for path in maps {
        let grid = load_map(&path).unwrap_or_else(|e| panic!("{e}"));
        let text = std::fs::read_to_string(&path).unwrap();
        let height: u32 =
            text.lines().find_map(|l| l.strip_prefix("height ")).unwrap().trim().parse().unwrap();
        let width: u32 = text.lines().find_map(|l| l.strip_prefix("width ")).unwrap().trim().parse().unwrap();
        assert_eq!((grid.width(), grid.height()), (width, height), "{}", path.display());
        assert!(grid.free_count() > 0 && grid.free_count() <= grid.cell_count());
    }
}

#[test]
fn every_data_scen_parses_and_builds_scenarios() {
    let dir = mapf_data();
    let scens = files_with("scen", &dir);
    assert!(scens.len() >= 3, "expected the MovingAI scenarios, found {scens:?}");
    for scen in scens {
        let rows = parse_scen(&std::fs::read_to_string(&scen).unwrap(), "x").unwrap();
        let map_name = std::fs::read_to_string(&scen)
            .unwrap()
            .lines()
            .nth(1)
            .unwrap()
            .split('\t')
            .nth(1)
            .unwrap()
            .to_string();
        let map = dir.join(map_name);
        let all = Scenario::from_movingai(&map, &scen, rows.len()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(all.robots.len(), rows.len());
        let first = &all.robots[0];
        assert_eq!((first.start, first.goal, first.id), (rows[0].start, rows[0].goal, 0));
        let few = rows.len().min(10);
        let ten = Scenario::from_movingai(&map, &scen, few).unwrap();
        assert_eq!(ten.robots[..], all.robots[..few]);
        assert_eq!(ten.map_label(), map.file_name().unwrap().to_string_lossy());
    }
}

#[test]
fn random_32_first_row_matches_the_file() {
    let dir = mapf_data();
    let s = Scenario::from_movingai(
        &dir.join("random-32-32-10.map"),
        &dir.join("random-32-32-10-random-1.scen"),
        100,
    )
    .unwrap();
    assert_eq!(s.robots.len(), 100);
    // First row: 3 random-32-32-10.map 32 32 11 6 7 18 ...
    assert_eq!(s.robots[0].start, Pos::new(11, 6));
    assert_eq!(s.robots[0].goal, Pos::new(7, 18));
}

fn paper(name: &str) -> Scenario {
    Scenario::load(&root().join("scenarios/paper").join(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn blocked(grid: &Grid) -> Vec<(u32, u32)> {
    let mut cells = Vec::new();
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            if !grid.is_free(Pos::new(x, y)) {
                cells.push((y, x)); // (row, col), as the paper lists them
            }
        }
    }
    cells
}

#[test]
fn paper_scenarios_have_the_papers_obstacles_and_corners() {
    let mut hard = vec![
        (1, 4),
        (1, 5),
        (2, 3),
        (2, 6),
        (3, 2),
        (3, 4),
        (3, 5),
        (3, 7),
        (4, 1),
        (4, 8),
        (5, 1),
        (5, 8),
        (6, 2),
        (6, 4),
        (6, 5),
        (6, 7),
        (7, 3),
        (7, 6),
        (8, 4),
        (8, 5),
    ];
    hard.sort();
    let s = paper("10x10-hard-4.toml");
    assert_eq!(blocked(&s.grid), hard);
    assert_eq!(s.robots.len(), 4);
    for r in &s.robots {
        assert_eq!((r.start.x + r.goal.x, r.start.y + r.goal.y), (9, 9), "corner to opposite corner");
        assert_eq!(r.start_time, 0);
    }
    let d = paper("10x10-hard-4-delayed.toml");
    let times: Vec<u64> = d.robots.iter().map(|r| r.start_time).collect();
    assert_eq!(times, vec![0, 0, 2, 2]);
    assert_eq!(blocked(&paper("5x5-medium-2.toml").grid), vec![(1, 1), (2, 2), (3, 3)]);
    let easy = paper("5x5-easy-2.toml");
    assert_eq!(blocked(&easy.grid), vec![(2, 1), (2, 3)]);
    assert_eq!(easy.robots[1].start, Pos::new(0, 4)); // row 4, col 0
    assert_eq!(easy.robots[1].goal, Pos::new(4, 0));
}

#[test]
fn every_paper_scenario_loads() {
    let files = files_with("toml", &root().join("scenarios/paper"));
    assert_eq!(files.len(), 10, "{files:?}");
    for f in files {
        let s = Scenario::load(&f).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.name, f.file_stem().unwrap().to_string_lossy());
        assert!(s.grid.width() == 5 || s.grid.width() == 10);
    }
}

#[test]
fn map_file_and_scen_rows_in_a_scenario_file() {
    let dir = tempfile::TempDir::new().unwrap();
    let map = mapf_data().join("random-32-32-10.map");
    let scen = mapf_data().join("random-32-32-10-random-1.scen");
    let text = format!(
        "name = \"r16\"\n[map]\nfile = {:?}\nscen = {:?}\nagents = 16\n[planner]\nsolver = \"pp\"\nwindow = 6\n",
        map.display().to_string(),
        scen.display().to_string()
    );
    let path = dir.path().join("r16.toml");
    std::fs::write(&path, text).unwrap();
    let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let direct = Scenario::from_movingai(&map, &scen, 16).unwrap();
    assert_eq!(s.robots, direct.robots);
    assert_eq!(s.grid, direct.grid);
    assert_eq!(s.map_label(), "random-32-32-10.map");
    assert_eq!(
        (s.planner.solver, s.planner.window),
        (Some(qfleet_common::scenario::MapfSolver::Pp), Some(6))
    );
    // A relative map path is read next to the scenario file, not the working directory.
    std::fs::copy(mapf_data().join("empty-8-8.map"), dir.path().join("e.map")).unwrap();
    let path = dir.path().join("e.toml");
    std::fs::write(
        &path,
        "[map]\nfile = \"e.map\"\n[[robots]]\nid = 0\nstart = [0, 0]\ngoal = [7, 7]\nstart_time = 3\n",
    )
    .unwrap();
    let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.robots[0].start_time, 3);
    assert_eq!(s.name, "e");
}
