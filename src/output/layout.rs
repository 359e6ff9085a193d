//! Where each output file goes (contract: `shared/spec/scene-format.md`, sections
//! `.sim` and "Maya particle cache").
//!
//! Entry points: [`OutputLayout::new`] (from the scene file's path, the scene's name and
//! frame rate, the optional `--out DIR`), [`OutputLayout::prepare`] (create the folders
//! and check they are writable, before the run starts), the path helpers
//! [`OutputLayout::sim_path`], [`OutputLayout::pdc_path`], [`OutputLayout::geo_dir`];
//! [`OutputFormats`] (parsed from the CLI's `--format sim,pdc`).
//!
//! Layout, with `<dir>` = `<scene folder>/<SceneName>Sim/` or the `--out DIR` given:
//!
//! | file                 | path                                   |
//! |----------------------|----------------------------------------|
//! | frame `n` `.sim`     | `<dir>/<SceneName>.<n:04>.sim`         |
//! | fluid `f` at frame `n` | `<dir>/pdc/<f>.<tick>.pdc`           |
//! | object meshes        | `<dir>/<SceneName>Geo/`                |
//!
//! `tick = round(n × 6000 / FramesPerSecond)`: Maya's 6000 ticks per second, rounded to
//! the nearest integer (ties away from zero) when the frame rate does not divide 6000
//! (250 ticks a frame at 24 fps, 200 at 30 fps). Frame rates above 6000 fps are refused
//! since two frames would then share a tick, hence a file name.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use super::error::OutputError;
use super::stage_info::StageInfo;

/// Maya's time unit: ticks per second.
pub const TICKS_PER_SECOND: f64 = 6000.0;

/// 2^53: below it an `f64` holds every integer, so every frame's tick is its own.
pub const MAX_EXACT_TICK: f64 = 9_007_199_254_740_992.0;

/// Which file kinds to write. Default: both.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutputFormats {
    /// Write one `.sim` file per frame.
    pub sim: bool,
    /// Write one Maya `.pdc` file per fluid per frame.
    pub pdc: bool,
    /// Write the USD stage `<SceneName>.usd` and one clip layer per frame ([`super::usd`]).
    pub usd: bool,
    /// Write one binary PLY point cloud per fluid per frame ([`super::ply`]).
    pub ply: bool,
    /// Write one VTK `.vtp` per fluid per frame and the `.pvd` collection ([`super::vtk`]).
    pub vtk: bool,
    /// Write one surface mesh `surface/<FluidName>.<frame:04>.obj` per fluid per frame.
    pub surface: bool,
}

impl Default for OutputFormats {
    fn default() -> Self {
        OutputFormats {
            sim: true,
            pdc: true,
            ..OutputFormats::NONE
        }
    }
}

impl OutputFormats {
    /// No format chosen.
    pub const NONE: OutputFormats = OutputFormats {
        sim: false,
        pdc: false,
        usd: false,
        ply: false,
        vtk: false,
        surface: false,
    };

    /// Each format's name with whether it is chosen, in [`FORMAT_NAMES`] order.
    pub fn chosen(&self) -> [(&'static str, bool); FORMAT_NAMES.len()] {
        [
            ("sim", self.sim),
            ("pdc", self.pdc),
            ("usd", self.usd),
            ("ply", self.ply),
            ("vtk", self.vtk),
            ("surface", self.surface),
        ]
    }
}

/// The format names [`OutputFormats::from_str`] accepts.
pub const FORMAT_NAMES: [&str; 6] = ["sim", "pdc", "usd", "ply", "vtk", "surface"];

/// A `--format` value that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseFormatsError {
    /// A comma-separated item is not a known format.
    #[error(
        "unknown output format \"{0}\" (allowed: sim, pdc, usd, ply, vtk, surface, comma-separated)"
    )]
    Unknown(String),
    /// The list is empty.
    #[error(
        "empty output format list (allowed: sim, pdc, usd, ply, vtk, surface, comma-separated)"
    )]
    Empty,
    /// One item of the list is empty (two commas in a row, or one at an end).
    #[error(
        "`{list}`: item {item} of the comma list is empty (a stray comma?); each item must be one of sim, pdc, usd, ply, vtk, surface"
    )]
    EmptyItem {
        /// The whole list as given.
        list: String,
        /// Which item (from 1).
        item: usize,
    },
}

