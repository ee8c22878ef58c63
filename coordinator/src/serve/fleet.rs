//! Fleet membership: which robots exist, where they are, whether they are alive, what they run.
//!
//! Built only from what agents publish (states, intents, liveliness tokens), so a restarted
//! coordinator rebuilds it from scratch. A state or intent counts only when it names a live
//! liveliness token of its robot (`alive/robot/{id}/{zid}`), which ties it to the agent that
//! holds the token (the trust rule of [`qfleet_common::protocol::peers`], as the agents keep
//! it). It also predicts where each robot will be at a future tick, which is what
//! the next window is planned from. Times are [`Duration`]s on the machine's clock.

use qfleet_common::distance::DistanceCache;
use qfleet_common::grid::{Grid, Pos};
use qfleet_common::protocol::{Liveness, PeerBook};
use qfleet_common::wire::{Encoding, IntentMsg, Mode, StateMsg, from_wire_pos};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::time::Duration;

/// A window plan published to one robot.
#[derive(Clone, Debug)]
pub struct SentPlan {
    pub start_tick: u64,
    pub path: Vec<Pos>,
    /// Sent while the robot was in fallback: it may take the plan at its start tick or, read
    /// late, a tick later (see [`Robot::may_be_rejoining`]). Set by [`RobotBook::record_plan`].
    pub rejoin: bool,
}

impl SentPlan {
    pub fn new(start_tick: u64, path: Vec<Pos>) -> Self {
        SentPlan { start_tick, path, rejoin: false }
    }

    /// The first tick after the plan's end as a robot that took it a tick late follows it.
    fn end_if_late(&self) -> u64 {
        self.start_tick + self.path.len().saturating_sub(1) as u64 + 1
    }

    /// The plan's cell at `tick`, if the plan covers it.
    pub fn cell_at(&self, tick: u64) -> Option<Pos> {
        let i = usize::try_from(tick.checked_sub(self.start_tick)?).ok()?;
        self.path.get(i).copied()
    }
}

/// What the coordinator knows about one robot.
#[derive(Clone, Debug)]
pub struct Robot {
    pub id: u32,
    pub pos: Pos,
    pub goal: Pos,
    /// Tick of the latest state.
    pub tick: u64,
    pub mode: Mode,
    /// The encoding its states come in, used for everything sent to it.
    pub encoding: Encoding,
    pub last_seen: Duration,
    /// Latest intent published in fallback: `(start_tick, path)`.
    pub intent: Option<(u64, Vec<Pos>)>,
    /// The start tick of the intent its latest state says it follows (`None`: none, it waits).
    pub intent_start: Option<u64>,
    /// The last plans sent to it in this epoch, oldest first.
    pub plans: VecDeque<SentPlan>,
    /// Its latest state as it sent it, relayed to the fleet ([`RobotBook::relayed_states`]).
    pub last_state: StateMsg,
}

impl Robot {
    /// The cell the robot should be in at `tick` according to the plans sent to it.
    fn planned_cell(&self, tick: u64) -> Option<Pos> {
        self.plans.iter().rev().find_map(|p| p.cell_at(tick))
    }

    /// The intent starting at `start` is the one the robot follows: its latest state names it,
    /// or it was made after that state. (An intent that was lost leaves an older one here,
    /// which the robot no longer follows.)
    fn follows_intent(&self, start: u64) -> bool {
        self.intent_start == Some(start) || start > self.tick
    }

    /// Every cell the robot may be on from its latest state on, if it moves by nothing but what
    /// it was sent or announced (a stopped robot may have moved after its last state arrived,
    /// until it noticed it was cut off): its cell, the cells of the plans sent to it and of its
    /// fallback intent from the tick of its latest state on, until it stopped (`live`: see
    /// [`Liveness::may_move_at`]).
    pub fn possible_cells(&self, live: &Liveness) -> Vec<Pos> {
        let mut cells = vec![self.pos];
        let span = |start: u64, path: &[Pos]| -> Vec<Pos> {
            (0..path.len() as u64)
                .filter(|i| live.may_move_at(self.tick, start + i))
                .filter_map(|i| path.get(i as usize).copied())
                .collect()
        };
        for plan in &self.plans {
            cells.extend(span(plan.start_tick, &plan.path));
        }
        if self.mode == Mode::Fallback
            && let Some((start, path)) = &self.intent
        {
            cells.extend(span(*start, path));
        }
        cells.sort();
        cells.dedup();
        cells
    }

