//! A recorded run read back from disk: the frames a `softsub run` wrote, for the
//! commands that work on a run after the fact (rendering, surfacing, exporting).
//!
//! Entry points: [`RecordedRun::open`] (a run's `Sim` folder, an `--out` folder, or the
//! scene file whose default `Sim` folder to read), [`RecordedRun::select`] (the frames of
//! an inclusive [`FrameRange`], `A..B`, so that a job can be split across machines), and
//! [`RecordedRun::check_frames`] (before a command writes anything: the chosen frames'
//! `.sim` files complete and numbered as named, and which `.pdc` caches are missing), and
//! [`RecordedRun::read_frame`] (one frame as a [`FrameRecord`], positions from the
//! `.sim` file and velocities from the `.pdc` caches where they exist).
//!
//! A frame counts as recorded when its `.sim` file, named `<SceneName>.<frame:04>.sim`,
//! exists: the writer renames a frame's `.pdc` files into place before its `.sim` file
//! (see [`crate::output::writer`]). A folder may hold the frames of several scenes; the
//! scene given picks its own. Every frame file is opened with
//! [`crate::output::open::open_regular_bounded`] (no symlink, FIFO or device; at most
//! `sim_bound` or [`pdc_bound`] bytes), and a `.sim` whose `<Frame Number>` is not the
//! number in its name is refused. The frames are read at the rate they were recorded at,
//! from their `Time` ([`RecordedRun::frames_per_second`]), even when the scene's
//! `FramesPerSecond` changed after the run (with a warning).
//!
//! A pouring run (issue 26: a fluid with an emitter or a lifespan, or one a sink
//! removes, [`SceneDesc::fluid_changes_count`]) records each such fluid's own count
//! and ids in every frame: its frames are read with the count their `.sim` gives
//! (0 included), at most the fluid's peak ([`crate::world::fluid_peak`] by the last
//! recorded frame, one frame's births of slack), with its `<Ids>` (strictly
//! ascending), and its `.pdc` cache must hold exactly those ids. A fluid whose count
//! cannot change must have the scene's count in every frame, its ids (when written)
//! its scene-order ones.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use std::collections::BTreeMap;
use std::io::Read;

use crate::output::frame::{FluidFrame, FrameRecord};
use crate::output::layout::{OutputFormats, OutputLayout};
use crate::output::open::{Bound, OpenError, open_regular_bounded, read_regular_bounded};
use crate::output::{pdc, sim};
use crate::scene::{SceneDesc, SceneError, load_scene};

/// Errors reading a recorded run.
#[derive(Debug, thiserror::Error)]
pub enum RecordedError {
    /// The folder or file cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// What could not be read.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The folder holds no `<SceneName>.<frame>.sim` files.
    #[error("{} holds no recorded frames (no <SceneName>.<frame>.sim files)", dir.display())]
    NoFrames {
        /// The folder.
        dir: PathBuf,
    },
    /// Frames of more than one scene are in the folder.
    #[error("{} holds frames of several scenes ({names}); pass the scene with --scene", dir.display())]
    SeveralScenes {
        /// The folder.
        dir: PathBuf,
        /// The scene names found, comma-separated.
        names: String,
    },
    /// No scene file was found for the frames.
    #[error("no scene named {name:?} found beside {} (looked for {looked}); pass it with --scene", dir.display())]
    SceneNotFound {
        /// The scene name the frames carry.
        name: String,
        /// The frames' folder.
        dir: PathBuf,
        /// Where it looked.
        looked: String,
    },
    /// The scene given does not name the frames' scene.
    #[error("the scene {} is named {scene:?} but the frames in {} are of {frames:?}", path.display(), dir.display())]
    SceneMismatch {
        /// The scene file.
        path: PathBuf,
        /// Its `Name`.
        scene: String,
        /// The frames' folder.
        dir: PathBuf,
        /// The frames' scene name.
        frames: String,
    },
    /// The scene file is invalid.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A frame range asks for frames that were not recorded.
    #[error("frames {range}: {reason}")]
    Range {
        /// The range asked for.
        range: FrameRange,
        /// What is wrong (which frames are missing, or the last one recorded).
        reason: String,
    },
    /// A frame file is not a regular file of bounded size, or does not open
    /// ([`crate::output::open::open_regular_bounded`]).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A recorded file is damaged or does not match the scene.
    #[error("{}: {reason}", path.display())]
    Damaged {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// An inclusive range of frame numbers, `A..B` (or one frame, `A`), as the command line
/// writes it: `--frames 0..49` and `--frames 50..99` together are `--frames 0..99`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRange {
    /// First frame (inclusive).
    pub first: u32,
    /// Last frame (inclusive).
    pub last: u32,
}

impl std::fmt::Display for FrameRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}..{}", self.first, self.last)
    }
}

