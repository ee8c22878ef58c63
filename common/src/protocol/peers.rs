//! What both machines know of the fleet's other members, and the two rules they read it by.
//!
//! - **Trust.** A member's message counts only when it names the Zenoh session of one of the
//!   member's live liveliness tokens (and, where the transport reports the sender, comes from
//!   that session): [`Liveness::vouches_for`].
//! - **Where a stopped robot may be.** A robot moves at most one cell a tick, and only until it
//!   stops: once every token of it went, it had stopped by the tick its loss was learnt (plus
//!   one, for clock offsets between members). So from its latest state on it may have moved
//!   only up to that tick ([`Liveness::reach`], [`Liveness::may_move_at`]), whether the
//!   reader knows where it was sent (the coordinator) or only how far it could go (an agent).
//!
//! The coordinator keeps a [`PeerBook`] of every robot; an agent keeps a [`Liveness`] in each
//! of its peers, and one for the coordinators it hears.

use std::collections::{BTreeMap, BTreeSet};

/// One member's liveliness tokens as a machine saw them come and go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Liveness {
    /// The session ids of its live tokens.
    tokens: BTreeSet<String>,
    /// False once every token of it went, until one comes back: it stands where it stopped.
    /// True for a member not heard of yet (known from the scenario, say).
    alive: bool,
    /// The tick (plus one) at which the machine learnt that every token was gone; `None`
    /// while alive, or when the loss came before the machine's clock ran.
    lost_tick: Option<u64>,
    /// The session whose token was the last to go, while lost.
    lost_zid: Option<String>,
}

impl Default for Liveness {
    fn default() -> Self {
        Liveness { tokens: BTreeSet::new(), alive: true, lost_tick: None, lost_zid: None }
    }
}

/// What a token's change did to a member.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Change {
    /// Its last token went: it has stopped.
    Lost,
    /// A token came back after a loss.
    Back,
    /// Neither.
    Same,
}

impl Liveness {
    /// A token of session `zid` appeared or went; `tick` is the machine's running tick, if its
    /// clock runs (the loss is dated one tick later, for the members' clock offsets).
    pub fn set_token(&mut self, zid: &str, alive: bool, tick: Option<u64>) -> Change {
        if alive {
            self.tokens.insert(zid.to_string());
        } else {
            self.tokens.remove(zid);
        }
        let was_alive = self.alive;
        self.alive = !self.tokens.is_empty();
        match (was_alive, self.alive) {
            (true, false) => {
                self.lost_tick = tick.map(|t| t + 1);
                self.lost_zid = Some(zid.to_string());
                Change::Lost
            }
            (false, true) => {
                self.lost_tick = None;
                self.lost_zid = None;
                Change::Back
            }
            _ => Change::Same,
        }
    }

    /// Taken for lost, but a word of it from after the loss shows session `zid` up after all
    /// (the token's removal arrived after its return, as when a partition heals).
    pub fn revive(&mut self, zid: &str) {
        self.tokens.insert(zid.to_string());
        self.alive = true;
        self.lost_tick = None;
        self.lost_zid = None;
    }

    /// The revival rule: a message of session `zid` sent at tick `tick` shows the member up
    /// after all when that very session's token was the last to go and the message is from two
    /// ticks or more after the loss was learnt. A stopped robot sends nothing after it stopped,
    /// and what it sent before is older than the loss; a live one whose token's return was
    /// never heard (the put that re-announces a token after a link's lease ran out can be lost,
    /// or the reader's table of that session's declarations left without it) goes on sending.
    /// Without this it stayed lost for good: refused, planned around, never back. A stranger
    /// that names the lost session can revive it only as it can forge a live robot's state
    /// (the fleet's Zenoh build reports no sender); a secured fleet's access policy keeps
    /// strangers off the fleet's keys.
    pub fn outlived_by(&self, zid: &str, tick: u64) -> bool {
        !self.alive
            && self.lost_zid.as_deref() == Some(zid)
            && self.lost_tick.is_some_and(|lost| tick > lost + 1)
    }

