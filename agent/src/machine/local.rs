//! The robot on its own, in fallback: the intent it follows (the committed rest of the
//! coordinator's plans, then its own local plans), its priority, and how it gives way. Conflicting
//! intents are settled by [`crate::priority`] (PIBT's order, inherited by a robot that gives
//! way); a robot idle at its goal steps aside for an intent through its cell. This only decides
//! who plans around whom: the step rule ([`super::peers::Peer::may_be_at`]) still decides every
//! step. While the coordinator talks again, the robot holds where it stands until a plan of it
//! starts there.

use super::{Agent, Level, Output, unix_ms};
use crate::fallback::{Passing, PeerView, intent_needs, obstacles, plan_intent};
use crate::priority::{Claim, Priority, must_yield};
use crate::track::Track;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::wire::{IntentMsg, Mode, WIRE_VERSION, to_wire_pos};
use std::collections::BTreeMap;

/// Ticks between two publications of an unchanged fallback intent.
pub const INTENT_REPEAT_TICKS: u64 = 4;
/// How late, in ticks, a robot giving way takes the higher intents to be when no plan clears
/// them on time, tried in turn (see [`Agent::plan_local`]).
pub const HELD_UP_TICKS: [u32; 4] = [0, 2, 4, 8];
/// Ticks in a row a held-up fallback intent is carried on before the robot plans afresh.
pub const MAX_INTENT_DELAYS: u32 = 3;

/// The intent a robot in fallback follows, and what it was made around.
#[derive(Clone, Debug)]
pub(super) struct LocalIntent {
    /// The intent followed in fallback, and whether it is the committed rest of a window.
    pub(super) intent: Option<(Track, bool)>,
    /// The priority the intent was made with (see [`crate::priority`]).
    pub(super) intent_priority: Priority,
    /// Start tick of the last intent made: every new intent starts later, so a start tick
    /// names one intent.
    pub(super) last_intent_start: Option<u64>,
    /// The intent last published, by its start tick, and the tick it went out at.
    pub(super) intent_sent: Option<(u64, u64)>,
    /// The higher intents the robot's own intent was planned around, by robot and start tick: a
    /// conflict with one of them was accepted when the plan was made (see
    /// [`Agent::plan_local`]) and is no reason to plan again.
    pub(super) planned_around: BTreeMap<u32, u64>,
    /// Times in a row the fallback intent was carried on a tick later instead of re-planned.
    pub(super) intent_delays: u32,
    /// A peer's intent this robot must yield to came after it had already re-planned in this
    /// tick: it re-plans once at its next tick (see [`Agent::on_peer_intent`]).
    pub(super) yield_due: bool,
    /// Fallback began with nothing committed left: the first local plan is made at the next
    /// step, right after the mode change went out (see [`Agent::enter_fallback`]).
    pub(super) local_plan_due: bool,
}

impl Default for LocalIntent {
    fn default() -> Self {
        LocalIntent {
            intent: None,
            intent_priority: Priority::AT_GOAL,
            last_intent_start: None,
            intent_sent: None,
            planned_around: BTreeMap::new(),
            intent_delays: 0,
            yield_due: false,
            local_plan_due: false,
        }
    }
}

impl Agent {
    /// The coordinator went silent: report fallback, publish the committed rest as intent.
    pub(super) fn enter_fallback(&mut self, why: &str) {
        self.in_fallback = true;
        self.stats.fallback_entries += 1;
        self.stats.fallback_entered_unix_ms.push(unix_ms(self.now));
        let tick = self.last_tick.unwrap_or(0);
        self.log(Level::Warn, format!("tick {tick}: coordinator silent ({why}): fallback"));
        self.local.intent = self.plans.committed_rest(tick, self.pos).map(|t| (t, true));
        self.local.intent_priority = Priority::COMMITTED;
        if let Some((t, _)) = &mut self.local.intent {
            if self.local.last_intent_start.is_some_and(|s| s >= t.start_tick) {
                // A start tick names one intent: this one starts a tick later, where it stands.
                let start = t.start_tick + 1;
                *t = t.rest_from(start);
            }
            self.local.last_intent_start = Some(t.start_tick);
            if t.path.len() < 2 {
                self.local.intent = None;
            }
        }
        self.plans.clear();
        // Nothing committed left: plan at once, so the next tick is not a stall, but only
        // after this step's outputs went out. A local plan takes a while (a whole fleet plans
        // at the same moment on a loaded machine), and the peers and the recorder learn of the
        // fallback from the mode change, which must not wait for it.
        self.local.local_plan_due = self.local.intent.is_none();
        self.publish_mode_change();
        self.publish_intent();
    }

