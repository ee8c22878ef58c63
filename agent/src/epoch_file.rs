//! The agent's epoch floor on disk (`--epoch-file`): the newest coordinator epoch a robot took,
//! read when its agent starts and rewritten whenever it rises, so a restarted agent never
//! follows a coordinator older than one it already followed (as Raft keeps its term).
//!
//! The file holds the epoch as a decimal number and a newline. It is replaced whole (a temporary
//! file beside it, then a rename): an agent killed while writing leaves the old number or the
//! new one, never half of one.

use std::path::{Path, PathBuf};

/// The floor kept in `path`: `Ok(None)` when there is no file yet (a first start); an error
/// naming the file when it cannot be read or holds anything but an epoch.
pub fn read(path: &Path) -> Result<Option<u64>, String> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("epoch file {}: cannot read it: {e}", path.display())),
    };
    let number = text.trim();
    number.parse::<u64>().map(Some).map_err(|e| {
        let shown: String = number.chars().take(40).collect();
        format!("epoch file {}: `{shown}` is not an epoch (unix ms): {e}", path.display())
    })
}

/// Keep `epoch` in `path`, replacing what was there in one rename.
pub fn write(path: &Path, epoch: u64) -> std::io::Result<()> {
    use std::io::Write;
    let tmp = temporary(path);
    let mut file = std::fs::File::create(&tmp)?;
    file.write_all(format!("{epoch}\n").as_bytes())?;
    // On disk before the rename makes it the floor: a power cut must not leave an empty file.
    file.sync_all()?;
    drop(file);
    std::fs::rename(&tmp, path)
}

/// The temporary file beside `path` (the same directory, so the rename is atomic).
fn temporary(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_else(|| "epoch".into());
    name.push(".tmp");
    path.with_file_name(name)
}

/// The floor a driver keeps: rewritten only when an epoch above the last one kept is taken.
#[derive(Debug)]
pub struct EpochFile {
    path: PathBuf,
    kept: Option<u64>,
}

impl EpochFile {
    /// The file at `path`, which holds `kept` (as [`read`] found it).
    pub fn new(path: PathBuf, kept: Option<u64>) -> Self {
        EpochFile { path, kept }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The floor kept: the machine takes no epoch below it.
    pub fn floor(&self) -> Option<u64> {
        self.kept
    }

    /// The machine took `epoch`: keep it if it is above the floor kept. Errors leave the old
    /// floor in place (and the next rise tries again).
    pub fn taken(&mut self, epoch: u64) -> std::io::Result<()> {
        if self.kept.is_some_and(|k| epoch <= k) {
            return Ok(());
        }
        write(&self.path, epoch)?;
        self.kept = Some(epoch);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("qfleet-epoch-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        dir
    }

    #[test]
    fn a_floor_goes_round_and_only_rises() {
        let dir = dir("round");
        let path = dir.join("agent-3.epoch");
        assert_eq!(read(&path), Ok(None), "no file: no floor");
        let mut file = EpochFile::new(path.clone(), None);
        file.taken(1_700_000_000_500).expect("written");
        assert_eq!(read(&path), Ok(Some(1_700_000_000_500)));
        file.taken(1_700_000_000_000).expect("an older epoch writes nothing");
        assert_eq!(read(&path), Ok(Some(1_700_000_000_500)));
        file.taken(1_700_000_009_000).expect("written");
        assert_eq!(read(&path), Ok(Some(1_700_000_009_000)));
        assert!(!temporary(&path).exists(), "the temporary file was renamed");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn garbage_is_refused_naming_the_file() {
        let dir = dir("garbage");
        let path = dir.join("agent-3.epoch");
        for bad in ["", "17000000\u{0}00", "-5", "soon", "1700000000000 1700000000001"] {
            std::fs::write(&path, bad).expect("written");
            let e = read(&path).expect_err(bad);
            assert!(e.contains(&path.display().to_string()), "{e}");
        }
        // A directory where the file should be cannot be read.
        let e = read(&dir).expect_err("a directory");
        assert!(e.contains(&dir.display().to_string()), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
