//! Writing a frame's files, atomically, on a background thread.
//!
//! Entry points: [`FrameWriter::start`] / [`FrameWriter::submit`] /
//! [`FrameWriter::finish`] (the background writer the run loop feeds), and
//! [`write_frame_files`] (the same work, synchronously, for one frame).
//!
//! # Atomicity
//! Every file is written to a temporary name in its final folder,
//! `.<final name>.tmp-<pid>`, flushed, closed, then `rename`d over the final name
//! (atomic on POSIX file systems within one folder). A run killed at any moment never
//! leaves a half-written file under a final name; at worst a `.….tmp-<pid>` file
//! remains (a failed write removes its own). Within a frame the `.pdc` files are
//! written first and the `.sim` file last, so a frame's `.sim` existing means its
//! caches exist too.
//!
//! # Durability (`sync_data`)
//! Off by default ([`OutputLayout::with_sync`] turns it on). Rename without a sync
//! already gives the guarantee that matters here, against the *process* being killed:
//! the kernel holds the data and will write it. Only a power loss or kernel crash
//! right after a rename can leave a final-named file empty or short, and a lost frame
//! is recomputed by rerunning. With sync on, each file is `sync_data`'d before its
//! rename and each folder `sync_all`'d after the frame's renames (Unix); this costs a
//! device flush per file. Measured on the development VM (ext4 on a virtual disk, one
//! frame of 100 000 particles, `.sim` + `.pdc`, release build): about 33–40 ms without
//! sync, 37–46 ms with it; on a real disk without a write cache the flushes cost far
//! more. Re-measure with the `#[ignore]`d `time_100k_particle_frame` test in
//! `tests/integration/output_formats.rs`.
//!
//! # Back-pressure
//! Frames travel to the writer thread through a bounded channel
//! ([`DEFAULT_QUEUE_FRAMES`] frames; the run loop queues fewer large frames:
//! [`crate::backend::memory::queue_frames_for`] keeps the queue under 16 MiB): when the disk is slower than the
//! simulation, [`FrameWriter::submit`] blocks instead of queueing frames without bound.
//! Frames alive at once: the queue's, plus the one being written, plus the one the
//! caller is handing over.
//!
//! # Surfaces
//! With the `surface` format the writer thread also makes each frame's meshes
//! ([`crate::surface`]) before writing them (OBJ, and the USD clip's `_surface` meshes),
//! on a rayon pool of its own, so the solver goes on with the next frames meanwhile,
//! as far as the queue lets it; [`WriteStats::mesher`] is the time it took.

use std::collections::HashSet;
use std::fs::{self, File};
use std::io;
use std::path::Path;
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::error::OutputError;
use super::frame::FrameRecord;
use super::interchange::InterchangeWriters;
use super::layout::{OutputLayout, check_file_component};
use super::usd::SurfaceMesh;
use super::{pdc, sim};

/// Frames the channel to the writer thread holds before [`FrameWriter::submit`] blocks
/// (plus the one being written).
pub const DEFAULT_QUEUE_FRAMES: usize = crate::backend::memory::QUEUE_FRAMES;

/// What a [`FrameWriter`] wrote.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriteStats {
    /// Frames completely written.
    pub frames: u64,
    /// Files written (`.sim` and `.pdc`).
    pub files: u64,
    /// Bytes written, all files together.
    pub bytes: u64,
    /// Time the writer thread spent writing (not waiting for frames), meshing included.
    pub busy: Duration,
    /// Of `busy`, the time spent making surfaces (the `surface` format).
    pub mesher: Duration,
}

/// Writes every file of `frame` that `layout`'s formats ask for, each atomically
/// (module docs), creating folders as needed: the `.pdc` of each fluid, then the
/// `.sim`. Returns the number of files written.
///
/// Errors: [`OutputError::InvalidName`] / [`OutputError::DuplicateFluid`] for fluid
/// names that cannot name distinct `.pdc` files (checked before anything is written);
/// [`OutputError::CreateDir`]; [`OutputError::Write`] naming the frame and file.
pub fn write_frame_files(layout: &OutputLayout, frame: &FrameRecord) -> Result<usize, OutputError> {
    let mut mesher = Duration::ZERO;
    write_frame(layout, &mut InterchangeWriters::new(), frame, &mut mesher).map(|(files, _)| files)
}

