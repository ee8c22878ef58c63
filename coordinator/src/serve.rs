//! `qfleet-coordinator serve`.

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ServeArgs {}

pub fn run(_args: ServeArgs) -> ExitCode {
    eprintln!("qfleet-coordinator serve: not built yet");
    ExitCode::from(2)
}