    /// Revive the member as session `zid` if a message of that session from tick `tick`
    /// outlived its loss ([`Liveness::outlived_by`]); whether it did.
    pub fn revive_if_outlived(&mut self, zid: &str, tick: u64) -> bool {
        let outlived = self.outlived_by(zid, tick);
        if outlived {
            self.revive(zid);
        }
        outlived
    }

    /// The trust rule: a message naming session `named`, sent from `source` where the transport
    /// says, is this member's only when `named` holds a live token of it and is the sender.
    pub fn vouches_for(&self, named: &str, source: Option<&str>) -> bool {
        !named.is_empty() && self.tokens.contains(named) && source.is_none_or(|s| s == named)
    }

    /// True when session `zid` holds a live token of it.
    pub fn holds(&self, zid: &str) -> bool {
        self.tokens.contains(zid)
    }

    /// Not lost (a member never heard of is not lost either).
    pub fn alive(&self) -> bool {
        self.alive
    }

    /// At least one token of it is up.
    pub fn has_token(&self) -> bool {
        !self.tokens.is_empty()
    }

    /// The tick (plus one) at which its loss was learnt; `None` while alive, or when the loss
    /// came before the clock ran.
    pub fn lost_tick(&self) -> Option<u64> {
        self.lost_tick
    }

    /// The last tick at which it may still move: the tick it was lost, or none at all.
    fn moving_until(&self) -> u64 {
        self.lost_tick.unwrap_or(u64::MAX)
    }

    /// How many cells a robot seen at tick `seen` may have moved by `tick`: one a tick, none
    /// after it stopped.
    pub fn reach(&self, seen: u64, tick: u64) -> u64 {
        tick.min(self.moving_until()).saturating_sub(seen)
    }

    /// True when a robot seen at tick `seen` may still be moving at tick `t`: from its latest
    /// state on, until it stopped.
    pub fn may_move_at(&self, seen: u64, t: u64) -> bool {
        (seen..=self.moving_until()).contains(&t)
    }
}

/// Every member's [`Liveness`], by robot id.
#[derive(Clone, Debug, Default)]
pub struct PeerBook {
    members: BTreeMap<u32, Liveness>,
}

impl PeerBook {
    /// A token of robot `id`'s session `zid` appeared or went (see [`Liveness::set_token`]).
    pub fn set_token(&mut self, id: u32, zid: &str, alive: bool, tick: Option<u64>) -> Change {
        self.members.entry(id).or_default().set_token(zid, alive, tick)
    }

    /// Robot `id`'s liveliness (a robot never heard of: alive, with no token).
    pub fn get(&self, id: u32) -> Liveness {
        self.members.get(&id).cloned().unwrap_or_default()
    }

    /// The trust rule for a message of robot `id` (see [`Liveness::vouches_for`]).
    pub fn vouches_for(&self, id: u32, named: &str, source: Option<&str>) -> bool {
        self.members.get(&id).is_some_and(|m| m.vouches_for(named, source))
    }

    /// [`Liveness::revive_if_outlived`] for robot `id`.
    pub fn revive_if_outlived(&mut self, id: u32, zid: &str, tick: u64) -> bool {
        self.members.get_mut(&id).is_some_and(|m| m.revive_if_outlived(zid, tick))
    }

    /// At least one token of robot `id` is up.
    pub fn has_token(&self, id: u32) -> bool {
        self.members.get(&id).is_some_and(Liveness::has_token)
    }

    /// The tick (plus one) at which robot `id` was learnt lost, if it is.
    pub fn lost_tick(&self, id: u32) -> Option<u64> {
        self.members.get(&id).and_then(Liveness::lost_tick)
    }

    /// See [`Liveness::reach`].
    pub fn reach(&self, id: u32, seen: u64, tick: u64) -> u64 {
        self.members.get(&id).map_or(tick.saturating_sub(seen), |m| m.reach(seen, tick))
    }

