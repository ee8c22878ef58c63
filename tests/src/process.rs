//! Process management: finding (and if needed building) the fleet binaries, spawning them with
//! their logs in the run directory, signalling them, and never leaking one.
//!
//! Every child lives in a [`ChildGuard`]; dropping the guard kills the process (SIGCONT first,
//! so a frozen one dies too) and reaps it, so an error, a panic or an early return in the
//! runner cannot leave coordinators or agents behind.

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeSet;
use std::fs::File;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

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
    #[error("binary {0} not found after building")]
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

impl Binaries {
    /// The binaries next to the current executable, if both exist.
    pub fn beside_current_exe() -> Result<Self, ProcessError> {
        let dir = profile_dir()?;
        Ok(Binaries { coordinator: dir.join(COORDINATOR_BIN), agent: dir.join(AGENT_BIN) })
    }

    fn exist(&self) -> bool {
        self.coordinator.is_file() && self.agent.is_file()
    }

    /// The binaries next to the current executable, building them with cargo when missing
    /// (or always, with `rebuild`, so a test never runs stale binaries).
    pub fn locate(rebuild: bool) -> Result<Self, ProcessError> {
        let found = Self::beside_current_exe()?;
        if rebuild || !found.exist() {
            build_fleet_binaries(&profile_dir()?)?;
        }
        for path in [&found.coordinator, &found.agent] {
            if !path.is_file() {
                return Err(ProcessError::Missing(path.clone()));
            }
        }
        Ok(found)
    }

    /// Like [`Binaries::locate`] with `rebuild`, but builds at most once per process: tests run
    /// in parallel and must not start several cargo builds.
    pub fn locate_once() -> Result<Self, ProcessError> {
        static BUILT: Mutex<bool> = Mutex::new(false);
        let mut built = BUILT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let bins = Self::locate(!*built)?;
        *built = true;
        Ok(bins)
    }
}

/// Runs `cargo build -p qfleet-coordinator -p qfleet-agent` into the given `target/<profile>`
/// directory, with the matching profile.
fn build_fleet_binaries(profile_dir: &Path) -> Result<(), ProcessError> {
    let target_dir =
        profile_dir.parent().ok_or_else(|| ProcessError::NoTargetDir(profile_dir.to_path_buf()))?;
    let profile = profile_dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(&cargo);
    cmd.args(["build", "--quiet", "-p", "qfleet-coordinator", "-p", "qfleet-agent"])
        .arg("--target-dir")
        .arg(target_dir);
    match profile {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    if let Ok(root) = workspace_root() {
        cmd.current_dir(root);
    }
    let command = format!("{cmd:?}");
    tracing::info!("building the fleet binaries: {command}");
    let status = cmd
        .status()
        .map_err(|source| ProcessError::Spawn { program: cargo.to_string_lossy().into(), source })?;
    if status.success() {
        Ok(())
    } else {
        Err(ProcessError::BuildFailed { command, status: status.to_string() })
    }
}

/// The workspace root: the parent of the `target` directory the executable runs from.
pub fn workspace_root() -> Result<PathBuf, ProcessError> {
    let dir = profile_dir()?;
    dir.parent().and_then(Path::parent).map(Path::to_path_buf).ok_or(ProcessError::NoTargetDir(dir))
}

/// A free TCP port on 127.0.0.1, found by binding port 0 and releasing it; never one this
/// process was handed before, so endpoints asked for one after another cannot collide.
pub fn free_port() -> Result<u16, ProcessError> {
    static HANDED_OUT: Mutex<BTreeSet<u16>> = Mutex::new(BTreeSet::new());
    for _ in 0..64 {
        let listener = TcpListener::bind("127.0.0.1:0").map_err(ProcessError::NoPort)?;
        let port = listener.local_addr().map(|a| a.port()).map_err(ProcessError::NoPort)?;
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
