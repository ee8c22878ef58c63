//! Messages in: each input checked by the trust and epoch rules, then taken into the parts it
//! concerns (clock, coordinator watch, plans, peers, errand).

use super::clock_sync::ClockEvidence;
use super::plans::Pending;
use super::{Agent, Input, Level, Output};
use crate::priority::{Claim, Priority, must_yield};
use crate::track::Track;
use qfleet_common::grid::Pos;
use qfleet_common::protocol::TokenOwner;
use qfleet_common::protocol::peers::Change;
use qfleet_common::wire::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, PlanMsg, StateMsg, from_wire_pos,
};
use qfleet_net::clock::Clock;
use std::time::Duration;

impl Agent {
    pub(super) fn on_input(&mut self, now: Duration, input: Input) {
        match &input {
            Input::Plan { .. } | Input::Heartbeat { .. } | Input::Errand { .. } | Input::Dropped(_) => {
                self.stats.messages_received += 1;
            }
            Input::PeerState { .. } | Input::PeerIntent { .. } | Input::RelayedStates { .. } => {
                self.stats.messages_received += 1;
                self.stats.peer_messages_received += 1;
            }
            Input::Wake | Input::CoordinatorToken { .. } | Input::PeerToken { .. } => {}
        }
        match input {
            Input::Wake => {}
            Input::Plan { msg, source } => self.on_plan(now, msg, source),
            Input::Errand { msg, source } => self.on_errand(now, msg, source),
            Input::Heartbeat { msg, source } => self.on_heartbeat(now, msg, source),
            Input::CoordinatorToken { zid, alive } => {
                let word = if alive { "up" } else { "gone" };
                self.log(Level::Debug, format!("coordinator token {zid} {word}"));
                let tick = self.sync.tick_at(now).or(self.last_tick);
                self.watch.set_token(&zid, alive, tick);
                if alive && self.in_fallback {
                    // A (new) coordinator predicts robots in fallback from their intents.
                    self.publish_intent();
                }
            }
            Input::PeerState { msg, source } => self.on_peer_state(now, &msg, source.as_deref(), false),
            Input::RelayedStates { msg, source } => self.on_relayed_states(now, &msg, source),
            Input::PeerIntent { msg, source } => self.on_peer_intent(now, msg, source),
            Input::PeerToken { robot, zid, alive } => {
                if robot == self.settings.id {
                    return;
                }
                let now_tick = self.sync.tick_at(now).or(self.last_tick);
                let (change, seen) = self.peers.set_token(robot, &zid, alive, now_tick);
                match change {
                    Change::Lost => self.log(
                        Level::Info,
                        format!("robot {robot}'s agent is gone (last state of tick {seen:?}): avoided"),
                    ),
                    Change::Back => self.log(Level::Info, format!("robot {robot}'s agent is back")),
                    Change::Same => {}
                }
            }
            Input::Dropped(dropped) => {
                self.stats.messages_dropped += 1;
                self.log_drop(Level::Warn, "malformed messages", || dropped.to_string());
            }
        }
    }

