//! `qfleet-coordinator plan`.

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct PlanArgs {}

pub fn run(_args: PlanArgs) -> ExitCode {
    eprintln!("qfleet-coordinator plan: not built yet");
    ExitCode::from(2)
}
