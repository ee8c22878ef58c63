//! Process management: finding the fleet binaries of the same build (and rebuilding them, visibly,
//! when they are older than their sources), spawning them with their logs in the run directory,
//! signalling them, and never leaking one.
//!
//! Every child lives in a [`ChildGuard`]; dropping the guard kills the process (SIGCONT first,
//! so a frozen one dies too) and reaps it, so an error, a panic or an early return in the
//! runner cannot leave coordinators or agents behind.

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeSet;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime};

/// Name of the coordinator executable.
pub const COORDINATOR_BIN: &str = "qfleet-coordinator";
/// Name of the agent executable.
pub const AGENT_BIN: &str = "qfleet-agent";

/// Errors of process management.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("cannot locate the target directory from the current executable {0}")]
    NoTargetDir(PathBuf),
    #[error("`{command}` failed ({status}); the fleet binaries could not be built")]
    BuildFailed { command: String, status: String },
    #[error(
        "fleet binary {0} not found; build it with `cargo build --workspace` (same profile as this program)"
    )]
    Missing(PathBuf),
    #[error("cannot spawn {program}: {source}")]
    Spawn { program: String, source: std::io::Error },
    #[error("cannot create log file {path}: {source}")]
    Log { path: PathBuf, source: std::io::Error },
    #[error("cannot find a free loopback port: {0}")]
    NoPort(std::io::Error),
}

/// Where the coordinator and agent executables are.
#[derive(Clone, Debug)]
pub struct Binaries {
    pub coordinator: PathBuf,
    pub agent: PathBuf,
}

/// The `target/<profile>` directory of the running executable: the executable's directory, or
/// its parent when it is a test binary in `target/<profile>/deps`.
pub fn profile_dir() -> Result<PathBuf, ProcessError> {
    let exe = std::env::current_exe().map_err(|_| ProcessError::NoTargetDir(PathBuf::new()))?;
    let dir = exe.parent().ok_or_else(|| ProcessError::NoTargetDir(exe.clone()))?;
    let dir = if dir.file_name().is_some_and(|n| n == "deps") {
        dir.parent().ok_or_else(|| ProcessError::NoTargetDir(exe.clone()))?
    } else {
        dir
    };
    Ok(dir.to_path_buf())
}

/// The workspace the runner was built from, if its sources are still there (an installed or
/// copied runner has none, and then never builds).
pub fn workspace_root() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent()?.to_path_buf();
    root.join("Cargo.toml").is_file().then_some(root)
}

/// The workspace members whose sources go into each fleet binary.
const COORDINATOR_CRATES: &[&str] = &["common", "net", "coordinator"];
const AGENT_CRATES: &[&str] = &["common", "net", "agent"];

/// Written into `target/<profile>` after a successful build: a build after which cargo found
/// nothing to relink still counts as fresh.
const BUILD_STAMP: &str = ".qfleet-fleet-binaries.stamp";

impl Binaries {
    /// The binaries in the same `target/<profile>` directory as the current executable (so
    /// the binaries of the same cargo invocation, profile and target directory).
    pub fn beside_current_exe() -> Result<Self, ProcessError> {
        let dir = profile_dir()?;
        Ok(Binaries { coordinator: dir.join(COORDINATOR_BIN), agent: dir.join(AGENT_BIN) })
    }

    /// The binaries beside the current executable, built first with a visible `cargo build`
    /// (same target directory and profile) when one is missing or older than its sources.
    /// Without the workspace sources (an installed runner) nothing is built.
    pub fn locate() -> Result<Self, ProcessError> {
        let found = Self::beside_current_exe()?;
        let dir = profile_dir()?;
        if let Some(root) = workspace_root() {
            let reason = staleness(&found.coordinator, COORDINATOR_CRATES, &root, &dir)
                .or_else(|| staleness(&found.agent, AGENT_CRATES, &root, &dir));
            if let Some(reason) = reason {
                build_fleet_binaries(&dir, &root, &reason)?;
            }
        }
        for path in [&found.coordinator, &found.agent] {
            if !path.is_file() {
                return Err(ProcessError::Missing(path.clone()));
            }
        }
        Ok(found)
    }

