//! `qfleet-agent`: one simulated robot of the fleet.

fn main() -> std::process::ExitCode {
    eprintln!("qfleet-agent: not built yet");
    std::process::ExitCode::from(2)
}