impl FromStr for FrameRange {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let number = |t: &str| {
            t.trim().parse::<u32>().map_err(|_| {
                format!(
                    "frame range `{s}`: `{t}` is not a frame number (expected A..B or A, inclusive)"
                )
            })
        };
        let (first, last) = match s.split_once("..") {
            Some((a, b)) => (number(a)?, number(b.strip_prefix('=').unwrap_or(b))?),
            None => {
                let a = number(s)?;
                (a, a)
            }
        };
        if first > last {
            return Err(format!(
                "frame range `{s}`: the first frame is after the last"
            ));
        }
        Ok(FrameRange { first, last })
    }
}

/// A run's recorded frames on disk and the scene they came from.
#[derive(Debug, Clone)]
pub struct RecordedRun {
    /// The scene file.
    pub scene_path: PathBuf,
    /// The scene, parsed and validated.
    pub scene: SceneDesc,
    /// The folder holding the `.sim` files (and `pdc/`).
    pub sim_dir: PathBuf,
    /// The recorded frame numbers, ascending.
    pub frames: Vec<u32>,
    /// The rate the frames were recorded at (frames per second): from the `Time` of the
    /// last recorded frame's `.sim` (`Number / Time`), the scene's `FramesPerSecond`
    /// when only frame 0 is recorded. It names the `.pdc` caches and times the exports.
    pub frames_per_second: f64,
}

/// What [`RecordedRun::check_frames`] found: the `.pdc` caches of the frames checked
/// that are not on disk.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FramesCheck {
    /// How many caches the frames should have (frames × fluids).
    pub caches: usize,
    /// The caches that are missing, in frame order.
    pub missing_caches: Vec<PathBuf>,
}

impl RecordedRun {
    /// Opens a recorded run: `dir_or_scene` is a folder of frames (a `<SceneName>Sim`
    /// folder or an `--out` folder) or a scene file (its default `<SceneName>Sim` folder
    /// is read). The scene of a folder is `scene` when given, else the `.scene` file in
    /// the folder's parent whose `Name` is the frames' scene name (`<SceneName>.scene`
    /// first). A folder holding the frames of several scenes is read with the scene
    /// given (its `Name` picks the frames); without one it is refused.
    ///
    /// The recording rate ([`Self::frames_per_second`]) comes from the frames; when the
    /// scene's `FramesPerSecond` differs (the scene was edited after the run) a warning
    /// says so and the frames are read at their own rate.
    pub fn open(dir_or_scene: &Path, scene: Option<&Path>) -> Result<RecordedRun, RecordedError> {
        let (scene_path, desc, sim_dir) = if dir_or_scene.is_file() {
            let desc = load_scene(dir_or_scene)?;
            let layout = layout_for(dir_or_scene, &desc, desc.frames_per_second, None)?;
            let sim_dir = layout.sim_dir().to_path_buf();
            (dir_or_scene.to_path_buf(), Some(desc), sim_dir)
        } else {
            match scene {
                Some(p) => (
                    p.to_path_buf(),
                    Some(load_scene(p)?),
                    dir_or_scene.to_path_buf(),
                ),
                None => (PathBuf::new(), None, dir_or_scene.to_path_buf()),
            }
        };
        let mut names = scan(&sim_dir)?;
        let (scene_path, desc, frames) = match desc {
            Some(desc) => match names.remove(&desc.name) {
                Some(frames) => (scene_path, desc, frames),
                None => {
                    return Err(RecordedError::SceneMismatch {
                        path: scene_path,
                        scene: desc.name,
                        dir: sim_dir,
                        frames: names.keys().cloned().collect::<Vec<_>>().join(", "),
                    });
                }
            },
            None => {
                if names.len() > 1 {
                    return Err(RecordedError::SeveralScenes {
                        dir: sim_dir,
                        names: names.keys().cloned().collect::<Vec<_>>().join(", "),
                    });
                }
                let Some((name, frames)) = names.into_iter().next() else {
                    return Err(RecordedError::NoFrames { dir: sim_dir });
                };
                let (path, desc) = find_scene(&sim_dir, &name)?;
                (path, desc, frames)
            }
        };
        let mut run = RecordedRun {
            scene_path,
            frames_per_second: desc.frames_per_second,
            scene: desc,
            sim_dir,
            frames,
        };
        run.frames_per_second = run.recorded_rate()?;
        Ok(run)
    }

