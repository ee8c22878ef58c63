//! The agent's event loop: the robot's ticks, the coordinator watch, fallback and rejoin.
//!
//! At every tick boundary the robot takes one step along what it follows (the coordinator's
//! plan, or its intent in fallback), or waits, and publishes its state. The coordinator counts
//! as silent when its liveliness token goes away or no heartbeat came for `--silence-ms`; from
//! that moment the state says `fallback`, the rest of the committed window is published as the
//! robot's intent and followed, and then the robot plans locally among its peers' intents.
//! A plan from the coordinator (same or newer epoch) that starts where the robot will be is
//! taken at its start tick, which ends the fallback.

use crate::fallback::{PeerView, must_yield, plan_intent};
use crate::io::Event;
use crate::stats::Stats;
use crate::track::Track;
use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::planner::PlannerConfig;
use qfleet_common::wire::{
    Encoding, IntentMsg, Mode, PlanMsg, StateMsg, WIRE_VERSION, from_wire_pos, to_wire_pos,
};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Clock;
use qfleet_net::payload::put;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedReceiver;
use zenoh::Session;

/// Fixed settings of one agent.
pub struct Settings {
    pub id: u32,
    pub start: Pos,
    pub goal: Pos,
    /// The robot appears (publishes states) from this tick on.
    pub start_time: u64,
    pub tick: Duration,
    pub silence: Duration,
    pub encoding: Encoding,
    pub clock_origin_ms: Option<u64>,
}

/// What the agent knows about a peer.
#[derive(Clone, Debug)]
struct Peer {
    pos: Pos,
    mode: Mode,
    intent: Option<Track>,
    /// False once its liveliness token is gone: it stays where it stopped.
    alive: bool,
}

pub struct Agent {
    session: Session,
    keys: FleetKeys,
    settings: Settings,
    grid: Arc<Grid>,
    distances: DistanceCache,
    /// The map with stopped peers walled in (and its distances), for the last set of them.
    walled: Option<(Vec<Pos>, Grid, DistanceCache)>,
    cfg: PlannerConfig,
    pos: Pos,
    clock: Option<Clock>,
    /// The clock came from `--clock-origin-ms`, not from a coordinator.
    clock_from_origin: bool,
    last_tick: Option<u64>,
    in_fallback: bool,
    published_mode: Option<Mode>,
    epoch: Option<u64>,
    /// Plans of the current epoch: `(window, track)`, oldest first.
    plans: Vec<(u64, Track)>,
    window: Option<u64>,
    /// The intent followed in fallback, and whether it is the committed rest of a window.
    intent: Option<(Track, bool)>,
    /// A coordinator plan waiting for its start tick to end the fallback.
    pending: Option<(u64, Track)>,
    peers: BTreeMap<u32, Peer>,
    coordinator_token: Option<bool>,
    last_heartbeat: Option<Instant>,
    last_idle_state: Option<Instant>,
    pub stats: Stats,
}

impl Agent {
    pub fn new(
        session: Session,
        keys: FleetKeys,
        settings: Settings,
        grid: Arc<Grid>,
        cfg: PlannerConfig,
    ) -> Self {
        let clock = settings.clock_origin_ms.map(|ms| Clock::from_unix_origin(ms, settings.tick));
        let stats = Stats { robot: settings.id, ..Stats::default() };
        Agent {
            session,
            keys,
            pos: settings.start,
            settings,
            grid,
            distances: DistanceCache::new(),
            walled: None,
            cfg,
            clock_from_origin: clock.is_some(),
            clock,
            last_tick: None,
            in_fallback: false,
            published_mode: None,
            epoch: None,
            plans: Vec::new(),
            window: None,
            intent: None,
            pending: None,
            peers: BTreeMap::new(),
            coordinator_token: None,
            last_heartbeat: None,
            last_idle_state: None,
            stats,
        }
    }

