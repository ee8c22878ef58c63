//! The fleets seeds are drawn on: a small random map (5-8 cells square, 2-5 robots) for most
//! seeds, and for one seed in [`LARGE_EVERY`] a MovingAI benchmark map (the repo's copies in
//! `data/mapf/`, built into the simulator) with tens to a couple of hundred robots, so the
//! protocol is also simulated at the sizes the fleet runs at. A large seed's map, fleet size,
//! starts and goals come from a generator of its own; its network and faults are drawn as a
//! small seed's are.

use qfleet_common::distance::DistanceTable;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::mapfile::parse_map;
use qfleet_common::scenario::RobotSpec;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One seed in this many is drawn on a MovingAI map.
pub const LARGE_EVERY: u64 = 100;

/// The MovingAI maps large seeds are drawn on, with the most robots each gets.
const MAPS: [(&str, &str, usize); 5] = [
    ("empty-16-16", include_str!("../../data/mapf/empty-16-16.map"), 40),
    ("random-32-32-10", include_str!("../../data/mapf/random-32-32-10.map"), 120),
    ("maze-32-32-4", include_str!("../../data/mapf/maze-32-32-4.map"), 60),
    ("room-32-32-4", include_str!("../../data/mapf/room-32-32-4.map"), 60),
    ("random-64-64-10", include_str!("../../data/mapf/random-64-64-10.map"), 200),
];

/// Whether `seed` is drawn on a MovingAI map.
pub fn is_large(seed: u64) -> bool {
    seed % LARGE_EVERY == LARGE_EVERY - 1
}

/// The MovingAI map of a large seed, and its fleet: 20 robots up to the map's most, with
/// distinct starts and goals in the map's largest connected region.
pub fn large_fleet(seed: u64) -> Result<(&'static str, Grid, Vec<RobotSpec>), String> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6d6f_7669_6e67_6169);
    let (name, text, most) = MAPS[rng.random_range(0..MAPS.len())];
    let grid = parse_map(text, name).map_err(|e| e.to_string())?;
    let mut cells = largest_region(&grid);
    let n = rng.random_range(20..=most).min(cells.len() / 2);
    for i in (1..cells.len()).rev() {
        cells.swap(i, rng.random_range(0..=i));
    }
    let robots = (0..n)
        .map(|i| RobotSpec { id: i as u32, start: cells[i], goal: cells[n + i], start_time: 0 })
        .collect();
    Ok((name, grid, robots))
}

/// The free cells of the largest 4-connected region of `grid`.
fn largest_region(grid: &Grid) -> Vec<Pos> {
    let mut seen = vec![false; grid.cell_count()];
    let mut best: Vec<Pos> = Vec::new();
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            let p = Pos::new(x, y);
            if !grid.is_free(p) || seen[grid.index(p)] {
                continue;
            }
            let table = DistanceTable::from_target(grid, grid.index(p));
            let region: Vec<Pos> = (0..grid.height())
                .flat_map(|y| (0..grid.width()).map(move |x| Pos::new(x, y)))
                .filter(|&q| grid.is_free(q) && table.distance(grid.index(q)).is_some())
                .collect();
            for q in &region {
                seen[grid.index(*q)] = true;
            }
            if region.len() > best.len() {
                best = region;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_seeds_draw_movingai_fleets_of_tens_to_hundreds() {
        let seeds: Vec<u64> = (0..3000).filter(|&s| is_large(s)).collect();
        assert_eq!(seeds.len(), 30);
        let fleets: Vec<_> =
            seeds.iter().map(|&s| large_fleet(s).expect("the built-in maps parse")).collect();
        let sizes: Vec<usize> = fleets.iter().map(|f| f.2.len()).collect();
        assert!(sizes.iter().all(|&n| n >= 20) && sizes.iter().any(|&n| n >= 100), "{sizes:?}");
        for (name, grid, robots) in &fleets {
            let starts: std::collections::BTreeSet<Pos> = robots.iter().map(|r| r.start).collect();
            assert_eq!(starts.len(), robots.len(), "{name}: distinct starts");
            for r in robots {
                let to_goal = DistanceTable::from_target(grid, grid.index(r.goal));
                assert!(to_goal.distance(grid.index(r.start)).is_some(), "{name}: robot {} cut off", r.id);
            }
        }
        assert!(fleets.iter().map(|f| f.0).collect::<std::collections::BTreeSet<_>>().len() >= 3);
    }
}
