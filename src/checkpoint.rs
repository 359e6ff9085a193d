//! The run state file: what `softsub run --resume` continues from, and the record of which
//! frames of an output folder are complete.
//!
//! Entry points: [`RunState`] (what is saved), [`RunState::write`] (atomic: a temporary
//! name in the same folder, then a rename), [`RunState::read`] (refuses a damaged,
//! foreign or other-version file with a [`CheckpointError`], never half-uses one, and
//! reads only a regular file of bounded size, never through a link:
//! [`crate::output::open`]), [`state_path`], [`Fingerprint`] (the scene text, the
//! input files it names and the settings that change the frames), [`max_state_bytes`].
//!
//! # Format (version 2, little-endian)
//! | bytes | what |
//! |---|---|
//! | 16 | magic `SOFTSUB-STATE\0\0\0` |
//! | 4 | format version (2; version 1 is read too) |
//! | 8 + n | fingerprint (a hash of the scene file and the settings), as text |
//! | 8 + n | settings, human-readable, for messages |
//! | 1 + 4 | a complete frame (0/1) and the last one (every format of frames `0..=N` is written); version 1: 4 bytes, always a frame |
//! | 4 | CPU threads of the run (pair-once sums depend on the split) |
//! | 1 + 8 + n | solver state present (0/1), its length and bytes ([`crate::backend::solver::Solver::save_state`]) |
//! | 8 | checksum: FNV-1a (64-bit) of every byte before it |
//!
//! A run writes the file before it removes or writes any frame, with no complete frame
//! (the run has begun: whatever frames the folder holds are partial or an older run's),
//! and rewrites it after every recorded frame once that frame's files are all renamed
//! into place (by the writer thread, in order). So after any stop — `kill -9` included
//! — the file names this run and its frame is a complete one; frames after it may be
//! partial (a resumed or new run removes them first: [`crate::output::clean`]).

use crate::backend::state_bytes::{StateReader, StateWriter};
use std::path::{Path, PathBuf};

/// The state file's name inside the output folder.
pub const STATE_FILE: &str = "softsub.state";
/// The first bytes of a state file.
pub const MAGIC: &[u8; 16] = b"SOFTSUB-STATE\0\0\0";
/// The format version this build writes and reads.
pub const VERSION: u32 = 2;

/// `<sim dir>/softsub.state`.
pub fn state_path(sim_dir: &Path) -> PathBuf {
    sim_dir.join(STATE_FILE)
}

/// The largest state file a run of `particles` particles and `bodies` rigid bodies
/// writes, with room to spare: a solver state is at most 56 bytes a particle (`f64`
/// positions and velocities and an index) and 160 a body
/// ([`crate::backend::memory::run_state_bytes`]), and the fields a few kilobytes. A
/// larger file is refused unread.
pub fn max_state_bytes(particles: usize, bodies: usize) -> u64 {
    (1u64 << 20)
        .saturating_add((particles as u64).saturating_mul(128))
        .saturating_add((bodies as u64).saturating_mul(4096))
}

/// Why a state file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: cannot read the run state: {source}", .path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot write the run state: {source}", .path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a softsub run state file (it does not start with the state magic)", .path.display())]
    Foreign { path: PathBuf },
    #[error("{}: run state format version {found}, this softsub reads versions 1 and {VERSION}; rerun without --resume (with --overwrite)", .path.display())]
    Version { path: PathBuf, found: u32 },
    #[error("{}: the run state is damaged ({why}); rerun without --resume (with --overwrite)", .path.display())]
    Damaged { path: PathBuf, why: String },
    #[error("the run state cannot be read: {0}")]
    Unsafe(#[source] crate::output::open::OpenError),
}

/// What identifies the frames a run writes: a hash of the scene file's bytes and of the
/// settings that change them (substeps, backend, integrator, table, precision, pair
/// mode, formats, and a hash of each input file the scene names, such as its OBJ
/// meshes; not `--frames`, so a resume may run longer).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fingerprint {
    /// 16 hexadecimal digits.
    pub hash: String,
    /// The settings, readable (`scene … ; substeps 8; cpu f32 …; input post.obj …`).
    pub settings: String,
}