    /// The rate of the recorded frames: `Number / Time` of the last frame whose header
    /// reads (the scene's rate with only frame 0), snapped to the scene's rate or to six
    /// decimals where within rounding; a warning when it is not the scene's.
    fn recorded_rate(&self) -> Result<f64, RecordedError> {
        let scene_fps = self.scene.frames_per_second;
        let layout = self.layout()?;
        // Before the rate is known, a pouring fluid's peak is bounded at one frame a
        // second (a bound only: the header's 4 KiB are read).
        let bound = sim_bound(&self.scene, &self.fluids_by(self.end_seconds(1.0)));
        let mut first_error = None;
        for &n in self.frames.iter().rev().filter(|&&n| n > 0).take(8) {
            let (path, time) = match self.frame_header(&layout, n, &bound) {
                Ok(h) => h,
                Err(e) => {
                    first_error.get_or_insert(e);
                    continue;
                }
            };
            let rate = 1.0 / (time / f64::from(n));
            let near = |x: f64| (rate - x).abs() <= 1e-9 * x;
            let nice = (rate * 1e6).round() / 1e6;
            let rate = if near(scene_fps) {
                scene_fps
            } else if near(nice) {
                nice
            } else {
                rate
            };
            if !(rate.is_finite() && rate > 0.0 && rate <= crate::output::layout::TICKS_PER_SECOND)
            {
                return Err(RecordedError::Damaged {
                    path,
                    reason: format!(
                        "Time=\"{time}\" of frame {n} gives a frame rate of {rate} per second, not in (0, 6000]"
                    ),
                });
            }
            if rate != scene_fps {
                log::warn!(
                    "the scene {} says FramesPerSecond=\"{scene_fps}\", but its frames in {} were recorded at {rate} per second (Time=\"{time}\" of frame {n}): reading them at {rate} (the scene was edited after the run?)",
                    self.scene_path.display(),
                    self.sim_dir.display()
                );
            }
            return Ok(rate);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(scene_fps),
        }
    }

