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
    /// A robot's state.
    State,
    /// The coordinator's state relay: the largest message, and a lost one only costs waits.
    Bulk,
}

impl Urgency {
    fn priority(self) -> Priority {
        match self {
            Urgency::Liveness => Priority::InteractiveHigh,
            Urgency::Command => Priority::InteractiveLow,
            Urgency::Intent => Priority::DataHigh,
            Urgency::State => Priority::Data,
            Urgency::Bulk => Priority::DataLow,
        }
    }
}

/// The publishers of one process, declared on a key's first put and kept: states, intents,
/// heartbeats and plans go out every tick on the same few keys, and a declared publisher lets
/// Zenoh resolve the key and its matching once instead of on every put. The keys a process
/// writes are its own robot's, or one per robot of the fleet for the coordinator, so the map
/// stays as small as the fleet.
pub struct Publishers {
    session: zenoh::Session,
    declared: tokio::sync::Mutex<HashMap<String, Publisher<'static>>>,
}

impl Publishers {
    pub fn new(session: zenoh::Session) -> Self {
        Publishers { session, declared: tokio::sync::Mutex::new(HashMap::new()) }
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
        if !declared.contains_key(key) {
            let publisher = self
                .session
                .declare_publisher(key.to_owned())
                .priority(urgency.priority())
                .express(urgency == Urgency::Liveness)
                .await?;
            declared.insert(key.to_owned(), publisher);
        }
        match declared.get(key) {
            Some(publisher) => publisher.put(wire::encode(msg, enc)).encoding(zenoh_encoding(enc)).await,
            None => Ok(()),
        }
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
}