    /// Its latest fallback intent keeps it on its cell, and its latest state follows it (an
    /// agent in fallback holds so once the coordinator talks again).
    pub fn holds(&self) -> bool {
        self.intent
            .as_ref()
            .is_some_and(|(start, path)| self.follows_intent(*start) && path.iter().all(|c| *c == self.pos))
    }

    /// On a plan sent to it in fallback, or maybe on it, in a way its latest state does not
    /// tell. An agent in fallback takes a plan at its start tick or, read late during that
    /// tick, from the next one on, shifted by one (its state of the next tick then says
    /// `centralized`). So a robot whose latest state in fallback is of the plan's start tick
    /// or earlier may be on the plan or holding, and one whose state says it took the plan may
    /// be on it a tick behind the plan's own timing until the plan has ended. Planning the next
    /// window from either guess alone let two robots take one cell: one on its rejoin plan, the
    /// other on the next window's plan, made with the first one predicted holding (or, taken
    /// late, off its plan and so holding).
    pub fn may_be_rejoining(&self, tick: u64) -> bool {
        self.plans.iter().filter(|p| p.rejoin).any(|p| match self.mode {
            Mode::Fallback => self.tick <= p.start_tick && p.end_if_late() >= tick,
            Mode::Centralized | Mode::Arrived => self.tick < p.end_if_late(),
        })
    }

    /// Where the robot will be at `tick` (>= its latest state's tick).
    ///
    /// On track with our plans: the plan's cell. In fallback with an intent: the intent's cell
    /// (its last cell once it ends, where it waits). Otherwise it is not following anything and
    /// waits where it is.
    pub fn predicted(&self, tick: u64) -> Pos {
        if self.mode != Mode::Fallback && self.planned_cell(self.tick) == Some(self.pos) {
            if let Some(p) = self.planned_cell(tick) {
                return p;
            }
            if let Some(last) = self.plans.back().and_then(|p| p.path.last()) {
                return *last;
            }
        }
        if self.mode == Mode::Fallback
            && let Some((start, path)) = &self.intent
            && *start <= tick
            && self.follows_intent(*start)
        {
            let i = usize::try_from(tick - start).unwrap_or(usize::MAX).min(path.len().saturating_sub(1));
            if let Some(p) = path.get(i) {
                return *p;
            }
        }
        self.pos
    }
}

/// Why an incoming message was not taken.
#[derive(Debug, PartialEq, Eq)]
pub enum Rejected {
    /// The id is not one of the fleet's robots.
    UnknownRobot(u32),
    /// The message is well-formed but makes no sense on this map.
    Inconsistent(String),
    /// The message names no live liveliness token of its robot.
    Untrusted(u32),
}

/// All robots the coordinator knows, by id.
pub struct RobotBook {
    robots: BTreeMap<u32, Robot>,
    /// Ids allowed to join (the scenario's robots).
    allowed: HashSet<u32>,
    /// Every robot's liveliness tokens, and when it was lost.
    book: PeerBook,
    /// A robot with no state for this long counts as stopped.
    stale_after: Duration,
}

impl RobotBook {
    pub fn new(allowed: impl IntoIterator<Item = u32>, stale_after: Duration) -> Self {
        RobotBook {
            robots: BTreeMap::new(),
            allowed: allowed.into_iter().collect(),
            book: PeerBook::default(),
            stale_after,
        }
    }

    /// Take a robot's state; a new robot joins the fleet.
    pub fn observe_state(
        &mut self,
        msg: &StateMsg,
        encoding: Encoding,
        now: Duration,
        grid: &Grid,
        distances: &DistanceCache,
    ) -> Result<bool, Rejected> {
        if !self.allowed.contains(&msg.robot) {
            return Err(Rejected::UnknownRobot(msg.robot));
        }
        if !self.holds_token(msg.robot, &msg.agent) {
            return Err(Rejected::Untrusted(msg.robot));
        }
        let (pos, goal) = (from_wire_pos(msg.pos), from_wire_pos(msg.goal));
        if !grid.is_free(pos) || !grid.is_free(goal) {
            return Err(Rejected::Inconsistent(format!(
                "robot {}: pos {pos} or goal {goal} is outside the map or blocked",
                msg.robot
            )));
        }
        if distances.to_goal(grid, goal).distance(grid.index(pos)).is_none() {
            return Err(Rejected::Inconsistent(format!(
                "robot {}: goal {goal} unreachable from {pos}",
                msg.robot
            )));
        }
        let joined = !self.robots.contains_key(&msg.robot);
        let robot = self.robots.entry(msg.robot).or_insert_with(|| Robot {
            id: msg.robot,
            pos,
            goal,
            tick: msg.tick,
            mode: msg.mode,
            encoding,
            last_seen: now,
            intent: None,
            intent_start: msg.intent_start,
            plans: VecDeque::new(),
            last_state: msg.clone(),
        });
        if msg.tick >= robot.tick || joined {
            robot.pos = pos;
            robot.goal = goal;
            robot.tick = msg.tick;
            robot.mode = msg.mode;
            robot.intent_start = msg.intent_start;
            robot.last_state = msg.clone();
        }
        robot.encoding = encoding;
        robot.last_seen = now;
        Ok(joined)
    }

