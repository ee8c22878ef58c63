//! Window encoding: time-expanded, BFS-pruned binary variables and penalties of one planning window.
//!
//! [`domain`] decides which space-time cells each robot may use (the pruning rule), [`penalties`]
//! holds the weight sets, [`encode`] turns a set of robots' domains into one QUBO with a variable
//! map, and [`decode`] reads paths back from a 0/1 sample.

pub mod decode;
pub mod domain;
pub mod encode;
pub mod penalties;

pub use decode::decode_paths;
pub use domain::{DomainLimits, RobotDomain, robot_domain};
pub use encode::{EncodeRobot, EncodedWindow, VarInfo, encode_window};
pub use penalties::Penalties;
