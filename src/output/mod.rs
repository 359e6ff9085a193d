//! Frame output: `.sim` files and Maya `.pdc` particle caches, written atomically on a
//! background thread.
//!
//! Entry points: [`FrameRecord`] (one recorded frame, in scene order), [`OutputLayout`]
//! (where each file goes), [`FrameWriter`] (the background writer the run loop feeds),
//! [`write_frame_files`] (one frame, synchronously), [`sim::write_sim`] and
//! [`pdc::write_pdc`] (the encoders), [`geo::write_object_meshes`] (each object's mesh,
//! once, into `<SceneName>Geo/`).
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

pub mod export;
pub mod geo;
pub mod interchange;
pub mod layout;
pub mod pdc;
pub mod ply;
pub mod sim;
pub mod usd;
pub mod vtk;
pub mod writer;

pub use layout::{OutputFormats, OutputLayout, ParseFormatsError};
pub use writer::{FrameWriter, OutputError, WriteStats, write_frame_files};

/// One recorded frame, everything in scene order (the order of the scene file).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Frame number: 0 is the initial state, 1 the first simulated frame.
    pub number: u32,
    /// Simulated time (seconds): `number / FramesPerSecond`.
    pub time: f64,
    /// One entry per fluid, in scene order.
    pub fluids: Vec<FluidFrame>,
    /// One entry per object, in scene order.
    pub objects: Vec<ObjectFrame>,
}

/// The state of one fluid at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidFrame {
    /// The fluid's `Name` (also its Maya particle shape's name).
    pub name: String,
    /// Positions (length), in the scene file's particle order.
    pub positions: Vec<[f32; 3]>,
    /// Velocities (length/time), same order.
    pub velocities: Vec<[f32; 3]>,
    /// Index in the scene of the fluid's first particle: particle `k` of this fluid has
    /// `particleId = first_id + k` (global scene order: fluids in file order, each
    /// fluid's particles in file order).
    pub first_id: u32,
}

/// The state of one object at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectFrame {
    /// The object's `Name`.
    pub name: String,
    /// Uniform scale.
    pub uniform_scale: f64,
    /// Position of the body's origin (length).
    pub position: [f64; 3],
    /// Unit quaternion `x y z w`.
    pub rotation: [f64; 4],
    /// The object's mesh file, as written in the `.sim` file.
    pub filename: String,
}