    /// Take a robot's fallback intent.
    pub fn observe_intent(&mut self, msg: &IntentMsg, grid: &Grid) -> Result<(), Rejected> {
        if !self.allowed.contains(&msg.robot) {
            return Err(Rejected::UnknownRobot(msg.robot));
        }
        if !self.holds_token(msg.robot, &msg.agent) {
            return Err(Rejected::Untrusted(msg.robot));
        }
        let path: Vec<Pos> = msg.path.iter().copied().map(from_wire_pos).collect();
        if path.is_empty()
            || path.iter().any(|p| !grid.is_free(*p))
            || path.windows(2).any(|w| !w[0].is_step_to(w[1]))
        {
            return Err(Rejected::Inconsistent(format!("robot {}: intent is not a legal path", msg.robot)));
        }
        if let Some(robot) = self.robots.get_mut(&msg.robot) {
            robot.intent = Some((msg.start_tick, path));
        }
        Ok(())
    }

    /// A robot's liveliness token (of session `zid`) appeared or went away; `tick` is the
    /// coordinator's running tick, if its clock runs (its last token gone, the robot had
    /// stopped by the tick after: [`Robot::possible_cells`]).
    pub fn set_token(&mut self, id: u32, zid: &str, alive: bool, tick: Option<u64>) -> Result<(), Rejected> {
        if !self.allowed.contains(&id) {
            return Err(Rejected::UnknownRobot(id));
        }
        self.book.set_token(id, zid, alive, tick);
        Ok(())
    }

    /// Robot `id`'s state of session `zid` and tick `tick` came after its token was learnt
    /// gone: revived if it outlived the loss (the revival rule, [`PeerBook::revive_if_outlived`]);
    /// whether it was.
    pub fn revive_if_outlived(&mut self, id: u32, zid: &str, tick: u64) -> bool {
        self.allowed.contains(&id) && self.book.revive_if_outlived(id, zid, tick)
    }

    /// True when `zid` holds a live token of robot `id`.
    pub fn holds_token(&self, id: u32, zid: &str) -> bool {
        self.book.vouches_for(id, zid, None)
    }

    /// Every cell `robot` may be on (see [`Robot::possible_cells`]).
    pub fn possible_cells(&self, robot: &Robot) -> Vec<Pos> {
        robot.possible_cells(&self.book.get(robot.id))
    }

    /// True when the robot's agent is running: a token of it is up and it talks.
    pub fn is_active(&self, robot: &Robot, now: Duration) -> bool {
        self.book.has_token(robot.id) && now.saturating_sub(robot.last_seen) <= self.stale_after
    }

    pub fn get(&self, id: u32) -> Option<&Robot> {
        self.robots.get(&id)
    }

    /// Where every active robot will be at `tick`, by id: [`Robot::predicted`], tick by tick
    /// from its latest state, except that a robot predicted to enter a cell some other robot
    /// stands on at the tick before waits where it is from then on. Its agent never enters such
    /// a cell (that robot may not leave it) and, off its plan's timing, follows the plan no
    /// more: so a robot planned in behind a late one stays, and its next window must start it
    /// there. Stopped robots stand where they were seen last; a robot whose latest state is
    /// of a later tick than the one a step starts from blocks nobody at that step (where it
    /// was then is not known, and a wrong wait predicted from its later cell would start every
    /// window of a robot whose states come late at a cell it is not on).
    pub fn predicted_at(&self, tick: u64, now: Duration) -> BTreeMap<u32, Pos> {
        let robots: Vec<&Robot> = self.robots.values().collect();
        let active: Vec<bool> = robots.iter().map(|r| self.is_active(r, now)).collect();
        let mut cells: Vec<Pos> = robots.iter().map(|r| r.pos).collect();
        let mut waiting = vec![false; robots.len()];
        let oldest = robots.iter().zip(&active).filter(|(_, a)| **a).map(|(r, _)| r.tick).min();
        for t in oldest.map_or(tick, |o| o + 1)..=tick {
            // Where each robot stood at `t - 1`, as far as that is known: a robot seen last
            // at a later tick may have been anywhere then (it blocks no one), and one that
            // stopped stands where it was seen.
            let occupied: HashMap<Pos, usize> = cells
                .iter()
                .enumerate()
                .filter(|&(i, _)| robots[i].tick < t || !active[i])
                .map(|(i, &c)| (c, i))
                .collect();
            for (i, r) in robots.iter().enumerate() {
                if !active[i] || waiting[i] || r.tick >= t {
                    continue;
                }
                let next = r.predicted(t);
                if next != cells[i] && occupied.get(&next).is_some_and(|&o| o != i) {
                    waiting[i] = true;
                } else {
                    cells[i] = next;
                }
            }
        }
        robots.iter().zip(cells).zip(active).filter(|(_, a)| *a).map(|((r, c), _)| (r.id, c)).collect()
    }

