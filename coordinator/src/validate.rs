//! `qfleet-coordinator validate`.

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ValidateArgs {}

pub fn run(_args: ValidateArgs) -> ExitCode {
    eprintln!("qfleet-coordinator validate: not built yet");
    ExitCode::from(2)
}