impl FromStr for OutputFormats {
    type Err = ParseFormatsError;

    /// Parses a comma-separated list such as `sim,pdc`, `pdc` or `sim`; spaces around
    /// items are ignored, repeats are harmless, names are case-sensitive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut formats = OutputFormats::NONE;
        if s.trim().is_empty() {
            return Err(ParseFormatsError::Empty);
        }
        for (k, item) in s.split(',').map(str::trim).enumerate() {
            match item {
                "sim" => formats.sim = true,
                "pdc" => formats.pdc = true,
                "usd" => formats.usd = true,
                "ply" => formats.ply = true,
                "vtk" => formats.vtk = true,
                "surface" => formats.surface = true,
                "" => {
                    return Err(ParseFormatsError::EmptyItem {
                        list: s.to_string(),
                        item: k + 1,
                    });
                }
                other => return Err(ParseFormatsError::Unknown(other.to_string())),
            }
        }
        Ok(formats)
    }
}

impl fmt::Display for OutputFormats {
    /// The `--format` spelling: the chosen names comma-separated in [`FORMAT_NAMES`]
    /// order (`sim,pdc`, `sim,usd,ply`, ...), or `none`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self
            .chosen()
            .iter()
            .filter(|(_, on)| *on)
            .map(|(name, _)| *name)
            .collect();
        if names.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&names.join(","))
        }
    }
}

/// Where each output file of one run goes. Cheap to clone.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputLayout {
    scene_name: String,
    frames_per_second: f64,
    sim_dir: PathBuf,
    geo_dir: PathBuf,
    formats: OutputFormats,
    sync: bool,
    stage_info: Option<Arc<StageInfo>>,
    surface: Option<std::sync::Arc<crate::surface::SurfaceJob>>,
}

impl OutputLayout {
    /// The layout of a run of the scene at `scene_path` named `scene_name`, recorded at
    /// `fps` frames per second (1/s), into `out_dir` (`--out DIR`) or, without one,
    /// `<scene folder>/<SceneName>Sim/`.
    ///
    /// Errors: [`OutputError::InvalidName`] when `scene_name` cannot be a file name
    /// (empty, `.`/`..`, a path separator or NUL); [`OutputError::InvalidFrameRate`]
    /// unless `0 < fps <= 6000` and finite.
    pub fn new(
        scene_path: &Path,
        scene_name: &str,
        fps: f64,
        out_dir: Option<PathBuf>,
        formats: OutputFormats,
    ) -> Result<OutputLayout, OutputError> {
        check_file_component(scene_name)?;
        if !(fps.is_finite() && fps > 0.0 && fps <= TICKS_PER_SECOND) {
            return Err(OutputError::InvalidFrameRate(fps));
        }
        let scene_folder = scene_path.parent().unwrap_or(Path::new(""));
        let sim_dir = out_dir.unwrap_or_else(|| scene_folder.join(format!("{scene_name}Sim")));
        // Inside the output folder, so a run needs nothing writable but that folder.
        let geo_dir = sim_dir.join(geo_folder_name(scene_name));
        Ok(OutputLayout {
            scene_name: scene_name.to_string(),
            frames_per_second: fps,
            sim_dir,
            geo_dir,
            formats,
            sync: false,
            stage_info: None,
            surface: None,
        })
    }

    /// Same layout, with `sync_data` before each rename on (`true`) or off (`false`,
    /// the default). See [`super::writer`] for what it buys and costs.
    pub fn with_sync(mut self, sync: bool) -> OutputLayout {
        self.sync = sync;
        self
    }

