//! The output stage's error: [`OutputError`].

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong writing output.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Writing one file of one frame failed (`path` is the file's final name).
    #[error("cannot write frame {frame} to {}: {source}", path.display())]
    Write {
        /// The frame number.
        frame: u32,
        /// The final name of the file that could not be written.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// An output folder could not be created.
    #[error("cannot create output folder {}: {source}", path.display())]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// An output folder exists but a file cannot be created in it.
    #[error("output folder {} is not writable: {source}", path.display())]
    NotWritable {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A scene or fluid name cannot be used in a file name.
    #[error("the name {name:?} cannot be used in an output file name: {reason}")]
    InvalidName {
        /// The name.
        name: String,
        /// Why not.
        reason: &'static str,
    },
    /// Two fluids of one frame share a name, so their `.pdc` files would collide.
    #[error("frame {frame}: two fluids are named {name:?}, their .pdc files would collide")]
    DuplicateFluid {
        /// The frame number.
        frame: u32,
        /// The shared name.
        name: String,
    },
    /// An object's mesh could not be written to the `Geo` folder.
    #[error("cannot write the mesh of object {object:?} to {}: {source}", path.display())]
    Geometry {
        /// The object's name.
        object: String,
        /// The mesh file's final name.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The frame rate is not in `(0, 6000]` frames per second.
    #[error("FramesPerSecond must be in (0, 6000] for output, got {0}")]
    InvalidFrameRate(f64),
    /// A frame's Maya tick is beyond what an `f64` counts exactly (2^53), so `.pdc` names
    /// of different frames could be the same.
    #[error(
        "frame {frame} at FramesPerSecond {fps} is Maya tick {tick:.0}, beyond 2^53 where ticks stop being exact and two frames' .pdc files could share a name; raise FramesPerSecond or simulate fewer frames"
    )]
    TickBeyondExact {
        /// The last frame.
        frame: u32,
        /// The frame rate (1/s).
        fps: f64,
        /// Its tick, as computed.
        tick: f64,
    },
    /// The writer thread could not be started.
    #[error("cannot start the output writer thread: {0}")]
    Spawn(#[source] io::Error),
    /// The writer thread panicked (a bug).
    #[error("the output writer thread panicked")]
    WriterPanicked,
    /// Surfacing a frame failed.
    #[error("surface: {0}")]
    Surface(crate::surface::SurfaceError),
    /// `surface` output was asked for on a layout without surface settings (a bug).
    #[error("surface output asked for without surface settings (OutputLayout::with_surface)")]
    NoSurfaceSettings,
}

impl OutputError {
    /// A copy of `self` (io errors are re-created from their OS code, or kind and
    /// message), so that [`crate::output::FrameWriter::submit`] can report an error that
    /// [`crate::output::FrameWriter::finish`] reports again.
    pub(crate) fn duplicate(&self) -> OutputError {
        fn dup(e: &io::Error) -> io::Error {
            match e.raw_os_error() {
                Some(code) => io::Error::from_raw_os_error(code),
                None => io::Error::new(e.kind(), e.to_string()),
            }
        }
        match self {
            OutputError::Write {
                frame,
                path,
                source,
            } => OutputError::Write {
                frame: *frame,
                path: path.clone(),
                source: dup(source),
            },
            OutputError::CreateDir { path, source } => OutputError::CreateDir {
                path: path.clone(),
                source: dup(source),
            },
            OutputError::NotWritable { path, source } => OutputError::NotWritable {
                path: path.clone(),
                source: dup(source),
            },
            OutputError::InvalidName { name, reason } => OutputError::InvalidName {
                name: name.clone(),
                reason,
            },
            OutputError::DuplicateFluid { frame, name } => OutputError::DuplicateFluid {
                frame: *frame,
                name: name.clone(),
            },
            OutputError::Geometry {
                object,
                path,
                source,
            } => OutputError::Geometry {
                object: object.clone(),
                path: path.clone(),
                source: dup(source),
            },
            OutputError::InvalidFrameRate(f) => OutputError::InvalidFrameRate(*f),
            OutputError::TickBeyondExact { frame, fps, tick } => OutputError::TickBeyondExact {
                frame: *frame,
                fps: *fps,
                tick: *tick,
            },
            OutputError::Spawn(e) => OutputError::Spawn(dup(e)),
            OutputError::WriterPanicked => OutputError::WriterPanicked,
            OutputError::Surface(m) => OutputError::Surface(m.clone()),
            OutputError::NoSurfaceSettings => OutputError::NoSurfaceSettings,
        }
    }
}
