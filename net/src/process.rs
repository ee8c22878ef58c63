//! Process plumbing shared by the qfleet binaries: log set-up, scheduling priority and the
//! shutdown signal.

/// Log to stderr with `RUST_LOG` if set, else `info` for qfleet and `warn` for Zenoh.
pub fn init_logging() {
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into());
    let _ = tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter(filter).try_init();
}

/// The `--nice` flag of the fleet binaries.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct PriorityArgs {
    /// Lower this process's CPU priority by N (as `nice -n N`: 0-19) before it starts a thread.
    /// For many fleet processes sharing a host with their Zenoh router: a router starved of CPU
    /// holds up every message of the fleet, so it should get the CPU first. The scenario
    /// runner starts its fleet this way (`--fleet-nice`).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(0..=19))]
    pub nice: Option<i32>,
}

impl PriorityArgs {
    /// Apply `--nice`. Call it first thing, before any runtime starts: Linux keeps a priority
    /// per thread, and only the threads started after the call inherit it.
    pub fn apply(&self) -> Result<(), String> {
        match self.nice {
            None | Some(0) => Ok(()),
            Some(n) => rustix::process::nice(n)
                .map(|_| ())
                .map_err(|e| format!("--nice {n}: cannot lower the process priority: {e}")),
        }
    }
}

/// Resolves on SIGINT or SIGTERM, so a process can flush its stats before it exits.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        Err(e) => {
            tracing::warn!("cannot listen for SIGTERM: {e}");
            let _ = ctrl_c.await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        priority: PriorityArgs,
    }

    #[test]
    fn nice_takes_what_nice_takes_and_zero_changes_nothing() {
        let parse = |args: &[&str]| Cli::try_parse_from(["x"].iter().chain(args)).map(|c| c.priority.nice);
        assert_eq!(parse(&[]).unwrap(), None);
        assert_eq!(parse(&["--nice", "19"]).unwrap(), Some(19));
        for bad in ["--nice=20", "--nice=-1", "--nice=x"] {
            let err = parse(&[bad]).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(err.contains("--nice"), "{bad}: {err}");
        }
        assert_eq!(PriorityArgs { nice: Some(0) }.apply(), Ok(()));
        assert_eq!(PriorityArgs::default().apply(), Ok(()));
    }
}