    /// The first local plan deferred by [`Agent::enter_fallback`], if it is still wanted.
    pub(super) fn plan_if_due(&mut self) {
        if !std::mem::take(&mut self.local.local_plan_due) {
            return;
        }
        if let Some(tick) = self.last_tick
            && self.in_fallback
            && self.local.intent.is_none()
            && self.appeared()
            && self.pos != self.settings.goal
        {
            self.replan(tick, self.own_priority());
        }
    }

    pub(super) fn peer_views(&self) -> Vec<PeerView> {
        let now = self.last_tick.unwrap_or(0);
        self.peers
            .values()
            .map(|p| PeerView {
                pos: p.pos,
                intent: p.fallback_intent().cloned(),
                priority: p.intent_priority,
                makes_way: p.mode == Mode::Fallback && p.live.alive() && p.fresh_at(now),
                pushes: false,
            })
            .collect()
    }

    /// The highest priority of the peers' intents that take the robot's cell within the next
    /// window, if any: the robot, idle there, steps aside for them (peers plan through an idle
    /// robot's cell, see [`PeerView::makes_way`]) and pushes on with that priority.
    pub(super) fn pushed_by(&self, tick: u64) -> Option<Priority> {
        self.peers
            .values()
            .filter(|p| p.fallback_intent().is_some_and(|t| self.needs_my_cell(t, tick)))
            .map(|p| p.intent_priority)
            .max()
    }

    /// A peer's intent takes the robot's cell within the next window.
    pub(super) fn needs_my_cell(&self, intent: &Track, tick: u64) -> bool {
        intent_needs(intent, self.pos, tick, self.cfg.window.max(1) as u64)
    }

    /// The robot's own priority: last at its goal, else by how long it has been away from it.
    pub(super) fn own_priority(&self) -> Priority {
        if self.pos == self.settings.goal {
            Priority::AT_GOAL
        } else {
            Priority::away_since(self.last_at_goal, self.settings.id)
        }
    }

    /// In fallback: plan a new local intent when the current one has run out, the robot is off
    /// it (it waited), or (`yield_due`) it still conflicts with a peer's it must yield to.
    pub(super) fn keep_intent(&mut self, tick: u64, yield_due: bool) {
        if self.plans.pending().is_some() {
            return;
        }
        if yield_due && let Some(higher) = self.must_yield_to(tick) {
            self.local.intent = None;
            self.replan(tick, self.own_priority().inherit(higher));
            return;
        }
        let running = self.local.intent.as_ref().is_some_and(|(t, _)| {
            t.end_tick() > tick && (t.start_tick > tick || t.cell_at(tick) == Some(self.pos))
        });
        if running {
            return;
        }
        if let Some(delayed) = self.delayed_intent(tick) {
            self.local.intent_delays += 1;
            self.stats.intents_delayed += 1;
            self.local.last_intent_start = Some(delayed.start_tick);
            self.local.intent = Some((delayed, false));
            self.publish_intent();
            return;
        }
        self.local.intent = None;
        let pushed = self.pushed_by(tick);
        if self.pos != self.settings.goal || pushed.is_some() {
            self.replan(tick, self.own_priority().inherit(pushed.unwrap_or_default()));
        }
    }

