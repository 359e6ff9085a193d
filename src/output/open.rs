//! Opening a file of a run folder (a frame's `.sim` or `.pdc`, the lock, the run state):
//! never through a symlink, never anything but a regular file, never more than a bound.
//! A FIFO would block the run, a device could be read without end or changed by the
//! opening, a link points outside the folder, and an oversized file would be read into
//! memory whole.
//!
//! Entry points: [`open_regular_bounded`] (the checked [`File`] and its size),
//! [`read_regular_bounded`] (its bytes), [`read_regular_if_any`] (its bytes, `None` when
//! there is no file) and [`open_regular_with`] (the caller's [`OpenOptions`], which may
//! create the file), all refusing with an [`OpenError`] that names the file and the rule. A FIFO or a device is refused without blocking on it (the open
//! is non-blocking on Unix), a symlink without following it (`O_NOFOLLOW`: only the last
//! component of the path is checked; the folders above it may be links). The bound is
//! the caller's: a [`Bound`] carries its byte count and the sentence that explains it,
//! which the refusal quotes.

use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::path::{Path, PathBuf};

/// The most bytes a file may have, with the rule that gives that number (quoted in the
/// refusal, e.g. "64 KiB + 256 bytes a particle for a .sim of 1000 particles").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bound {
    /// The largest size accepted (bytes).
    pub bytes: u64,
    /// Where the number comes from.
    pub rule: String,
}

/// Why a file was not opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The path is a symbolic link (not followed).
    #[error("{} is a symbolic link; files in a run folder are not followed through links", path.display())]
    Symlink {
        /// The link.
        path: PathBuf,
    },
    /// The path is not a regular file (a FIFO, a device, a socket, a folder).
    #[error("{} is {kind}, not a regular file; files in a run folder must be regular files", path.display())]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is ("a FIFO", "a character device", ...).
        kind: &'static str,
    },
    /// The file is larger than the bound.
    #[error("{} is {size} bytes, more than the {} allowed ({})", path.display(), bound.bytes, bound.rule)]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (bytes), or the bytes read when it grew past the bound while read.
        size: u64,
        /// The bound it exceeds.
        bound: Bound,
    },
    /// Opening or reading failed.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error (`NotFound` for a missing file).
        source: io::Error,
    },
}

impl OpenError {
    /// Whether the file does not exist at all.
    pub fn is_not_found(&self) -> bool {
        matches!(self, OpenError::Io { source, .. } if source.kind() == io::ErrorKind::NotFound)
    }
}

/// Opens `path` for reading if it is a regular file (not a symlink, FIFO, device, socket
/// or folder) of at most `bound.bytes` bytes; returns the file and its size.
///
/// Errors: [`OpenError::Symlink`], [`OpenError::NotRegular`], [`OpenError::TooLarge`],
/// [`OpenError::Io`] (a missing file: [`OpenError::is_not_found`]).
pub fn open_regular_bounded(path: &Path, bound: &Bound) -> Result<(File, u64), OpenError> {
    match open_regular_with(path, OpenOptions::new().read(true), bound)? {
        Some(opened) => Ok(opened),
        None => Err(OpenError::Io {
            path: path.to_path_buf(),
            source: io::Error::from(io::ErrorKind::NotFound),
        }),
    }
}

/// Opens `path` with `options` (which may create it) only as a regular file of at most
/// `bound.bytes` bytes, never through a symbolic link (not even a dangling one that
/// `options` would create through); returns the file and its size, or `Ok(None)` when
/// there is no file and `options` do not create one.
pub fn open_regular_with(
    path: &Path,
    options: &OpenOptions,
    bound: &Bound,
) -> Result<Option<(File, u64)>, OpenError> {
    let io = |source| OpenError::Io {
        path: path.to_path_buf(),
        source,
    };
    // Before the open, so that a link is named as one (O_NOFOLLOW's ELOOP says less)
    // and a FIFO or device is never opened; the checks on the open file below are what
    // holds against a swap in between.
    match std::fs::symlink_metadata(path) {
        Ok(before) => check_type(path, &before.file_type())?,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(e)),
    }
    let file = match open_no_follow(path, options) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) if is_link_refusal(&e) => {
            return Err(OpenError::Symlink {
                path: path.to_path_buf(),
            });
        }
        Err(e) => return Err(io(e)),
    };
    let meta = file.metadata().map_err(io)?;
    check_type(path, &meta.file_type())?;
    if meta.len() > bound.bytes {
        return Err(OpenError::TooLarge {
            path: path.to_path_buf(),
            size: meta.len(),
            bound: bound.clone(),
        });
    }
    Ok(Some((file, meta.len())))
}