    /// Like [`Binaries::locate`], but checks (and builds) at most once per process: tests run
    /// in parallel and must not start several cargo builds.
    pub fn locate_once() -> Result<Self, ProcessError> {
        static FOUND: Mutex<Option<Binaries>> = Mutex::new(None);
        let mut found = FOUND.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(bins) = found.as_ref() {
            return Ok(bins.clone());
        }
        let bins = Self::locate()?;
        *found = Some(bins.clone());
        Ok(bins)
    }
}

/// Why `binary` needs a build (missing, or a source of `crates` newer than it and than the
/// last build stamp), or `None` when it is fresh.
fn staleness(binary: &Path, crates: &[&str], root: &Path, profile_dir: &Path) -> Option<String> {
    let Some(built) = modified(binary) else {
        return Some(format!("{} does not exist yet", binary.display()));
    };
    let built = modified(&profile_dir.join(BUILD_STAMP)).map_or(built, |stamp| stamp.max(built));
    let mut sources = vec![root.join("Cargo.toml"), root.join("Cargo.lock")];
    for name in crates {
        let dir = root.join(name);
        sources.push(dir.join("Cargo.toml"));
        sources.push(dir.join("build.rs"));
        collect_files(&dir.join("src"), &mut sources);
    }
    let newer = sources.iter().find(|path| modified(path).is_some_and(|t| t > built))?;
    let shown = newer.strip_prefix(root).unwrap_or(newer);
    Some(format!("{} changed since {} was built", shown.display(), binary.display()))
}

fn modified(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect_files(&path, out);
        } else {
            out.push(path);
        }
    }
}