    /// The path and `Time` of frame `n`'s `.sim`, from its first 4 KiB, checking that its
    /// `Number` is `n`.
    fn frame_header(
        &self,
        layout: &OutputLayout,
        n: u32,
        bound: &Bound,
    ) -> Result<(PathBuf, f64), RecordedError> {
        const HEAD: u64 = 4096;
        let path = layout.sim_path(n);
        let (file, _) = open_regular_bounded(&path, bound)?;
        let mut head = Vec::with_capacity(HEAD as usize);
        file.take(HEAD)
            .read_to_end(&mut head)
            .map_err(|source| RecordedError::Io {
                path: path.clone(),
                source,
            })?;
        let text = match std::str::from_utf8(&head) {
            Ok(t) => t,
            // A character cut by the 4 KiB; anything else is found by the full read.
            Err(e) => std::str::from_utf8(&head[..e.valid_up_to()]).unwrap_or(""),
        };
        let (number, time) = sim::read_sim_header(text).map_err(|e| RecordedError::Damaged {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        check_number(&path, n, number)?;
        Ok((path, time))
    }

    /// Checks, before anything is written, the `.sim` files of `frames`: each a regular
    /// file of bounded size (`sim_bound`) whose `<Frame Number>` is the number in its
    /// name, whose `Time` is that frame's at [`Self::frames_per_second`], and which ends
    /// with `</Frame>` (one that does not is read in full, for the message that says
    /// where it ends); and each `.pdc` cache there a regular file of bounded size
    /// ([`pdc_bound`]) whose header and size are softsub's for the fluid's particles
    /// (one that is not is read in full: refused unless it holds those particles).
    /// Returns which caches are missing. Damage inside the numbers (a non-finite one)
    /// is found by [`Self::read_frame`].
    pub fn check_frames(&self, frames: &[u32]) -> Result<FramesCheck, RecordedError> {
        let layout = self.layout()?;
        let mut check = FramesCheck::default();
        let fluids = self.fluids();
        let bound = self.sim_bound();
        for &n in frames {
            let (path, time) = self.frame_header(&layout, n, &bound)?;
            self.check_time(&path, n, time)?;
            if !ends_with_frame_close(&path, &bound)? {
                // The full read says where and inside what the file ends.
                self.read_frame(n)?;
                return Err(RecordedError::Damaged {
                    path,
                    reason: "it does not end with </Frame>".into(),
                });
            }
            for fluid in &fluids {
                check.caches += 1;
                let pdc_path = layout.pdc_path(fluid.name, n);
                let (mut file, size) = match open_regular_bounded(&pdc_path, &pdc_bound(fluid.most))
                {
                    Ok(f) => f,
                    Err(e) if e.is_not_found() => {
                        check.missing_caches.push(pdc_path);
                        continue;
                    }
                    Err(e) => return Err(e.into()),
                };
                // softsub's own layout, of this count (a pouring fluid's: the one its
                // size gives, at most its peak; its ids are matched to the `.sim`'s by
                // `read_frame`): the header and size tell. Any other is read in full,
                // for its message or its particles.
                let count = if fluid.changes {
                    pdc::pdc_count_of_size(size).filter(|&c| c <= fluid.most)
                } else {
                    Some(fluid.own)
                };
                let mut head = [0u8; pdc::PDC_HEADER_BYTES];
                let own = file.read_exact(&mut head).is_ok()
                    && count.is_some_and(|c| pdc::is_written_layout(&head, size, c));
                if !own {
                    if fluid.changes {
                        // Its particles are the frame's: read it with them.
                        self.read_frame(n)?;
                    } else {
                        let ids = |k: usize| u64::from(fluid.first) + k as u64;
                        read_velocities(&pdc_path, fluid.name, fluid.own, &ids, n)?;
                    }
                }
            }
        }
        Ok(check)
    }

    fn check_time(&self, path: &Path, n: u32, time: f64) -> Result<(), RecordedError> {
        let expected = f64::from(n) * (1.0 / self.frames_per_second);
        if (time - expected).abs() > 1e-9 * expected.max(1.0) {
            return Err(RecordedError::Damaged {
                path: path.to_path_buf(),
                reason: format!(
                    "Time=\"{time}\", but frame {n} of frames recorded at {} per second is at {expected} s; a frame's Time must be its number over the run's frame rate",
                    self.frames_per_second
                ),
            });
        }
        Ok(())
    }

    /// The output layout the run was written with (its `.sim` and `.pdc` paths).
    pub fn layout(&self) -> Result<OutputLayout, RecordedError> {
        layout_for(
            &self.scene_path,
            &self.scene,
            self.frames_per_second,
            Some(self.sim_dir.clone()),
        )
    }

    /// The frames of `range` (every recorded frame without one). Every frame of the
    /// range must have been recorded.
    pub fn select(&self, range: Option<FrameRange>) -> Result<Vec<u32>, RecordedError> {
        let Some(range) = range else {
            return Ok(self.frames.clone());
        };
        let last = self.frames.last().copied().unwrap_or(0);
        if range.last > last {
            return Err(RecordedError::Range {
                range,
                reason: format!(
                    "the last recorded frame in {} is {last}",
                    self.sim_dir.display()
                ),
            });
        }
        let chosen: Vec<u32> = self
            .frames
            .iter()
            .copied()
            .filter(|f| (range.first..=range.last).contains(f))
            .collect();
        let expected = (range.last - range.first) as usize + 1;
        if chosen.len() != expected {
            let missing: Vec<String> = (range.first..=range.last)
                .filter(|f| chosen.binary_search(f).is_err())
                .take(10)
                .map(|f| f.to_string())
                .collect();
            return Err(RecordedError::Range {
                range,
                reason: format!(
                    "frames {} are not recorded in {}",
                    missing.join(", "),
                    self.sim_dir.display()
                ),
            });
        }
        Ok(chosen)
    }

    /// Reads frame `n`: positions and objects from its `.sim` file, velocities from the
    /// fluids' `.pdc` caches where they exist (a fluid without one keeps empty
    /// `velocities`). Every file is a regular one of bounded size (`sim_bound`,
    /// [`pdc_bound`]); the frame's `Number` must be `n` and its `Time` that of frame `n`
    /// at [`Self::frames_per_second`], and it must match the scene (fluids, names,
    /// counts, ids).
    pub fn read_frame(&self, n: u32) -> Result<FrameRecord, RecordedError> {
        let layout = self.layout()?;
        let path = layout.sim_path(n);
        let bytes = read_regular_bounded(&path, &self.sim_bound())?;
        let damaged = |path: &Path, reason: String| RecordedError::Damaged {
            path: path.to_path_buf(),
            reason,
        };
        let text = String::from_utf8(bytes).map_err(|e| {
            damaged(
                &path,
                format!(
                    "byte {}: not UTF-8 text (a .sim file is UTF-8 XML)",
                    e.utf8_error().valid_up_to()
                ),
            )
        })?;
        let mut frame = sim::read_sim(&text).map_err(|e| damaged(&path, e.to_string()))?;
        check_number(&path, n, frame.number)?;
        self.check_time(&path, n, frame.time)?;
        if frame.fluids.len() != self.scene.fluids.len() {
            return Err(damaged(
                &path,
                format!(
                    "{} fluids, but the scene {} has {}",
                    frame.fluids.len(),
                    self.scene_path.display(),
                    self.scene.fluids.len()
                ),
            ));
        }
        for (f, d) in frame.fluids.iter_mut().zip(&self.fluids()) {
            if let Some(reason) = d.refuses(f) {
                return Err(damaged(&path, reason));
            }
            // The scene-order first id, whatever the counts before it in this frame.
            f.first_id = d.first;
            let pdc_path = layout.pdc_path(&f.name, n);
            let ids = |k: usize| f.id(k);
            let read = read_velocities(&pdc_path, &f.name, f.positions.len(), &ids, n)?;
            if let Some(v) = read {
                f.velocities = v;
            }
        }
        Ok(frame)
    }

    /// The time (seconds) of the last recorded frame at `fps` frames a second, plus
    /// one frame (slack for the births of a frame's last substep).
    fn end_seconds(&self, fps: f64) -> f64 {
        (f64::from(self.frames.last().copied().unwrap_or(0)) + 1.0) / fps
    }

    /// The scene's fluids as the frames record them, bounded at the last recorded
    /// frame ([`Self::frames_per_second`]).
    fn fluids(&self) -> Vec<RecordedFluid<'_>> {
        self.fluids_by(self.end_seconds(self.frames_per_second))
    }

    /// The scene's fluids as the frames record them, a pouring one's count bounded by
    /// its peak up to `end` (seconds).
    fn fluids_by(&self, end: f64) -> Vec<RecordedFluid<'_>> {
        let mut first = 0u64;
        self.scene
            .fluids
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let own = f.positions.len();
                let changes = self.scene.fluid_changes_count(k);
                let most = if changes {
                    usize::try_from(crate::world::fluid_peak(f, own as u64, end))
                        .unwrap_or(usize::MAX)
                } else {
                    own
                };
                let at = u32::try_from(first).unwrap_or(u32::MAX);
                first += own as u64;
                RecordedFluid {
                    name: &f.name,
                    first: at,
                    own,
                    changes,
                    most,
                }
            })
            .collect()
    }

    /// The largest `.sim` file of this run ([`sim_bound`] at its fluids' peaks).
    fn sim_bound(&self) -> Bound {
        sim_bound(&self.scene, &self.fluids())
    }
}