    /// Same layout, with what the USD stage needs beyond the frames (each fluid's
    /// width and colour, each object's mesh). Without it a stage has no widths, colours
    /// or object geometry (only transforms).
    pub fn with_stage_info(mut self, info: StageInfo) -> OutputLayout {
        self.stage_info = Some(Arc::new(info));
        self
    }

    /// What [`Self::with_stage_info`] set.
    pub fn stage_info(&self) -> Option<&StageInfo> {
        self.stage_info.as_deref()
    }

    /// Same layout, surfacing each frame with `job` when the `surface` format is on.
    pub fn with_surface(mut self, job: crate::surface::SurfaceJob) -> OutputLayout {
        self.surface = Some(std::sync::Arc::new(job));
        self
    }

    /// The surface settings ([`Self::with_surface`]), if any.
    pub fn surface_job(&self) -> Option<&crate::surface::SurfaceJob> {
        self.surface.as_deref()
    }

    /// Whether each file is `sync_data`'d before its rename.
    pub fn sync(&self) -> bool {
        self.sync
    }

    /// The scene's name (prefix of the `.sim` files).
    pub fn scene_name(&self) -> &str {
        &self.scene_name
    }

    /// Frames per second (1/s).
    pub fn frames_per_second(&self) -> f64 {
        self.frames_per_second
    }

    /// The formats written.
    pub fn formats(&self) -> OutputFormats {
        self.formats
    }

    /// The folder of the `.sim` files: `<SceneName>Sim/` or `--out DIR`.
    pub fn sim_dir(&self) -> &Path {
        &self.sim_dir
    }

    /// The folder of the `.pdc` files: `<sim dir>/pdc/`.
    pub fn pdc_dir(&self) -> PathBuf {
        self.sim_dir.join("pdc")
    }

    /// The folder of the USD clip, topology and manifest layers: `<sim dir>/usd/`
    /// ([`super::usd`]; the stage itself is `<sim dir>/<SceneName>.usd`).
    pub fn usd_dir(&self) -> PathBuf {
        self.sim_dir.join("usd")
    }

    /// The folder of the PLY point clouds: `<sim dir>/ply/` ([`super::ply`]).
    pub fn ply_dir(&self) -> PathBuf {
        self.sim_dir.join("ply")
    }

    /// The folder of the VTK files: `<sim dir>/vtk/` ([`super::vtk`]).
    pub fn vtk_dir(&self) -> PathBuf {
        self.sim_dir.join("vtk")
    }

    /// The folder of the surface meshes: `<sim dir>/surface/` ([`super::surface`]).
    pub fn surface_dir(&self) -> PathBuf {
        self.sim_dir.join("surface")
    }

    /// The folder for the objects' meshes, `<sim dir>/<SceneName>Geo/` (inside the
    /// output folder, so an unwritable parent does not fail a run whose `--out` is
    /// writable). Not created by [`Self::prepare`].
    pub fn geo_dir(&self) -> &Path {
        &self.geo_dir
    }

    /// `<sim dir>/<SceneName>.<frame:04>.sim` (more digits past frame 9999).
    pub fn sim_path(&self, frame: u32) -> PathBuf {
        self.sim_dir
            .join(format!("{}.{frame:04}.sim", self.scene_name))
    }

    /// Maya's tick of frame `frame`: `round(frame × 6000 / FramesPerSecond)`.
    pub fn tick(&self, frame: u32) -> u64 {
        // frame ≤ u32::MAX and fps ≥ 1/…: the product is far inside f64's exact range
        // for any realistic run; `as` saturates rather than wrapping otherwise.
        (f64::from(frame) * TICKS_PER_SECOND / self.frames_per_second).round() as u64
    }

    /// Checks that every frame up to `last_frame` has its own exact tick (a `.pdc` name
    /// of its own): the tick stays below 2^53, where `f64` counts every integer.
    ///
    /// Errors: [`OutputError::TickBeyondExact`] (only when `.pdc` files are written).
    pub fn check_ticks(&self, last_frame: u32) -> Result<(), OutputError> {
        let tick = f64::from(last_frame) * TICKS_PER_SECOND / self.frames_per_second;
        if self.formats.pdc && tick >= MAX_EXACT_TICK {
            return Err(OutputError::TickBeyondExact {
                frame: last_frame,
                fps: self.frames_per_second,
                tick,
            });
        }
        Ok(())
    }

