//! What an agent knows of its peers (their latest states and fallback intents, their
//! liveliness), and the rule it reads them by: where a peer may be at a tick.
//!
//! A peer in fallback moves at the tick after its latest state only along the intent that
//! state names: when the robot holds that intent (or the state names none, and is not the first
//! of its fallback) the peer is known up to that tick, and in doubt after it only by the cells
//! it could reach since (a peer whose clock runs a tick or more behind is always read a state
//! late); with stale or missing information it may be anywhere within reach. A centralised
//! peer is trusted to go where the plan sends it, except that it might stay. A peer whose
//! tokens are gone moved at most until they were gone ([`Liveness::reach`]).

use super::ISOLATION_TICKS;
use crate::priority::Priority;
use crate::track::Track;
use qfleet_common::grid::Pos;
use qfleet_common::protocol::Liveness;
use qfleet_common::protocol::peers::Change;
use qfleet_common::wire::{Mode, StateMsg, from_wire_pos};
use std::collections::BTreeMap;

/// What the agent knows about a peer.
#[derive(Clone, Debug)]
pub struct Peer {
    pub pos: Pos,
    /// Tick of the latest state (`None`: known from an intent only).
    pub tick: Option<u64>,
    pub mode: Mode,
    /// The intent its latest state names.
    pub intent_start: Option<u64>,
    pub intent: Option<Track>,
    /// The priority its intent was made with.
    pub intent_priority: Priority,
    /// The tick of the first state of its current fallback heard (`None`: not in fallback as
    /// far as its states say).
    pub fallback_since: Option<u64>,
    /// Its liveliness tokens and, once every one is gone, the tick (of this agent's clock, plus
    /// one for the peers' clock offsets) by which it had stopped moving: a crashed agent at
    /// once, a cut-off one after [`ISOLATION_TICKS`], well within a liveliness lease.
    pub live: Liveness,
}

impl Peer {
    fn new(pos: Pos) -> Self {
        Peer {
            pos,
            tick: None,
            mode: Mode::Centralized,
            intent_start: None,
            intent: None,
            intent_priority: Priority::AT_GOAL,
            fallback_since: None,
            live: Liveness::default(),
        }
    }

    /// Seen in `cell` at `tick` (the scenario's start, before a word of it).
    pub fn sighted(cell: Pos, tick: u64) -> Self {
        Peer { tick: Some(tick), ..Peer::new(cell) }
    }

    /// Whether the peer may be in `cell` at `tick` as far as this agent can tell. `fallback`:
    /// the reader is in fallback, so a centralised peer's next move is not trusted either.
    pub fn may_be_at(&self, tick: u64, cell: Pos, fallback: bool) -> bool {
        let Some(seen) = self.tick else {
            // Never heard where it is (known from its token or an intent only): it may be
            // anywhere, unless it is gone.
            return self.live.alive();
        };
        if seen >= tick {
            return self.pos == cell;
        }
        if !self.live.alive() {
            // Stopped (crashed) or cut off: it moved at most until its tokens were gone, by
            // whatever it followed, from where it was seen last (its last states may have been
            // lost: that can be more than ISOLATION_TICKS + 1 cells).
            return self.pos.manhattan(cell) as u64 <= self.live.reach(seen, tick);
        }
        let reach = tick - seen;
        if self.pos.manhattan(cell) as u64 > reach {
            return false;
        }
        if let Some(next) = self.named_step(seen) {
            // Known up to the tick after its state; from there it may go one cell a tick.
            let doubt = reach - 1;
            let near = |from: Pos| from.manhattan(cell) as u64 <= doubt;
            return near(self.pos) || next.is_some_and(near);
        }
        if reach > 1 {
            return true; // stale
        }
        if self.pos == cell {
            return true;
        }
        match self.mode {
            // In fallback, its next move unknown.
            Mode::Fallback => true,
            // Following the coordinator itself, a robot trusts the plan about where its
            // centralised peers go; only that they might stay where they are is checked.
            Mode::Arrived | Mode::Centralized => fallback,
        }
    }

    /// A peer in fallback moves at the tick after its state of `seen` only along the intent
    /// that state names: `Some(step)` when that move is known (the cell the intent steps to,
    /// `None` for no intent), `None` when it is not (not in fallback, or that intent unheard,
    /// or no intent named by the state that begins its fallback: the first local plan is made
    /// after that state went out and may start at its tick). Either way it may also stay, held
    /// up. Its later moves are as unknown as any: a peer read two ticks late is in doubt by one
    /// cell, not two, so a robot whose clock runs more than a tick behind the reader's (its
    /// state of the tick before comes in during the reader's tick) does not hold up every robot
    /// within two cells of it for as long as it stays there.
    fn named_step(&self, seen: u64) -> Option<Option<Pos>> {
        if self.mode != Mode::Fallback {
            return None;
        }
        match (self.intent_start, &self.intent) {
            (None, _) if self.fallback_since.is_some_and(|since| since < seen) => Some(None),
            (Some(s), Some(i)) if i.start_tick == s => Some(i.step(seen + 1, self.pos)),
            _ => None,
        }
    }

