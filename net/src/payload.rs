//! Wire messages on Zenoh samples: which codec a sample uses, and publishing in a given one
//! (once, or through declared publishers for the keys a process writes every tick).
//!
//! A sample whose encoding is `application/json` (or `text/json`) carries JSON; anything else
//! is read as bincode, the default between qfleet processes, which are tagged
//! `application/octet-stream`.

use qfleet_common::wire::{self, Encoding, WireError, WireMessage};
use std::collections::HashMap;
use zenoh::bytes::Encoding as ZEncoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::Priority;

/// The wire encoding a Zenoh encoding announces.
pub fn wire_encoding(z: &ZEncoding) -> Encoding {
    if *z == ZEncoding::APPLICATION_JSON || *z == ZEncoding::TEXT_JSON {
        Encoding::Json
    } else {
        Encoding::Bincode
    }
}

/// The Zenoh encoding to tag a payload of this wire encoding with.
pub fn zenoh_encoding(e: Encoding) -> ZEncoding {
    match e {
        Encoding::Json => ZEncoding::APPLICATION_JSON,
        Encoding::Bincode => ZEncoding::APPLICATION_OCTET_STREAM,
    }
}

/// Decode a sample's payload as `T`, returning the message and the encoding it came in.
pub fn decode_sample<T: WireMessage>(sample: &zenoh::sample::Sample) -> Result<(T, Encoding), WireError> {
    let enc = wire_encoding(sample.encoding());
    let bytes = sample.payload().to_bytes();
    wire::decode::<T>(&bytes, enc).map(|m| (m, enc))
}

/// Publish `msg` on `key` in encoding `enc`.
pub async fn put<T: WireMessage>(
    session: &zenoh::Session,
    key: &str,
    msg: &T,
    enc: Encoding,
) -> zenoh::Result<()> {
    session.put(key, wire::encode(msg, enc)).encoding(zenoh_encoding(enc)).await
}

/// How urgent a key's messages are. Zenoh queues each priority apart on every link and sends
/// the higher ones first, so a heartbeat is not held up, or dropped with a full queue, behind a
/// backlog of states or relays on a link to a slow (starved) process.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Urgency {
    /// The coordinator's heartbeat: what agents judge its silence by (sent at once, unbatched).
    Liveness,
    /// A coordinator's plan.
    Command,
    /// A fallback intent: what peers in fallback may move by.
    Intent,
    /// A robot's state, and the coordinator's relay of them all. The relay went at the lowest
    /// priority once (the largest message, a lost one only costs waits); behind the states it
    /// reached a 450-robot fleet two or three ticks late, and robots whose last relay was that
    /// old beaconed to the whole fleet on the plain key, which made the queues longer still.
    State,
}

impl Urgency {
    fn priority(self) -> Priority {
        match self {
            Urgency::Liveness => Priority::InteractiveHigh,
            Urgency::Command => Priority::InteractiveLow,
            Urgency::Intent => Priority::DataHigh,
            Urgency::State => Priority::Data,
        }
    }
}

/// The publishers of one process, declared on a key's first put and kept while the key is in
/// use: states, intents, heartbeats and plans go out every tick on the same few keys, and a
/// declared publisher lets Zenoh resolve the key and its matching once instead of on every put.
///
/// A robot's region keys change as it moves, so publishers that are never used again are
/// undeclared ([`RecentKeys`]). Kept for good, they would grow with the distance a process's
/// robots travel (a state and an intent key for every region passed), each declaration a
/// subscriber interest at the router.
pub struct Publishers {
    session: zenoh::Session,
    declared: tokio::sync::Mutex<RecentKeys<Publisher<'static>>>,
}

impl Publishers {
    pub fn new(session: zenoh::Session) -> Self {
        Publishers { session, declared: tokio::sync::Mutex::new(RecentKeys::default()) }
    }

