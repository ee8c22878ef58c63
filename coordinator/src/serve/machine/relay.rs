//! The state relay: once a tick, every robot's latest state in one message (in each encoding
//! the fleet speaks), so an agent hears the fleet through one subscription; states that come
//! in after their tick's relay went out are relayed once more half a tick later.

use super::{Coordinator, Output};
use crate::serve::fleet::Robot;
use qfleet_common::wire::{Encoding, FleetStatesMsg, StateMsg, WIRE_VERSION};
use qfleet_net::clock::Clock;
use std::time::Duration;

impl Coordinator {
    /// The encodings of a message to the whole fleet: bincode, and JSON too while a robot
    /// speaks it.
    pub(super) fn broadcast_encodings(&self, now: Duration) -> Vec<Encoding> {
        let mut encodings = vec![Encoding::Bincode];
        if self.fleet.active(now).any(|r| r.encoding == Encoding::Json) {
            encodings.push(Encoding::Json);
        }
        encodings
    }

    /// Relay every robot's latest state once a tick: as soon as the states of the current tick
    /// are all in, else a quarter tick after it began, so the agents hear where the fleet was
    /// at this tick before the next one begins.
    pub(super) fn relay(&mut self, now: Duration) {
        let (Some(clock), Some(tick)) = (self.clock, self.last_heartbeat) else { return };
        if self.last_relay.is_some_and(|r| r >= tick) {
            self.relay_late_states(now, clock, tick);
            return;
        }
        let all_in = self.fleet.active(now).all(|r| r.tick >= tick);
        if !all_in && now < clock.start_of(tick) + self.settings.timing.tick / 4 {
            return;
        }
        self.last_relay = Some(tick);
        self.relay_behind = self.fleet.active(now).filter(|r| r.tick < tick).map(|r| r.id).collect();
        let states = self.fleet.relayed_states();
        self.send_relay(now, tick, states);
    }

    /// The states of the relay's tick that came in after it went out, relayed once more when
    /// they are all in, or half a tick in with those that are (only robots still holding the
    /// token their state names, as in every relay). A robot whose next cell is near
    /// a late one waits into the tick for its state rather than losing its step (see the
    /// agent's `waits_for_news`), and the relay is how it hears.
    pub(super) fn relay_late_states(&mut self, now: Duration, clock: Clock, tick: u64) {
        if self.relay_behind.is_empty() || self.last_relay != Some(tick) {
            return;
        }
        let late: Vec<&Robot> = self
            .relay_behind
            .iter()
            .filter_map(|&id| self.fleet.get(id))
            .filter(|r| self.fleet.is_active(r, now) && self.fleet.holds_token(r.id, &r.last_state.agent))
            .collect();
        let arrived: Vec<StateMsg> =
            late.iter().filter(|r| r.tick >= tick).map(|r| r.last_state.clone()).collect();
        if arrived.len() < late.len() && now < clock.start_of(tick) + self.settings.timing.tick / 2 {
            return;
        }
        self.relay_behind.clear();
        if !arrived.is_empty() {
            self.send_relay(now, tick, arrived);
        }
    }

    pub(super) fn send_relay(&mut self, now: Duration, tick: u64, states: Vec<StateMsg>) {
        let msg = FleetStatesMsg {
            v: WIRE_VERSION,
            tick,
            epoch: self.epoch,
            coordinator: self.settings.zid.clone(),
            states,
        };
        let encodings = self.broadcast_encodings(now);
        self.stats.messages_sent += encodings.len() as u64;
        self.stats.states_relayed += msg.states.len() as u64;
        self.out.push(Output::Relay { msg, encodings });
    }
}