    /// Active robots, by id.
    pub fn active(&self, now: Duration) -> impl Iterator<Item = &Robot> {
        self.robots.values().filter(move |r| self.is_active(r, now))
    }

    /// The latest state of every robot still holding a token, for the relay: a robot whose
    /// tokens are gone is left out, so the relay never vouches for where a lost robot stopped.
    pub fn relayed_states(&self) -> Vec<StateMsg> {
        self.robots
            .values()
            .filter(|r| self.holds_token(r.id, &r.last_state.agent))
            .map(|r| r.last_state.clone())
            .collect()
    }

    /// Robots whose agent died or went silent: obstacles at their last cell.
    pub fn stopped(&self, now: Duration) -> impl Iterator<Item = &Robot> {
        self.robots.values().filter(move |r| !self.is_active(r, now))
    }

    /// Remember the plan sent to a robot (the last three are kept, as many as an agent keeps:
    /// enough to check it is on track and to know where it may have gone when it stops).
    pub fn record_plan(&mut self, id: u32, plan: SentPlan) {
        if let Some(robot) = self.robots.get_mut(&id) {
            let rejoin = robot.mode == Mode::Fallback;
            robot.plans.push_back(SentPlan { rejoin, ..plan });
            while robot.plans.len() > 3 {
                robot.plans.pop_front();
            }
        }
    }

    /// Forget every plan sent (a new epoch starts: only states and intents count).
    pub fn forget_plans(&mut self) {
        for robot in self.robots.values_mut() {
            robot.plans.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::{WIRE_VERSION, to_wire_pos};

    fn state(id: u32, tick: u64, pos: Pos, mode: Mode) -> StateMsg {
        StateMsg {
            v: WIRE_VERSION,
            robot: id,
            tick,
            pos: to_wire_pos(pos),
            goal: [3, 3],
            mode,
            plan_window: None,
            agent: "z".into(),
            intent_start: None,
            errand: None,
            errand_done: None,
        }
    }

    #[test]
    fn unknown_ids_and_bad_cells_are_rejected() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0, 1], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        let bad =
            f.observe_state(&state(7, 0, Pos::new(0, 0), Mode::Centralized), Encoding::Json, now, &grid, &d);
        assert_eq!(bad, Err(Rejected::UnknownRobot(7)));
        let off =
            f.observe_state(&state(0, 0, Pos::new(9, 0), Mode::Centralized), Encoding::Json, now, &grid, &d);
        assert!(matches!(off, Err(Rejected::Inconsistent(_))));
        assert_eq!(
            f.observe_state(&state(0, 0, Pos::new(0, 0), Mode::Centralized), Encoding::Json, now, &grid, &d),
            Ok(true)
        );
        assert_eq!(f.get(0).map(|r| r.encoding), Some(Encoding::Json));
    }