impl Fingerprint {
    /// The fingerprint of `scene_bytes` run with `settings` (a canonical description).
    pub fn new(scene_bytes: &[u8], settings: &str) -> Fingerprint {
        let mut h = Fnv::default();
        h.write(scene_bytes);
        h.write(&[0]);
        h.write(settings.as_bytes());
        Fingerprint {
            hash: format!("{:016x}", h.0),
            settings: settings.to_string(),
        }
    }
}

/// The saved state of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunState {
    pub fingerprint: Fingerprint,
    /// Frames `0..=last_frame` are complete in every format; `None`: the run has begun
    /// and no frame of it is complete yet.
    pub last_frame: Option<u32>,
    /// Rayon threads of the run that wrote it.
    pub threads: u32,
    /// The solver's state at `last_frame`; `None` when the backend cannot save it (the
    /// file then only records the complete frames and the fingerprint).
    pub solver: Option<Vec<u8>>,
}

impl RunState {
    /// The file's bytes (module docs).
    pub fn encode(&self) -> Vec<u8> {
        let mut bytes = self.header();
        if let Some(s) = &self.solver {
            bytes.extend_from_slice(s);
        }
        let sum = checksum(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        bytes
    }

    /// Everything before the solver state's bytes (the fields, the flag, the length).
    fn header(&self) -> Vec<u8> {
        header(
            &self.fingerprint,
            self.last_frame,
            self.threads,
            self.solver.as_ref().map(|s| s.len() as u64),
        )
    }

    /// Parses [`Self::encode`]'s bytes; `path` is for messages.
    pub fn decode(bytes: &[u8], path: &Path) -> Result<RunState, CheckpointError> {
        let damaged = |why: String| CheckpointError::Damaged {
            path: path.to_path_buf(),
            why,
        };
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(CheckpointError::Foreign {
                path: path.to_path_buf(),
            });
        }
        let mut r = StateReader::new(&bytes[MAGIC.len()..]);
        let version = r.u32("the version").map_err(damaged)?;
        if version != VERSION && version != 1 {
            return Err(CheckpointError::Version {
                path: path.to_path_buf(),
                found: version,
            });
        }
        if bytes.len() < MAGIC.len() + 4 + 8 {
            return Err(damaged("too short".into()));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let mut stored = [0u8; 8];
        stored.copy_from_slice(tail);
        if u64::from_le_bytes(stored) != checksum(body) {
            return Err(damaged("its checksum does not match its contents".into()));
        }
        let mut r = StateReader::new(&body[MAGIC.len() + 4..]);
        let hash = r.str("the fingerprint").map_err(damaged)?;
        let settings = r.str("the settings").map_err(damaged)?;
        let complete = if version == 1 {
            1
        } else {
            r.byte("the complete-frame flag").map_err(damaged)?
        };
        let last_frame = match complete {
            0 => None,
            1 => Some(r.u32("the last frame").map_err(damaged)?),
            other => return Err(damaged(format!("bad complete-frame flag {other}"))),
        };
        let threads = r.u32("the thread count").map_err(damaged)?;
        let has = r.byte("the solver-state flag").map_err(damaged)?;
        let solver = match has {
            0 => None,
            1 => {
                let n = r.u64("the solver state's length").map_err(damaged)?;
                let n = usize::try_from(n).map_err(|_| damaged("length too large".into()))?;
                Some(r.bytes(n, "the solver state").map_err(damaged)?.to_vec())
            }
            other => return Err(damaged(format!("bad solver-state flag {other}"))),
        };
        r.finish().map_err(damaged)?;
        Ok(RunState {
            fingerprint: Fingerprint { hash, settings },
            last_frame,
            threads,
            solver,
        })
    }

    /// Writes the state to `path` atomically (`.<name>.tmp-<pid>`, then a rename).
    /// Returns the bytes written.
    pub fn write(&self, path: &Path) -> Result<u64, CheckpointError> {
        let fields = StateFields {
            fingerprint: self.fingerprint.clone(),
            last_frame: self.last_frame,
            threads: self.threads,
        };
        let tmp = pending_path(path, None);
        let solver = |sink: &mut dyn FnMut(&[u8])| {
            if let Some(s) = &self.solver {
                sink(s);
            }
            Ok::<bool, std::convert::Infallible>(self.solver.is_some())
        };
        let n = match write_streamed(&fields, &tmp, path, solver) {
            Ok(written) => written?,
            Err(never) => match never {},
        };
        publish(&tmp, path)?;
        Ok(n)
    }

    /// Reads and checks the state at `path`; `Ok(None)` when there is none. Only a
    /// regular file of at most `max_bytes` is read, never through a symbolic link
    /// ([`max_state_bytes`] bounds a run's).
    pub fn read(path: &Path, max_bytes: u64) -> Result<Option<RunState>, CheckpointError> {
        use crate::output::open::{Bound, OpenError, read_regular_if_any};
        let bound = Bound {
            bytes: max_bytes,
            rule: "the largest state this run's particles and bodies make".into(),
        };
        match read_regular_if_any(path, &bound) {
            Ok(Some(bytes)) => RunState::decode(&bytes, path).map(Some),
            Ok(None) => Ok(None),
            Err(OpenError::Io { path, source }) => Err(CheckpointError::Read { path, source }),
            Err(e) => Err(CheckpointError::Unsafe(e)),
        }
    }
}

/// A state file's bytes before the solver state: magic, version, the fields, the
/// solver-state flag and, with one, its length.
fn header(
    fingerprint: &Fingerprint,
    last_frame: Option<u32>,
    threads: u32,
    solver: Option<u64>,
) -> Vec<u8> {
    let mut w = StateWriter::default();
    w.bytes.extend_from_slice(MAGIC);
    w.u32(VERSION);
    w.str(&fingerprint.hash);
    w.str(&fingerprint.settings);
    match last_frame {
        Some(f) => {
            w.bytes.push(1);
            w.u32(f);
        }
        None => w.bytes.push(0),
    }
    w.u32(threads);
    match solver {
        Some(len) => {
            w.bytes.push(1);
            w.u64(len);
        }
        None => w.bytes.push(0),
    }
    w.bytes
}

/// What a streamed state file holds besides the solver's bytes.
#[derive(Debug, Clone)]
pub struct StateFields {
    pub fingerprint: Fingerprint,
    /// Frames `0..=last_frame` are complete in every format (`None`: none yet).
    pub last_frame: Option<u32>,
    /// Rayon threads of the run.
    pub threads: u32,
}

/// Writes the state file [`RunState::encode`] would give for `fields` and the solver's
/// bytes to `tmp` (a [`pending_path`] of `path`), streaming the solver's bytes:
/// `solver(sink)` hands them to `sink` in pieces and returns whether it has a state
/// (then it is called twice, once to count the bytes, once to write them; both calls
/// must give the same bytes). Nothing of the state is held beyond the piece in hand.
/// [`publish`] then renames the file over `path`. Returns the bytes written; on error
/// `tmp` is removed.
pub fn write_streamed<E>(
    fields: &StateFields,
    tmp: &Path,
    path: &Path,
    mut solver: impl FnMut(&mut dyn FnMut(&[u8])) -> Result<bool, E>,
) -> Result<Result<u64, CheckpointError>, E> {
    use std::io::Write;
    let mut len = 0u64;
    let has = solver(&mut |b| len += b.len() as u64)?;
    let head = header(
        &fields.fingerprint,
        fields.last_frame,
        fields.threads,
        has.then_some(len),
    );
    let file = match std::fs::File::create(tmp) {
        Ok(f) => f,
        Err(source) => {
            return Ok(Err(CheckpointError::Write {
                path: path.to_path_buf(),
                source,
            }));
        }
    };
    let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
    let mut sum = Fnv::default();
    let mut failed: Option<std::io::Error> = None;
    let mut written = 0u64;
    let mut put = |b: &[u8]| {
        sum.write(b);
        written += b.len() as u64;
        if failed.is_none()
            && let Err(e) = out.write_all(b)
        {
            failed = Some(e);
        }
    };
    put(&head);
    if has {
        solver(&mut put)?;
    }
    let body = written - head.len() as u64;
    let tail = sum.0.to_le_bytes();
    let result = match failed {
        Some(e) => Err(e),
        None if has && body != len => Err(std::io::Error::other(format!(
            "the solver state changed between two reads ({len} then {body} bytes)"
        ))),
        None => out
            .write_all(&tail)
            .and_then(|()| out.into_inner().map(drop).map_err(|e| e.into_error())),
    };
    Ok(match result {
        Ok(()) => Ok(written + 8),
        Err(source) => {
            let _ = std::fs::remove_file(tmp);
            Err(CheckpointError::Write {
                path: path.to_path_buf(),
                source,
            })
        }
    })
}

/// Where the state for `path` is written before [`publish`] renames it: a writer
/// temporary (`.<name>[.f<frame>].tmp-<pid>`, which a later run removes as stale if this
/// one died before the rename); `frame` keeps the files of frames in flight apart.
pub fn pending_path(path: &Path, frame: Option<u32>) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tag = frame.map(|f| format!(".f{f}")).unwrap_or_default();
    path.with_file_name(format!(".{name}{tag}.tmp-{}", std::process::id()))
}

