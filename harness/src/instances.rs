//! The study's instance for one seed: a scenario whose robots come from a MovingAI `.scen`
//! (`[map] scen` + `agents = N`) is run, for seed `k`, with N rows of that `.scen` drawn in an
//! order shuffled by `k` (the first N usable rows of the shuffled file), written as a scenario
//! file with explicit `[[robots]]` that every process of the run reads. A scenario that lists
//! its robots is run as it is, for every seed.

use qfleet_common::mapfile;
use qfleet_common::scenario::movingai;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use toml::{Table, Value};

/// The scenario file to run for `seed`, and the `.scen` lines its robots were taken from
/// (empty when the scenario lists its robots). Derived files are written under `dir`.
pub fn for_seed(path: &Path, seed: u64, dir: &Path) -> Result<(PathBuf, Vec<usize>), String> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
    let mut table: Table = toml::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
    let folder = path.parent().unwrap_or(Path::new(""));
    let Some(Value::Table(map)) = table.get_mut("map") else {
        return Ok((path.to_path_buf(), Vec::new()));
    };
    let Some(scen) = map.get("scen").and_then(Value::as_str).map(|s| folder.join(s)) else {
        return Ok((path.to_path_buf(), Vec::new()));
    };
    let agents = match map.get("agents").and_then(Value::as_integer) {
        Some(n) if n > 0 => n as usize,
        _ => return Err(format!("{file}: map.agents: `scen` needs a positive `agents = N`")),
    };
    let grid = match map.get("file").and_then(Value::as_str) {
        Some(map_file) => {
            let map_path = absolute(&folder.join(map_file))?;
            let grid = mapfile::load_map(&map_path).map_err(|e| e.to_string())?;
            map.insert("file".into(), Value::String(map_path.display().to_string()));
            grid
        }
        // Inline `rows`: let the scenario loader build the grid (and report its errors).
        None => qfleet_common::scenario::Scenario::load(path).map_err(|e| e.to_string())?.grid,
    };
    map.remove("scen");
    map.remove("agents");
    let scen_file = scen.display().to_string();
    let scen_text = std::fs::read_to_string(&scen).map_err(|e| format!("{scen_file}: {e}"))?;
    let mut rows = movingai::parse_scen(&scen_text, &scen_file).map_err(|e| e.to_string())?;
    rows.shuffle(&mut Xoshiro256PlusPlus::seed_from_u64(seed));
    let robots = movingai::robots_from_rows(&grid, &rows, agents, &scen_file).map_err(|e| e.to_string())?;
    let lines: Vec<usize> = robots
        .iter()
        .filter_map(|r| {
            rows.iter().find(|row| row.start == r.start && row.goal == r.goal).map(|row| row.line)
        })
        .collect();
    let entries = robots
        .iter()
        .map(|r| {
            let mut t = Table::new();
            t.insert("id".into(), Value::Integer(i64::from(r.id)));
            t.insert("start".into(), Value::Array(vec![int(r.start.x), int(r.start.y)]));
            t.insert("goal".into(), Value::Array(vec![int(r.goal.x), int(r.goal.y)]));
            Value::Table(t)
        })
        .collect();
    let stem = path.file_stem().map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned());
    table.entry("name").or_insert_with(|| Value::String(stem.clone()));
    table.insert("robots".into(), Value::Array(entries));
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let out = dir.join(format!("{stem}-seed{seed}.toml"));
    let header = format!(
        "# {file}, seed {seed}: {agents} robots from {scen_file} lines {lines:?} (rows shuffled by the seed)\n"
    );
    let body = toml::to_string(&table).map_err(|e| format!("{}: {e}", out.display()))?;
    std::fs::write(&out, header + &body).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok((out, lines))
}

fn int(v: u32) -> Value {
    Value::Integer(i64::from(v))
}

fn absolute(path: &Path) -> Result<PathBuf, String> {
    std::path::absolute(path).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::scenario::Scenario;

    fn scenario_dir() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let map = "type octile\nheight 3\nwidth 4\nmap\n....\n....\n....\n";
        std::fs::write(dir.path().join("m.map"), map).unwrap();
        let mut scen = String::from("version 1\n");
        for i in 0..4u32 {
            scen.push_str(&format!("0\tm.map\t4\t3\t{i}\t0\t{}\t2\t2\n", 3 - i));
        }
        std::fs::write(dir.path().join("m.scen"), scen).unwrap();
        let toml = "[map]\nfile = \"m.map\"\nscen = \"m.scen\"\nagents = 2\n[run]\nmax_ticks = 50\n";
        let path = dir.path().join("s.toml");
        std::fs::write(&path, toml).unwrap();
        (dir, path)
    }

    #[test]
    fn a_seed_picks_scen_rows_and_writes_a_loadable_scenario() {
        let (dir, path) = scenario_dir();
        let out = dir.path().join("out");
        let (file, lines) = for_seed(&path, 3, &out).unwrap();
        assert_eq!(lines.len(), 2);
        assert!(lines.iter().all(|l| (2..=5).contains(l)), "{lines:?}");
        let scenario = Scenario::load(&file).unwrap();
        assert_eq!(scenario.name, "s");
        assert_eq!(scenario.robots.len(), 2);
        assert_eq!(scenario.run.max_ticks, Some(50));
        // The same seed gives the same robots; over a few seeds, more than one set is drawn.
        let again = Scenario::load(&for_seed(&path, 3, &out).unwrap().0).unwrap();
        assert_eq!(again.robots, scenario.robots);
        let picks: std::collections::BTreeSet<Vec<usize>> =
            (1..=6).map(|s| for_seed(&path, s, &out).unwrap().1).collect();
        assert!(picks.len() > 1, "every seed drew the same rows: {picks:?}");
    }

    #[test]
    fn listed_robots_are_kept_and_bad_agents_are_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.toml");
        std::fs::write(&path, "[map]\nrows = [\"..\"]\n[[robots]]\nid = 0\nstart = [0, 0]\ngoal = [1, 0]\n")
            .unwrap();
        assert_eq!(for_seed(&path, 1, dir.path()).unwrap(), (path.clone(), Vec::new()));
        let (_keep, scen) = scenario_dir();
        let text = std::fs::read_to_string(&scen).unwrap().replace("agents = 2", "agents = 0");
        std::fs::write(&scen, text).unwrap();
        let err = for_seed(&scen, 1, dir.path()).unwrap_err();
        assert!(err.contains("map.agents"), "{err}");
    }
}