/// Runs `cargo build -p qfleet-coordinator -p qfleet-agent` into the given `target/<profile>`
/// directory with the matching profile, saying why, and with cargo's own progress on stderr.
fn build_fleet_binaries(profile_dir: &Path, root: &Path, reason: &str) -> Result<(), ProcessError> {
    let target_dir =
        profile_dir.parent().ok_or_else(|| ProcessError::NoTargetDir(profile_dir.to_path_buf()))?;
    let profile = profile_dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(&cargo);
    cmd.args(["build", "-p", "qfleet-coordinator", "-p", "qfleet-agent"]);
    match profile {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    cmd.arg("--target-dir").arg(target_dir).current_dir(root).stdin(Stdio::null());
    let shown = format!(
        "{} {}",
        Path::new(&cargo).file_name().map_or_else(|| cargo.to_string_lossy(), |n| n.to_string_lossy()),
        cmd.get_args().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ")
    );
    eprintln!("qfleet: {reason}; building the fleet binaries: {shown}");
    let status = cmd
        .status()
        .map_err(|source| ProcessError::Spawn { program: cargo.to_string_lossy().into(), source })?;
    if !status.success() {
        return Err(ProcessError::BuildFailed { command: shown, status: status.to_string() });
    }
    if let Err(err) = std::fs::write(profile_dir.join(BUILD_STAMP), reason) {
        tracing::debug!("cannot write the build stamp: {err}");
    }
    Ok(())
}

/// A free TCP port on 127.0.0.1, found by binding port 0 and releasing it; never one this
/// process was handed before, so endpoints asked for one after another cannot collide.
pub fn free_port() -> Result<u16, ProcessError> {
    static HANDED_OUT: Mutex<BTreeSet<u16>> = Mutex::new(BTreeSet::new());
    for _ in 0..64 {
        let port = qfleet_net::config::free_loopback_port().map_err(ProcessError::NoPort)?;
        if HANDED_OUT.lock().unwrap_or_else(PoisonError::into_inner).insert(port) {
            return Ok(port);
        }
    }
    let exhausted =
        std::io::Error::new(std::io::ErrorKind::AddrInUse, "64 tries gave only ports already handed out");
    Err(ProcessError::NoPort(exhausted))
}

/// A spawned child process that is killed and reaped when dropped.
#[derive(Debug)]
pub struct ChildGuard {
    name: String,
    child: Option<Child>,
    frozen: bool,
    /// Set once the runner killed or asked the process to stop, so its exit is expected.
    stopping: bool,
}

impl ChildGuard {
    /// Spawns `program args...` with stdout and stderr appended to `log`.
    pub fn spawn(name: &str, program: &Path, args: &[String], log: &Path) -> Result<Self, ProcessError> {
        let open_log = || {
            File::options()
                .create(true)
                .append(true)
                .open(log)
                .map_err(|source| ProcessError::Log { path: log.to_path_buf(), source })
        };
        let (out, err) = (open_log()?, open_log()?);
        tracing::debug!("spawn {name}: {} {}", program.display(), args.join(" "));
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .map_err(|source| ProcessError::Spawn { program: program.display().to_string(), source })?;
        Ok(ChildGuard { name: name.to_string(), child: Some(child), frozen: false, stopping: false })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    fn pid(&self) -> Option<Pid> {
        self.child.as_ref().and_then(|c| i32::try_from(c.id()).ok()).map(Pid::from_raw)
    }

    /// Sends a signal; a process that is already gone is not an error.
    pub fn signal(&mut self, signal: Signal) {
        if let Some(pid) = self.pid() {
            if let Err(err) = kill(pid, signal) {
                tracing::debug!("{}: {signal} failed: {err}", self.name);
            }
            match signal {
                Signal::SIGSTOP => self.frozen = true,
                Signal::SIGCONT => self.frozen = false,
                Signal::SIGKILL | Signal::SIGTERM | Signal::SIGINT => self.stopping = true,
                _ => {}
            }
        }
    }

    /// True while the process has not exited.
    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(child) => matches!(child.try_wait(), Ok(None)),
            None => false,
        }
    }

    /// True once the runner killed the process or asked it to stop.
    pub fn is_stopped_by_us(&self) -> bool {
        self.stopping
    }

    /// SIGTERM (after SIGCONT when frozen) without waiting: see [`ChildGuard::wait_until`].
    pub fn request_stop(&mut self) {
        if self.frozen {
            self.signal(Signal::SIGCONT);
        }
        self.signal(Signal::SIGTERM);
    }

    /// Waits for the process to exit until `deadline`, then kills it.
    pub fn wait_until(&mut self, deadline: Instant) -> Option<ExitStatus> {
        while Instant::now() < deadline {
            match self.child.as_mut().map(Child::try_wait) {
                Some(Ok(Some(status))) => {
                    self.child = None;
                    return Some(status);
                }
                Some(Ok(None)) => std::thread::sleep(Duration::from_millis(20)),
                _ => return None,
            }
        }
        if self.child.is_some() {
            tracing::warn!("{} did not stop in time after SIGTERM; killing it", self.name);
        }
        self.kill()
    }

    /// SIGKILL now and reap.
    pub fn kill(&mut self) -> Option<ExitStatus> {
        self.signal(Signal::SIGKILL);
        self.child.take().and_then(|mut c| c.wait().ok())
    }

    /// Asks the process to stop (SIGTERM, after SIGCONT if frozen) so it flushes its
    /// statistics, waits up to `grace`, then kills it. Returns how it ended.
    pub fn terminate(&mut self, grace: Duration) -> Option<ExitStatus> {
        self.request_stop();
        self.wait_until(Instant::now() + grace)
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.child.is_some() {
            if self.frozen {
                self.signal(Signal::SIGCONT);
            }
            self.kill();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sleeper(dir: &Path) -> ChildGuard {
        let args = vec!["30".to_string()];
        ChildGuard::spawn("sleep", Path::new("/bin/sleep"), &args, &dir.join("sleep.log")).unwrap()
    }

    #[test]
    fn dropping_the_guard_kills_the_child() {
        let dir = tempfile::tempdir().unwrap();
        let mut guard = sleeper(dir.path());
        let pid = guard.pid().unwrap();
        assert!(guard.is_running());
        drop(guard);
        // The child was reaped, so its pid no longer names a process of ours.
        assert!(kill(pid, None).is_err());
    }

    #[test]
    fn frozen_children_still_terminate() {
        let dir = tempfile::tempdir().unwrap();
        let mut guard = sleeper(dir.path());
        guard.signal(Signal::SIGSTOP);
        let status = guard.terminate(Duration::from_secs(5)).unwrap();
        assert!(!status.success());
        assert!(!guard.is_running());
    }

    #[test]
    fn free_ports_are_distinct_and_nonzero() {
        let ports: Vec<u16> = (0..50).map(|_| free_port().unwrap()).collect();
        assert!(ports.iter().all(|&p| p != 0), "{ports:?}");
        let distinct: BTreeSet<u16> = ports.iter().copied().collect();
        assert_eq!(distinct.len(), ports.len(), "a port was handed out twice: {ports:?}");
    }
}