/// [`write_frame_files`], also returning the bytes written.
/// `mesher` gains the time spent making the frame's surfaces.
fn write_frame(
    layout: &OutputLayout,
    interchange: &mut InterchangeWriters,
    frame: &FrameRecord,
    mesher: &mut Duration,
) -> Result<(usize, u64), OutputError> {
    let formats = layout.formats();
    let mut files = 0;
    let mut bytes = 0;
    if formats.pdc || formats.ply || formats.vtk {
        let mut seen = HashSet::with_capacity(frame.fluids.len());
        for fluid in &frame.fluids {
            check_file_component(&fluid.name)?;
            if !seen.insert(fluid.name.as_str()) {
                return Err(OutputError::DuplicateFluid {
                    frame: frame.number,
                    name: fluid.name.clone(),
                });
            }
        }
    }
    if formats.pdc {
        let dir = layout.pdc_dir();
        create_dir(&dir)?;
        for fluid in &frame.fluids {
            let path = layout.pdc_path(&fluid.name, frame.number);
            bytes += write_atomic(&path, frame.number, layout.sync(), |f| {
                pdc::write_pdc(fluid, f)
            })?;
            files += 1;
        }
        if layout.sync() && !frame.fluids.is_empty() {
            sync_dir(&dir, frame.number)?;
        }
    }
    let save = |path: &Path, n: u32, encode: &mut dyn FnMut(&mut File) -> io::Result<()>| {
        write_atomic(path, n, layout.sync(), encode)
    };
    // The surfaces first: the USD clip holds them too.
    let surfaces = if formats.surface {
        let job = layout.surface_job().ok_or(OutputError::NoSurfaceSettings)?;
        let started = Instant::now();
        let s = super::surface::surface_frame(job, frame).map_err(OutputError::Surface)?;
        *mesher += started.elapsed();
        s
    } else {
        Vec::new()
    };
    let vertices: Vec<Vec<[f32; 3]>> = if formats.usd {
        surfaces.iter().map(super::surface::usd_vertices).collect()
    } else {
        Vec::new()
    };
    let meshes: Vec<SurfaceMesh<'_>> = (frame.fluids.iter().zip(&surfaces).zip(&vertices))
        .map(|((f, s), v)| SurfaceMesh {
            fluid: &f.name,
            vertices: v,
            normals: &s.mesh.normals,
            triangles: &s.mesh.triangles,
        })
        .collect();
    let (f, b) = interchange.write_frame(layout, &save, frame, &meshes)?;
    files += f;
    bytes += b;
    drop(meshes);
    drop(vertices);
    if formats.surface {
        let s = super::surface::write_surfaces(layout, frame, &surfaces)?;
        files += s.files;
        bytes += s.bytes;
    }
    drop(surfaces);
    if formats.sim {
        let dir = layout.sim_dir();
        create_dir(dir)?;
        let path = layout.sim_path(frame.number);
        bytes += write_atomic(&path, frame.number, layout.sync(), |f| {
            sim::write_sim(frame, f)
        })?;
        files += 1;
        if layout.sync() {
            sync_dir(dir, frame.number)?;
        }
    }
    bytes += interchange.finish_frame(layout, &save, frame)?;
    Ok((files, bytes))
}

/// Lowers the calling thread's scheduling priority (Linux: `nice` 10 for this thread
/// alone), so that the solver's threads run first and the mesher takes the rest.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain system calls on the calling thread's own id.
        let rc = unsafe {
            let tid = libc::gettid();
            libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10)
        };
        if rc != 0 {
            log::debug!(
                "mesher thread: setpriority failed: {}",
                io::Error::last_os_error()
            );
        }
    }
}

fn create_dir(dir: &Path) -> Result<(), OutputError> {
    fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })
}

/// Makes the folder's entries (the renames) durable. A no-op off Unix, where folders
/// cannot be opened as files.
fn sync_dir(dir: &Path, frame: u32) -> Result<(), OutputError> {
    #[cfg(unix)]
    {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|source| OutputError::Write {
                frame,
                path: dir.to_path_buf(),
                source,
            })?;
    }
    #[cfg(not(unix))]
    let _ = (dir, frame);
    Ok(())
}

pub use crate::host::files::temp_path;

/// Writes a file through `encode` under [`temp_path`], optionally `sync_data`s it, and
/// renames it to `path`. On any failure the temporary file is removed (best effort)
/// and nothing appears under `path`. Returns the file's size in bytes.
pub(super) fn write_atomic(
    path: &Path,
    frame: u32,
    sync: bool,
    encode: impl FnOnce(&mut File) -> io::Result<()>,
) -> Result<u64, OutputError> {
    let tmp = temp_path(path);
    let result = (|| {
        let mut file = File::create(&tmp)?;
        encode(&mut file)?;
        if sync {
            file.sync_data()?;
        }
        let bytes = file.metadata()?.len();
        drop(file);
        fs::rename(&tmp, path)?;
        super::test_hook::reached("renamed");
        Ok(bytes)
    })();
    result.map_err(|source| {
        // Nothing useful to do if this fails too (e.g. the create itself failed).
        let _ = fs::remove_file(&tmp);
        OutputError::Write {
            frame,
            path: path.to_path_buf(),
            source,
        }
    })
}