    /// Take its state `s` (heard directly, or `relayed` by the coordinator); false when it is
    /// older than the one held and changes nothing. A relayed state must be newer: one of the
    /// same tick may be an earlier copy of a state the robot re-sent within that tick on a mode
    /// change, which must not undo it.
    pub fn take_state(&mut self, s: &StateMsg, relayed: bool) -> bool {
        if self.tick.is_some_and(|t| s.tick < t || (relayed && s.tick == t)) {
            return false;
        }
        self.pos = from_wire_pos(s.pos);
        self.tick = Some(s.tick);
        self.mode = s.mode;
        self.intent_start = s.intent_start;
        self.fallback_since = (s.mode == Mode::Fallback).then(|| self.fallback_since.unwrap_or(s.tick));
        if s.mode != Mode::Fallback {
            self.intent = None;
        }
        true
    }

    /// Take its fallback intent `theirs` of `priority`; false when an intent of a later start
    /// is held (a reordered message).
    pub fn take_intent(&mut self, theirs: Track, priority: Priority) -> bool {
        if self.intent.as_ref().is_some_and(|i| i.start_tick > theirs.start_tick) {
            return false;
        }
        if self.tick.is_none()
            && let Some(&first) = theirs.path.first()
        {
            self.pos = first;
        }
        self.mode = Mode::Fallback;
        self.intent = Some(theirs);
        self.intent_priority = priority;
        true
    }

    /// Its intent, if it follows one of its own (in fallback).
    pub fn fallback_intent(&self) -> Option<&Track> {
        self.intent.as_ref().filter(|_| self.mode == Mode::Fallback)
    }

    /// Live, and as last heard it cannot come within `margin` cells of `me` by `tick`.
    pub fn far_beyond_doubt(&self, me: Pos, tick: u64, margin: u64) -> bool {
        let Some(seen) = self.tick else { return false };
        let reach = tick.saturating_sub(seen);
        self.live.alive() && u64::from(self.pos.manhattan(me)) > reach + margin
    }

    /// Heard from at `now` (or later), by [`ISOLATION_TICKS`]: it can still be trusted to make
    /// way.
    pub fn fresh_at(&self, now: u64) -> bool {
        self.tick.is_some_and(|seen| seen + ISOLATION_TICKS >= now)
    }
}

/// Every peer of one agent, by robot id.
#[derive(Clone, Debug, Default)]
pub struct Peers {
    by_robot: BTreeMap<u32, Peer>,
}

impl Peers {
    /// The peers known before a word of them: the fleet's start cells, `me` left out.
    pub fn sighted(sightings: impl IntoIterator<Item = (u32, Pos, u64)>, me: u32) -> Self {
        let by_robot = sightings
            .into_iter()
            .filter(|(robot, _, _)| *robot != me)
            .map(|(robot, cell, tick)| (robot, Peer::sighted(cell, tick)))
            .collect();
        Peers { by_robot }
    }

    pub fn len(&self) -> usize {
        self.by_robot.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_robot.is_empty()
    }

    pub fn get(&self, robot: u32) -> Option<&Peer> {
        self.by_robot.get(&robot)
    }

    pub fn get_mut(&mut self, robot: u32) -> Option<&mut Peer> {
        self.by_robot.get_mut(&robot)
    }

    pub fn iter(&self) -> impl Iterator<Item = (u32, &Peer)> {
        self.by_robot.iter().map(|(id, p)| (*id, p))
    }

    pub fn values(&self) -> impl Iterator<Item = &Peer> {
        self.by_robot.values()
    }

    /// A token of `robot`'s session `zid` appeared or went, at the agent's tick `tick` (if its
    /// clock runs); a robot not known yet is added, anywhere until it is heard. A peer whose
    /// last token went has no intent any more: it stands where it stopped.
    pub fn set_token(
        &mut self,
        robot: u32,
        zid: &str,
        alive: bool,
        tick: Option<u64>,
    ) -> (Change, Option<u64>) {
        let peer = self.by_robot.entry(robot).or_insert_with(|| Peer::new(Pos::new(0, 0)));
        let change = peer.live.set_token(zid, alive, tick);
        if !peer.live.alive() {
            peer.intent = None;
        }
        (change, peer.tick)
    }

    /// A peer message names a live token of its robot (and its sender, where known): the
    /// protocol's trust rule ([`Liveness::vouches_for`]).
    pub fn trusted(&self, robot: u32, named: &str, source: Option<&str>) -> bool {
        self.get(robot).is_some_and(|p| p.live.vouches_for(named, source))
    }

