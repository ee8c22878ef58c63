//! Who gives way to whom in fallback: every intent carries a priority, and when two intents
//! conflict the lower one re-plans around the higher.
//!
//! The order is PIBT's: the robot that has been away from its goal the longest comes first (ties
//! by the lower robot id), and a robot at its goal comes last. Unlike the age of an intent,
//! which every re-plan resets, this order stays put while robots wait on each other, so the
//! robot at the head of a jam keeps its right of way until it is through instead of handing it
//! round the jam. A robot that re-plans to give way to a higher intent inherits the priority
//! just below that intent's (priority inheritance): the robots in front of it give way to it in
//! turn, so a whole queue backs out of a corridor for the robot at its head, and it never pushes
//! back the robot it gives way to. The priority only settles who
//! plans around whom: whatever it says, a robot enters a cell only when no peer can be in it.

use crate::track::Track;

/// How much an intent counts against its peers' (higher wins).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Priority(pub u64);

/// Robot ids take this many low bits of a robot's rank; higher ids share the lowest rank.
const ID_BITS: u32 = 24;
/// The lowest bits of a priority count the steps of inheritance from the robot whose own rank
/// it is (all ones: its own intent; one less per robot that gave way in between).
const DEPTH_BITS: u32 = 8;

impl Priority {
    /// A robot standing at its goal: every robot that still has somewhere to go comes first.
    pub const AT_GOAL: Priority = Priority(0);
    /// The committed rest of a coordinator window: the coordinator planned it clear of the other
    /// robots' windows, so it never gives way.
    pub const COMMITTED: Priority = Priority(u64::MAX);

    /// A robot away from its goal since tick `since` (the last tick it stood there, or 0 for one
    /// that never did): the earlier, the higher, and on the same tick the lower id.
    pub fn away_since(since: u64, robot: u32) -> Priority {
        let rank_bits = u64::BITS - DEPTH_BITS;
        let since = since.min(u64::MAX >> (ID_BITS + DEPTH_BITS + 1));
        let order = (since << ID_BITS) | u64::from(robot.min((1 << ID_BITS) - 1));
        let rank = (u64::MAX >> DEPTH_BITS) - 1 - order;
        debug_assert!(rank < 1 << rank_bits);
        Priority((rank << DEPTH_BITS) | ((1 << DEPTH_BITS) - 1))
    }

    /// The priority of an intent made to give way to one of `other`: the higher of the robot's
    /// own and the one just below `other`'s, so the robot pushes on whatever `other` pushes and
    /// still gives way to it.
    pub fn inherit(self, other: Priority) -> Priority {
        let depth_left = other.0 & ((1 << DEPTH_BITS) - 1) > 0;
        let below = if depth_left { Priority(other.0 - 1) } else { other };
        self.max(below)
    }
}

/// An intent with what it counts for: whose it is and at which priority.
#[derive(Copy, Clone, Debug)]
pub struct Claim<'a> {
    pub track: &'a Track,
    pub priority: Priority,
    pub robot: u32,
}

/// Who re-plans when two intents conflict: the lower priority, then (an inherited priority is
/// shared) the later intent, then the higher robot id. Both sides evaluate it the same way, so
/// exactly one of two conflicting robots re-plans.
pub fn must_yield(mine: Claim, theirs: Claim) -> bool {
    let rank = |c: &Claim| (std::cmp::Reverse(c.priority), c.track.start_tick, c.robot);
    rank(&mine) > rank(&theirs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claim(track: &Track, priority: Priority, robot: u32) -> Claim<'_> {
        Claim { track, priority, robot }
    }

    #[test]
    fn the_longest_away_comes_first_and_a_robot_at_its_goal_last() {
        assert!(Priority::away_since(3, 9) > Priority::away_since(4, 0));
        assert!(Priority::away_since(3, 1) > Priority::away_since(3, 2));
        assert!(Priority::away_since(u64::MAX, u32::MAX) > Priority::AT_GOAL);
        assert!(Priority::COMMITTED > Priority::away_since(0, 0));
        // Inherited: just below the pusher, above whatever the pusher is above.
        let pusher = Priority::away_since(5, 5);
        let pushed = Priority::AT_GOAL.inherit(pusher);
        assert!(pushed < pusher);
        assert!(pushed > Priority::away_since(5, 6));
        assert!(Priority::AT_GOAL.inherit(pushed) < pushed, "every step of inheritance is one lower");
        assert_eq!(pusher.inherit(Priority::away_since(7, 0)), pusher, "a lower one is not inherited");
    }

    #[test]
    fn yielding_is_antisymmetric() {
        let a = Track { start_tick: 3, path: vec![] };
        let b = Track { start_tick: 3, path: vec![] };
        let p = Priority::away_since(0, 0);
        assert!(must_yield(claim(&a, p, 2), claim(&b, p, 1)));
        assert!(!must_yield(claim(&b, p, 1), claim(&a, p, 2)));
        let late = Track { start_tick: 4, path: vec![] };
        assert!(must_yield(claim(&late, p, 0), claim(&a, p, 5)));
        assert!(!must_yield(claim(&a, p, 5), claim(&late, p, 0)));
        // A higher priority wins whatever the age of the intents.
        let high = Priority::away_since(0, 9);
        let low = Priority::away_since(7, 1);
        assert!(must_yield(claim(&a, low, 1), claim(&late, high, 9)));
        assert!(!must_yield(claim(&late, high, 9), claim(&a, low, 1)));
    }
}
