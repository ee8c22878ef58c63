//! The errands of a lifelong fleet: which robot is on which errand, and the next one to hand
//! out, learned from nothing but the robots' states, so a restarted coordinator picks up where
//! the last one stopped.
//!
//! Ids are deterministic: errand `k` is the `k`-th errand of the task stream (a seeded stream
//! or a `.scen` file's goal column), whoever hands it out. A coordinator hands out nothing
//! until it has heard, since it started, a state of every robot it expects (or a few ticks of
//! them); it then fast-forwards the stream past the highest id any robot names (in `errand` or
//! `errand_done`), so it never hands out an id that a robot took from an earlier coordinator.
//! An errand sent and never taken (its robot turned out to be on another one) goes back to the
//! front of the queue under its own id; one a robot's agent dropped undone (it restarted and
//! forgot it, away from the errand's cell) is sent to that robot again. An id an earlier
//! coordinator sent and no robot took, below one that a robot did take, cannot be known here
//! and is skipped; the run's checker counts such ids.
//!
//! No two robots are sent to one cell at once: an errand whose cell is another robot's goal
//! (its open errand's cell, or where it waits for its next one) or the cell of an errand in
//! flight waits at the front of the queue, under its id, until that cell is free, and the
//! stream's next errand goes out instead. The window planner plans one-shot MAPF, which has
//! no plan for two robots with one goal: LaCAM gives up, and the fleet moves by PIBT's steps.

use qfleet_common::Pos;
use qfleet_common::lifelong::tasks::{Errand, TaskStream};
use qfleet_common::wire::{StateMsg, from_wire_pos};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// An errand sent to a robot and not yet named by its state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sent {
    pub errand: Errand,
    /// The coordinator's tick when it was first sent.
    pub tick: u64,
}

/// What a robot's latest state says about its errands (`cell`: its goal, the errand's cell
/// while it is on one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Known {
    on: Option<u64>,
    done: Option<u64>,
    cell: Pos,
}

/// The coordinator's errand book.
pub struct Errands {
    stream: TaskStream,
    /// Errands sent back (never taken), handed out before the stream's next ones.
    returned: BTreeMap<u64, Errand>,
    /// The stream's next id: every lower one was handed out by this coordinator or an earlier.
    next_id: u64,
    robots: BTreeMap<u32, Known>,
    sent: BTreeMap<u32, Sent>,
    /// Robots heard since this coordinator started.
    heard: BTreeSet<u32>,
    /// The robots' states have been heard and the stream moved past their ids.
    learned: bool,
    /// Errands handed out (first sends), and sends in all.
    pub handed: u64,
    pub sends: u64,
    /// Errands sent that the robot never took and that went back to the queue.
    pub returned_count: u64,
    /// Ids the stream was moved past at start (handed out by an earlier coordinator).
    pub skipped_at_start: u64,
    /// Errands sent again to a robot whose agent dropped them undone (it restarted).
    pub resumed: u64,
    /// Errands held back because another robot was bound for their cell.
    pub deferred: u64,
}

impl Errands {
    pub fn new(stream: TaskStream) -> Self {
        Errands {
            stream,
            returned: BTreeMap::new(),
            next_id: 0,
            robots: BTreeMap::new(),
            sent: BTreeMap::new(),
            heard: BTreeSet::new(),
            learned: false,
            handed: 0,
            sends: 0,
            returned_count: 0,
            skipped_at_start: 0,
            resumed: 0,
            deferred: 0,
        }
    }

    /// Take a robot's state (one the fleet accepted, the newest it has of that robot).
    pub fn observe(&mut self, state: &StateMsg) {
        self.heard.insert(state.robot);
        let known = Known { on: state.errand, done: state.errand_done, cell: from_wire_pos(state.goal) };
        let before = self.robots.insert(state.robot, known);
        if let Some(Known { on: Some(k), cell, .. }) = before
            && known.on.is_none()
            && known.done != Some(k)
            && from_wire_pos(state.pos) != cell
            && !self.sent.contains_key(&state.robot)
        {
            // Its agent restarted and forgot the errand it was on: the same errand again. Not
            // when the robot stands on the errand's cell: it finished it there (an agent
            // finishes an errand on the first tick it stands on its cell), and the state that
            // said so was lost with the process (killed just after, or cut off until then).
            self.resumed += 1;
            self.sent.insert(state.robot, Sent { errand: Errand { id: k, cell }, tick: state.tick });
        }
        let highest = known.on.max(known.done);
        if let Some(h) = highest {
            self.next_id = self.next_id.max(h + 1);
        }
        let Some(sent) = self.sent.get(&state.robot).copied() else { return };
        let id = sent.errand.id;
        if known.on == Some(id) || known.done == Some(id) {
            // Taken (and maybe finished already). Ids do not rise for a robot: a returned or
            // deferred errand goes out after higher ones, so a higher id done says nothing
            // about this one (the robot names the errand it is on, then the one it did last,
            // until it takes its next one, which only this book sends it).
            self.sent.remove(&state.robot);
        } else if known.on.is_some() {
            // The robot is on another errand: ours was never taken; it goes back.
            self.sent.remove(&state.robot);
            self.give_back(sent.errand);
        }
    }