    /// The highest priority of the fallback peers' intents the robot's own intent conflicts
    /// with and must yield to (see [`must_yield`]), if any.
    pub(super) fn must_yield_to(&self, tick: u64) -> Option<Priority> {
        let Some((mine, false)) = &self.local.intent else { return None };
        let mine = Claim { track: mine, priority: self.local.intent_priority, robot: self.settings.id };
        self.peers
            .iter()
            .filter_map(|(id, p)| {
                let theirs = Claim { track: p.fallback_intent()?, priority: p.intent_priority, robot: id };
                let yields = !self.planned_around(id, theirs.track)
                    && mine.track.conflicts_with(theirs.track, tick)
                    && must_yield(mine, theirs);
                yields.then_some(p.intent_priority)
            })
            .max()
    }

    /// The intent the robot was held up on, carried on from where it waited and starting now,
    /// when that is still clear of every peer's intent (a robot that waited has learnt nothing
    /// a new plan would use: the peer that held it up is what the step rule saw, not an
    /// obstacle of the plan). Saves a QUBO solve per robot and tick while a crowd waits; after
    /// [`MAX_INTENT_DELAYS`] in a row the robot plans afresh, as the peers may have moved on.
    pub(super) fn delayed_intent(&self, tick: u64) -> Option<Track> {
        let (intent, _) = self.local.intent.as_ref()?;
        if self.local.intent_delays >= MAX_INTENT_DELAYS
            || self.local.last_intent_start.is_some_and(|s| s >= tick)
        {
            return None;
        }
        let waited_on = usize::try_from(tick.checked_sub(1)?.checked_sub(intent.start_tick)?).ok()?;
        if intent.path.get(waited_on) != Some(&self.pos) {
            return None;
        }
        let track = Track { start_tick: tick, path: intent.path[waited_on..].to_vec() };
        let clear = track.path.len() > 1
            && track.path.iter().any(|c| *c != self.pos)
            && obstacles(&self.peer_views(), tick, Passing::Around).path_is_clear(&track.path);
        clear.then_some(track)
    }

    /// True when the intent keeps the robot where it is.
    pub(super) fn holding(&self) -> bool {
        self.local.intent.as_ref().is_some_and(|(t, _)| t.path.iter().all(|c| *c == self.pos))
    }

    /// In fallback while the coordinator talks again: stop where it stands and say so, so the
    /// coordinator predicts the robot on its cell and the next window starts there, where the
    /// robot takes it. (Going on by its own intent, a robot held up by a peer is never where
    /// the coordinator predicted it, and never takes a plan.)
    pub(super) fn hold(&mut self, tick: u64) {
        if self.plans.pending().is_some() || self.holding() {
            return;
        }
        self.plans.leave_window();
        let start = tick.max(self.local.last_intent_start.map_or(0, |s| s + 1));
        self.local.last_intent_start = Some(start);
        self.local.intent = Some((Track { start_tick: start, path: vec![self.pos, self.pos] }, false));
        self.local.intent_priority = self.own_priority();
        self.log(Level::Debug, format!("tick {tick}: the coordinator is back: holding on {}", self.pos));
        self.publish_intent();
    }

    /// In fallback, a coordinator heard: hold from the next tick on and say so now, rather
    /// than at the next tick, so a restarted coordinator sees the fleet held and plans a tick
    /// sooner (it takes an intent made after a robot's latest state as the one it follows).
    /// Staying put is always safe: no peer enters a cell the robot was seen on last. True when
    /// it published a hold.
    pub(super) fn hold_at_once(&mut self) -> bool {
        let Some(tick) = self.last_tick else { return false };
        if !self.appeared() || !self.coordinator_talking() || self.plans.pending().is_some() || self.holding()
        {
            return false;
        }
        self.hold(tick + 1);
        true
    }

    /// The map to plan on: stopped peers become walls so the distances guide round them,
    /// unless that cuts the robot off from its goal.
    pub(super) fn refresh_walls(&mut self) {
        let dead = self.peers.stopped_cells(self.pos);
        if dead.is_empty() {
            self.walled = None;
        } else if self.walled.as_ref().is_none_or(|(walls, _, _)| *walls != dead) {
            let mut grid = (*self.grid).clone();
            for &p in &dead {
                if grid.in_bounds(p) {
                    grid.set_free(p, false);
                }
            }
            self.walled = Some((dead, grid, DistanceCache::new()));
        }
    }

