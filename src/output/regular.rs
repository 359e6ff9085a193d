//! Opening a file of a run folder only when it is what the program expects: a regular
//! file, not followed through a symbolic link, and of bounded size (the lock, the run
//! state). A FIFO would block the run, a device could be read without end or changed by
//! the opening, a link points outside the folder, and an oversized file would be read
//! into memory whole.
//!
//! Entry points: [`open_regular`] (open with the caller's options, refusing anything
//! else), [`read_regular`] (the whole file, `Ok(None)` when there is none), and
//! [`RegularError`] (which names the file, what it is and the rule).
//!
//! The checks: `lstat` before opening (a device or FIFO is never opened), `O_NOFOLLOW`
//! and `O_NONBLOCK` on the open itself (a link or FIFO swapped in meanwhile fails or
//! does not block), then `fstat` of what was opened (regular, at most `max_bytes`).

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a file of a run folder was refused.
#[derive(Debug, thiserror::Error)]
pub enum RegularError {
    #[error(
        "{}: is a symbolic link; softsub does not follow links for the files it keeps in a run folder: remove it",
        .path.display()
    )]
    Symlink { path: PathBuf },
    #[error(
        "{}: is a {kind}, not a regular file; softsub only uses regular files here: remove it",
        .path.display()
    )]
    NotRegular { path: PathBuf, kind: &'static str },
    #[error(
        "{}: is {bytes} bytes, more than the {max} such a file can hold; it is not one softsub wrote: remove it",
        .path.display()
    )]
    TooLarge { path: PathBuf, bytes: u64, max: u64 },
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What a file type is, in words (`a FIFO`, …) for messages.
fn kind_of(t: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "FIFO (named pipe)";
        }
        if t.is_char_device() {
            return "character device";
        }
        if t.is_block_device() {
            return "block device";
        }
        if t.is_socket() {
            return "socket";
        }
    }
    if t.is_dir() {
        "folder"
    } else if t.is_symlink() {
        "symbolic link"
    } else {
        "special file"
    }
}

/// Checks what `lstat`/`fstat` gave: a regular file of at most `max_bytes`.
fn check(path: &Path, meta: &std::fs::Metadata, max_bytes: u64) -> Result<(), RegularError> {
    let t = meta.file_type();
    if t.is_symlink() {
        return Err(RegularError::Symlink {
            path: path.to_path_buf(),
        });
    }
    if !t.is_file() {
        return Err(RegularError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_of(t),
        });
    }
    if meta.len() > max_bytes {
        return Err(RegularError::TooLarge {
            path: path.to_path_buf(),
            bytes: meta.len(),
            max: max_bytes,
        });
    }
    Ok(())
}

/// Opens `path` with `options` (which may create it) only as a regular file of at most
/// `max_bytes`, never through a symbolic link; `Ok(None)` when it does not exist and
/// `options` do not create it.
pub fn open_regular(
    path: &Path,
    options: &OpenOptions,
    max_bytes: u64,
) -> Result<Option<File>, RegularError> {
    let io = |source| RegularError::Io {
        path: path.to_path_buf(),
        source,
    };
    match std::fs::symlink_metadata(path) {
        Ok(meta) => check(path, &meta, max_bytes)?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(e)),
    }
    let mut options = options.clone();
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    }
    let file = match options.open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        #[cfg(unix)]
        Err(e) if e.raw_os_error() == Some(libc::ELOOP) => {
            return Err(RegularError::Symlink {
                path: path.to_path_buf(),
            });
        }
        Err(e) => return Err(io(e)),
    };
    check(path, &file.metadata().map_err(io)?, max_bytes)?;
    Ok(Some(file))
}

/// The bytes of `path`, a regular file of at most `max_bytes` ([`open_regular`]);
/// `Ok(None)` when it does not exist.
pub fn read_regular(path: &Path, max_bytes: u64) -> Result<Option<Vec<u8>>, RegularError> {
    let Some(file) = open_regular(path, OpenOptions::new().read(true), max_bytes)? else {
        return Ok(None);
    };
    let mut bytes = Vec::new();
    // The size was checked; a file growing meanwhile is cut at the bound plus one
    // byte, and refused.
    file.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| RegularError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > max_bytes {
        return Err(RegularError::TooLarge {
            path: path.to_path_buf(),
            bytes: bytes.len() as u64,
            max: max_bytes,
        });
    }
    Ok(Some(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_files_are_read_and_everything_else_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("f");
        std::fs::write(&f, b"hello").unwrap();
        assert_eq!(read_regular(&f, 5).unwrap().unwrap(), b"hello");
        assert!(read_regular(&dir.path().join("none"), 5).unwrap().is_none());
        let e = read_regular(&f, 4).unwrap_err();
        assert!(matches!(e, RegularError::TooLarge { bytes: 5, .. }), "{e}");
        let e = read_regular(dir.path(), 5).unwrap_err();
        assert!(e.to_string().contains("is a folder"), "{e}");
        #[cfg(unix)]
        {
            let l = dir.path().join("l");
            std::os::unix::fs::symlink(&f, &l).unwrap();
            let e = read_regular(&l, 5).unwrap_err();
            assert!(matches!(e, RegularError::Symlink { .. }), "{e}");
            // A dangling link is not created through either.
            let d = dir.path().join("d");
            std::os::unix::fs::symlink(dir.path().join("target"), &d).unwrap();
            let mut create = OpenOptions::new();
            create.read(true).write(true).create(true).truncate(false);
            let e = open_regular(&d, &create, 5).unwrap_err();
            assert!(matches!(e, RegularError::Symlink { .. }), "{e}");
            assert!(!dir.path().join("target").exists());
            let e = read_regular(Path::new("/dev/null"), 5).unwrap_err();
            assert!(e.to_string().contains("character device"), "{e}");
        }
    }
}