type Failure = Arc<Mutex<Option<OutputError>>>;

/// Work for the writer thread, in order: a frame, or a task run once every frame
/// submitted before it is written (a checkpoint).
enum Job {
    Frame(FrameRecord),
    After(AfterTask),
}

/// A task [`FrameWriter::submit_after`] queues; returns the bytes it wrote.
pub type AfterTask = Box<dyn FnOnce() -> Result<u64, OutputError> + Send>;

/// The background writer: frames go in with [`submit`](Self::submit), a thread writes
/// them in order with [`write_frame_files`]. The first error stops the thread; it is
/// returned by the next `submit` and again by [`finish`](Self::finish). Dropping a
/// `FrameWriter` without `finish` still writes the frames already submitted (and logs an
/// error, if any).
#[derive(Debug)]
pub struct FrameWriter {
    sender: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<WriteStats>>,
    failure: Failure,
    unwritten: Unwritten,
}

/// Frames submitted and not yet written, shared with the writer thread, and whether
/// the thread has ended (then nobody waits for it).
#[derive(Debug, Clone, Default)]
struct Unwritten(Arc<(Mutex<(u64, bool)>, std::sync::Condvar)>);

impl Unwritten {
    fn change(&self, f: impl FnOnce(&mut (u64, bool))) {
        let (m, c) = &*self.0;
        f(&mut m.lock().unwrap_or_else(PoisonError::into_inner));
        c.notify_all();
    }
    fn add(&self) {
        self.change(|s| s.0 += 1);
    }
    fn sub(&self) {
        self.change(|s| s.0 = s.0.saturating_sub(1));
    }
    fn wait_zero(&self) {
        let (m, c) = &*self.0;
        let mut s = m.lock().unwrap_or_else(PoisonError::into_inner);
        while s.0 > 0 && !s.1 {
            s = c.wait(s).unwrap_or_else(PoisonError::into_inner);
        }
    }
    /// A guard that, dropped when the thread ends (a panic too), releases every waiter
    /// for good.
    fn on_exit(&self) -> impl Drop + use<> {
        struct Exit(Unwritten);
        impl Drop for Exit {
            fn drop(&mut self) {
                self.0.change(|s| s.1 = true);
            }
        }
        Exit(self.clone())
    }
}

impl FrameWriter {
    /// Starts the writer thread with a queue of [`DEFAULT_QUEUE_FRAMES`] frames. Does
    /// not create folders: call [`OutputLayout::prepare`] first to fail early.
    pub fn start(layout: OutputLayout) -> Result<FrameWriter, OutputError> {
        Self::start_with_queue(layout, DEFAULT_QUEUE_FRAMES)
    }

    /// [`start`](Self::start) with a queue of `queue_frames` frames (0: every `submit`
    /// waits for the thread to take the frame).
    pub fn start_with_queue(
        layout: OutputLayout,
        queue_frames: usize,
    ) -> Result<FrameWriter, OutputError> {
        Self::start_throttled(layout, queue_frames, Duration::ZERO)
    }

