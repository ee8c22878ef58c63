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

    /// Publish `msg` on `key` in encoding `enc` through the key's declared publisher.
    pub async fn put<T: WireMessage>(&self, key: &str, msg: &T, enc: Encoding) -> zenoh::Result<()> {
        let mut declared = self.declared.lock().await;
        if !declared.contains_key(key) {
            let publisher = self.session.declare_publisher(key.to_owned()).await?;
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
