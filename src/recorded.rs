//! A recorded run read back from disk: the frames a `softsub run` wrote, for the
//! commands that work on a run after the fact (rendering, surfacing, exporting).
//!
//! Entry points: [`RecordedRun::open`] (a run's `Sim` folder, an `--out` folder, or the
//! scene file whose default `Sim` folder to read), [`RecordedRun::select`] (the frames of
//! an inclusive [`FrameRange`], `A..B`, so that a job can be split across machines), and
//! [`RecordedRun::read_frame`] (one frame as a [`FrameRecord`], positions from the
//! `.sim` file and velocities from the `.pdc` caches where they exist).
//!
//! A frame counts as recorded when its `.sim` file exists: the writer renames a frame's
//! `.pdc` files into place before its `.sim` file (see [`crate::output::writer`]).

use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::output::frame::FrameRecord;
use crate::output::layout::{OutputFormats, OutputLayout};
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
}

impl RecordedRun {
    /// Opens a recorded run: `dir_or_scene` is a folder of frames (a `<SceneName>Sim`
    /// folder or an `--out` folder) or a scene file (its default `<SceneName>Sim` folder
    /// is read). The scene of a folder is `scene` when given, else the `.scene` file in
    /// the folder's parent whose `Name` is the frames' scene name (`<SceneName>.scene`
    /// first).
    pub fn open(dir_or_scene: &Path, scene: Option<&Path>) -> Result<RecordedRun, RecordedError> {
        if dir_or_scene.is_file() {
            let desc = load_scene(dir_or_scene)?;
            let layout = layout_for(dir_or_scene, &desc, None)?;
            let sim_dir = layout.sim_dir().to_path_buf();
            let (name, frames) = scan(&sim_dir)?;
            if name != desc.name {
                return Err(RecordedError::SceneMismatch {
                    path: dir_or_scene.to_path_buf(),
                    scene: desc.name,
                    dir: sim_dir,
                    frames: name,
                });
            }
            return Ok(RecordedRun {
                scene_path: dir_or_scene.to_path_buf(),
                scene: desc,
                sim_dir,
                frames,
            });
        }
        let sim_dir = dir_or_scene.to_path_buf();
        let (name, frames) = scan(&sim_dir)?;
        let (scene_path, desc) = match scene {
            Some(p) => (p.to_path_buf(), load_scene(p)?),
            None => find_scene(&sim_dir, &name)?,
        };
        if desc.name != name {
            return Err(RecordedError::SceneMismatch {
                path: scene_path,
                scene: desc.name,
                dir: sim_dir,
                frames: name,
            });
        }
        Ok(RecordedRun {
            scene_path,
            scene: desc,
            sim_dir,
            frames,
        })
    }

    /// The output layout the run was written with (its `.sim` and `.pdc` paths).
    pub fn layout(&self) -> Result<OutputLayout, RecordedError> {
        layout_for(&self.scene_path, &self.scene, Some(self.sim_dir.clone()))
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
    /// `velocities`). The frame must match the scene (fluids, names, counts, ids).
    pub fn read_frame(&self, n: u32) -> Result<FrameRecord, RecordedError> {
        let layout = self.layout()?;
        let path = layout.sim_path(n);
        let text = std::fs::read_to_string(&path).map_err(|source| RecordedError::Io {
            path: path.clone(),
            source,
        })?;
        let damaged = |path: &Path, reason: String| RecordedError::Damaged {
            path: path.to_path_buf(),
            reason,
        };
        let mut frame = sim::read_sim(&text).map_err(|e| damaged(&path, e.to_string()))?;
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
        for (f, d) in frame.fluids.iter_mut().zip(&self.scene.fluids) {
            if f.name != d.name || f.positions.len() != d.positions.len() {
                return Err(damaged(
                    &path,
                    format!(
                        "fluid {:?} with {} particles where the scene has {:?} with {}",
                        f.name,
                        f.positions.len(),
                        d.name,
                        d.positions.len()
                    ),
                ));
            }
            let pdc_path = layout.pdc_path(&f.name, n);
            let bytes = match std::fs::read(&pdc_path) {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(source) => {
                    return Err(RecordedError::Io {
                        path: pdc_path,
                        source,
                    });
                }
            };
            let cache = pdc::read_pdc(&bytes).map_err(|e| damaged(&pdc_path, e.to_string()))?;
            let ids_match = cache.ids.len() == f.positions.len()
                && cache
                    .ids
                    .iter()
                    .enumerate()
                    .all(|(k, &id)| id as usize == f.first_id as usize + k);
            if !ids_match || cache.velocities.len() != f.positions.len() {
                return Err(damaged(
                    &pdc_path,
                    format!(
                        "its particles do not match fluid {:?} of frame {n} ({} particles from id {})",
                        f.name,
                        f.positions.len(),
                        f.first_id
                    ),
                ));
            }
            f.velocities = cache.velocities;
        }
        Ok(frame)
    }
}

fn layout_for(
    scene_path: &Path,
    desc: &SceneDesc,
    out: Option<PathBuf>,
) -> Result<OutputLayout, RecordedError> {
    OutputLayout::new(
        scene_path,
        &desc.name,
        desc.frames_per_second,
        out,
        OutputFormats::default(),
    )
    .map_err(|e| RecordedError::Damaged {
        path: scene_path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The scene name and the frame numbers of the `<Name>.<frame>.sim` files in `dir`.
fn scan(dir: &Path) -> Result<(String, Vec<u32>), RecordedError> {
    let entries = std::fs::read_dir(dir).map_err(|source| RecordedError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut names = std::collections::BTreeMap::<String, Vec<u32>>::new();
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
        if let Ok(n) = number.parse::<u32>() {
            names.entry(name.to_string()).or_default().push(n);
        }
    }
    if names.len() > 1 {
        return Err(RecordedError::SeveralScenes {
            dir: dir.to_path_buf(),
            names: names.keys().cloned().collect::<Vec<_>>().join(", "),
        });
    }
    let Some((name, mut frames)) = names.into_iter().next() else {
        return Err(RecordedError::NoFrames {
            dir: dir.to_path_buf(),
        });
    };
    frames.sort_unstable();
    frames.dedup();
    Ok((name, frames))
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