    /// [`start_with_queue`](Self::start_with_queue) on a slow disk: the thread waits
    /// `per_frame` before writing each frame (tests of the back-pressure; 0 for none).
    pub fn start_throttled(
        layout: OutputLayout,
        queue_frames: usize,
        per_frame: Duration,
    ) -> Result<FrameWriter, OutputError> {
        let (sender, receiver) = mpsc::sync_channel::<Job>(queue_frames);
        let failure: Failure = Arc::new(Mutex::new(None));
        let thread_failure = Arc::clone(&failure);
        let unwritten = Unwritten::default();
        let thread_unwritten = unwritten.clone();
        let handle = std::thread::Builder::new()
            .name("softsub-output".into())
            .spawn(move || {
                // However the thread ends, nobody waits for it any more.
                let _done = thread_unwritten.on_exit();
                let mut stats = WriteStats::default();
                let mut interchange = InterchangeWriters::new();
                // Surfaces are made on a pool of their own, at a lower priority: on the
                // solver's pool (the global one) the solver's parallel loops would queue
                // behind the mesher's tasks, and at the same priority a small scene's
                // solver, which wakes its threads many times a frame, would wait for a
                // time slice at each wake-up.
                let pool = if layout.formats().surface {
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(rayon::current_num_threads())
                        .thread_name(|i| format!("softsub-mesher-{i}"))
                        .start_handler(|_| lower_priority())
                        .build()
                        .inspect_err(|e| {
                            log::warn!(
                                "no thread pool for the surfaces ({e}): they share the solver's"
                            )
                        })
                        .ok()
                } else {
                    None
                };
                for job in receiver {
                    let frame = match job {
                        Job::Frame(frame) => {
                            if !per_frame.is_zero() {
                                std::thread::sleep(per_frame);
                            }
                            frame
                        }
                        Job::After(task) => match task() {
                            Ok(bytes) => {
                                stats.bytes += bytes;
                                continue;
                            }
                            Err(e) => {
                                log::error!("{e}");
                                *thread_failure
                                    .lock()
                                    .unwrap_or_else(PoisonError::into_inner) = Some(e);
                                break;
                            }
                        },
                    };
                    let started = Instant::now();
                    let mut mesher = Duration::ZERO;
                    let mut write = || write_frame(&layout, &mut interchange, &frame, &mut mesher);
                    let written = match &pool {
                        Some(p) => p.install(write),
                        None => write(),
                    };
                    let number = frame.number;
                    drop(frame);
                    thread_unwritten.sub();
                    match written {
                        Ok((files, bytes)) => {
                            stats.frames += 1;
                            stats.files += files as u64;
                            stats.bytes += bytes;
                            stats.busy += started.elapsed();
                            stats.mesher += mesher;
                            log::debug!(
                                "wrote frame {number} ({files} files, {bytes} bytes) in {:?}",
                                started.elapsed()
                            );
                        }
                        Err(e) => {
                            log::error!("{e}");
                            *thread_failure
                                .lock()
                                .unwrap_or_else(PoisonError::into_inner) = Some(e);
                            break; // drops the receiver: `submit` sees it at once
                        }
                    }
                }
                stats
            })
            .map_err(OutputError::Spawn)?;
        Ok(FrameWriter {
            sender: Some(sender),
            handle: Some(handle),
            failure,
            unwritten,
        })
    }

    /// Waits until every frame submitted so far is written and freed (or the writer
    /// has stopped). The run loop calls it before a large frame's snapshot is built,
    /// so that a snapshot and the previous frame are never held at once.
    pub fn wait_written(&self) {
        self.unwritten.wait_zero();
    }

    /// Queues `frame` for writing; blocks while the queue is full (back-pressure).
    ///
    /// Errors: the writer thread's error, if it has failed (on this frame's
    /// predecessors; this frame is then not written); [`OutputError::WriterPanicked`].
    pub fn submit(&self, frame: FrameRecord) -> Result<(), OutputError> {
        self.unwritten.add();
        let sent = self.send(Job::Frame(frame));
        if sent.is_err() {
            self.unwritten.sub();
        }
        sent
    }

    /// Queues `task` to run on the writer thread once every frame submitted before it
    /// is written (its error stops the writer like a frame's).
    pub fn submit_after(&self, task: AfterTask) -> Result<(), OutputError> {
        self.send(Job::After(task))
    }

    fn send(&self, job: Job) -> Result<(), OutputError> {
        if let Some(e) = self.failure() {
            return Err(e);
        }
        let sent = match &self.sender {
            Some(sender) => sender.send(job).is_ok(),
            None => false,
        };
        if sent {
            Ok(())
        } else {
            Err(self.failure().unwrap_or(OutputError::WriterPanicked))
        }
    }

    /// Waits until every submitted frame is written and the thread has ended.
    ///
    /// Errors: the first error of the writer thread; [`OutputError::WriterPanicked`].
    pub fn finish(mut self) -> Result<WriteStats, OutputError> {
        drop(self.sender.take());
        let joined = match self.handle.take() {
            Some(handle) => handle.join().map_err(|_| OutputError::WriterPanicked),
            None => Err(OutputError::WriterPanicked),
        };
        let failure = self
            .failure
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        match failure {
            Some(e) => Err(e),
            None => joined,
        }
    }

    fn failure(&self) -> Option<OutputError> {
        self.failure
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_ref()
            .map(OutputError::duplicate)
    }
}

impl Drop for FrameWriter {
    fn drop(&mut self) {
        drop(self.sender.take());
        if let Some(handle) = self.handle.take()
            && handle.join().is_err()
        {
            log::error!("the output writer thread panicked");
        }
    }
}
