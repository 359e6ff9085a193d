//! Frame output: `.sim` files and Maya `.pdc` particle caches, written atomically on a
//! background thread.
//!
//! Entry points: [`FrameRecord`] (one recorded frame, in scene order), [`OutputLayout`]
//! (where each file goes), [`FrameWriter`] (the background writer the run loop feeds),
//! [`write_frame_files`] (one frame, synchronously), [`sim::write_sim`] and
//! [`pdc::write_pdc`] (the encoders), [`geo::write_object_meshes`] (each object's mesh,
//! once, into `<SceneName>Geo/`). For other applications (`--format usd,ply,vtk`):
//! [`usd`], [`ply`], [`vtk`] (the encoders and paths), [`interchange`] (their per-frame
//! dispatch in the writer), [`stage_info`] (what the USD stage needs beyond the frames).
//! Reading back: [`sim::read_sim`], [`pdc::read_pdc`], and [`open::open_regular_bounded`]
//! (how any file in a run folder is opened: a regular file of bounded size, never
//! through a symlink).
//! The run folder's own files: [`lock`], [`clean`] (opened by [`open`] too);
//! [`test_hook`] (test-only hard stops).
//!
//! Typical use in a run loop:
//!
//! ```no_run
//! # use softsub::output::*;
//! # fn run(frames: Vec<FrameRecord>) -> Result<(), OutputError> {
//! let layout = OutputLayout::new(
//!     "scenes/honey.scene".as_ref(), "honey", 24.0, None, OutputFormats::default())?;
//! layout.prepare()?; // fail before simulating if the folder is not writable
//! let writer = FrameWriter::start(layout)?;
//! for frame in frames {
//!     writer.submit(frame)?; // blocks when the disk falls behind
//! }
//! let stats = writer.finish()?;
//! println!("{} files, {} bytes", stats.files, stats.bytes);
//! # Ok(()) }
//! ```

pub mod clean;
pub mod error;
pub mod frame;
pub mod frame_size;
pub mod geo;
pub mod interchange;
pub mod layout;
pub mod lock;
pub mod open;
pub mod pdc;
pub mod ply;
pub mod save;
pub mod sim;
pub mod stage_info;
pub mod surface;
pub mod test_hook;
pub mod usd;
pub mod vtk;
pub mod writer;

pub use error::OutputError;
pub use frame::{FluidFrame, FrameRecord, ObjectFrame};
pub use layout::{OutputFormats, OutputLayout, ParseFormatsError};
pub use writer::{FrameWriter, WriteStats, write_frame_files};
