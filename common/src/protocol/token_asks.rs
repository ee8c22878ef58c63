//! When a machine asks the network again for a member's live liveliness tokens.
//!
//! Token events are not a reliable stream: when a node is frozen or cut off, the others see its
//! link lease expire and its tokens go, and when it comes back the put that re-announces them
//! can be missed (seen with Zenoh peers after a coordinator was stopped and resumed: one robot's
//! token never came back, so its every state was refused as untrusted and it stayed in
//! fallback for good). A machine that keeps hearing a member whose messages name a session it
//! holds no token of therefore asks the network which tokens of that member are live (a
//! liveliness query, answered by the nodes that hold them) instead of waiting for an event that
//! may never come. It asks at most once per interval a member, so a flood of forged messages
//! costs one query an interval, not one a message.

use std::collections::HashMap;
use std::time::Duration;

/// Whose tokens to ask for.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum TokenOwner {
    /// Any coordinator's (`alive/coordinator/*`).
    Coordinator,
    /// Robot `id`'s (`alive/robot/{id}/*`).
    Robot(u32),
}

/// The last time each member's tokens were asked for.
#[derive(Clone, Debug)]
pub struct TokenAsks {
    interval: Duration,
    last: HashMap<TokenOwner, Duration>,
}

impl TokenAsks {
    /// Ask about a member at most once per `interval`.
    pub fn new(interval: Duration) -> Self {
        Self { interval, last: HashMap::new() }
    }

    /// A message of `owner` naming no token held here came at `now`: whether to ask the network
    /// for its tokens now (and, if so, noted as asked).
    pub fn due(&mut self, owner: TokenOwner, now: Duration) -> bool {
        match self.last.get(&owner) {
            Some(&at) if now.saturating_sub(at) < self.interval => false,
            _ => {
                self.last.insert(owner, now);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_member_is_asked_about_at_most_once_an_interval() {
        let ms = Duration::from_millis;
        let mut asks = TokenAsks::new(ms(300));
        assert!(asks.due(TokenOwner::Robot(3), ms(1000)));
        assert!(!asks.due(TokenOwner::Robot(3), ms(1299)), "within the interval");
        assert!(asks.due(TokenOwner::Robot(4), ms(1299)), "another member has its own interval");
        assert!(asks.due(TokenOwner::Coordinator, ms(1299)));
        assert!(asks.due(TokenOwner::Robot(3), ms(1300)), "the interval passed");
        assert!(!asks.due(TokenOwner::Robot(3), ms(1400)));
    }
}