    pub(super) fn on_heartbeat(&mut self, now: Duration, hb: HeartbeatMsg, source: Option<String>) {
        if !self.watch.trusted(&hb.coordinator, source.as_deref())
            && !self.revive_coordinator(now, &hb, source.as_deref())
        {
            self.stats.untrusted_dropped += 1;
            self.ask_tokens(TokenOwner::Coordinator, now);
            self.log_drop(Level::Debug, "untrusted heartbeats", || {
                format!("heartbeat naming coordinator `{}`, which has no live token: ignored", hb.coordinator)
            });
            return;
        }
        if !self.watch.epoch_acceptable(now, hb.epoch) {
            self.stats.epochs_refused += 1;
            let current = self.watch.epoch();
            self.log_drop(Level::Warn, "heartbeats of a refused epoch", || {
                format!("heartbeat epoch {} refused (current {current:?})", hb.epoch)
            });
            return;
        }
        let origin = Clock::origin_from(now, hb.tick, self.settings.timing.tick);
        let new_epoch = self.watch.epoch() != Some(hb.epoch);
        // The word of the coordinator this agent already follows, in its epoch.
        let followed = !new_epoch && self.watch.followed() == Some(hb.coordinator.as_str());
        match self.sync.observe(origin, hb.epoch, new_epoch, self.settings.timing.silence) {
            // One read late (delayed on the way, or by a starved agent) shows the coordinator
            // at work, and says nothing about the clock.
            ClockEvidence::Taken | ClockEvidence::Late => {}
            ClockEvidence::Resynced => self.stats.clock_resyncs += 1,
            ClockEvidence::Stale => {
                self.stats.stale_heartbeats += 1;
                self.log(
                    Level::Debug,
                    format!("heartbeat tick {} read late: counted from its tick", hb.tick),
                );
                // Too late to say anything of the clock or to count as fresh, it still shows the
                // coordinator at work when it was sent: the silence counts from then. Dropped,
                // an agent that read every heartbeat a few hundred ms late (a starved process,
                // a backed-up router) fell back while the coordinator worked.
                if followed {
                    self.heard_from_coordinator_at(hb.tick);
                }
                return;
            }
            ClockEvidence::Ahead => {
                self.stats.clock_jumps_refused += 1;
                self.log_drop(Level::Warn, "heartbeats moving the clock too far", || {
                    format!("heartbeat tick {} would move the clock too far: ignored", hb.tick)
                });
                // Still the word of the coordinator followed, with its token up: it is at work,
                // whatever the clock says, so it does not count as silent while the clock
                // re-syncs (under load, a clock taken from a late heartbeat made every on-time
                // heartbeat after it look early, and the robot fell back with no fault).
                if followed {
                    self.watch.heard(now);
                    self.last_heard = Some(now);
                }
                return;
            }
        }
        if new_epoch {
            self.take_epoch(hb.epoch, &hb.coordinator);
        }
        self.watch.heard(now);
        self.last_heard = Some(now);
        self.sync.coordinator_heard();
        if self.in_fallback {
            // A new coordinator learns the robot's intent either way: the hold, or the old one.
            let held = self.hold_at_once();
            if new_epoch && !held {
                self.publish_intent();
            }
        }
    }

    /// A newer epoch: plans of older ones no longer count.
    pub(super) fn take_epoch(&mut self, epoch: u64, coordinator: &str) {
        if self.watch.epoch().is_some() {
            self.log(Level::Info, format!("new coordinator epoch {epoch} from {coordinator}"));
        }
        self.watch.take_epoch(epoch, coordinator);
        self.plans.new_epoch(epoch);
        self.out.push(Output::EpochTaken(epoch));
    }

    /// A heartbeat of a coordinator taken for gone revives it if it outlived its token's loss
    /// (the revival rule, [`qfleet_common::protocol::Liveness::outlived_by`]); whether it did.
    fn revive_coordinator(&mut self, now: Duration, hb: &HeartbeatMsg, source: Option<&str>) -> bool {
        let revived = !self.sync.is_from_the_future(now, hb.tick)
            && self.watch.revive_if_outlived(&hb.coordinator, hb.tick, source);
        if revived {
            let zid = &hb.coordinator;
            self.log(
                Level::Info,
                format!("coordinator {zid} is back: its heartbeats go on past its token's loss"),
            );
        }
        revived
    }

    /// The coordinator's word of tick `tick`, read late, moves its last heartbeat up to the start
    /// of that tick at most.
    pub(super) fn heard_from_coordinator_at(&mut self, tick: u64) {
        if let Some(clock) = self.sync.clock() {
            self.watch.heard_sent_at(clock.start_of(tick));
        }
    }