/// Renames a [`write_streamed`] file over `path` (atomic); on error the
/// pending file is removed.
pub fn publish(tmp: &Path, path: &Path) -> Result<(), CheckpointError> {
    std::fs::rename(tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(tmp);
        CheckpointError::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// FNV-1a, 64-bit.
#[derive(Debug)]
struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// The checksum of a state file's body: FNV-1a, 64-bit.
pub fn checksum(bytes: &[u8]) -> u64 {
    let mut h = Fnv::default();
    h.write(bytes);
    h.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> RunState {
        RunState {
            fingerprint: Fingerprint::new(b"<Scene/>", "substeps 8"),
            last_frame: Some(12),
            threads: 2,
            solver: Some((0..=255u8).collect()),
        }
    }

    #[test]
    fn round_trip() {
        let s = state();
        let p = Path::new("x/softsub.state");
        assert_eq!(RunState::decode(&s.encode(), p).unwrap(), s);
        let none = RunState {
            solver: None,
            ..state()
        };
        assert_eq!(RunState::decode(&none.encode(), p).unwrap(), none);
    }

    #[test]
    fn every_flipped_byte_and_every_cut_is_refused() {
        let bytes = state().encode();
        let p = Path::new("s");
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            assert!(RunState::decode(&b, p).is_err(), "flip at {i}");
        }
        for n in 0..bytes.len() {
            assert!(RunState::decode(&bytes[..n], p).is_err(), "cut at {n}");
        }
        let e = RunState::decode(b"hello world, not a state file", p).unwrap_err();
        assert!(matches!(e, CheckpointError::Foreign { .. }), "{e}");
        let mut v = bytes.clone();
        v[16] = 9;
        let e = RunState::decode(&v, p).unwrap_err();
        assert!(
            matches!(e, CheckpointError::Version { found: 9, .. }),
            "{e}"
        );
    }

    #[test]
    fn a_begun_state_round_trips_and_version_1_is_read() {
        let p = Path::new("s");
        let begun = RunState {
            last_frame: None,
            solver: None,
            ..state()
        };
        assert_eq!(RunState::decode(&begun.encode(), p).unwrap(), begun);
        // Version 1: the last frame without its flag.
        let s = state();
        let mut w = StateWriter::default();
        w.bytes.extend_from_slice(MAGIC);
        w.u32(1);
        w.str(&s.fingerprint.hash);
        w.str(&s.fingerprint.settings);
        w.u32(12);
        w.u32(s.threads);
        w.bytes.push(0);
        let mut bytes = w.bytes;
        let sum = checksum(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        let read = RunState::decode(&bytes, p).unwrap();
        assert_eq!(read.last_frame, Some(12));
        assert_eq!(read.solver, None);
    }

    #[test]
    fn fingerprints_differ_by_scene_and_settings() {
        let a = Fingerprint::new(b"a", "s");
        assert_eq!(a, Fingerprint::new(b"a", "s"));
        assert_ne!(a.hash, Fingerprint::new(b"b", "s").hash);
        assert_ne!(a.hash, Fingerprint::new(b"a", "t").hash);
    }
}