    /// Publish `msg` on `key` in encoding `enc` through the key's declared publisher, which is
    /// declared with `urgency`'s priority on first use (one key, one urgency).
    pub async fn put<T: WireMessage>(
        &self,
        key: &str,
        msg: &T,
        enc: Encoding,
        urgency: Urgency,
    ) -> zenoh::Result<()> {
        let mut declared = self.declared.lock().await;
        if declared.touch(key).is_none() {
            let publisher = self
                .session
                .declare_publisher(key.to_owned())
                .priority(urgency.priority())
                .express(urgency == Urgency::Liveness)
                .await?;
            declared.insert(key, publisher);
        }
        match declared.get(key) {
            Some(publisher) => publisher.put(wire::encode(msg, enc)).encoding(zenoh_encoding(enc)).await,
            None => Ok(()),
        }
    }
}

/// Puts between two sweeps of [`RecentKeys`], at least. Small, because every declared
/// publisher is an interest at the router, and the router checks each subscriber that any
/// session declares (a robot's area moving on by a region) against every interest of every
/// session. At 256 a one-robot agent, which puts once or twice a tick, kept the publishers of
/// the regions of its last hundred ticks or more, and those checks were about a tenth of the
/// router's CPU in a 100-process run.
const MIN_SWEEP_PUTS: u64 = 16;

/// Values by key, each dropped once a whole sweep interval passed without its key being used.
/// A sweep comes every `max(MIN_SWEEP_PUTS, 2 * len)` uses, so a key used once a tick stays,
/// and the map holds about the keys of the last few ticks however long the process runs.
pub struct RecentKeys<V> {
    entries: HashMap<String, (V, u64)>,
    uses: u64,
    last_sweep: u64,
    next_sweep: u64,
}

impl<V> Default for RecentKeys<V> {
    fn default() -> Self {
        RecentKeys { entries: HashMap::new(), uses: 0, last_sweep: 0, next_sweep: MIN_SWEEP_PUTS }
    }
}

impl<V> RecentKeys<V> {
    /// The value of `key`, marked used; a due sweep runs first.
    pub fn touch(&mut self, key: &str) -> Option<&V> {
        self.uses += 1;
        if self.uses >= self.next_sweep {
            let since = self.last_sweep;
            self.entries.retain(|k, (_, used)| *used > since || k == key);
            self.last_sweep = self.uses;
            self.next_sweep = self.uses + MIN_SWEEP_PUTS.max(2 * self.entries.len() as u64);
        }
        let uses = self.uses;
        self.entries.get_mut(key).map(|(value, used)| {
            *used = uses;
            &*value
        })
    }

    /// The value of `key`, not counted as a use.
    pub fn get(&self, key: &str) -> Option<&V> {
        self.entries.get(key).map(|(value, _)| value)
    }

    pub fn insert(&mut self, key: &str, value: V) {
        self.entries.insert(key.to_owned(), (value, self.uses));
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodings_map_both_ways() {
        for e in [Encoding::Json, Encoding::Bincode] {
            assert_eq!(wire_encoding(&zenoh_encoding(e)), e);
        }
        assert_eq!(wire_encoding(&ZEncoding::TEXT_JSON), Encoding::Json);
        assert_eq!(wire_encoding(&ZEncoding::ZENOH_BYTES), Encoding::Bincode);
    }

    /// A robot walking through regions: its old region keys go, the keys used every round stay.
    #[test]
    fn keys_out_of_use_are_dropped_and_keys_in_use_kept() {
        let mut keys = RecentKeys::default();
        let mut declared = 0;
        for round in 0..2_000u32 {
            for key in ["heartbeat".to_string(), format!("robot/1/state/{}", round / 10)] {
                if keys.touch(&key).is_none() {
                    keys.insert(&key, round);
                    declared += 1;
                }
            }
            assert!(keys.touch("heartbeat").is_some(), "round {round}: a key used every round stays");
            assert!(keys.len() <= 3 * MIN_SWEEP_PUTS as usize, "round {round}: {} keys kept", keys.len());
        }
        assert_eq!(declared, 1 + 200, "each key declared once while in use");
        assert!(keys.len() < 100, "{} keys kept of 201 used", keys.len());
        assert_eq!(keys.touch("heartbeat"), Some(&0));
    }
}
