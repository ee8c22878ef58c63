//! The lacam3/pibt2 solution format: round trip, padding, metrics in the header, and reading
//! a file as lacam3 writes it.

use qfleet_common::checker::check;
use qfleet_common::solution::Solution;
use qfleet_common::{Grid, Pos};

fn p(x: u32, y: u32) -> Pos {
    Pos::new(x, y)
}

fn sample() -> (Grid, Solution) {
    let grid = Grid::open(4, 3);
    let paths = vec![vec![p(0, 0), p(1, 0), p(2, 0), p(3, 0)], vec![p(3, 2), p(2, 2)]];
    let mut s = Solution::new("open-4-3.map", "pp", vec![p(0, 0), p(3, 2)], vec![p(3, 0), p(2, 2)], paths);
    s.comp_time_ms = 1.5;
    s.seed = Some(7);
    (grid, s)
}

#[test]
fn new_pads_paths_by_staying_at_the_last_cell() {
    let (_, s) = sample();
    assert_eq!(s.paths[1], vec![p(3, 2), p(2, 2), p(2, 2), p(2, 2)]);
    assert_eq!(s.timesteps(), 4);
}

#[test]
fn text_has_lacam_keys_and_round_trips() {
    let (grid, s) = sample();
    let text = s.to_text(&grid);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(&lines[..4], &["agents=2", "map_file=open-4-3.map", "solver=pp", "solved=1"]);
    for key in
        ["soc=4", "soc_lb=4", "makespan=3", "makespan_lb=3", "sum_of_loss=4", "comp_time=1.5", "seed=7"]
    {
        assert!(lines.contains(&key), "missing {key} in\n{text}");
    }
    assert!(lines.contains(&"starts=(0,0),(3,2),"));
    assert!(lines.contains(&"goals=(3,0),(2,2),"));
    let at = lines.iter().position(|l| *l == "solution=").unwrap();
    assert_eq!(lines[at + 1], "0:(0,0),(3,2),");
    assert_eq!(lines[at + 4], "3:(3,0),(2,2),");
    let back = Solution::parse(&text, "x").unwrap();
    assert_eq!(back, s);
    let dir = tempfile::TempDir::new().unwrap();
    let file = dir.path().join("s.txt");
    s.write(&file, &grid).unwrap();
    assert_eq!(Solution::load(&file).unwrap(), s);
}

#[test]
fn reads_a_lacam3_style_file_with_extra_keys() {
    let text = "agents=2\nmap_file=empty-8-8.map\nsolver=planner\nsolved=1\nsoc=3\nsoc_lb=3\nmakespan=2\n\
                makespan_lb=2\nsum_of_loss=3\nsum_of_loss_lb=3\ncomp_time=0\nseed=0\ncheckpoints=-1\n\
                optimal=0\nobjective=0\nloop_cnt=1\nnum_node_gen=3\nstarts=(0,0),(5,5),\ngoals=(2,0),(5,6),\n\
                solution=\n0:(0,0),(5,5),\n1:(1,0),(5,6),\n2:(2,0),(5,6),\n";
    let s = Solution::parse(text, "lacam.txt").unwrap();
    assert_eq!(s.paths.len(), 2);
    assert_eq!(s.paths[0], vec![p(0, 0), p(1, 0), p(2, 0)]);
    let grid = Grid::open(8, 8);
    let report = check(&grid, &s.starts, &s.goals, &s.paths);
    assert!(report.feasible);
    let m = report.metrics.unwrap();
    assert_eq!((m.soc, m.soc_lb, m.makespan, m.sum_of_loss), (3, 3, 2, 3));
}

#[test]
fn unsolved_solution_has_no_timesteps() {
    let grid = Grid::open(2, 2);
    let mut s = Solution::new("m.map", "cbs", vec![p(0, 0)], vec![p(1, 1)], vec![vec![]]);
    s.solved = false;
    let text = s.to_text(&grid);
    assert!(text.contains("solved=0\n") && text.ends_with("solution=\n"), "{text}");
    let back = Solution::parse(&text, "x").unwrap();
    assert!(!back.solved);
    assert_eq!(back.paths, vec![Vec::<Pos>::new()]);
}