    /// The ids waiting in the queue or sent and not yet taken, in order.
    pub fn held(&self) -> Vec<u64> {
        let held: BTreeSet<u64> =
            self.returned.keys().copied().chain(self.sent.values().map(|s| s.errand.id)).collect();
        held.into_iter().collect()
    }

    fn give_back(&mut self, errand: Errand) {
        if self.robots.values().any(|k| k.on == Some(errand.id) || k.done == Some(errand.id)) {
            return;
        }
        self.returned_count += 1;
        self.returned.insert(errand.id, errand);
    }

    /// Ready to hand out: every expected robot heard since this coordinator started, or
    /// `force` (the fleet runs without some of them). The stream then moves past every id the
    /// robots name.
    pub fn learn(&mut self, expected: &[u32], force: bool) -> bool {
        if self.learned {
            return true;
        }
        if !force && !expected.iter().all(|r| self.heard.contains(r)) {
            return false;
        }
        while self.stream.handed() < self.next_id {
            if self.stream.next().is_none() {
                break;
            }
            self.skipped_at_start += 1;
        }
        self.learned = true;
        true
    }

    /// The errands to send at `tick` to `robots` (active, in id order): a robot with none open
    /// and none in flight gets the next one; with `resend`, one in flight is sent again.
    pub fn due(&mut self, tick: u64, robots: &[u32], resend: bool) -> Vec<(u32, Sent)> {
        if !self.learned {
            return Vec::new();
        }
        let mut out = Vec::new();
        let mut bound = self.bound_cells();
        for &r in robots {
            if let Some(sent) = self.sent.get(&r) {
                if resend {
                    out.push((r, *sent));
                }
                continue;
            }
            let free = self.robots.get(&r).is_some_and(|k| k.on.is_none());
            if !free {
                continue;
            }
            let Some(errand) = self.next_errand(r, &bound, robots.len()) else { break };
            *bound.entry(errand.cell).or_default() += 1;
            let sent = Sent { errand, tick };
            self.handed += 1;
            self.sent.insert(r, sent);
            out.push((r, sent));
        }
        self.sends += out.len() as u64;
        out
    }

    /// How many robots are bound for each cell: their goals (the open errand's cell, or where
    /// they wait for their next) and the cells of errands in flight. Built once per
    /// [`Errands::due`] and kept up as errands go out.
    fn bound_cells(&self) -> HashMap<Pos, u32> {
        let mut bound: HashMap<Pos, u32> = HashMap::new();
        for cell in self.robots.values().map(|k| k.cell).chain(self.sent.values().map(|s| s.errand.cell)) {
            *bound.entry(cell).or_default() += 1;
        }
        bound
    }

