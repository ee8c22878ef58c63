//! `qfleet-agent`: one simulated robot of a fleet (see the `qfleet_agent` library).

fn main() -> std::process::ExitCode {
    qfleet_agent::cli::main()
}
