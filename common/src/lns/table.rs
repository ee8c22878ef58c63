//! The path table of large-neighbourhood search: who stands where at which tick, with paths
//! that can be taken out and put back as neighbourhoods are re-planned.
//!
//! A path is a list of cells from tick 0 that ends when its robot arrives at its goal for good;
//! from then on the robot is *parked* there. Per cell the table keeps the occupant of each tick
//! up to the last visit, plus the parked robot, and the taken ticks as sorted runs (so that the
//! ends of free and taken stretches, which SIPP asks for all the time, are binary searches
//! instead of scans over long waits). Size: the sum of the path lengths plus a few entries per
//! cell.
//!
//! Under the fleet's rules ([`PathTable::no_following`]) a robot's record also holds each cell
//! it leaves for the tick after it left (its *trail*): nobody may enter a cell that was occupied
//! at the tick before, so a move into a cell whose tick is taken by a trail is blocked like one
//! into an occupied cell, and a robot may leave a cell only when the tick after is free there.
//! Plans made against such a table can be carried out tick for tick by robots that never
//! follow each other closely.

use crate::classical::pibt::NONE;

/// Space-time occupancy of a set of paths.
#[derive(Clone, Debug)]
pub struct PathTable {
    occupant: Vec<Vec<u32>>,
    /// Per cell: the maximal runs `(first, last)` of ticks at which `occupant` holds a robot,
    /// sorted.
    runs: Vec<Vec<(u32, u32)>>,
    /// Per cell: the robot parked there and the tick it parks from (`NONE` when nobody).
    parked: Vec<(u32, u32)>,
    /// `lengths[l]`: cells whose record is `l` ticks long (`l >= 1`).
    lengths: Vec<u32>,
    /// The longest record.
    longest: usize,
    /// Record trails and block moves that leave a cell onto someone's next tick there.
    trail: bool,
}

impl PathTable {
    pub fn new(cells: usize) -> Self {
        PathTable {
            occupant: vec![Vec::new(); cells],
            runs: vec![Vec::new(); cells],
            parked: vec![(NONE, NONE); cells],
            lengths: Vec::new(),
            longest: 0,
            trail: false,
        }
    }

    /// A table under the fleet's rules: no robot enters a cell occupied at the tick before.
    pub fn no_following(cells: usize) -> Self {
        PathTable { trail: true, ..PathTable::new(cells) }
    }

    /// Whether this table keeps the fleet's rules (see [`PathTable::no_following`]).
    pub fn keeps_trails(&self) -> bool {
        self.trail
    }

    fn count(&mut self, from: usize, to: usize) {
        if from == to {
            return;
        }
        if to > 0 {
            if self.lengths.len() <= to {
                self.lengths.resize(to + 1, 0);
            }
            self.lengths[to] += 1;
            self.longest = self.longest.max(to);
        }
        if from > 0 {
            self.lengths[from] -= 1;
            while self.longest > 0 && self.lengths[self.longest] == 0 {
                self.longest -= 1;
            }
        }
    }