    pub(super) fn planning_map(&self) -> (&Grid, &DistanceCache) {
        let (pos, goal) = (self.pos, self.settings.goal);
        match &self.walled {
            Some((_, grid, distances))
                if grid.is_free(goal)
                    && distances.to_goal(grid, goal).distance(grid.index(pos)).is_some() =>
            {
                (grid, distances)
            }
            _ => (&self.grid, &self.distances),
        }
    }

    /// Plan a new local intent of `priority` from tick `tick` (or the first tick after the
    /// last intent's start).
    pub(super) fn replan(&mut self, tick: u64, priority: Priority) {
        self.plans.leave_window();
        self.local.intent_delays = 0;
        // A start tick names one intent: a second plan within a tick starts a tick later.
        let tick = tick.max(self.local.last_intent_start.map_or(0, |s| s + 1));
        self.refresh_walls();
        match self.plan_local(tick, priority) {
            Ok(track) => {
                self.stats.local_plans += 1;
                self.local.last_intent_start = Some(track.start_tick);
                self.local.intent = Some((track, false));
                self.local.intent_priority = priority;
                self.local.planned_around = self.higher_intents(priority);
                self.publish_intent();
            }
            Err(e) => {
                self.stats.local_plan_failures += 1;
                self.local.intent = None;
                self.log(Level::Debug, format!("tick {tick}: no local plan, waiting: {e}"));
            }
        }
    }

    /// A local plan of `priority` from `tick`: around every peer if that brings the robot at
    /// least half a window nearer its goal (or keeps it there), else through the peers that
    /// give way to it (a parked robot in a corridor, a queue in the way), if that works. One
    /// that gives way to a higher intent and finds no way clear of it on that intent's timing
    /// takes the higher intents as held up a few ticks: in a queue the robots in front have to
    /// move first, and the robot that pushes cannot come on faster than they do anyway (it
    /// never enters a cell that was taken at the tick before).
    pub(super) fn plan_local(&self, tick: u64, priority: Priority) -> Result<Track, String> {
        let yielding = priority > self.own_priority();
        let mut peers = self.peer_views();
        if yielding {
            for (view, (id, _)) in peers.iter_mut().zip(self.peers.iter()) {
                view.pushes = self.gives_way_to(id, tick);
            }
        }
        let map = self.planning_map();
        let plan = |passing| {
            plan_intent(map, self.pos, self.settings.goal, &obstacles(&peers, tick, passing), tick, &self.cfg)
        };
        let around = plan(Passing::Around);
        if around.as_ref().is_ok_and(|track| self.gets_on(track)) {
            return around;
        }
        let delays: &[u32] = if yielding { &HELD_UP_TICKS } else { &HELD_UP_TICKS[..1] };
        let mut failure = None;
        for &held_up in delays {
            match plan(Passing::Through { priority, held_up }) {
                Ok(track) => return Ok(track),
                Err(e) => failure = failure.or(Some(e)),
            }
        }
        around.map_err(|e| failure.unwrap_or(e))
    }

    /// Peer `robot` has an intent of a higher priority than the robot's own that needs its cell
    /// within the next window or conflicts with its intent: the robot gives way to it.
    pub(super) fn gives_way_to(&self, robot: u32, tick: u64) -> bool {
        let Some(peer) = self.peers.get(robot) else { return false };
        let Some(theirs) = peer.fallback_intent() else { return false };
        let in_the_way = self.needs_my_cell(theirs, tick)
            || self.local.intent.as_ref().is_some_and(|(mine, _)| mine.conflicts_with(theirs, tick));
        peer.intent_priority > self.own_priority() && in_the_way
    }

