//! qfleet-agent: one simulated robot of the fleet (or several in one process, `--robots`).
//!
//! The robot moves one cell per tick along the coordinator's window plans over Zenoh, and plans
//! locally with the single-robot QUBO when the coordinator falls silent. Every decision lives in
//! the pure state machine [`machine`] (which the deterministic simulator also drives); [`track`]
//! (timed paths), [`fallback`] (local planning among peers) and [`priority`] (who gives way to
//! whom in fallback) are its parts, [`stats`] the
//! counters it keeps (the schema of `--stats-out`). The Zenoh side is [`io`] (subscriptions,
//! liveliness token, map query) and [`driver`] (the event loop that feeds the machine);
//! [`cli`] is the command line, [`robots`] the `--robots` list and per-robot output paths,
//! [`epoch_file`] the epoch floor kept on disk across restarts.

pub mod batch;
pub mod cli;
pub mod driver;
pub mod epoch_file;
pub mod fallback;
pub mod io;
pub mod machine;
pub mod priority;
pub mod robots;
pub mod stats;
pub mod track;
