//! `qfleet-coordinator qubo`: solve, evaluate and draw QUBO files.

use std::process::ExitCode;

#[derive(clap::Subcommand)]
pub enum QuboCommand {}

pub fn run(cmd: QuboCommand) -> ExitCode {
    match cmd {}
}