    /// The track ends at least half a window nearer the robot's goal than it starts, or at the
    /// goal.
    pub(super) fn gets_on(&self, track: &Track) -> bool {
        let (grid, distances) = self.planning_map();
        let to_goal = distances.to_goal(grid, self.settings.goal);
        let distance = |p: &Pos| to_goal.distance(grid.index(*p)).map_or(u64::MAX, u64::from);
        let (Some(first), Some(last)) = (track.path.first(), track.path.last()) else { return false };
        let half = (track.path.len() as u64 / 2).max(1);
        distance(last) == 0 || distance(last).saturating_add(half) <= distance(first)
    }

    /// The intents a plan of `priority` keeps clear of (or of them held up): those of peers in
    /// fallback that do not give way to it, by robot and start tick.
    pub(super) fn higher_intents(&self, priority: Priority) -> BTreeMap<u32, u64> {
        self.peers.intents_at_least(priority)
    }

    /// The robot's plan was made around this intent of `robot` (see [`Agent::plan_local`]).
    pub(super) fn planned_around(&self, robot: u32, intent: &Track) -> bool {
        self.local.planned_around.get(&robot) == Some(&intent.start_tick)
    }

    /// In fallback at the goal with nothing left to do while the coordinator talks again: the
    /// coordinator does not plan for robots that are all home, so switch back by ourselves.
    pub(super) fn rejoin_at_goal(&mut self, tick: u64) {
        let idle = self.holding() || self.local.intent.as_ref().is_none_or(|(t, _)| t.end_tick() <= tick);
        let talking = self.coordinator_talking();
        if self.pos == self.settings.goal && idle && self.plans.pending().is_none() && talking {
            self.in_fallback = false;
            self.local.intent = None;
            self.count_rejoin();
            self.log(Level::Info, format!("tick {tick}: at goal and the coordinator is back: centralized"));
        }
    }

    /// Where the robot will be at `tick` following its intent (waiting at its end).
    pub(super) fn expected_cell(&self, tick: u64) -> Pos {
        match &self.local.intent {
            Some((t, _)) if t.cell_at(self.last_tick.unwrap_or(0)) == Some(self.pos) => t
                .cell_at(tick)
                .or_else(|| t.path.last().copied().filter(|_| tick > t.end_tick()))
                .unwrap_or(self.pos),
            _ => self.pos,
        }
    }

    pub(super) fn publish_intent(&mut self) {
        let Some((track, _)) = &self.local.intent else { return };
        let msg = IntentMsg {
            v: WIRE_VERSION,
            robot: self.settings.id,
            start_tick: track.start_tick,
            path: track.path.iter().copied().map(to_wire_pos).collect(),
            agent: self.settings.zid.clone(),
            priority: self.local.intent_priority.0,
        };
        self.local.intent_sent = Some((track.start_tick, self.last_tick.unwrap_or(0)));
        self.stats.messages_sent += 1;
        let region = self.settings.regions.region_of(self.pos);
        self.out.push(Output::Intent(msg, region));
    }

    /// In fallback: publish the intent the robot follows again every
    /// [`INTENT_REPEAT_TICKS`] ticks, so a lost intent message costs peers and coordinator a
    /// few ticks of waiting (a peer without the intent a state names does not predict the robot
    /// and keeps clear), not the whole intent. Once a tick, every robot in fallback sent n
    /// intents to n peers each tick on top of its states: half the fallback traffic. With
    /// regions on, an intent reaches only the robots around, and a robot that comes near has
    /// not heard it (it went to the region the robot was in): there it goes out every tick.
    pub(super) fn republish_intent(&mut self, tick: u64) {
        let period = if self.settings.regions.enabled() { 1 } else { INTENT_REPEAT_TICKS };
        let current = self
            .local
            .intent
            .as_ref()
            .is_some_and(|(t, _)| t.start_tick > tick || t.cell_at(tick) == Some(self.pos));
        let sent = self.out.iter().any(|o| matches!(o, Output::Intent(..)));
        let due = match (&self.local.intent, self.local.intent_sent) {
            (Some((t, _)), Some((start, at))) => t.start_tick != start || tick >= at + period,
            _ => true,
        };
        if current && !sent && due {
            self.publish_intent();
        }
    }
}
