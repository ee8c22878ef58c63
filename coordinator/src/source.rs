//! The "which scenario" arguments of every subcommand: the shared clap group of
//! `qfleet_common::scenario`, so every binary parses a scenario source the same way.

pub use qfleet_common::scenario::ScenarioArgs as ScenarioSource;