    /// Run until `shutdown` resolves.
    pub async fn run(
        &mut self,
        mut events: UnboundedReceiver<Event>,
        shutdown: impl std::future::Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        loop {
            let wake = self.next_wake(Instant::now());
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                event = events.recv() => match event {
                    Some(event) => self.on_event(event).await,
                    None => break,
                },
                _ = tokio::time::sleep_until(wake.into()) => {}
            }
            self.step().await;
        }
        self.stats.final_tick = self.last_tick;
        self.stats.final_pos = Some(to_wire_pos(self.pos));
        self.stats.arrived = self.pos == self.settings.goal;
    }

    fn next_wake(&self, now: Instant) -> Instant {
        let idle = now + self.settings.tick / 4;
        let mut wake = idle;
        if let Some(clock) = &self.clock {
            let next_tick = self.last_tick.map_or(0, |t| t + 1);
            wake = wake.min(clock.start_of(next_tick).max(now));
        }
        if !self.in_fallback
            && let Some(hb) = self.last_heartbeat
        {
            wake = wake.min((hb + self.settings.silence).max(now));
        }
        wake
    }

    fn coordinator_silent(&self, now: Instant) -> bool {
        if self.coordinator_token == Some(false) {
            return true;
        }
        match (self.last_heartbeat, &self.clock) {
            (Some(hb), _) => now.saturating_duration_since(hb) > self.settings.silence,
            (None, Some(clock)) if self.clock_from_origin => {
                now.saturating_duration_since(clock.start_of(0)) > self.settings.silence
                    && clock.tick_at(now).is_some()
            }
            _ => false,
        }
    }

    async fn step(&mut self) {
        let now = Instant::now();
        if !self.in_fallback && self.coordinator_silent(now) {
            self.enter_fallback().await;
        }
        let Some(clock) = self.clock else {
            self.idle_state(now).await;
            return;
        };
        let Some(tick) = clock.tick_at(now) else {
            self.idle_state(now).await;
            return;
        };
        if self.last_tick.is_none_or(|t| tick > t) {
            self.on_tick(tick).await;
        }
    }

    /// Before the clock runs: announce the robot once a tick so the coordinator can see it.
    async fn idle_state(&mut self, now: Instant) {
        if self.settings.start_time > 0 {
            return;
        }
        if self.last_idle_state.is_some_and(|t| now.saturating_duration_since(t) < self.settings.tick) {
            return;
        }
        self.last_idle_state = Some(now);
        self.publish_state(0).await;
    }

    fn mode(&self) -> Mode {
        if self.in_fallback {
            Mode::Fallback
        } else if self.pos == self.settings.goal {
            Mode::Arrived
        } else {
            Mode::Centralized
        }
    }

    async fn publish_state(&mut self, tick: u64) {
        let mode = self.mode();
        let msg = StateMsg {
            v: WIRE_VERSION,
            robot: self.settings.id,
            tick,
            pos: to_wire_pos(self.pos),
            goal: to_wire_pos(self.settings.goal),
            mode,
            plan_window: self.window,
        };
        self.published_mode = Some(mode);
        match put(&self.session, &self.keys.state(self.settings.id), &msg, self.settings.encoding).await {
            Ok(()) => self.stats.messages_sent += 1,
            Err(e) => tracing::warn!("state not sent: {e}"),
        }
    }

    /// Publish the state again at once when the mode changed within a tick.
    async fn publish_mode_change(&mut self) {
        if self.published_mode != Some(self.mode()) && self.appeared() {
            self.publish_state(self.last_tick.unwrap_or(0)).await;
        }
    }

    fn appeared(&self) -> bool {
        self.settings.start_time == 0 || self.last_tick.is_some_and(|t| t >= self.settings.start_time)
    }

    async fn publish_intent(&mut self) {
        let Some((track, _)) = &self.intent else { return };
        let msg = IntentMsg {
            v: WIRE_VERSION,
            robot: self.settings.id,
            start_tick: track.start_tick,
            path: track.path.iter().copied().map(to_wire_pos).collect(),
        };
        match put(&self.session, &self.keys.intent(self.settings.id), &msg, self.settings.encoding).await {
            Ok(()) => self.stats.messages_sent += 1,
            Err(e) => tracing::warn!("intent not sent: {e}"),
        }
    }

    /// One tick: step, count, publish, then keep the fallback intent going.
    async fn on_tick(&mut self, tick: u64) {
        self.last_tick = Some(tick);
        let covered = self.take_step(tick);
        if !self.appeared() {
            return;
        }
        self.stats.ticks += 1;
        if !covered && self.pos != self.settings.goal && tick > self.settings.start_time {
            self.stats.stalls += 1;
        }
        if self.in_fallback {
            self.stats.ticks_in_fallback += 1;
        }
        self.publish_state(tick).await;
        if self.in_fallback {
            self.keep_intent(tick).await;
            self.rejoin_at_goal(tick).await;
        }
    }

    /// Move for `tick` along whatever the robot follows; true when something covered the move.
    fn take_step(&mut self, tick: u64) -> bool {
        if !self.in_fallback {
            let next = self.plans.iter().rev().find_map(|(w, t)| t.step(tick, self.pos).map(|c| (*w, c)));
            if let Some((window, cell)) = next {
                self.pos = cell;
                self.window = Some(window);
                return true;
            }
            return false;
        }
        let mut covered = false;
        if let Some((track, _)) = &self.intent
            && let Some(cell) = track.step(tick, self.pos)
        {
            self.pos = cell;
            covered = true;
        }
        if let Some((window, plan)) = self.pending.clone() {
            if plan.start_tick == tick && plan.path.first() == Some(&self.pos) {
                tracing::info!(tick, window, "coordinator plan taken: back to centralized");
                self.in_fallback = false;
                self.plans = vec![(window, plan)];
                self.window = Some(window);
                self.intent = None;
                self.pending = None;
                self.stats.rejoins += 1;
                covered = true;
            } else if plan.start_tick <= tick {
                self.pending = None;
                self.stats.plans_ignored += 1;
            }
        }
        covered
    }

    /// The coordinator went silent: report fallback, publish the committed rest as intent.
    async fn enter_fallback(&mut self) {
        self.in_fallback = true;
        self.stats.fallback_entries += 1;
        let tick = self.last_tick.unwrap_or(0);
        tracing::warn!(tick, "coordinator silent: fallback");
        self.intent = self.committed_rest(tick).map(|t| (t, true));
        self.plans.clear();
        self.pending = None;
        self.publish_mode_change().await;
        if self.intent.is_some() {
            self.publish_intent().await;
        } else if self.last_tick.is_some() && self.appeared() && self.pos != self.settings.goal {
            // Nothing committed is left: plan at once, so the next tick is not a stall.
            self.replan(tick).await;
        }
    }

    /// The rest of the coordinator's plans from `tick`, chained, if the robot is on them.
    fn committed_rest(&self, tick: u64) -> Option<Track> {
        let mut plans: Vec<&Track> = self.plans.iter().map(|(_, t)| t).collect();
        plans.sort_by_key(|t| t.start_tick);
        let first = plans.iter().position(|t| t.cell_at(tick) == Some(self.pos) && t.end_tick() > tick)?;
        let mut rest = plans[first].rest_from(tick);
        for next in &plans[first + 1..] {
            if next.start_tick == rest.end_tick() && next.path.first() == rest.path.last() {
                rest.path.extend(next.path.iter().skip(1));
            }
        }
        (rest.path.len() > 1).then_some(rest)
    }

    fn peer_views(&self) -> Vec<PeerView> {
        self.peers
            .values()
            .map(|p| PeerView { pos: p.pos, intent: p.intent.clone().filter(|_| p.mode == Mode::Fallback) })
            .collect()
    }

    /// In fallback: plan a new local intent when the current one has run out.
    async fn keep_intent(&mut self, tick: u64) {
        if self.pending.is_some() {
            return;
        }
        let running = self.intent.as_ref().is_some_and(|(t, _)| t.end_tick() > tick);
        if running {
            return;
        }
        self.intent = None;
        if self.pos != self.settings.goal {
            self.replan(tick).await;
        }
    }

    /// The map to plan on: stopped peers become walls so the distances guide round them,
    /// unless that cuts the robot off from its goal.
    fn refresh_walls(&mut self) {
        let mut dead: Vec<Pos> =
            self.peers.values().filter(|p| !p.alive && p.pos != self.pos).map(|p| p.pos).collect();
        dead.sort();
        dead.dedup();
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

    fn planning_map(&self) -> (&Grid, &DistanceCache) {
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

    async fn replan(&mut self, tick: u64) {
        self.window = None;
        let peers = self.peer_views();
        self.refresh_walls();
        let (grid, distances) = self.planning_map();
        match plan_intent(grid, distances, self.pos, self.settings.goal, &peers, tick, &self.cfg) {
            Ok(track) => {
                self.stats.local_plans += 1;
                self.intent = Some((track, false));
                self.publish_intent().await;
            }
            Err(e) => {
                self.stats.local_plan_failures += 1;
                self.intent = None;
                tracing::debug!(tick, "no local plan, waiting: {e}");
            }
        }
    }

    /// In fallback at the goal with nothing left to do while the coordinator talks again: the
    /// coordinator does not plan for robots that are all home, so switch back by ourselves.
    async fn rejoin_at_goal(&mut self, tick: u64) {
        let idle = self.intent.as_ref().is_none_or(|(t, _)| t.end_tick() <= tick);
        let talking = self.last_heartbeat.is_some_and(|hb| hb.elapsed() < self.settings.tick * 2)
            && self.coordinator_token != Some(false);
        if self.pos == self.settings.goal && idle && self.pending.is_none() && talking {
            self.in_fallback = false;
            self.intent = None;
            self.stats.rejoins += 1;
            tracing::info!(tick, "at goal and the coordinator is back: centralized");
            self.publish_mode_change().await;
        }
    }

    async fn on_event(&mut self, event: Event) {
        match event {
            Event::Plan(msg) => self.on_plan(msg),
            Event::Heartbeat(hb, at) => {
                if self.epoch.is_some_and(|e| hb.epoch < e) {
                    return;
                }
                if self.new_epoch(hb.epoch) && self.in_fallback {
                    self.publish_intent().await;
                }
                self.last_heartbeat = Some(at);
                let origin = Clock::origin_from(at, hb.tick, self.settings.tick);
                match &mut self.clock {
                    Some(clock) => clock.observe(origin),
                    None => self.clock = Some(Clock::new(origin, self.settings.tick)),
                }
                self.clock_from_origin = false;
            }
            Event::Coordinator(alive) => {
                self.coordinator_token = Some(alive);
                if alive && self.in_fallback {
                    // A (new) coordinator predicts robots in fallback from their intents.
                    self.publish_intent().await;
                }
            }
            Event::PeerState(s) => {
                let peer = self.peers.entry(s.robot).or_insert(Peer {
                    pos: from_wire_pos(s.pos),
                    mode: s.mode,
                    intent: None,
                    alive: true,
                });
                peer.pos = from_wire_pos(s.pos);
                peer.mode = s.mode;
                if s.mode != Mode::Fallback {
                    peer.intent = None;
                }
            }
            Event::PeerIntent(i) => self.on_peer_intent(i).await,
            Event::PeerToken(id, alive) => {
                if let Some(peer) = self.peers.get_mut(&id) {
                    peer.alive = alive;
                    if !alive {
                        peer.intent = None;
                    }
                }
            }
            Event::Dropped { key, reason } => {
                self.stats.messages_dropped += 1;
                tracing::warn!("dropped a message on {key}: {reason}");
            }
        }
    }

    /// A newer epoch: plans of older ones no longer count.
    /// True when `epoch` is newer than any seen so far.
    fn new_epoch(&mut self, epoch: u64) -> bool {
        if self.epoch.is_none_or(|e| epoch > e) {
            if self.epoch.is_some() {
                tracing::info!(epoch, "new coordinator epoch");
            }
            self.epoch = Some(epoch);
            self.plans.clear();
            return true;
        }
        false
    }

    fn on_plan(&mut self, msg: PlanMsg) {
        if self.epoch.is_some_and(|e| msg.epoch < e) {
            self.stats.plans_ignored += 1;
            return;
        }
        let path: Vec<Pos> = msg.path.iter().copied().map(from_wire_pos).collect();
        let legal = !path.is_empty()
            && path.iter().all(|p| self.grid.is_free(*p))
            && path.windows(2).all(|w| w[0].is_step_to(w[1]));
        if !legal {
            self.stats.messages_dropped += 1;
            tracing::warn!(window = msg.window, "dropped a plan that is not a legal path");
            return;
        }
        let _ = self.new_epoch(msg.epoch);
        let track = Track { start_tick: msg.start_tick, path };
        if !self.in_fallback {
            self.plans.retain(|(w, _)| *w != msg.window);
            self.plans.push((msg.window, track));
            if self.plans.len() > 3 {
                self.plans.remove(0);
            }
            return;
        }
        // In fallback: a plan is taken only if it starts where the robot will be.
        let now = self.last_tick.unwrap_or(0);
        let expected = self.expected_cell(track.start_tick);
        if track.start_tick >= now && track.path.first() == Some(&expected) {
            self.pending = Some((msg.window, track));
        } else {
            self.stats.plans_ignored += 1;
            tracing::debug!(
                window = msg.window,
                "plan does not start where the robot will be; staying in fallback"
            );
        }
    }

    /// Where the robot will be at `tick` following its intent (waiting at its end).
    fn expected_cell(&self, tick: u64) -> Pos {
        match &self.intent {
            Some((t, _)) => t
                .cell_at(tick)
                .or_else(|| t.path.last().copied().filter(|_| tick > t.end_tick()))
                .unwrap_or(self.pos),
            None => self.pos,
        }
    }

    async fn on_peer_intent(&mut self, msg: IntentMsg) {
        let theirs =
            Track { start_tick: msg.start_tick, path: msg.path.iter().copied().map(from_wire_pos).collect() };
        let peer = self.peers.entry(msg.robot).or_insert(Peer {
            pos: theirs.path.first().copied().unwrap_or(Pos::new(0, 0)),
            mode: Mode::Fallback,
            intent: None,
            alive: true,
        });
        peer.mode = Mode::Fallback;
        peer.intent = Some(theirs.clone());
        let Some(tick) = self.last_tick else { return };
        if !self.in_fallback || self.pending.is_some() {
            return;
        }
        if let Some((mine, committed)) = &self.intent
            && !committed
            && mine.conflicts_with(&theirs, tick)
            && must_yield(mine, self.settings.id, &theirs, msg.robot)
        {
            tracing::debug!(tick, peer = msg.robot, "intent conflicts with a peer's: re-planning");
            self.replan(tick).await;
        }
    }
}