    /// The first errand, returned ones first, whose cell no robot but `robot` is bound for
    /// (`bound`, see [`Errands::bound_cells`]; `robot` has no errand in flight); the stream's
    /// errands passed over meanwhile wait in the queue. At most `lookahead` of them are drawn
    /// (`None` then: every cell drawn was taken).
    fn next_errand(&mut self, robot: u32, bound: &HashMap<Pos, u32>, lookahead: usize) -> Option<Errand> {
        let own = self.robots.get(&robot).map(|k| k.cell);
        let taken = |cell: &Pos| bound.get(cell).copied().unwrap_or(0) > u32::from(own == Some(*cell));
        if let Some(&id) = self.returned.iter().find(|(_, e)| !taken(&e.cell)).map(|(id, _)| id) {
            return self.returned.remove(&id);
        }
        for _ in 0..=lookahead {
            let e = self.stream.next()?;
            self.next_id = self.next_id.max(e.id + 1);
            if !taken(&e.cell) {
                return Some(e);
            }
            self.deferred += 1;
            self.returned.insert(e.id, e);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream() -> TaskStream {
        TaskStream::from_cells((0..50).map(|i| Pos::new(i, 0)).collect(), "list")
    }

    /// A state of `robot`, standing on a cell of its own off the stream's cells.
    fn state(robot: u32, on: Option<u64>, done: Option<u64>) -> StateMsg {
        let cell = [robot, 10];
        StateMsg { errand: on, errand_done: done, ..StateMsg::new(robot, 1, cell, cell) }
    }

    fn ids(out: &[(u32, Sent)]) -> Vec<(u32, u64)> {
        out.iter().map(|(r, s)| (*r, s.errand.id)).collect()
    }

    /// A book of the errands on `cells`, robots 0 and 1 heard with none: ready to hand out.
    fn ready_book(cells: Vec<Pos>) -> Errands {
        let mut book = Errands::new(TaskStream::from_cells(cells, "list"));
        book.observe(&state(0, None, None));
        book.observe(&state(1, None, None));
        assert!(book.learn(&[0, 1], false));
        book
    }

    /// An errand on a cell another robot is bound for waits, under its id, until that robot
    /// has left for its next errand; the stream's next one goes out meanwhile.
    #[test]
    fn no_two_robots_are_sent_to_one_cell() {
        let cells = vec![Pos::new(5, 0), Pos::new(5, 0), Pos::new(6, 0), Pos::new(7, 0)];
        let mut book = ready_book(cells);
        let first = book.due(1, &[0, 1], false);
        assert_eq!(ids(&first), vec![(0, 0), (1, 2)], "errand 1 shares errand 0's cell");
        assert_eq!(book.deferred, 1);
        // robot 0 takes errand 0 (its goal is now (5,0)), robot 1 errand 2
        book.observe(&StateMsg { goal: [5, 0], ..state(0, Some(0), None) });
        book.observe(&StateMsg { goal: [6, 0], ..state(1, Some(2), None) });
        // robot 1 is done; errand 1's cell is still robot 0's goal: errand 3 goes out
        book.observe(&StateMsg { goal: [6, 0], ..state(1, None, Some(2)) });
        assert_eq!(ids(&book.due(2, &[0, 1], false)), vec![(1, 3)]);
        book.observe(&StateMsg { goal: [7, 0], ..state(1, Some(3), None) });
        // robot 0 is done at (5,0): errand 1 is its own cell now, so it may have it
        book.observe(&StateMsg { goal: [5, 0], ..state(0, None, Some(0)) });
        assert_eq!(ids(&book.due(3, &[0, 1], false)), vec![(0, 1)]);
    }

    /// A deferred errand goes to a robot after higher ids: the robot's last errand done being
    /// higher does not count it as taken; only a state naming it does.
    #[test]
    fn an_errand_below_the_robots_last_done_is_taken_only_when_named() {
        let cells = vec![Pos::new(5, 0), Pos::new(5, 0), Pos::new(6, 0)];
        let mut book = ready_book(cells);
        assert_eq!(ids(&book.due(1, &[0, 1], false)), vec![(0, 0), (1, 2)], "errand 1 waits");
        book.observe(&StateMsg { goal: [5, 0], ..state(0, Some(0), None) });
        book.observe(&StateMsg { goal: [6, 0], ..state(1, Some(2), None) });
        // robot 0 leaves (5,0) for good, robot 1 finished errand 2: errand 1 goes to robot 1
        book.observe(&StateMsg { goal: [9, 9], ..state(0, Some(0), None) });
        book.observe(&StateMsg { goal: [6, 0], ..state(1, None, Some(2)) });
        assert_eq!(ids(&book.due(2, &[1], false)), vec![(1, 1)]);
        book.observe(&StateMsg { goal: [6, 0], ..state(1, None, Some(2)) });
        assert_eq!(ids(&book.due(3, &[1], true)), vec![(1, 1)], "not taken yet: sent again");
        book.observe(&StateMsg { goal: [5, 0], ..state(1, Some(1), Some(2)) });
        assert!(book.due(4, &[1], true).is_empty(), "named: taken");
        assert_eq!(book.held(), Vec::<u64>::new());
    }

    /// A restarted agent names no errand: the errand it was on goes to it again, unless the
    /// robot stands on that errand's cell (it finished it there; the state saying so was lost).
    #[test]
    fn a_restarted_agent_gets_its_errand_again_unless_it_stands_on_its_cell() {
        let cells = vec![Pos::new(5, 0), Pos::new(6, 0), Pos::new(7, 0)];
        let mut book = ready_book(cells);
        assert_eq!(ids(&book.due(1, &[0, 1], false)), vec![(0, 0), (1, 1)]);
        book.observe(&StateMsg { goal: [5, 0], ..state(0, Some(0), None) });
        book.observe(&StateMsg { goal: [6, 0], ..state(1, Some(1), None) });
        // Both agents restart: robot 0 off its errand's cell, robot 1 on it.
        book.observe(&state(0, None, None));
        book.observe(&StateMsg { pos: [6, 0], goal: [6, 0], ..state(1, None, None) });
        assert_eq!(book.resumed, 1);
        assert_eq!(ids(&book.due(2, &[0, 1], true)), vec![(0, 0), (1, 2)], "robot 1 goes on to the next");
    }

    #[test]
    fn a_free_robot_gets_the_next_errand_and_it_is_resent_until_taken() {
        let mut e = Errands::new(stream());
        e.observe(&state(0, None, None));
        e.observe(&state(1, None, None));
        assert!(!e.learn(&[0, 1, 2], false), "robot 2 not heard yet");
        assert!(e.learn(&[0, 1], false));
        assert_eq!(ids(&e.due(5, &[0, 1], true)), [(0, 0), (1, 1)]);
        assert!(e.due(5, &[0, 1], false).is_empty(), "in flight, sent again only once a tick");
        assert_eq!(ids(&e.due(6, &[0, 1], true)), [(0, 0), (1, 1)], "resent until the states name them");
        e.observe(&state(0, Some(0), None));
        e.observe(&state(1, None, Some(1)));
        assert_eq!(ids(&e.due(7, &[0, 1], true)), [(1, 2)], "robot 1 took and finished 1 at once");
        assert_eq!(e.handed, 3);
    }

    #[test]
    fn a_restarted_coordinator_goes_on_after_the_highest_id_it_hears() {
        let mut e = Errands::new(stream());
        e.observe(&state(0, Some(7), Some(3)));
        e.observe(&state(1, None, Some(9)));
        assert!(e.learn(&[0, 1], false));
        assert_eq!(e.skipped_at_start, 10);
        let out = e.due(40, &[0, 1], true);
        assert_eq!(ids(&out), [(1, 10)]);
        assert_eq!(out[0].1.errand.cell, Pos::new(10, 0), "errand k is the stream's k-th cell");
    }

    #[test]
    fn an_errand_its_robot_never_took_goes_to_the_next_free_robot_under_its_id() {
        let mut e = Errands::new(stream());
        e.observe(&state(0, None, None));
        e.observe(&state(1, Some(5), None));
        e.learn(&[0, 1], false);
        assert_eq!(ids(&e.due(1, &[0, 1], true)), [(0, 6)]);
        // Robot 0 turns out to be on an errand of an earlier coordinator.
        e.observe(&state(0, Some(4), None));
        e.observe(&state(1, None, Some(5)));
        assert_eq!(ids(&e.due(2, &[0, 1], true)), [(1, 6)]);
        assert_eq!(e.returned_count, 1);
    }

    #[test]
    fn a_robot_whose_agent_forgot_its_errand_gets_the_same_errand_again() {
        let mut e = Errands::new(stream());
        let on = |robot, id| StateMsg { errand: Some(id), ..StateMsg::new(robot, 1, [0, 0], [3, 4]) };
        e.observe(&on(0, 2));
        e.observe(&state(1, None, Some(1)));
        e.learn(&[0, 1], false);
        assert_eq!(ids(&e.due(1, &[0, 1], true)), [(1, 3)]);
        e.observe(&state(0, None, None));
        let out = e.due(2, &[0, 1], true);
        assert_eq!(ids(&out), [(0, 2), (1, 3)]);
        assert_eq!((out[0].1.errand.cell, e.resumed), (Pos::new(3, 4), 1));
    }

    #[test]
    fn a_dry_stream_hands_out_nothing_more() {
        let mut e = Errands::new(TaskStream::from_cells(vec![Pos::new(1, 1)], "one"));
        e.observe(&state(0, None, None));
        e.observe(&state(1, None, None));
        e.learn(&[0, 1], false);
        assert_eq!(ids(&e.due(1, &[0, 1], true)), [(0, 0)]);
        e.observe(&state(0, None, Some(0)));
        assert!(e.due(2, &[0, 1], true).is_empty());
    }
}