/// One fluid of the scene as a recorded frame holds it.
#[derive(Debug, Clone)]
struct RecordedFluid<'a> {
    /// Its `Name`.
    name: &'a str,
    /// The id of its first initial particle (scene order: the fluids before it).
    first: u32,
    /// Its initial particles, the scene's.
    own: usize,
    /// Whether its count can change ([`SceneDesc::fluid_changes_count`]).
    changes: bool,
    /// The most particles a frame of it may hold: `own`, or its peak.
    most: usize,
}

impl RecordedFluid<'_> {
    /// Why frame fluid `f` cannot be this fluid's, if it cannot: another name; a count
    /// other than the scene's (a fluid whose count cannot change) or above the peak
    /// (one whose count can); ids other than the scene-order ones (the first kind) or
    /// missing or not strictly ascending (the second: ids are never reused, and the
    /// arrays keep the survivors' order).
    fn refuses(&self, f: &FluidFrame) -> Option<String> {
        let n = f.positions.len();
        if f.name != self.name {
            return Some(format!(
                "fluid {:?} where the scene has {:?}",
                f.name, self.name
            ));
        }
        if !self.changes {
            if n != self.own {
                return Some(format!(
                    "fluid {:?} with {n} particles where the scene has {} (its count cannot change: no emitter, lifespan or sink)",
                    f.name, self.own
                ));
            }
            let scene_order = |(k, &id): (usize, &u32)| id as usize == self.first as usize + k;
            if !f.ids.is_empty() && !f.ids.iter().enumerate().all(scene_order) {
                return Some(format!(
                    "fluid {:?}: its <Ids> are not its scene-order ids {}..{} (its count cannot change)",
                    f.name,
                    self.first,
                    self.first as usize + n
                ));
            }
            return None;
        }
        if n > self.most {
            return Some(format!(
                "fluid {:?} with {n} particles, more than the {} its emitters and MaxParticles allow by the last recorded frame",
                f.name, self.most
            ));
        }
        if f.ids.len() != n {
            return Some(format!(
                "fluid {:?} with {n} particles but no <Ids>: a fluid whose count changes records each particle's id",
                f.name
            ));
        }
        if let Some(k) = f.ids.windows(2).position(|w| w[0] >= w[1]) {
            return Some(format!(
                "fluid {:?}: its <Ids> are not strictly ascending ({} then {} at particle {})",
                f.name,
                f.ids[k],
                f.ids[k + 1],
                k + 1
            ));
        }
        None
    }
}

