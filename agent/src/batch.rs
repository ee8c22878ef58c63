//! The outgoing traffic of a process of many robots: its robots' states and intents gathered
//! for a moment and sent as one [`TrafficMsg`] on `traffic/{zid}`.
//!
//! Zenoh's cost is per message, at the router and at every receiver: 450 robots in nine
//! processes, each state on its own key, made about 5 000 deliveries a tick, and the receiving
//! processes fell seconds behind reading them (their heartbeats sat behind the backlog, and
//! robots fell back with the coordinator at work). The robots of a process tick together, so
//! what they send within [`GATHER`] goes in one message. Each entry keeps the region it would
//! have gone on, and receivers hand it on as if it had come on that key.

use qfleet_common::wire::{Encoding, IntentMsg, Routed, StateMsg, TrafficMsg, WIRE_VERSION};
use qfleet_net::payload::{Publishers, Urgency};
use qfleet_net::regions::Region;
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

/// How long the first message waits for its process's others: the robots' tick steps finish
/// within a millisecond or two of each other; a late one goes in the next batch.
pub const GATHER: Duration = Duration::from_millis(2);

/// Entries in one batch at most, so a batch stays far below the wire's size limit however
/// many robots a process runs.
pub const MAX_ENTRIES: usize = 256;

/// The states and intents waiting for the next batch.
#[derive(Default)]
struct Pending {
    states: Vec<Routed<StateMsg>>,
    intents: Vec<Routed<IntentMsg>>,
}

impl Pending {
    fn is_empty(&self) -> bool {
        self.states.is_empty() && self.intents.is_empty()
    }

    /// The first [`MAX_ENTRIES`] entries (states first), taken out.
    fn split_off_batch(&mut self) -> Pending {
        let states = self.states.len().min(MAX_ENTRIES);
        let intents = self.intents.len().min(MAX_ENTRIES - states);
        Pending {
            states: self.states.drain(..states).collect(),
            intents: self.intents.drain(..intents).collect(),
        }
    }
}

/// What the robots of one process send, gathered into batches by [`Outbox::run`].
#[derive(Default)]
pub struct Outbox {
    pending: Mutex<Pending>,
    wake: tokio::sync::Notify,
}

fn routed<T>(msg: T, region: Option<Region>) -> Routed<T> {
    Routed { region: region.map(|r| [r.rx, r.ry]), msg }
}

impl Outbox {
    /// A state for the next batch; `region` is the key it stands for (`None`: the plain key).
    pub fn state(&self, msg: StateMsg, region: Option<Region>) {
        self.pending.lock().unwrap_or_else(PoisonError::into_inner).states.push(routed(msg, region));
        self.wake.notify_one();
    }

    /// An intent for the next batch, as [`Self::state`].
    pub fn intent(&self, msg: IntentMsg, region: Option<Region>) {
        self.pending.lock().unwrap_or_else(PoisonError::into_inner).intents.push(routed(msg, region));
        self.wake.notify_one();
    }

    /// Everything waiting, as batches of at most [`MAX_ENTRIES`] entries from agent `agent`.
    fn take(&self, agent: &str) -> Vec<TrafficMsg> {
        let mut pending = self.pending.lock().unwrap_or_else(PoisonError::into_inner);
        let mut batches = Vec::new();
        while !pending.is_empty() {
            let Pending { states, intents } = pending.split_off_batch();
            batches.push(TrafficMsg { v: WIRE_VERSION, agent: agent.to_string(), states, intents });
        }
        batches
    }

    /// Send batches on `key` as entries come, until `shutdown` resolves; what is waiting then
    /// goes out last. The batches go at the intents' priority, above the states', since
    /// intents are what peers in fallback move by.
    pub async fn run(
        &self,
        publishers: &Publishers,
        key: &str,
        agent: &str,
        encoding: Encoding,
        shutdown: impl std::future::Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                _ = self.wake.notified() => {}
            }
            tokio::time::sleep(GATHER).await;
            self.send(publishers, key, agent, encoding).await;
        }
        self.send(publishers, key, agent, encoding).await;
    }

    async fn send(&self, publishers: &Publishers, key: &str, agent: &str, encoding: Encoding) {
        for batch in self.take(agent) {
            if let Err(e) = publishers.put(key, &batch, encoding, Urgency::Intent).await {
                tracing::warn!("batched states and intents not sent: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(robot: u32) -> StateMsg {
        StateMsg { agent: "a1".into(), ..crate::io::tests::state(robot) }
    }

    #[test]
    fn entries_keep_their_region_and_batches_stay_bounded() {
        let outbox = Outbox::default();
        assert!(outbox.take("a1").is_empty(), "nothing waiting, nothing sent");
        outbox.state(state(0), Some(Region { rx: 2, ry: 7 }));
        outbox.state(state(1), None);
        let intent = IntentMsg {
            v: WIRE_VERSION,
            robot: 1,
            start_tick: 3,
            path: vec![[1, 2]],
            agent: "a1".into(),
            priority: 4,
        };
        outbox.intent(intent.clone(), Some(Region { rx: 0, ry: 1 }));
        let batches = outbox.take("a1");
        assert_eq!(batches.len(), 1);
        let b = &batches[0];
        assert_eq!(b.agent, "a1");
        assert_eq!((b.states[0].region, b.states[0].msg.robot), (Some([2, 7]), 0));
        assert_eq!((b.states[1].region, b.states[1].msg.robot), (None, 1));
        assert_eq!(b.intents, vec![Routed { region: Some([0, 1]), msg: intent }]);
        assert!(outbox.take("a1").is_empty(), "taken once");

        for robot in 0..(MAX_ENTRIES as u32 * 2 + 5) {
            outbox.state(state(robot), None);
        }
        let sizes: Vec<usize> = outbox.take("a1").iter().map(|b| b.states.len()).collect();
        assert_eq!(sizes, [MAX_ENTRIES, MAX_ENTRIES, 5]);
    }

    #[test]
    fn a_full_batch_still_encodes_within_the_wire_limit() {
        let outbox = Outbox::default();
        for robot in 0..MAX_ENTRIES as u32 {
            outbox.state(state(robot), Some(Region { rx: robot, ry: robot }));
        }
        let batch = outbox.take("a1").remove(0);
        let path = vec![[u32::MAX, u32::MAX]; 64];
        let mut with_intents = batch.clone();
        with_intents.states.truncate(MAX_ENTRIES / 2);
        with_intents.intents = (0..MAX_ENTRIES as u32 / 2)
            .map(|robot| Routed {
                region: None,
                msg: IntentMsg {
                    v: WIRE_VERSION,
                    robot,
                    start_tick: 0,
                    path: path.clone(),
                    agent: "a1".into(),
                    priority: 0,
                },
            })
            .collect();
        for msg in [batch, with_intents] {
            for enc in [Encoding::Bincode, Encoding::Json] {
                let bytes = qfleet_common::wire::encode(&msg, enc);
                assert!(
                    bytes.len() < qfleet_common::wire::MAX_MESSAGE_BYTES,
                    "{enc:?}: {} bytes",
                    bytes.len()
                );
                assert_eq!(qfleet_common::wire::decode::<TrafficMsg>(&bytes, enc).ok(), Some(msg.clone()));
            }
        }
    }
}