    #[test]
    fn prediction_follows_plans_intents_or_waits() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        f.observe_state(&state(0, 5, Pos::new(0, 0), Mode::Centralized), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        assert_eq!(f.get(0).unwrap().predicted(8), Pos::new(0, 0), "no plan: waits");
        let path = vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)];
        f.record_plan(0, SentPlan::new(5, path));
        assert_eq!(f.get(0).unwrap().predicted(6), Pos::new(1, 0));
        assert_eq!(f.get(0).unwrap().predicted(9), Pos::new(2, 0), "waits at the plan's end");
        // Off track (it did not move at tick 6): predicted to stay.
        f.observe_state(&state(0, 6, Pos::new(0, 0), Mode::Centralized), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        assert_eq!(f.get(0).unwrap().predicted(7), Pos::new(0, 0));
        // Fallback with an intent (the state names it).
        let following = StateMsg { intent_start: Some(7), ..state(0, 7, Pos::new(0, 1), Mode::Fallback) };
        f.observe_state(&following, Encoding::Bincode, now, &grid, &d).unwrap();
        let intent = IntentMsg {
            v: 1,
            robot: 0,
            start_tick: 7,
            path: vec![[0, 1], [0, 2], [1, 2]],
            agent: "z".into(),
            priority: 0,
        };
        f.observe_intent(&intent, &grid).unwrap();
        assert_eq!(f.get(0).unwrap().predicted(8), Pos::new(0, 2));
        assert_eq!(f.get(0).unwrap().predicted(20), Pos::new(1, 2));
        // A later state that names no intent (it waits, or the intent it follows was lost):
        // the old intent no longer predicts it.
        f.observe_state(&state(0, 8, Pos::new(0, 1), Mode::Fallback), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        assert_eq!(f.get(0).unwrap().predicted(9), Pos::new(0, 1));
    }

    #[test]
    fn a_robot_planned_in_behind_a_late_one_is_predicted_to_wait() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0, 1], Duration::from_secs(1));
        let now = Duration::from_secs(100);
        let p = |x| Pos::new(x, 0);
        for id in [0, 1] {
            f.set_token(id, "z", true, None).unwrap();
            f.observe_state(&state(id, 4, p(id), Mode::Centralized), Encoding::Bincode, now, &grid, &d)
                .unwrap();
        }
        // Robot 1 should leave (1,0) at tick 5 and robot 0 enter it at tick 6.
        f.record_plan(0, SentPlan::new(4, vec![p(0), p(0), p(1)]));
        f.record_plan(1, SentPlan::new(4, vec![p(1), p(2), p(3)]));
        f.observe_state(&state(0, 5, p(0), Mode::Centralized), Encoding::Bincode, now, &grid, &d).unwrap();
        f.observe_state(&state(1, 5, p(2), Mode::Centralized), Encoding::Bincode, now, &grid, &d).unwrap();
        let on_time = f.predicted_at(6, now);
        assert_eq!((on_time[&0], on_time[&1]), (p(1), p(3)));
        // Robot 1 was late: it is still on (1,0) at tick 5, so robot 0 waits too.
        f.observe_state(&state(1, 5, p(1), Mode::Centralized), Encoding::Bincode, now, &grid, &d).unwrap();
        let late = f.predicted_at(6, now);
        assert_eq!((late[&0], late[&1]), (p(0), p(1)));
        // Two ticks ahead: robot 0 is planned into (1,0) at tick 7 right behind robot 1, so it
        // waits then, off its plan's timing, and still stands on (0,0) at tick 8.
        f.record_plan(0, SentPlan::new(6, vec![p(0), p(1), p(2)]));
        f.record_plan(1, SentPlan::new(6, vec![p(1), p(2), p(3)]));
        f.observe_state(&state(0, 6, p(0), Mode::Centralized), Encoding::Bincode, now, &grid, &d).unwrap();
        f.observe_state(&state(1, 6, p(1), Mode::Centralized), Encoding::Bincode, now, &grid, &d).unwrap();
        let ahead = f.predicted_at(8, now);
        assert_eq!(ahead[&0], p(0), "robot 0 waits behind robot 1 at tick 7 and stays");
        assert_eq!(ahead[&1], p(3));
    }

    #[test]
    fn a_robot_in_fallback_may_be_on_a_plan_sent_to_it_until_a_later_state_says_no() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        let fallback = |tick| state(0, tick, Pos::new(0, 0), Mode::Fallback);
        f.observe_state(&fallback(5), Encoding::Bincode, now, &grid, &d).unwrap();
        assert!(!f.get(0).unwrap().may_be_rejoining(8), "nothing sent: it holds");
        // A rejoin plan for ticks 7..=9 is sent.
        let path = vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)];
        f.record_plan(0, SentPlan::new(7, path));
        let robot = f.get(0).unwrap();
        assert!(robot.may_be_rejoining(8) && robot.may_be_rejoining(10), "taken late, it ends at 10");
        assert!(!robot.may_be_rejoining(11));
        assert!(f.possible_cells(robot).contains(&Pos::new(2, 0)));
        // Its state of tick 8, still in fallback: it did not take the plan.
        f.observe_state(&fallback(8), Encoding::Bincode, now, &grid, &d).unwrap();
        assert!(!f.get(0).unwrap().may_be_rejoining(9));
    }

    /// Read late, a rejoin plan is followed a tick behind its own timing: the robot's state
    /// says it took the plan but stands a cell short of it, which reads as off its plan (so
    /// holding) while it goes on. Until a state of the plan's late end, it may be anywhere on it.
    #[test]
    fn a_rejoin_plan_taken_a_tick_late_keeps_the_robot_uncertain_until_the_plan_has_ended() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        let at = |tick, x| state(0, tick, Pos::new(x, 0), Mode::Centralized);
        f.observe_state(&state(0, 6, Pos::new(0, 0), Mode::Fallback), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        f.record_plan(0, SentPlan::new(7, vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)]));
        // Taken late: at tick 8 it is on the plan's cell of tick 7.
        f.observe_state(&at(8, 0), Encoding::Bincode, now, &grid, &d).unwrap();
        let robot = f.get(0).unwrap();
        assert_eq!(robot.predicted(9), Pos::new(0, 0), "off its plan by the plan's timing");
        assert!(robot.may_be_rejoining(9), "but it may go on");
        assert!(f.possible_cells(robot).contains(&Pos::new(2, 0)));
        f.observe_state(&at(9, 1), Encoding::Bincode, now, &grid, &d).unwrap();
        assert!(f.get(0).unwrap().may_be_rejoining(10));
        f.observe_state(&at(10, 2), Encoding::Bincode, now, &grid, &d).unwrap();
        assert!(!f.get(0).unwrap().may_be_rejoining(11), "its state of the late end says where it is");
        // A plan sent while it follows the coordinator is no rejoin plan.
        f.record_plan(0, SentPlan::new(11, vec![Pos::new(2, 0), Pos::new(3, 0)]));
        f.observe_state(&at(11, 2), Encoding::Bincode, now, &grid, &d).unwrap();
        assert!(!f.get(0).unwrap().may_be_rejoining(12));
    }

    #[test]
    fn a_stopped_robot_may_be_anywhere_on_what_it_was_sent() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        f.observe_state(&state(0, 5, Pos::new(0, 0), Mode::Centralized), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        let path = vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)];
        f.record_plan(0, SentPlan::new(4, vec![Pos::new(0, 1), Pos::new(0, 0)]));
        f.record_plan(0, SentPlan::new(5, path));
        let cells = f.possible_cells(f.get(0).unwrap());
        assert_eq!(cells, [Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)], "not the cell before its state");
        // Its token went during tick 5: by tick 6 it had stopped, at most one cell on.
        f.set_token(0, "z", false, Some(5)).unwrap();
        assert_eq!(f.possible_cells(f.get(0).unwrap()), [Pos::new(0, 0), Pos::new(1, 0)]);
        f.set_token(0, "z", true, Some(8)).unwrap();
        assert_eq!(f.possible_cells(f.get(0).unwrap()), cells, "back, it may be anywhere again");
    }

    #[test]
    fn a_state_without_its_robots_token_is_untrusted() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        let now = Duration::from_secs(100);
        let s = state(0, 0, Pos::new(0, 0), Mode::Centralized);
        assert_eq!(f.observe_state(&s, Encoding::Json, now, &grid, &d), Err(Rejected::Untrusted(0)));
        f.set_token(0, "other", true, None).unwrap();
        assert_eq!(f.observe_state(&s, Encoding::Json, now, &grid, &d), Err(Rejected::Untrusted(0)));
        f.set_token(0, "z", true, None).unwrap();
        assert_eq!(f.observe_state(&s, Encoding::Json, now, &grid, &d), Ok(true));
    }

    #[test]
    fn a_dead_token_stops_a_robot() {
        let grid = Grid::open(4, 4);
        let d = DistanceCache::new();
        let mut f = RobotBook::new([0], Duration::from_secs(1));
        f.set_token(0, "z", true, None).unwrap();
        let now = Duration::from_secs(100);
        f.observe_state(&state(0, 0, Pos::new(0, 0), Mode::Centralized), Encoding::Bincode, now, &grid, &d)
            .unwrap();
        assert_eq!(f.active(now).count(), 1);
        f.set_token(0, "z", false, None).unwrap();
        assert_eq!(f.active(now).count(), 0);
        assert_eq!(f.stopped(now).count(), 1);
        f.set_token(0, "z", true, None).unwrap();
        assert_eq!(f.active(now).count(), 1);
    }
}
