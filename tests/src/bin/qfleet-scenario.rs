//! `qfleet-scenario`: run scripted multi-process fleet scenarios and studies.

fn main() -> std::process::ExitCode {
    eprintln!("qfleet-scenario: not built yet");
    std::process::ExitCode::from(2)
}
