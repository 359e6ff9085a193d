//! One run per output folder: an advisory OS lock (`flock`) on `<sim dir>/.softsub.lock`,
//! released by the kernel when the process ends however it ends (`kill -9` included).
//!
//! Entry point: [`OutputLock::acquire`]. The holder writes who it is (pid, host, start
//! time, command line) into the file, so a refused run can name it, and removes the
//! file when it ends normally (a run that checks, after locking, that the name still
//! points at the file it locked, so a file removed meanwhile is never trusted).
//! The lock file is only used as a regular file of at most [`LOCK_MAX_BYTES`], never
//! through a symbolic link ([`super::open`]): anything else there is refused.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside the output folder.
pub const LOCK_FILE: &str = "softsub.lock";
/// The largest lock file used: its holder's line is far shorter.
pub const LOCK_MAX_BYTES: u64 = 64 * 1024;

/// Why the lock could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error(
        "{}: another softsub run is writing into this folder ({holder}); wait for it to end, or give another --out",
        .folder.display()
    )]
    Held { folder: PathBuf, holder: String },
    #[error("cannot use the output folder's lock file: {0}")]
    Unsafe(#[source] super::open::OpenError),
    #[error("{}: cannot lock the output folder: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A held lock; dropping it releases the folder.
#[derive(Debug)]
pub struct OutputLock {
    _file: File,
    path: PathBuf,
}

impl OutputLock {
    /// Locks `folder` (which must exist) for this process, or says who holds it.
    pub fn acquire(folder: &Path) -> Result<OutputLock, LockError> {
        // A holder that ends removes the file; one that locked it just before the
        // removal holds an unnamed file: retry on the new one.
        let mut tries = 0;
        loop {
            let lock = Self::acquire_once(folder)?;
            tries += 1;
            if lock.still_named() || tries >= 5 {
                return Ok(lock);
            }
        }
    }

    #[cfg(unix)]
    fn still_named(&self) -> bool {
        use std::os::unix::fs::MetadataExt;
        match (self._file.metadata(), std::fs::metadata(&self.path)) {
            (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
            _ => false,
        }
    }

    #[cfg(not(unix))]
    fn still_named(&self) -> bool {
        true
    }

    fn acquire_once(folder: &Path) -> Result<OutputLock, LockError> {
        let path = folder.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        let mut options = OpenOptions::new();
        options.read(true).write(true).create(true).truncate(false);
        let bound = super::open::Bound {
            bytes: LOCK_MAX_BYTES,
            rule: "a lock file holds one line naming the run that holds it".into(),
        };
        let mut file = match super::open::open_regular_with(&path, &options, &bound) {
            Ok(Some((f, _))) => f,
            Ok(None) => {
                return Err(io(std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "the folder disappeared",
                )));
            }
            Err(super::open::OpenError::Io { source, .. }) => return Err(io(source)),
            Err(e) => return Err(LockError::Unsafe(e)),
        };
        if !try_lock(&file).map_err(io)? {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let holder = if holder.is_empty() {
                "a process that has not written its name yet".to_string()
            } else {
                holder.chars().take(300).collect()
            };
            return Err(LockError::Held {
                folder: folder.to_path_buf(),
                holder,
            });
        }
        let args: Vec<String> = std::env::args().collect();
        // RFC 3339 in UTC, to the second (e.g. 2026-12-21T13:38:09Z).
        let started = jiff::Timestamp::now()
            .round(jiff::Unit::Second)
            .map_or_else(|_| "at an unknown time".to_string(), |t| t.to_string());
        let who = format!(
            "pid {} on {}, started {started}: {}",
            std::process::id(),
            hostname(),
            args.join(" ")
        );
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        file.write_all(who.as_bytes()).map_err(io)?;
        Ok(OutputLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Still locked while the name goes; only our own file (a name that now points
        // at another run's file is left alone).
        if self.still_named() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(unix)]
fn try_lock(file: &File) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    // SAFETY: a valid open descriptor; flock has no other precondition.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.kind() == std::io::ErrorKind::WouldBlock {
        Ok(false)
    } else {
        Err(e)
    }
}

#[cfg(not(unix))]
fn try_lock(file: &File) -> std::io::Result<bool> {
    file.try_lock().map(|()| true).or_else(|e| match e {
        std::fs::TryLockError::WouldBlock => Ok(false),
        std::fs::TryLockError::Error(e) => Err(e),
    })
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "this host".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_and_names_the_holder_then_released() {
        let dir = tempfile::tempdir().unwrap();
        let first = OutputLock::acquire(dir.path()).unwrap();
        // flock locks belong to open file descriptions: a second open in the same
        // process conflicts as another process would.
        let e = OutputLock::acquire(dir.path()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        OutputLock::acquire(dir.path()).unwrap();
    }
}