    /// A peer that may be in `cell` at `tick` (see [`Peer::may_be_at`]).
    pub fn blocker(&self, cell: Pos, tick: u64, fallback: bool) -> Option<u32> {
        self.iter().find(|(_, p)| p.may_be_at(tick, cell, fallback)).map(|(id, _)| id)
    }

    /// Some peer has a live token.
    pub fn any_live(&self) -> bool {
        self.values().any(|p| p.live.has_token())
    }

    /// At every phase of the staggered beacons (`period` ticks) at least two live peers
    /// beacon, so one lost or dead peer still leaves a word a tick from far off.
    pub fn cover_every_beacon_phase(&self, period: u64) -> bool {
        let period = period.max(1);
        if (self.len() as u64) < 2 * period {
            return false;
        }
        let mut per_phase: BTreeMap<u64, u32> = BTreeMap::new();
        for (id, _) in self.iter().filter(|(_, p)| p.live.has_token()) {
            *per_phase.entry(u64::from(id) % period).or_insert(0) += 1;
        }
        per_phase.len() as u64 == period && per_phase.values().all(|&n| n >= 2)
    }

    /// The cells of the peers that have stopped (every token gone), other than `except`,
    /// sorted and without repeats.
    pub fn stopped_cells(&self, except: Pos) -> Vec<Pos> {
        let mut dead: Vec<Pos> =
            self.values().filter(|p| !p.live.alive() && p.pos != except).map(|p| p.pos).collect();
        dead.sort();
        dead.dedup();
        dead
    }