    /// See [`Liveness::may_move_at`].
    pub fn may_move_at(&self, id: u32, seen: u64, t: u64) -> bool {
        self.members.get(&id).is_none_or(|m| m.may_move_at(seen, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_live_token_s_session_vouches_and_only_as_the_sender() {
        let mut book = PeerBook::default();
        assert!(!book.vouches_for(3, "a", None), "no token yet");
        book.set_token(3, "a", true, None);
        assert!(book.vouches_for(3, "a", None));
        assert!(book.vouches_for(3, "a", Some("a")));
        assert!(!book.vouches_for(3, "a", Some("b")), "named a, sent by b");
        assert!(!book.vouches_for(3, "b", None), "b holds no token of 3");
        assert!(!book.vouches_for(4, "a", None), "a holds no token of 4");
        assert!(!book.vouches_for(3, "", None), "an empty name never vouches");
        book.set_token(3, "a", false, Some(7));
        assert!(!book.vouches_for(3, "a", None), "its token went");
    }

    #[test]
    fn only_the_lost_session_s_word_from_past_the_loss_revives_a_member() {
        let mut book = PeerBook::default();
        book.set_token(3, "a", true, Some(1));
        book.set_token(3, "a", false, Some(9));
        assert_eq!(book.lost_tick(3), Some(10));
        assert!(!book.revive_if_outlived(3, "a", 11), "sent a tick after the loss: may be in flight");
        assert!(!book.revive_if_outlived(3, "b", 12), "another session");
        assert!(!book.revive_if_outlived(4, "a", 12), "another robot");
        assert!(book.revive_if_outlived(3, "a", 12));
        assert!(book.vouches_for(3, "a", None) && book.lost_tick(3).is_none());
        assert!(!book.revive_if_outlived(3, "a", 20), "alive: nothing to revive");
        let mut unclocked = PeerBook::default();
        unclocked.set_token(5, "z", true, None);
        unclocked.set_token(5, "z", false, None);
        assert!(!unclocked.revive_if_outlived(5, "z", 1_000), "a loss with no date is never outlived");
    }

    #[test]
    fn the_last_token_going_dates_the_loss_and_a_return_clears_it() {
        let mut live = Liveness::default();
        assert!(live.alive() && !live.has_token(), "known, not heard of: not lost");
        assert_eq!(live.set_token("a", true, Some(1)), Change::Same);
        assert_eq!(live.set_token("b", true, Some(1)), Change::Same);
        assert_eq!(live.set_token("a", false, Some(4)), Change::Same, "b is still up");
        assert_eq!(live.set_token("b", false, Some(5)), Change::Lost);
        assert_eq!((live.alive(), live.lost_tick()), (false, Some(6)));
        assert_eq!(live.set_token("b", false, Some(9)), Change::Same, "lost once, dated once");
        assert_eq!(live.lost_tick(), Some(6));
        assert_eq!(live.set_token("c", true, Some(10)), Change::Back);
        assert_eq!((live.alive(), live.lost_tick()), (true, None));
        let mut undated = Liveness::default();
        undated.set_token("a", true, None);
        assert_eq!(undated.set_token("a", false, None), Change::Lost);
        assert_eq!(undated.lost_tick(), None, "lost before the clock ran");
        undated.revive("a");
        assert!(undated.alive() && undated.vouches_for("a", None));
    }

    #[test]
    fn a_stopped_robot_moved_only_until_it_was_lost() {
        let mut live = Liveness::default();
        live.set_token("a", true, Some(0));
        // Seen at tick 3; alive, it may be anywhere within one cell a tick.
        assert_eq!(live.reach(3, 10), 7);
        assert!(live.may_move_at(3, 100));
        assert!(!live.may_move_at(3, 2), "before its latest state is not its future");
        live.set_token("a", false, Some(5));
        // Lost at tick 6: it moved at most 3 cells, at ticks 3 to 6.
        assert_eq!(live.reach(3, 10), 3);
        assert_eq!(live.reach(3, 4), 1);
        assert!(live.may_move_at(3, 6) && !live.may_move_at(3, 7));
        // Seen after its loss was dated (a late state): it moved no further.
        assert_eq!(live.reach(8, 10), 0);
        // A book answers the same for its members, and for a robot it never heard of as alive.
        let mut book = PeerBook::default();
        book.set_token(1, "a", true, Some(0));
        book.set_token(1, "a", false, Some(5));
        assert_eq!(book.reach(1, 3, 10), 3);
        assert_eq!(book.reach(2, 3, 10), 7);
        assert!(!book.may_move_at(1, 3, 7) && book.may_move_at(2, 3, 7));
    }
}
