//! Hearing the neighbourhood, not the fleet: which key each state goes on (the robot's region,
//! or the plain key for a beacon), which regions the agent listens to, and which of the
//! coordinator's relayed states it reads at all.

use super::{Agent, ISOLATION_TICKS, Output};
use qfleet_net::regions::Region;

/// A robot publishes no beacon while it took a state relay of the coordinator's tick this many
/// ticks ago or later: the relay tells the fleet where it is.
pub const RELAY_FRESH_TICKS: u64 = 2;

impl Agent {
    /// Listen to the regions around the robot's cell (see [`RegionGrid::next_area`]).
    pub(super) fn update_area(&mut self) {
        let (w, h) = (self.grid.width(), self.grid.height());
        if let Some(area) = self.settings.regions.next_area(&self.area, self.pos, w, h) {
            self.area = area.clone();
            self.out.push(Output::Area(area));
        }
    }

    /// Where the state of `tick` goes: the robot's region, or (`None`) the plain key for a
    /// beacon and with regions off. While the coordinator's state relays come in, there are no
    /// beacons: the relay tells every agent where this robot was. With the coordinator silent
    /// (fallback) the beacons are what tells a robot it is not cut off, so when the fleet is
    /// too small for the beacons of others to come every tick
    /// ([`Agent::beacons_come_every_tick`]) every state is a beacon.
    pub(super) fn state_region(&self, tick: u64) -> Option<Region> {
        let regions = self.settings.regions;
        if self.relay_fresh(tick) {
            return regions.region_of(self.pos);
        }
        let heard_anyway = self.coordinator_talking() || self.beacons_come_every_tick();
        if regions.beacon_at(self.settings.id, tick) || !heard_anyway {
            return None;
        }
        regions.region_of(self.pos)
    }

    /// A state relay of the coordinator's tick `tick - RELAY_FRESH_TICKS` or later was taken,
    /// and the coordinator still talks.
    pub(super) fn relay_fresh(&self, tick: u64) -> bool {
        self.last_relay.is_some_and(|r| r + RELAY_FRESH_TICKS >= tick) && self.coordinator_talking()
    }

    /// At every tick at least two live peers (a token up) other than this robot beacon: the staggered
    /// beacons ([`RegionGrid::beacon_at`]) of the fleet this agent knows cover each phase twice,
    /// so one lost or dead peer still leaves a word a tick from far off, and a robot alone in
    /// its area does not take itself for cut off ([`ISOLATION_TICKS`]).
    pub(super) fn beacons_come_every_tick(&self) -> bool {
        self.peers.cover_every_beacon_phase(self.settings.regions.beacon)
    }

    /// The live peer `robot`, as last heard, cannot come near this robot for a while: the
    /// cells it may have reached by `tick` (all within its staleness of where it was seen) stay
    /// more than `margin` ([`Agent::relay_margin`]) cells away. Its relayed state is then left unread: the
    /// gap shrinks by two cells a tick at most (each robot one step), so the peer's state is
    /// read again well before its region of doubt could reach anything this robot plans or
    /// checks, and an older state only ever makes that region larger. A process of 50 robots
    /// on the warehouse map read 22 500 relayed states a tick this way, a fifth of the machine.
    pub(super) fn far_beyond_doubt(&self, robot: u32, tick: u64, margin: u64) -> bool {
        self.peers.get(robot).is_some_and(|p| p.far_beyond_doubt(self.pos, tick, margin))
    }

    /// Cells between this robot and the region of doubt of a peer whose relayed states it
    /// skips: both robots' moves over a planning window, and the ticks until the peer's beacons
    /// take over from the relay if the coordinator stops.
    pub(super) fn relay_margin(&self) -> u64 {
        let window = self.cfg.window.max(1) as u64;
        2 * (window + 1) + RELAY_FRESH_TICKS + self.settings.regions.beacon.max(1) + ISOLATION_TICKS
    }
}