fn layout_for(
    scene_path: &Path,
    desc: &SceneDesc,
    fps: f64,
    out: Option<PathBuf>,
) -> Result<OutputLayout, RecordedError> {
    OutputLayout::new(scene_path, &desc.name, fps, out, OutputFormats::default()).map_err(|e| {
        RecordedError::Damaged {
            path: scene_path.to_path_buf(),
            reason: e.to_string(),
        }
    })
}

/// The frame numbers of the `<Name>.<frame>.sim` files in `dir`, by scene name
/// (ascending; at least one name).
fn scan(dir: &Path) -> Result<BTreeMap<String, Vec<u32>>, RecordedError> {
    let entries = std::fs::read_dir(dir).map_err(|source| RecordedError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut names = BTreeMap::<String, Vec<u32>>::new();
    for entry in entries {
        let entry = entry.map_err(|source| RecordedError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let file = entry.file_name();
        let Some(file) = file.to_str() else { continue };
        let Some(stem) = file.strip_suffix(".sim") else {
            continue;
        };
        if file.starts_with('.') {
            continue; // a temporary file of the writer
        }
        let Some((name, number)) = stem.rsplit_once('.') else {
            continue;
        };
        // Only the names the writer gives (`{n:04}`): the file read for frame n is the
        // one listed.
        match number.parse::<u32>() {
            Ok(n) if format!("{n:04}") == number => {
                names.entry(name.to_string()).or_default().push(n)
            }
            _ => log::debug!("{file}: not a frame file name (<SceneName>.<frame:04>.sim); skipped"),
        }
    }
    if names.is_empty() {
        return Err(RecordedError::NoFrames {
            dir: dir.to_path_buf(),
        });
    }
    for frames in names.values_mut() {
        frames.sort_unstable();
        frames.dedup();
    }
    Ok(names)
}

/// The velocities of fluid `name` (`count` particles, particle `k` of id `id(k)`) at
/// frame `n` from its cache `path` (`None` when there is none), which must be a regular
/// file of bounded size ([`pdc_bound`]) holding exactly those particles.
fn read_velocities(
    path: &Path,
    name: &str,
    count: usize,
    id: &dyn Fn(usize) -> u64,
    n: u32,
) -> Result<Option<Vec<[f32; 3]>>, RecordedError> {
    let bytes = match read_regular_bounded(path, &pdc_bound(count)) {
        Ok(b) => b,
        Err(e) if e.is_not_found() => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let damaged = |reason: String| RecordedError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    let cache = pdc::read_pdc(&bytes).map_err(|e| damaged(e.to_string()))?;
    let ids_match = cache.ids.len() == count
        && cache
            .ids
            .iter()
            .enumerate()
            .all(|(k, &i)| u64::from(i) == id(k));
    if !ids_match || cache.velocities.len() != count {
        let ids = match count {
            0 => String::new(),
            _ => format!(" of ids {}..={}", id(0), id(count - 1)),
        };
        return Err(damaged(format!(
            "its particles do not match fluid {name:?} of frame {n} ({count} particles{ids}, in order)"
        )));
    }
    Ok(Some(cache.velocities))
}

/// Refuses a `.sim` whose `<Frame Number>` is not the number in its file name.
fn check_number(path: &Path, named: u32, inside: u32) -> Result<(), RecordedError> {
    if inside == named {
        return Ok(());
    }
    Err(RecordedError::Damaged {
        path: path.to_path_buf(),
        reason: format!(
            "its <Frame Number=\"{inside}\"> disagrees with its file name (frame {named}); a frame file's number must be the one in its name"
        ),
    })
}

/// Whether the file ends with `</Frame>` (then white space), from its last bytes.
fn ends_with_frame_close(path: &Path, bound: &Bound) -> Result<bool, RecordedError> {
    use std::io::{Seek, SeekFrom};
    const TAIL: u64 = 256;
    let io = |source| RecordedError::Io {
        path: path.to_path_buf(),
        source,
    };
    let (mut file, size) = open_regular_bounded(path, bound)?;
    file.seek(SeekFrom::Start(size.saturating_sub(TAIL)))
        .map_err(io)?;
    let mut tail = Vec::with_capacity(TAIL as usize);
    file.take(TAIL).read_to_end(&mut tail).map_err(io)?;
    Ok(tail.trim_ascii_end().ends_with(b"</Frame>"))
}

/// The largest `.sim` file read for `scene` with `fluids`: 64 KiB, plus 256 bytes a
/// particle at the fluids' most (three coordinates of at most about 50 characters
/// each as the writer prints an `f32`, and an id), plus 64 KiB for each fluid and
/// object (their elements and names).
fn sim_bound(scene: &SceneDesc, fluids: &[RecordedFluid<'_>]) -> Bound {
    let particles: u64 = fluids
        .iter()
        .map(|f| f.most as u64)
        .fold(0, u64::saturating_add);
    let parts = (scene.fluids.len() + scene.objects.len()) as u64;
    Bound {
        bytes: (64u64 << 10)
            .saturating_add(particles.saturating_mul(256))
            .saturating_add((64 << 10) * parts),
        rule: format!(
            "a .sim of this scene: 64 KiB + 256 bytes for each of its {particles} particles + 64 KiB for each of its {parts} fluids and objects"
        ),
    }
}

/// The largest `.pdc` file read for a fluid of `n` particles: 16 times the size softsub
/// writes ([`pdc::pdc_size`], three attributes), plus 64 KiB: room for other
/// applications' extra attributes.
pub fn pdc_bound(n: usize) -> Bound {
    let written = pdc::pdc_size(n);
    Bound {
        bytes: written.saturating_mul(16).saturating_add(64 << 10),
        rule: format!("a .pdc of {n} particles: 16 × the {written} bytes softsub writes + 64 KiB"),
    }
}

/// The scene file named `name` beside the frames' folder.
fn find_scene(dir: &Path, name: &str) -> Result<(PathBuf, SceneDesc), RecordedError> {
    let parent = dir
        .canonicalize()
        .ok()
        .and_then(|d| d.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."));
    let first = parent.join(format!("{name}.scene"));
    let mut candidates = vec![first.clone()];
    if let Ok(entries) = std::fs::read_dir(&parent) {
        let mut others: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "scene") && *p != first)
            .collect();
        others.sort();
        candidates.extend(others);
    }
    for c in &candidates {
        if c.is_file()
            && let Ok(desc) = load_scene(c)
            && desc.name == name
        {
            return Ok((c.clone(), desc));
        }
    }
    Err(RecordedError::SceneNotFound {
        name: name.to_string(),
        dir: dir.to_path_buf(),
        looked: format!("{}/*.scene", parent.display()),
    })
}