/// [`read_regular_bounded`], but `Ok(None)` when there is no file at `path`.
pub fn read_regular_if_any(path: &Path, bound: &Bound) -> Result<Option<Vec<u8>>, OpenError> {
    match read_regular_bounded(path, bound) {
        Ok(bytes) => Ok(Some(bytes)),
        Err(e) if e.is_not_found() => Ok(None),
        Err(e) => Err(e),
    }
}

/// [`open_regular_bounded`], then the whole file: at most `bound.bytes` bytes even when
/// the file grows while it is read.
pub fn read_regular_bounded(path: &Path, bound: &Bound) -> Result<Vec<u8>, OpenError> {
    let (file, size) = open_regular_bounded(path, bound)?;
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(bound.bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|source| OpenError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > bound.bytes {
        return Err(OpenError::TooLarge {
            path: path.to_path_buf(),
            size: bytes.len() as u64,
            bound: bound.clone(),
        });
    }
    Ok(bytes)
}

fn check_type(path: &Path, t: &std::fs::FileType) -> Result<(), OpenError> {
    if t.is_file() {
        return Ok(());
    }
    if t.is_symlink() {
        return Err(OpenError::Symlink {
            path: path.to_path_buf(),
        });
    }
    Err(OpenError::NotRegular {
        path: path.to_path_buf(),
        kind: kind_of(t),
    })
}

#[cfg(unix)]
fn kind_of(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

#[cfg(not(unix))]
fn kind_of(t: &std::fs::FileType) -> &'static str {
    if t.is_dir() { "a folder" } else { "not a file" }
}

#[cfg(unix)]
fn open_no_follow(path: &Path, options: &OpenOptions) -> io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut options = options.clone();
    options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    options.open(path)
}

#[cfg(not(unix))]
fn open_no_follow(path: &Path, options: &OpenOptions) -> io::Result<File> {
    options.open(path)
}

#[cfg(unix)]
fn is_link_refusal(e: &io::Error) -> bool {
    e.raw_os_error() == Some(libc::ELOOP)
}

#[cfg(not(unix))]
fn is_link_refusal(_: &io::Error) -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bound(bytes: u64) -> Bound {
        Bound {
            bytes,
            rule: "test bound".into(),
        }
    }

    #[test]
    fn a_regular_file_within_the_bound_reads() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, b"hello").unwrap();
        assert_eq!(read_regular_bounded(&p, &bound(5)).unwrap(), b"hello");
        let e = read_regular_bounded(&p, &bound(4)).unwrap_err();
        assert!(matches!(e, OpenError::TooLarge { size: 5, .. }), "{e}");
        assert!(e.to_string().contains("test bound"), "{e}");
        let missing = read_regular_bounded(&dir.path().join("nothere"), &bound(5)).unwrap_err();
        assert!(missing.is_not_found(), "{missing}");
    }

    #[cfg(unix)]
    #[test]
    fn links_fifos_devices_and_folders_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target");
        std::fs::write(&target, b"x").unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = read_regular_bounded(&link, &bound(100)).unwrap_err();
        assert!(matches!(e, OpenError::Symlink { .. }), "{e}");
        let fifo = dir.path().join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_regular_bounded(&fifo, &bound(100)).unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
        let e = read_regular_bounded(Path::new("/dev/zero"), &bound(100)).unwrap_err();
        assert!(e.to_string().contains("a character device"), "{e}");
        let e = read_regular_bounded(dir.path(), &bound(100)).unwrap_err();
        assert!(e.to_string().contains("a folder"), "{e}");
        // A dangling link is not created through either, and a missing file is `None`.
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink(dir.path().join("elsewhere"), &dangling).unwrap();
        let mut create = OpenOptions::new();
        create.read(true).write(true).create(true).truncate(false);
        let e = open_regular_with(&dangling, &create, &bound(100)).unwrap_err();
        assert!(matches!(e, OpenError::Symlink { .. }), "{e}");
        assert!(!dir.path().join("elsewhere").exists());
        let none = read_regular_if_any(&dir.path().join("none"), &bound(100)).unwrap();
        assert!(none.is_none());
    }
}