    /// The trail of `path`: `(tick, cell)` of each cell a move leaves, at the tick after it
    /// left (nothing without trails).
    fn trail_of<'p>(&self, path: &'p [u32]) -> impl Iterator<Item = (usize, u32)> + 'p {
        let on = self.trail;
        path.windows(2).enumerate().filter(move |(_, w)| on && w[0] != w[1]).map(|(t, w)| (t + 1, w[0]))
    }

    /// Record `robot` on `path`; `park` keeps it on its last cell for good.
    pub fn add(&mut self, robot: u32, path: &[u32], park: bool) {
        for (t, &c) in path.iter().enumerate() {
            self.record(robot, t, c);
        }
        let trail: Vec<(usize, u32)> = self.trail_of(path).collect();
        for (t, c) in trail {
            self.record(robot, t, c);
        }
        if park && let Some(&last) = path.last() {
            self.parked[last as usize] = (robot, path.len() as u32 - 1);
        }
    }

    fn record(&mut self, robot: u32, t: usize, c: u32) {
        let cell = &mut self.occupant[c as usize];
        let before = cell.len();
        if before <= t {
            cell.resize(t + 1, NONE);
        }
        let was_free = cell[t] == NONE;
        cell[t] = robot;
        if was_free {
            take(&mut self.runs[c as usize], t as u32);
        }
        self.count(before, before.max(t + 1));
    }

    /// Take `robot`'s `path` out again.
    pub fn remove(&mut self, robot: u32, path: &[u32]) {
        for (t, &c) in path.iter().enumerate() {
            self.erase(robot, t, c);
        }
        let trail: Vec<(usize, u32)> = self.trail_of(path).collect();
        for (t, c) in trail {
            self.erase(robot, t, c);
        }
        if let Some(&last) = path.last()
            && self.parked[last as usize].0 == robot
        {
            self.parked[last as usize] = (NONE, NONE);
        }
    }

    fn erase(&mut self, robot: u32, t: usize, c: u32) {
        let cell = &mut self.occupant[c as usize];
        let before = cell.len();
        if cell.get(t) == Some(&robot) {
            cell[t] = NONE;
            free(&mut self.runs[c as usize], t as u32);
        }
        while cell.last() == Some(&NONE) {
            cell.pop();
        }
        let after = cell.len();
        self.count(before, after);
    }

    /// The robot on `cell` at tick `t`, or `NONE`.
    pub fn at(&self, cell: u32, t: u32) -> u32 {
        let c = cell as usize;
        if let Some(&r) = self.occupant[c].get(t as usize)
            && r != NONE
        {
            return r;
        }
        let (r, from) = self.parked[c];
        if r != NONE && t >= from { r } else { NONE }
    }

    /// Moving `from -> to` between `t` and `t + 1` collides with a recorded robot (with
    /// trails: or follows one into `to`, or leaves `from` for one to follow into it).
    pub fn blocked(&self, from: u32, to: u32, t: u32) -> bool {
        let there = self.at(to, t + 1);
        if there != NONE {
            return true;
        }
        if from == to {
            return false;
        }
        if self.trail {
            return self.at(from, t + 1) != NONE;
        }
        let other = self.at(to, t);
        other != NONE && self.at(from, t + 1) == other
    }

    /// A robot arriving on `cell` at tick `t` can stay there for good: nobody visits later.
    pub fn free_from(&self, cell: u32, t: u32) -> bool {
        self.occupant[cell as usize].len() <= t as usize && self.parked[cell as usize].0 == NONE
    }

    /// The first tick from which nobody else stands on `cell` any more (`u32::MAX`: someone is
    /// parked there).
    pub fn goal_free_from(&self, cell: u32) -> u32 {
        if self.parked[cell as usize].0 != NONE {
            u32::MAX
        } else {
            self.occupant[cell as usize].len() as u32
        }
    }

    /// `cell` is free at tick `t`: the last tick `e >= t` up to which it stays free
    /// (`u32::MAX`: free for good). `t` must be a free tick of `cell`.
    pub fn safe_end(&self, cell: u32, t: u32) -> u32 {
        let c = cell as usize;
        let runs = &self.runs[c];
        let i = runs.partition_point(|&(a, _)| a <= t);
        if let Some(&(a, _)) = runs.get(i) {
            return a - 1;
        }
        let (r, park) = self.parked[c];
        if r != NONE && park > t { park - 1 } else { u32::MAX }
    }

    /// The first tick `>= t` at which `cell` is free (`u32::MAX`: never again, someone is
    /// parked there from before the next free tick).
    pub fn next_free(&self, cell: u32, t: u32) -> u32 {
        let c = cell as usize;
        let runs = &self.runs[c];
        let i = runs.partition_point(|&(a, _)| a <= t);
        let k = match i.checked_sub(1).map(|j| runs[j]) {
            Some((_, b)) if b >= t => b + 1,
            _ => t,
        };
        let (r, park) = self.parked[c];
        if r != NONE && k >= park { u32::MAX } else { k }
    }

    /// Ticks up to which anything is recorded (after that only parked robots remain).
    pub fn horizon(&self) -> usize {
        self.longest
    }

    /// Robots that stand on `cell` at some tick, in tick order, parked one last.
    pub fn visitors(&self, cell: u32) -> impl Iterator<Item = u32> + '_ {
        let c = cell as usize;
        self.occupant[c].iter().copied().chain(std::iter::once(self.parked[c].0)).filter(|&r| r != NONE)
    }
}

/// Tick `t` of a cell became taken: extend or join the runs around it.
fn take(runs: &mut Vec<(u32, u32)>, t: u32) {
    let i = runs.partition_point(|&(a, _)| a <= t);
    let left = i > 0 && runs[i - 1].1.wrapping_add(1) == t;
    let right = i < runs.len() && runs[i].0 == t.wrapping_add(1);
    match (left, right) {
        (true, true) => {
            runs[i - 1].1 = runs[i].1;
            runs.remove(i);
        }
        (true, false) => runs[i - 1].1 = t,
        (false, true) => runs[i].0 = t,
        (false, false) => runs.insert(i, (t, t)),
    }
}

