//! Wire messages exchanged by the fleet and the one codec module that encodes them.
//!
//! [`messages`] owns the message shapes (the JSON shapes documented in the README under
//! "Fleet over Zenoh"); [`codec`] owns how they become bytes: bincode by default, JSON for
//! clients that send `application/json`. Nothing here touches the network, so the codec can be
//! used and tested without Zenoh. [`schema`] derives the JSON Schema of every message from these
//! types (kept in the repo's `schemas/` folder for non-Rust clients).

pub mod codec;
pub mod messages;
pub mod schema;

pub use codec::{Encoding, MAX_MESSAGE_BYTES, WireError, decode, encode};
pub use messages::{
    ErrandMsg, FleetStatesMsg, HeartbeatMsg, IntentMsg, MapMsg, Mode, PlanMsg, Routed, StateMsg, TrafficMsg,
    WIRE_VERSION, WireMessage, from_wire_pos, to_wire_pos,
};
