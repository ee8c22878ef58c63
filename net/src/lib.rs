//! qfleet-net: the Zenoh plumbing every qfleet process shares.
//!
//! [`config`] builds a session configuration (the embedded loopback default, or a user's
//! JSON5 file for `zenohd` deployments), [`keys`] names every key expression of a fleet ([`regions`]
//! the region grid that partitions robot states by place), and
//! [`payload`] puts wire messages on samples and takes them off again, choosing bincode or JSON
//! from the sample's encoding. The message types and codec themselves live in
//! `qfleet_common::wire`; nothing here plans or simulates. [`clock`] is the fleet's tick clock and [`process`]
//! the log set-up and shutdown signal every binary uses. [`credentials`] creates a fleet's
//! certificates and policy, and [`secure`] turns a session into a secured fleet member (mutual TLS,
//! access control). [`impair`] injects a seeded delay, jitter and loss into what a process receives.
//! [`liveliness`] asks the network which tokens are live, for a token event a machine missed.

pub mod clock;
pub mod config;
pub mod credentials;
pub mod impair;
pub mod keys;
pub mod liveliness;
pub mod payload;
pub mod process;
pub mod regions;
pub mod secure;

pub use config::{NetError, Role, ZenohArgs, ZenohMode};
pub use keys::FleetKeys;
