//! `qfleet-coordinator`: offline planning, validation and QUBO tools, and the fleet coordinator
//! (see the `qfleet_coordinator` library).

use clap::{Parser, Subcommand};
use qfleet_coordinator::{plan, qubo, serve, validate};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "qfleet-coordinator",
    version,
    about = "qfleet coordinator: plan, validate, QUBO tools, serve a fleet"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan a whole scenario offline and write the solution file.
    Plan(plan::PlanArgs),
    /// Check a solution file against a map or scenario.
    Validate(validate::ValidateArgs),
    /// QUBO tools: solve, energy, spy, random.
    #[command(subcommand)]
    Qubo(qubo::QuboCommand),
    /// Run the fleet coordinator over Zenoh.
    Serve(serve::ServeArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Plan(args) => plan::run(args),
        Command::Validate(args) => validate::run(args),
        Command::Qubo(cmd) => qubo::run(cmd),
        Command::Serve(args) => serve::run(args),
    }
}
