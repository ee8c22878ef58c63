//! Liveliness puts lost when a link comes back. Zenoh's liveliness is reliable on a live link,
//! but when a node was cut off long enough for its links' leases to run out, the put that
//! re-announces its tokens once the link is back can be lost, or the peer's table of the
//! node's declarations can be left without them (seen with Zenoh peers after a coordinator
//! was stopped and resumed). Modelled here on a partition's heal: the coordinator may not
//! learn that the healed robot's token is back, and a liveliness query to it finds none. Only
//! a coordinator that was linked to the robot when it was cut off can miss its return: one
//! that started since has no stale state of the robot's session to go wrong.
//! The coordinator must find its way back by itself: the robot's states of the same session
//! from past the loss revive it (`Liveness::outlived_by`).

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::HashSet;

/// The share of heals that lose the robot's put to a coordinator.
const LOSS_SHARE: f64 = 0.3;

/// Which coordinators lack which robots' tokens, and the generator that decides a heal's losses
/// (a generator of its own, so the seed's other draws stay as they were).
#[derive(Clone, Debug)]
pub struct LostTokens {
    rng: Option<Xoshiro256PlusPlus>,
    /// (coordinator slot, robot index) pairs whose token put was lost.
    lost: HashSet<(usize, usize)>,
    /// (coordinator slot, robot index) pairs cut off from each other since the robot's
    /// partition began.
    cut: HashSet<(usize, usize)>,
}

impl LostTokens {
    /// No put is ever lost.
    pub fn off() -> Self {
        LostTokens { rng: None, lost: HashSet::new(), cut: HashSet::new() }
    }

    /// Seed `seed`'s losses.
    pub fn random(seed: u64) -> Self {
        let rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7_0CE7_10C7);
        LostTokens { rng: Some(rng), lost: HashSet::new(), cut: HashSet::new() }
    }

    /// Robot `robot` is cut off from the running coordinator `coordinator`.
    pub fn cut_off(&mut self, coordinator: usize, robot: usize) {
        self.cut.insert((coordinator, robot));
    }

    /// Robot `robot`'s link healed: whether coordinator `coordinator` misses its token's put
    /// (only one that was linked to it when it was cut off can).
    pub fn heal_loses(&mut self, coordinator: usize, robot: usize) -> bool {
        if !self.cut.remove(&(coordinator, robot)) {
            return false;
        }
        let Some(rng) = self.rng.as_mut() else { return false };
        let lost = rng.random_bool(LOSS_SHARE);
        if lost {
            self.lost.insert((coordinator, robot));
        }
        lost
    }

    /// Whether coordinator `coordinator`'s table lacks robot `robot`'s live token.
    pub fn is_lost(&self, coordinator: usize, robot: usize) -> bool {
        self.lost.contains(&(coordinator, robot))
    }

    /// Robot `robot`'s agent opened a new session: every coordinator learns of its token.
    pub fn new_session(&mut self, robot: usize) {
        self.lost.retain(|&(_, r)| r != robot);
    }

    /// Coordinator `coordinator` started anew: it reads every token from scratch.
    pub fn restarted(&mut self, coordinator: usize) {
        self.lost.retain(|&(c, _)| c != coordinator);
        self.cut.retain(|&(c, _)| c != coordinator);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_put_stays_lost_until_a_new_session_or_a_coordinator_restart() {
        let mut off = LostTokens::off();
        assert!((0..100).all(|_| {
            off.cut_off(0, 1);
            !off.heal_loses(0, 1)
        }));
        let mut t = LostTokens::random(7);
        assert!(!t.heal_loses(0, 1), "never cut off from it");
        let losses = (0..1000)
            .filter(|_| {
                t.cut_off(0, 1);
                t.heal_loses(0, 1)
            })
            .count();
        assert!((200..400).contains(&losses), "{losses} of 1000 heals lost the put");
        assert!(t.is_lost(0, 1) && !t.is_lost(1, 1) && !t.is_lost(0, 2));
        t.new_session(1);
        assert!(!t.is_lost(0, 1));
        while !{
            t.cut_off(1, 2);
            t.heal_loses(1, 2)
        } {}
        t.restarted(0);
        assert!(t.is_lost(1, 2), "only the restarted coordinator's losses go");
        t.restarted(1);
        assert!(!t.is_lost(1, 2));
    }
}
