//! Writing a file the user named on the command line (`render --sheet`, `view
//! --screenshot`, `surface --csv`/`--plot`, `voxelize --out`, `tradeoff --csv`/`--plot`,
//! and `render`'s frames), by the usual convention:
//!
//! - a missing path or a regular file: written atomically, through a temporary name in
//!   the same folder (`.<name>.tmp-<pid>`), then renamed over it (an existing file's
//!   permissions are kept); nothing appears under the name on failure;
//! - a symlink: followed; a link to a regular file is resolved and its target written
//!   atomically as above (the link stays a link), a link to anything else (a device,
//!   a FIFO, `/proc/self/fd/1`) or to nothing is written through;
//! - a device node, FIFO or socket (`/dev/null`, `/dev/stdout`, a named pipe): written
//!   through, opened for writing as it is, never replaced;
//! - a folder: refused.
//!
//! Entry point: [`write_user_file`].

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes `path` through `write` by the convention of this module; returns the bytes
/// written. Errors are the I/O error of the step that failed (the caller names the
/// path); a folder gives [`io::ErrorKind::IsADirectory`].
pub fn write_user_file(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<u64> {
    match fs::symlink_metadata(path) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => atomic(path, None, write),
        Err(e) => Err(e),
        Ok(m) if m.file_type().is_symlink() => match fs::metadata(path) {
            Ok(t) if t.is_file() => atomic(&fs::canonicalize(path)?, Some(t.permissions()), write),
            Ok(t) if t.is_dir() => Err(folder()),
            // A device, FIFO or socket behind the link, or a link to nothing yet.
            Ok(_) => through(path, write),
            Err(e) if e.kind() == io::ErrorKind::NotFound => through(path, write),
            Err(e) => Err(e),
        },
        Ok(m) if m.is_dir() => Err(folder()),
        Ok(m) if m.is_file() => atomic(path, Some(m.permissions()), write),
        Ok(_) => through(path, write),
    }
}

fn folder() -> io::Error {
    io::Error::new(
        io::ErrorKind::IsADirectory,
        "is a folder; name a file to write",
    )
}

/// Counts the bytes written through it.
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Opens `path` for writing as it is (a device, a FIFO, a link's target) and writes.
fn through(path: &Path, write: impl FnOnce(&mut dyn Write) -> io::Result<()>) -> io::Result<u64> {
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)?;
    let mut w = Counting {
        inner: BufWriter::new(file),
        bytes: 0,
    };
    write(&mut w)?;
    w.flush()?;
    Ok(w.bytes)
}

/// The temporary name every file softsub writes atomically goes under first:
/// `.<name>.tmp-<pid>` in the same folder (the writer's frames and surfaces, the
/// wedge's files and [`write_user_file`]'s; `output::clean` recognises and sweeps them).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes a temporary beside `path`, then renames it over `path`; removes the
/// temporary on failure.
fn atomic(
    path: &Path,
    permissions: Option<fs::Permissions>,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<u64> {
    if path.file_name().is_none() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "does not name a file",
        ));
    }
    let tmp = temp_path(path);
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut w = Counting {
            inner: BufWriter::new(file),
            bytes: 0,
        };
        write(&mut w)?;
        let bytes = w.bytes;
        let file = w.inner.into_inner().map_err(|e| e.into_error())?;
        if let Some(p) = permissions {
            file.set_permissions(p)?;
        }
        file.sync_data()?;
        drop(file);
        fs::rename(&tmp, path)?;
        Ok(bytes)
    })();
    if result.is_err() {
        // Nothing more to do if this fails too (the create itself may have failed).
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn put(path: &Path, text: &str) -> io::Result<u64> {
        write_user_file(path, |w| w.write_all(text.as_bytes()))
    }

    #[test]
    fn new_and_existing_regular_files_are_replaced_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        assert_eq!(put(&p, "one").unwrap(), 3);
        assert_eq!(put(&p, "second").unwrap(), 6);
        assert_eq!(fs::read_to_string(&p).unwrap(), "second");
        assert_eq!(
            fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_stays_a_link_and_its_target_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("real.csv");
        fs::write(&target, "old").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        put(&link, "new").unwrap();
        assert!(
            fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read_to_string(&target).unwrap(), "new");
        // A dangling link: its target is created, the link kept.
        let dangling = dir.path().join("dangling.csv");
        std::os::unix::fs::symlink("made.csv", &dangling).unwrap();
        put(&dangling, "made").unwrap();
        assert!(
            fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(
            fs::read_to_string(dir.path().join("made.csv")).unwrap(),
            "made"
        );
    }

    #[test]
    fn a_folder_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let e = put(dir.path(), "x").unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::IsADirectory);
    }
}
