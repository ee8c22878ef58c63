//! Every message the simulator delivers goes through the fleet's real codec
//! ([`qfleet_common::wire`]): encoded once where it is published, decoded for its receivers,
//! in the seed's encoding (bincode, or JSON as a non-Rust client sends it). A message that
//! does not come back as it went is a codec bug, reported as a violation; what the receivers
//! get is what was decoded, so a codec that drops or mangles a field shows in the run too.

use qfleet_common::wire::{self, Encoding, WireMessage};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::fmt::Debug;

/// The encoding a seed's fleet speaks: JSON for a quarter of the seeds, drawn from a generator
/// of its own.
pub fn random_encoding(seed: u64) -> Encoding {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x636f_6465_6373_2121);
    if rng.random_bool(0.25) { Encoding::Json } else { Encoding::Bincode }
}

/// `msg` encoded and decoded again: the decoded message, or why it did not survive the trip.
pub fn round_trip<T: WireMessage + PartialEq + Debug>(msg: &T, encoding: Encoding) -> Result<T, String> {
    let bytes = wire::encode(msg, encoding);
    let back: T = wire::decode(&bytes, encoding)
        .map_err(|e| format!("a {} of {} bytes ({encoding:?}) did not decode: {e}", T::KIND, bytes.len()))?;
    if &back != msg {
        return Err(format!("a {} came back changed ({encoding:?}): sent {msg:?}, got {back:?}", T::KIND));
    }
    Ok(back)
}

/// `payload` through the codec (see [`round_trip`]); inputs that carry no message pass as
/// they are.
pub(crate) fn through_wire(payload: crate::Payload, encoding: Encoding) -> Result<crate::Payload, String> {
    use crate::Payload;
    use qfleet_agent::machine::Input as A;
    use qfleet_coordinator::machine::Input as C;
    use std::sync::Arc;
    Ok(match payload {
        Payload::Agent(input) => Payload::Agent(match input {
            A::Plan { msg, source } => A::Plan { msg: round_trip(&msg, encoding)?, source },
            A::Heartbeat { msg, source } => A::Heartbeat { msg: round_trip(&msg, encoding)?, source },
            A::Errand { msg, source } => A::Errand { msg: round_trip(&msg, encoding)?, source },
            A::PeerState { msg, source } => A::PeerState { msg: round_trip(&msg, encoding)?, source },
            A::PeerIntent { msg, source } => A::PeerIntent { msg: round_trip(&msg, encoding)?, source },
            A::RelayedStates { msg, source } => {
                A::RelayedStates { msg: Arc::new(round_trip(msg.as_ref(), encoding)?), source }
            }
            other => other,
        }),
        Payload::Coordinator(input) => Payload::Coordinator(match input {
            C::State { msg, source, .. } => C::State { msg: round_trip(&msg, encoding)?, encoding, source },
            C::Intent { msg, source } => C::Intent { msg: round_trip(&msg, encoding)?, source },
            other => other,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use qfleet_common::wire::{HeartbeatMsg, StateMsg, WIRE_VERSION};

    #[test]
    fn messages_survive_both_encodings() {
        let state = StateMsg::new(3, 17, [1, 2], [4, 5]);
        for enc in [Encoding::Bincode, Encoding::Json] {
            assert_eq!(round_trip(&state, enc).as_ref(), Ok(&state));
        }
        let hb = HeartbeatMsg { v: WIRE_VERSION, tick: 9, epoch: 1, robots: 2, coordinator: "c1".into() };
        assert_eq!(round_trip(&hb, Encoding::Json), Ok(hb));
        let encodings: Vec<Encoding> = (0..40).map(random_encoding).collect();
        assert!(encodings.contains(&Encoding::Json) && encodings.contains(&Encoding::Bincode));
    }
}
