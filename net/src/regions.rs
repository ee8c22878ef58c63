//! The fleet's region grid: which region a cell lies in, and which regions an agent listens to.
//!
//! The map is cut into squares of `size` cells ("regions", named `{rx}_{ry}`). A robot publishes
//! its per-tick state on its region's key ([`crate::keys::FleetKeys::state_in`]) and, every
//! `beacon` ticks, on the plain key every agent hears; an agent listens to the regions of its
//! *area*: those that meet the square of `radius` cells (Chebyshev) around its cell. So an
//! agent hears its neighbourhood every tick and every other robot every `beacon` ticks, and the
//! traffic an agent receives grows with the robots around it plus `n / beacon`, not with `n`.
//!
//! While the coordinator leads, its state relay (`coordinator/states`, every robot's latest state
//! once a tick) replaces the beacons, so the agent hears its area directly and the rest of the
//! fleet in one message a tick; the beacons below are what is left when no relay comes.
//!
//! Safety does not rest on this module: an agent treats a peer it last heard at tick `seen` as
//! anywhere within Manhattan distance `tick - seen` of where it was, so whatever it does not
//! hear only makes it wait. The settings keep that wait rare: a peer outside the area is more
//! than `radius` cells away, and with `beacon + 1 < radius` its reachable cells from the last
//! beacon do not reach the agent before the next beacon comes.

use qfleet_common::grid::Pos;
use std::fmt;

/// One region of the grid: cells `rx * size .. (rx + 1) * size` by `ry * size ..`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Region {
    pub rx: u32,
    pub ry: u32,
}

impl fmt::Display for Region {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}_{}", self.rx, self.ry)
    }
}

impl Region {
    /// The region named `{rx}_{ry}` (as in a key's last chunk).
    pub fn parse(chunk: &str) -> Option<Region> {
        let (x, y) = chunk.split_once('_')?;
        let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        (digits(x) && digits(y)).then_some(())?;
        Some(Region { rx: x.parse().ok()?, ry: y.parse().ok()? })
    }
}

/// The fleet-wide region settings; `size == 0` turns regions off (every state on the plain key,
/// every agent hearing every state).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct RegionGrid {
    /// Side of a region, in cells (0: regions off).
    pub size: u32,
    /// Half side of the square an agent listens to, in cells.
    pub radius: u32,
    /// A robot's state goes on the plain key every `beacon` ticks.
    pub beacon: u64,
}

/// The fleet's default region side, in cells (0 turns regions off).
pub const DEFAULT_SIZE: u32 = 4;

impl Default for RegionGrid {
    fn default() -> Self {
        RegionGrid::off()
    }
}

impl RegionGrid {
    /// Regions off: today's plain keys.
    pub const fn off() -> Self {
        RegionGrid { size: 0, radius: 0, beacon: 1 }
    }

    /// Regions of side `size` with the default radius (`size`, at least 3) and beacon period
    /// (`radius - 2`); `size == 0` is [`RegionGrid::off`].
    pub fn with_size(size: u32) -> Self {
        if size == 0 {
            return RegionGrid::off();
        }
        let radius = size.max(3);
        RegionGrid { size, radius, beacon: u64::from(radius - 2) }
    }

    /// Check explicit settings: a radius of at least 1 and a beacon period of at least 1.
    pub fn new(size: u32, radius: u32, beacon: u64) -> Result<Self, String> {
        if size == 0 {
            return Ok(RegionGrid::off());
        }
        if radius == 0 {
            return Err("the region radius must be at least 1 cell".into());
        }
        if beacon == 0 {
            return Err("the beacon period must be at least 1 tick".into());
        }
        Ok(RegionGrid { size, radius, beacon })
    }

    pub fn enabled(&self) -> bool {
        self.size > 0
    }

    /// The region of `cell` (`None` with regions off).
    pub fn region_of(&self, cell: Pos) -> Option<Region> {
        self.enabled().then(|| Region { rx: cell.x / self.size, ry: cell.y / self.size })
    }

    /// Robot `robot` beacons (publishes on the plain key) at `tick`: once every `beacon` ticks,
    /// staggered by robot id so the beacons of a fleet spread over the ticks.
    pub fn beacon_at(&self, robot: u32, tick: u64) -> bool {
        !self.enabled() || (tick + u64::from(robot)).is_multiple_of(self.beacon.max(1))
    }