    /// The fallback intents of `priority` or higher, by robot and start tick.
    pub fn intents_at_least(&self, priority: Priority) -> BTreeMap<u32, u64> {
        self.iter()
            .filter(|(_, p)| p.mode == Mode::Fallback && p.intent_priority >= priority)
            .filter_map(|(id, p)| Some((id, p.intent.as_ref()?.start_tick)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::{WIRE_VERSION, to_wire_pos};

    fn state(tick: u64, pos: Pos, mode: Mode, intent_start: Option<u64>) -> StateMsg {
        StateMsg {
            v: WIRE_VERSION,
            robot: 1,
            tick,
            pos: to_wire_pos(pos),
            goal: to_wire_pos(pos),
            mode,
            plan_window: None,
            agent: "a1".into(),
            intent_start,
            errand: None,
            errand_done: None,
        }
    }

    fn heard(tick: u64, pos: Pos, mode: Mode) -> Peer {
        let mut peer = Peer::sighted(Pos::new(0, 0), 0);
        peer.live.set_token("a1", true, None);
        assert!(peer.take_state(&state(tick, pos, mode, None), false));
        peer
    }

    #[test]
    fn a_centralised_peer_heard_a_tick_ago_may_only_have_stayed_unless_the_reader_is_in_fallback() {
        let peer = heard(4, Pos::new(3, 3), Mode::Centralized);
        assert!(peer.may_be_at(5, Pos::new(3, 3), false));
        assert!(!peer.may_be_at(5, Pos::new(3, 4), false));
        assert!(peer.may_be_at(5, Pos::new(3, 4), true));
        assert!(!peer.may_be_at(5, Pos::new(3, 5), true), "out of reach");
    }

    #[test]
    fn a_stale_peer_may_be_anywhere_within_reach() {
        let peer = heard(4, Pos::new(3, 3), Mode::Centralized);
        assert!(peer.may_be_at(7, Pos::new(5, 4), false));
        assert!(!peer.may_be_at(7, Pos::new(5, 5), false));
    }

    #[test]
    fn a_fallback_peer_moves_first_along_the_intent_its_state_names() {
        let mut peer = Peer::sighted(Pos::new(0, 0), 0);
        peer.live.set_token("a1", true, None);
        let intent = Track { start_tick: 4, path: vec![Pos::new(3, 3), Pos::new(4, 3), Pos::new(5, 3)] };
        assert!(peer.take_intent(intent, Priority::COMMITTED));
        assert!(peer.take_state(&state(4, Pos::new(3, 3), Mode::Fallback, Some(4)), false));
        assert!(peer.may_be_at(5, Pos::new(4, 3), false));
        assert!(peer.may_be_at(5, Pos::new(3, 3), false), "it may be held up");
        assert!(!peer.may_be_at(5, Pos::new(3, 4), false), "not off its intent");
        assert!(peer.may_be_at(6, Pos::new(4, 4), false), "in doubt by a cell from there");
    }

    #[test]
    fn a_stopped_peer_is_where_it_could_reach_before_its_tokens_went() {
        let mut peer = heard(4, Pos::new(3, 3), Mode::Centralized);
        peer.live.set_token("a1", false, Some(5));
        assert!(peer.may_be_at(20, Pos::new(3, 5), false));
        assert!(!peer.may_be_at(20, Pos::new(3, 6), false));
    }

    #[test]
    fn older_states_change_nothing_and_a_relayed_copy_of_the_same_tick_neither() {
        let mut peer = heard(4, Pos::new(3, 3), Mode::Fallback);
        assert!(!peer.take_state(&state(3, Pos::new(9, 9), Mode::Centralized, None), false));
        assert!(!peer.take_state(&state(4, Pos::new(9, 9), Mode::Centralized, None), true));
        assert_eq!((peer.pos, peer.mode, peer.fallback_since), (Pos::new(3, 3), Mode::Fallback, Some(4)));
        assert!(peer.take_state(&state(5, Pos::new(3, 4), Mode::Fallback, None), false));
        assert_eq!(peer.fallback_since, Some(4), "the fallback began at its first state");
        assert!(peer.take_state(&state(6, Pos::new(3, 4), Mode::Centralized, None), false));
        assert_eq!(peer.fallback_since, None);
    }

    #[test]
    fn a_peer_whose_token_went_loses_its_intent_and_its_cell_is_a_stopped_one() {
        let mut peers = Peers::sighted([(0, Pos::new(1, 1), 0), (1, Pos::new(3, 3), 0)], 0);
        assert_eq!(peers.len(), 1, "the agent itself is no peer");
        peers.set_token(1, "a1", true, None);
        let intent = Track { start_tick: 2, path: vec![Pos::new(3, 3), Pos::new(3, 4)] };
        peers.get_mut(1).map(|p| p.take_intent(intent, Priority::COMMITTED));
        assert!(peers.trusted(1, "a1", None) && !peers.trusted(1, "forger", None));
        let (change, _) = peers.set_token(1, "a1", false, Some(3));
        assert_eq!(change, Change::Lost);
        assert!(peers.get(1).is_some_and(|p| p.intent.is_none()));
        assert_eq!(peers.stopped_cells(Pos::new(1, 1)), vec![Pos::new(3, 3)]);
        assert_eq!(peers.stopped_cells(Pos::new(3, 3)), Vec::<Pos>::new());
    }

    #[test]
    fn beacons_cover_every_phase_only_with_two_live_peers_in_each() {
        let mut peers = Peers::sighted((1..=4).map(|r| (r, Pos::new(r, 0), 0)), 0);
        for r in 1..=4 {
            peers.set_token(r, &format!("a{r}"), true, None);
        }
        assert!(peers.cover_every_beacon_phase(2));
        peers.set_token(2, "a2", false, None);
        assert!(!peers.cover_every_beacon_phase(2));
        assert!(!peers.cover_every_beacon_phase(3), "too few peers for three phases");
    }

    /// A peer in fallback two ticks behind is in doubt by one cell past the move its state
    /// names (none, or that of an intent the agent holds), by two when that intent is unheard.
    #[test]
    fn a_fallback_peer_seen_two_ticks_ago_is_in_doubt_past_its_named_step() {
        let may_be_at = |peer: &Peer, x: u32| peer.may_be_at(12, Pos::new(x, 1), true);
        let mut peer = Peer {
            tick: Some(10),
            mode: Mode::Fallback,
            fallback_since: Some(10),
            ..Peer::new(Pos::new(4, 1))
        };
        assert!(may_be_at(&peer, 2), "its first state in fallback: its first local plan may follow");
        let next_tick = |peer: &Peer, x: u32| peer.may_be_at(11, Pos::new(x, 1), true);
        assert!(next_tick(&peer, 5), "in doubt at the tick after, too");
        peer.fallback_since = Some(8);
        assert!(!next_tick(&peer, 5), "no intent named: it stands");
        assert!(may_be_at(&peer, 4) && may_be_at(&peer, 5), "it stands at tick 11");
        assert!(!may_be_at(&peer, 6) && !may_be_at(&peer, 2), "no intent named: not two cells off");
        let path = vec![Pos::new(4, 1), Pos::new(5, 1), Pos::new(6, 1)];
        peer.intent = Some(Track { start_tick: 10, path });
        peer.intent_start = Some(10);
        assert!(may_be_at(&peer, 6) && may_be_at(&peer, 3), "on (5,1) or held up at tick 11");
        assert!(!may_be_at(&peer, 2), "two cells back is not on the way it named");
        peer.intent_start = Some(9);
        assert!(may_be_at(&peer, 2) && may_be_at(&peer, 6), "the intent named is unheard");
        peer.intent_start = None;
        peer.mode = Mode::Centralized;
        assert!(may_be_at(&peer, 2), "following a coordinator: stale");
    }
}