    /// `<sim dir>/pdc/<fluid_name>.<tick>.pdc`. The name is not checked here; the
    /// writer checks it with [`check_file_component`].
    pub fn pdc_path(&self, fluid_name: &str, frame: u32) -> PathBuf {
        self.pdc_dir()
            .join(format!("{fluid_name}.{}.pdc", self.tick(frame)))
    }

    /// Each format's folder with whether this layout's formats write into it.
    fn format_folders(&self) -> [(bool, PathBuf); 5] {
        let f = &self.formats;
        [
            (f.pdc, self.pdc_dir()),
            (f.usd, self.usd_dir()),
            (f.ply, self.ply_dir()),
            (f.vtk, self.vtk_dir()),
            (f.surface, self.surface_dir()),
        ]
    }

    /// The folders the chosen formats write into, the sim folder first: what
    /// [`Self::prepare`] makes.
    pub fn folders(&self) -> Vec<PathBuf> {
        let chosen = self.format_folders().into_iter().filter(|(on, _)| *on);
        std::iter::once(self.sim_dir.clone())
            .chain(chosen.map(|(_, d)| d))
            .collect()
    }

    /// Every folder a run or an export of this scene may write into, whatever the
    /// formats: the sim folder, each format's folder and the objects' meshes.
    pub fn every_folder(&self) -> Vec<PathBuf> {
        std::iter::once(self.sim_dir.clone())
            .chain(self.format_folders().into_iter().map(|(_, d)| d))
            .chain(std::iter::once(self.geo_dir.clone()))
            .collect()
    }

    /// Creates the output folders the chosen formats need and checks each is writable
    /// (by creating and removing a probe file), so a run fails before simulating rather
    /// than at its first frame.
    pub fn prepare(&self) -> Result<(), OutputError> {
        for dir in self.folders() {
            std::fs::create_dir_all(&dir).map_err(|source| OutputError::CreateDir {
                path: dir.clone(),
                source,
            })?;
            let probe = dir.join(format!(".softsub-probe-{}", std::process::id()));
            std::fs::File::create(&probe).map_err(|source| OutputError::NotWritable {
                path: dir.clone(),
                source,
            })?;
            std::fs::remove_file(&probe).map_err(|source| OutputError::NotWritable {
                path: dir.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

/// Checks that `name` (a scene or fluid name) can be used as one file-name component:
/// not empty, not `.` or `..`, no `/`, `\` or NUL.
pub fn check_file_component(name: &str) -> Result<(), OutputError> {
    let reason = if name.is_empty() {
        Some("it is empty")
    } else if name == "." || name == ".." {
        Some("it is a relative folder name")
    } else if name.contains(['/', '\\']) {
        Some("it contains a path separator")
    } else if name.contains('\0') {
        Some("it contains a NUL character")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(OutputError::InvalidName {
            name: name.to_string(),
            reason,
        }),
        None => Ok(()),
    }
}

/// The `Filename` a `.sim` file gives object `object` of scene `scene`:
/// `<SceneName>Geo/<ObjectName>.obj`, relative to the folder of the `.sim` file itself
/// (`<SceneName>Sim/` or `--out DIR`), where [`crate::run::simulate`] writes the object's
/// mesh once before frame 0. (The thesis, §4.3, puts the `Geo` folder beside the `Sim`
/// one; inside it, a run writes only into its output folder, and the relative path
/// stays valid wherever the folder is moved.)
pub fn object_mesh_filename(scene: &str, object: &str) -> String {
    format!("{}/{object}.obj", geo_folder_name(scene))
}

/// The name of the folder that holds a scene's object meshes: `<SceneName>Geo`.
pub fn geo_folder_name(scene: &str) -> String {
    format!("{scene}Geo")
}