/// Tick `t` of a cell became free: shorten or split the run holding it.
fn free(runs: &mut Vec<(u32, u32)>, t: u32) {
    let i = runs.partition_point(|&(a, _)| a <= t);
    let Some(j) = i.checked_sub(1) else { return };
    let (a, b) = runs[j];
    if b < t {
        return;
    }
    match (a == t, b == t) {
        (true, true) => {
            runs.remove(j);
        }
        (true, false) => runs[j].0 = t + 1,
        (false, true) => runs[j].1 = t - 1,
        (false, false) => {
            runs[j].1 = t - 1;
            runs.insert(j + 1, (t + 1, b));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `safe_end` and `next_free` (read from the runs) against a tick-by-tick reading of `at`
    /// (read from the records), while random paths, overlapping ones included, are added and
    /// taken out again.
    #[test]
    fn interval_queries_match_tick_by_tick() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let mut t = PathTable::new(4);
        let mut live: Vec<(u32, Vec<u32>)> = Vec::new();
        let mut checked = 0;
        for round in 0..300u32 {
            if live.len() > 3 || (!live.is_empty() && rng.random::<bool>()) {
                let (r, p) = live.swap_remove(rng.random_range(0..live.len()));
                t.remove(r, &p);
            } else {
                let len = rng.random_range(1..50);
                let mut c = rng.random_range(0..4u32);
                let path: Vec<u32> = (0..len)
                    .map(|_| {
                        if rng.random::<f64>() < 0.2 {
                            c = rng.random_range(0..4);
                        }
                        c
                    })
                    .collect();
                t.add(round, &path, rng.random::<f64>() < 0.3);
                live.push((round, path));
            }
            for cell in 0..4u32 {
                for tick in 0..60u32 {
                    let free_at = |x: u32| t.at(cell, x) == NONE;
                    let next = (tick..200).find(|&x| free_at(x)).unwrap_or(u32::MAX);
                    assert_eq!(t.next_free(cell, tick), if next >= 150 { u32::MAX } else { next });
                    if free_at(tick) {
                        let end = (tick..200).take_while(|&x| free_at(x)).last().unwrap_or(tick);
                        assert_eq!(t.safe_end(cell, tick), if end >= 150 { u32::MAX } else { end });
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 10_000, "{checked}");
    }

    #[test]
    fn trails_block_following_and_leaving_onto_a_visit() {
        let mut t = PathTable::no_following(5);
        // robot 0 goes 1 -> 2 -> 3 and parks there
        t.add(0, &[1, 2, 3], true);
        assert!(t.blocked(0, 1, 0), "robot 0 leaves cell 1 at tick 1: nobody enters it then");
        assert!(!t.blocked(0, 1, 1), "a tick later it is free");
        assert!(t.blocked(4, 2, 1), "entering 2 at tick 2 follows robot 0 out of it");
        // robot 1 waits on cell 0 and enters cell 4 at tick 3
        t.add(1, &[0, 0, 0, 4], false);
        assert!(t.blocked(4, 1, 2), "leaving 4 at tick 3 lets robot 1 follow into it");
        assert!(!t.blocked(4, 1, 3), "leaving 4 after robot 1 entered it is a vertex matter");
        t.remove(1, &[0, 0, 0, 4]);
        assert!(!t.blocked(4, 1, 2), "robot 1 is gone");
        t.remove(0, &[1, 2, 3]);
        assert_eq!((t.at(1, 1), t.at(2, 2), t.horizon()), (NONE, NONE, 0), "trails are taken out too");
        assert!(!PathTable::new(5).keeps_trails() && t.keeps_trails());
    }

    #[test]
    fn add_remove_and_parking() {
        let mut t = PathTable::new(4);
        t.add(0, &[0, 1, 2], true);
        assert_eq!(t.at(1, 1), 0);
        assert_eq!(t.at(2, 9), 0, "parked");
        assert!(t.blocked(2, 1, 0), "swap with robot 0 moving 1 -> 2");
        assert!(!t.free_from(1, 1));
        assert!(t.free_from(1, 2));
        assert_eq!(t.horizon(), 3, "cell 2 is recorded up to tick 2");
        assert_eq!(t.safe_end(2, 0), 1, "robot 0 parks on cell 2 at tick 2");
        assert_eq!(t.safe_end(1, 2), u32::MAX);
        assert_eq!(t.safe_end(1, 0), 0);
        t.add(1, &[3, 3, 3, 3, 1], false);
        assert_eq!(t.horizon(), 5);
        t.remove(1, &[3, 3, 3, 3, 1]);
        assert_eq!(t.horizon(), 3);
        t.remove(0, &[0, 1, 2]);
        assert_eq!(t.at(2, 9), NONE);
        assert_eq!(t.horizon(), 0);
    }
}
