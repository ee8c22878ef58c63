//! The qfleet process harness: spawns real coordinator and agent processes, injects faults,
//! records the trace and measures the run. The `qfleet-scenario` binary is a thin main over
//! [`cli`].
//!
//! [`runner`] drives one run from [`process`] (children and their guards), [`faults`] (the
//! schedule), [`recorder`] (the Zenoh trace subscription) and [`trace`] (JSONL and executed
//! trajectories); [`report`] and [`stats`] turn it into numbers ([`errands`] and
//! [`throughput`] those of a lifelong run), [`study`] into tables and
//! plots ([`study::lifelong`] those of lifelong fleets) (each seed's robots from [`instances`], medians and quartiles from [`summary`]),
//! and [`progress`] shows it live. [`stranger`] is the `forge` fault's uncredentialed session.
//! [`topology`] is the run's network: a mesh of peers, or a router every process joins as a
//! client. The deterministic simulation of the protocol's state machines, without processes
//! or Zenoh, is the `qfleet-sim` crate.

pub mod cli;
pub mod errands;
pub mod faults;
pub mod instances;
pub mod process;
pub mod progress;
pub mod recorder;
pub mod report;
pub mod runner;
pub mod stats;
pub mod stranger;
pub mod study;
pub mod summary;
pub mod throughput;
pub mod topology;
pub mod trace;