    /// The regions meeting the square of `radius` cells around `cell` on a `width` x `height`
    /// map, sorted (empty with regions off).
    pub fn area(&self, cell: Pos, radius: u32, width: u32, height: u32) -> Vec<Region> {
        if !self.enabled() || width == 0 || height == 0 {
            return Vec::new();
        }
        let span = |c: u32, limit: u32| {
            let lo = c.saturating_sub(radius) / self.size;
            let hi = c.saturating_add(radius).min(limit - 1) / self.size;
            lo..=hi
        };
        let mut out = Vec::new();
        for rx in span(cell.x, width) {
            for ry in span(cell.y, height) {
                out.push(Region { rx, ry });
            }
        }
        out.sort();
        out
    }

    /// The area an agent on `cell` should listen to, given the one it listens to now: kept while
    /// it still covers the square of `radius` around the cell, else the regions of the square of
    /// `radius + 1` (one cell of slack, so a robot pacing along a region border does not
    /// re-subscribe every tick). `None`: no change.
    pub fn next_area(&self, current: &[Region], cell: Pos, width: u32, height: u32) -> Option<Vec<Region>> {
        let needed = self.area(cell, self.radius, width, height);
        if needed.iter().all(|r| current.binary_search(r).is_ok()) && !current.is_empty() {
            return None;
        }
        let next = self.area(cell, self.radius + 1, width, height);
        (next != current).then_some(next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_and_names() {
        let g = RegionGrid::with_size(8);
        assert_eq!((g.radius, g.beacon), (8, 6));
        assert_eq!(g.region_of(Pos::new(17, 3)), Some(Region { rx: 2, ry: 0 }));
        assert_eq!(Region { rx: 2, ry: 0 }.to_string(), "2_0");
        assert_eq!(Region::parse("2_10"), Some(Region { rx: 2, ry: 10 }));
        for bad in ["2", "_1", "1_", "a_1", "1_2_3", "-1_2", "+1_2"] {
            assert_eq!(Region::parse(bad), None, "{bad}");
        }
        assert_eq!(RegionGrid::off().region_of(Pos::new(1, 1)), None);
        assert_eq!(RegionGrid::with_size(1), RegionGrid { size: 1, radius: 3, beacon: 1 });
        assert!(RegionGrid::new(4, 0, 1).is_err());
        assert!(RegionGrid::new(4, 3, 0).is_err());
        assert_eq!(RegionGrid::new(0, 0, 0), Ok(RegionGrid::off()));
    }

    #[test]
    fn beacons_are_staggered() {
        let g = RegionGrid::new(4, 5, 3).unwrap();
        let at: Vec<u64> = (0..9).filter(|&t| g.beacon_at(1, t)).collect();
        assert_eq!(at, vec![2, 5, 8]);
        assert!((0..9).all(|t| RegionGrid::off().beacon_at(1, t)));
    }

    #[test]
    fn the_area_covers_the_square_and_is_clipped_to_the_map() {
        let g = RegionGrid::new(4, 3, 1).unwrap();
        let r = |rx, ry| Region { rx, ry };
        assert_eq!(g.area(Pos::new(0, 0), 3, 20, 20), vec![r(0, 0)]);
        assert_eq!(g.area(Pos::new(4, 0), 3, 20, 20), vec![r(0, 0), r(1, 0)]);
        assert_eq!(g.area(Pos::new(4, 4), 3, 20, 20), vec![r(0, 0), r(0, 1), r(1, 0), r(1, 1)]);
        assert_eq!(g.area(Pos::new(9, 9), 3, 10, 10).len(), 4);
        // Every cell within the radius lies in a region of the area.
        for (x, y) in [(0u32, 0u32), (5, 7), (9, 2), (13, 13)] {
            let area = g.area(Pos::new(x, y), 3, 14, 14);
            for cx in x.saturating_sub(3)..=(x + 3).min(13) {
                for cy in y.saturating_sub(3)..=(y + 3).min(13) {
                    let region = g.region_of(Pos::new(cx, cy)).unwrap();
                    assert!(area.contains(&region), "{cx},{cy} from {x},{y}");
                }
            }
        }
    }

    #[test]
    fn the_area_changes_with_slack() {
        let g = RegionGrid::new(4, 2, 1).unwrap();
        let first = g.next_area(&[], Pos::new(5, 5), 40, 40).unwrap();
        assert_eq!(first, g.area(Pos::new(5, 5), 3, 40, 40));
        // One step that the area still covers: no change.
        assert_eq!(g.next_area(&first, Pos::new(6, 5), 40, 40), None);
        // Far enough that the square leaves it: a new area.
        let moved = g.next_area(&first, Pos::new(10, 5), 40, 40).unwrap();
        assert!(moved.contains(&Region { rx: 3, ry: 1 }));
        assert!(RegionGrid::off().next_area(&[], Pos::new(1, 1), 4, 4).is_none());
    }
}
