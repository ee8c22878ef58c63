//! `qfleet-scenario`: run scripted multi-process fleet scenarios and studies (see the
//! `qfleet_harness` library).

fn main() -> std::process::ExitCode {
    qfleet_harness::cli::main()
}
