//! Wire messages on Zenoh samples: which codec a sample uses, and publishing in a given one.
//!
//! A sample whose encoding is `application/json` (or `text/json`) carries JSON; anything else
//! is read as bincode, the default between qfleet processes, which are tagged
//! `application/octet-stream`.

use qfleet_common::wire::{self, Encoding, WireError, WireMessage};
use zenoh::bytes::Encoding as ZEncoding;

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