    pub(super) fn on_plan(&mut self, now: Duration, msg: PlanMsg, source: Option<String>) {
        if !self.watch.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.ask_tokens(TokenOwner::Coordinator, now);
            return;
        }
        if !self.watch.epoch_acceptable(now, msg.epoch) {
            self.stats.plans_ignored += 1;
            return;
        }
        let path: Vec<Pos> = msg.path.iter().copied().map(from_wire_pos).collect();
        let legal = !path.is_empty()
            && path.iter().all(|p| self.grid.is_free(*p))
            && path.windows(2).all(|w| w[0].is_step_to(w[1]));
        if !legal || msg.robot != self.settings.id {
            self.stats.messages_dropped += 1;
            self.log_drop(Level::Warn, "illegal plans", || {
                format!("dropped plan {}: not a legal path for this robot", msg.window)
            });
            return;
        }
        if self.watch.epoch() != Some(msg.epoch) {
            // A plan may overtake the first heartbeat of its epoch; it starts the epoch, but the
            // clock still only comes from heartbeats.
            self.take_epoch(msg.epoch, &msg.coordinator);
        }
        let track = Track { start_tick: msg.start_tick, path };
        if !self.in_fallback {
            self.plans.keep(msg.window, track);
            return;
        }
        // In fallback: a plan is taken only if it starts where the robot will be.
        let now_tick = self.last_tick.unwrap_or(0);
        let expected = self.expected_cell(track.start_tick);
        if track.start_tick > now_tick && track.path.first() == Some(&expected) {
            self.plans.set_pending(Pending { window: msg.window, epoch: msg.epoch, track });
        } else if track.start_tick == now_tick && track.path.first() == Some(&self.pos) && self.holding() {
            // Read during its own start tick (a delayed link, a starved agent): the robot holds
            // on the plan's first cell, so it takes the plan a tick late, as a robot held up
            // for a tick would follow it. It reports itself centralised for that tick before
            // its first move, as on time; a plan refused here would leave it holding for as
            // long as every plan comes late.
            self.stats.late_plans_taken += 1;
            let late = Track { start_tick: now_tick + 1, path: track.path };
            self.plans.set_pending(Pending { window: msg.window, epoch: msg.epoch, track: late });
        } else {
            self.stats.plans_ignored += 1;
            self.log(Level::Debug, format!("plan {} does not start where the robot will be", msg.window));
        }
    }

    /// A lifelong fleet's errand, trusted as a plan is (a coordinator with a live token, an
    /// epoch the agent takes). Taken only while following the coordinator (in fallback the
    /// robot finishes the errand it has; the coordinator sends again every tick), with no
    /// errand open, and not one of the last it did: an errand is never done twice. Its cell
    /// becomes the robot's goal.
    pub(super) fn on_errand(&mut self, now: Duration, msg: ErrandMsg, source: Option<String>) {
        if !self.watch.trusted(&msg.coordinator, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.ask_tokens(TokenOwner::Coordinator, now);
            self.log_drop(Level::Debug, "untrusted errands", || {
                format!("errand naming coordinator `{}`, which has no live token: ignored", msg.coordinator)
            });
            return;
        }
        if !self.watch.epoch_acceptable(now, msg.epoch) {
            self.stats.errands_ignored += 1;
            return;
        }
        let cell = from_wire_pos(msg.cell);
        let reachable = self.grid.is_free(cell)
            && self.distances.to_goal(&self.grid, cell).distance(self.grid.index(self.pos)).is_some();
        if !reachable || msg.robot != self.settings.id {
            self.stats.messages_dropped += 1;
            self.log_drop(Level::Warn, "illegal errands", || {
                format!("dropped errand {}: cell {cell} is not a cell this robot can reach", msg.errand)
            });
            return;
        }
        let stale = self.errands_done.contains(&msg.errand);
        if self.errand.is_some() || stale || self.in_fallback {
            self.stats.errands_ignored += 1;
            return;
        }
        self.errand = Some(msg.errand);
        self.settings.goal = cell;
        self.stats.errands_taken += 1;
        self.log(Level::Debug, format!("errand {} to {cell} taken", msg.errand));
    }

    /// A peer's state, heard directly or (`relayed`) through the coordinator's relay (see
    /// [`peers::Peer::take_state`]).
    pub(super) fn on_peer_state(&mut self, now: Duration, s: &StateMsg, source: Option<&str>, relayed: bool) {
        if s.robot == self.settings.id {
            return;
        }
        self.revive_if_outlived(now, s, source);
        if !self.peers.trusted(s.robot, &s.agent, source) {
            self.stats.untrusted_dropped += 1;
            self.ask_peer_tokens(s.robot, now);
            return;
        }
        if self.sync.is_from_the_future(now, s.tick) {
            self.stats.messages_dropped += 1;
            return;
        }
        self.last_heard = Some(now);
        if let Some(peer) = self.peers.get_mut(s.robot) {
            peer.take_state(s, relayed);
        }
    }

    /// The coordinator's relay: each state in it counts as that robot's state heard late, and
    /// under the same check (it must name a live token of its robot; an older state than the
    /// one held changes nothing). Taken only from the coordinator the robot follows, while it
    /// talks: robots stop beaconing while the relays come, so in fallback every state is heard
    /// directly again.
    pub(super) fn on_relayed_states(&mut self, now: Duration, msg: &FleetStatesMsg, source: Option<String>) {
        if !self.watch.trusted(&msg.coordinator, source.as_deref())
            || !self.watch.follows(&msg.coordinator, msg.epoch)
        {
            self.stats.untrusted_dropped += 1;
            return;
        }
        if !self.coordinator_talking() {
            return;
        }
        // Nothing from the future: neither a relay ahead of the clock nor a state newer than
        // its relay.
        if self.sync.is_from_the_future(now, msg.tick) {
            self.stats.messages_dropped += 1;
            return;
        }
        self.last_relay = Some(self.last_relay.map_or(msg.tick, |r| r.max(msg.tick)));
        self.last_heard = Some(now);
        let margin = self.relay_margin();
        for state in &msg.states {
            if state.tick > msg.tick {
                self.stats.messages_dropped += 1;
                continue;
            }
            if state.robot != self.settings.id {
                if self.far_beyond_doubt(state.robot, msg.tick, margin) {
                    self.stats.relayed_states_skipped += 1;
                    continue;
                }
                self.revive_if_relayed_past_its_loss(state);
                self.stats.relayed_states_taken += 1;
                self.on_peer_state(now, state, None, true);
            }
        }
    }

    /// A peer taken for gone whose state the coordinator relays from two ticks or more after
    /// the loss was not gone: the token's removal reached this agent after its return (a
    /// partition heals, and the two liveliness messages cross), and the coordinator relays only
    /// robots whose token it sees. A crashed robot publishes nothing after its loss, so this
    /// never revives one. Without it the peer stayed gone for good, and the cells it might have
    /// reached were avoided for the rest of the run.
    pub(super) fn revive_if_relayed_past_its_loss(&mut self, state: &StateMsg) {
        let Some(peer) = self.peers.get_mut(state.robot) else { return };
        let past_loss = peer.live.lost_tick().is_some_and(|lost| state.tick > lost + 1);
        if peer.live.alive() || !past_loss || state.agent.is_empty() {
            return;
        }
        peer.live.revive(&state.agent);
        let robot = state.robot;
        self.log(Level::Info, format!("robot {robot}'s agent is back: the coordinator relays its states"));
    }

    /// A peer taken for gone whose state of the same session goes on from two ticks or more
    /// after the loss is back (the revival rule,
    /// [`qfleet_common::protocol::Liveness::outlived_by`]): its token's return
    /// was never heard.
    fn revive_if_outlived(&mut self, now: Duration, s: &StateMsg, source: Option<&str>) {
        let from_the_future = self.sync.is_from_the_future(now, s.tick);
        let Some(peer) = self.peers.get_mut(s.robot) else { return };
        if from_the_future
            || source.is_some_and(|src| src != s.agent)
            || !peer.live.revive_if_outlived(&s.agent, s.tick)
        {
            return;
        }
        let robot = s.robot;
        self.log(
            Level::Info,
            format!("robot {robot}'s agent is back: its states go on past its token's loss"),
        );
    }

    pub(super) fn on_peer_intent(&mut self, now: Duration, msg: IntentMsg, source: Option<String>) {
        if msg.robot == self.settings.id {
            return;
        }
        if !self.peers.trusted(msg.robot, &msg.agent, source.as_deref()) {
            self.stats.untrusted_dropped += 1;
            self.ask_peer_tokens(msg.robot, now);
            return;
        }
        let theirs =
            Track { start_tick: msg.start_tick, path: msg.path.iter().copied().map(from_wire_pos).collect() };
        if theirs.path.is_empty() {
            self.stats.messages_dropped += 1;
            return;
        }
        let Some(peer) = self.peers.get_mut(msg.robot) else { return };
        if !peer.take_intent(theirs.clone(), Priority(msg.priority)) {
            return; // reordered: an older intent
        }
        let Some(tick) = self.last_tick else { return };
        // A robot holding for a coordinator that talks again stays put; any other waits only
        // as long as no higher intent needs its cell.
        if !self.in_fallback || self.plans.pending().is_some() || self.coordinator_talking() {
            return;
        }
        let theirs_claim = Claim { track: &theirs, priority: Priority(msg.priority), robot: msg.robot };
        if let Some((mine, committed)) = &self.local.intent
            && !committed
            && !self.planned_around(msg.robot, &theirs)
            && mine.conflicts_with(&theirs, tick)
            && must_yield(
                Claim { track: mine, priority: self.local.intent_priority, robot: self.settings.id },
                theirs_claim,
            )
        {
            if self.local.last_intent_start.is_some_and(|s| s > tick) {
                // Re-planned already in this tick: once more at the next tick, not once per
                // message. In a crowd every intent (each one sent again every tick) made each
                // robot that yields to it plan anew, many QUBO solves a tick per robot: the
                // agents fell behind their ticks and the coordinator behind its windows.
                self.local.yield_due = true;
                return;
            }
            self.log(
                Level::Debug,
                format!("tick {tick}: intent conflicts with robot {}'s: re-planning", msg.robot),
            );
            // The state of `tick` is out and names the old intent: the new one starts next tick.
            self.replan(tick + 1, self.own_priority().inherit(theirs_claim.priority));
        }
    }
}
