//! `softsub render DIR`: the frames of a recorded run (its `<SceneName>Sim` folder, or
//! the `--out` of `softsub run`), drawn as [`super::job`] draws simulated ones.
//!
//! Entry points: [`SimFolder::open`] (the complete `.sim` frames of a folder and the scene
//! they came from), [`SimFolder::read_frame`], [`render_recorded_dir`].
//!
//! This is a small reader of the `.sim` files (positions and object transforms only),
//! kept here until the project's shared reader of recorded runs is available.

use super::RenderError;
use super::camera::CameraOverrides;
use super::command::{RenderArgs, finish};
use super::job::{FramePainter, RenderSettings, default_out_dir, render_records, select_frames};
use crate::output::{FluidFrame, FrameRecord, ObjectFrame};
use crate::scene::{SceneDesc, load_scene};
use crate::world::{World, WorldOptions};
use anyhow::Context;
use quick_xml::events::Event;
use std::path::{Path, PathBuf};

/// A folder of recorded frames.
#[derive(Debug, Clone)]
pub struct SimFolder {
    pub dir: PathBuf,
    pub scene_path: PathBuf,
    pub scene: SceneDesc,
    /// Frame numbers on disk, sorted.
    pub frames: Vec<u32>,
}

fn err(what: String) -> RenderError {
    RenderError::Args(what)
}

/// `(name, frame)` of a file called `<name>.<digits>.sim`.
fn sim_name(file: &str) -> Option<(&str, u32)> {
    let stem = file.strip_suffix(".sim")?;
    let (name, num) = stem.rsplit_once('.')?;
    if num.is_empty() || !num.bytes().all(|b| b.is_ascii_digit()) || file.starts_with('.') {
        return None;
    }
    Some((name, num.parse().ok()?))
}

impl SimFolder {
    /// The frames in `dir` and their scene (`scene`, else the `.scene` file beside the
    /// folder whose `Name` the frames carry).
    pub fn open(dir: &Path, scene: Option<&Path>) -> Result<SimFolder, RenderError> {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| err(format!("cannot read folder `{}`: {e}", dir.display())))?;
        let mut name: Option<String> = None;
        let mut frames = Vec::new();
        for entry in entries.flatten() {
            let file = entry.file_name().to_string_lossy().into_owned();
            if let Some((n, f)) = sim_name(&file) {
                match &name {
                    Some(prev) if prev != n => {
                        return Err(err(format!(
                            "folder `{}` holds the frames of two scenes (`{prev}` and `{n}`)",
                            dir.display()
                        )));
                    }
                    _ => name = Some(n.to_string()),
                }
                frames.push(f);
            }
        }
        let Some(name) = name else {
            return Err(err(format!(
                "folder `{}` holds no recorded frames (files named <SceneName>.<frame>.sim, as `softsub run` writes)",
                dir.display()
            )));
        };
        frames.sort_unstable();
        let scene_path = match scene {
            Some(p) => p.to_path_buf(),
            None => find_scene(dir, &name)?,
        };
        let scene = load_scene(&scene_path).map_err(|e| err(e.to_string()))?;
        if scene.name != name {
            return Err(err(format!(
                "the frames in `{}` are of scene `{name}`, but `{}` is scene `{}`",
                dir.display(),
                scene_path.display(),
                scene.name
            )));
        }
        Ok(SimFolder {
            dir: dir.to_path_buf(),
            scene_path,
            scene,
            frames,
        })
    }

    /// Reads frame `n`.
    pub fn read_frame(&self, n: u32) -> Result<FrameRecord, RenderError> {
        let path = self.dir.join(format!("{}.{n:04}.sim", self.scene.name));
        let text = std::fs::read_to_string(&path)
            .map_err(|e| err(format!("cannot read `{}`: {e}", path.display())))?;
        parse_sim(&text).map_err(|e| err(format!("`{}`: {e}", path.display())))
    }
}

fn find_scene(dir: &Path, name: &str) -> Result<PathBuf, RenderError> {
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    let parent = abs.parent().unwrap_or(Path::new("."));
    let mut found = Vec::new();
    if let Ok(entries) = std::fs::read_dir(parent) {
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "scene")
                && load_scene(&p).is_ok_and(|s| s.name == name)
            {
                found.push(p);
            }
        }
    }
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(err(format!(
            "no scene `{name}` beside `{}`: name it with --scene FILE",
            dir.display()
        ))),
        _ => Err(err(format!(
            "several scenes named `{name}` beside `{}`: choose one with --scene FILE",
            dir.display()
        ))),
    }
}

fn numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("`{t}` is not a number"))
        })
        .collect()
}

fn parse_sim(text: &str) -> Result<FrameRecord, String> {
    let mut reader = quick_xml::reader::Reader::from_str(text);
    let mut rec = FrameRecord {
        number: 0,
        time: 0.0,
        fluids: Vec::new(),
        objects: Vec::new(),
    };
    let mut fluid: Option<FluidFrame> = None;
    let mut in_particles = false;
    let mut first_id = 0u32;
    loop {
        let ev = reader.read_event().map_err(|e| e.to_string())?;
        match ev {
            Event::Start(e) | Event::Empty(e) => {
                let get = |key: &str| -> Result<Option<String>, String> {
                    for a in e.attributes() {
                        let a = a.map_err(|x| x.to_string())?;
                        if a.key.as_ref() == key {
                            let v = a
                                .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                                .map_err(|x| x.to_string())?;
                            return Ok(Some(v.into_owned()));
                        }
                    }
                    Ok(None)
                };
                let name = e.name().as_ref().to_string();
                match name.as_str() {
                    "Frame" => {
                        let n = get("Number")?.ok_or("<Frame> without Number")?;
                        rec.number = n.parse().map_err(|_| format!("Number `{n}`"))?;
                        rec.time = get("Time")?.and_then(|t| t.parse().ok()).unwrap_or(0.0);
                    }
                    "Object" => {
                        let vec = |v: Option<String>, k: usize, what: &str| {
                            let v = numbers(&v.unwrap_or_default())?;
                            if v.len() == k {
                                Ok(v)
                            } else {
                                Err(format!("<Object> {what}: expected {k} numbers"))
                            }
                        };
                        let p = vec(get("Position")?, 3, "Position")?;
                        let r = vec(get("Rotation")?, 4, "Rotation")?;
                        rec.objects.push(ObjectFrame {
                            name: get("Name")?.unwrap_or_default(),
                            uniform_scale: get("UniformScale")?
                                .and_then(|s| s.parse().ok())
                                .unwrap_or(1.0),
                            position: [p[0], p[1], p[2]],
                            rotation: [r[0], r[1], r[2], r[3]],
                            filename: get("Filename")?.unwrap_or_default(),
                        });
                    }
                    "Fluid" => {
                        fluid = Some(FluidFrame {
                            name: get("Name")?.unwrap_or_default(),
                            positions: Vec::new(),
                            velocities: Vec::new(),
                            first_id,
                        });
                    }
                    "Particles" => in_particles = true,
                    _ => {}
                }
            }
            Event::Text(t) if in_particles => {
                let s: &str = t.as_ref();
                let v = numbers(s)?;
                if v.len() % 3 != 0 {
                    return Err("<Particles>: the count of numbers is not a multiple of 3".into());
                }
                if let Some(f) = fluid.as_mut() {
                    f.positions
                        .extend(v.chunks(3).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32]));
                }
            }
            Event::End(e) => match e.name().as_ref() {
                "Particles" => in_particles = false,
                "Fluid" => {
                    if let Some(f) = fluid.take() {
                        first_id += f.positions.len() as u32;
                        rec.fluids.push(f);
                    }
                }
                _ => {}
            },
            Event::Eof => break,
            _ => {}
        }
    }
    Ok(rec)
}

/// `softsub render DIR`.
pub fn render_recorded_dir(
    args: &RenderArgs,
    width: u32,
    height: u32,
    overrides: CameraOverrides,
    multi: &indicatif::MultiProgress,
    quiet: bool,
) -> anyhow::Result<()> {
    let folder = SimFolder::open(&args.input, args.scene.as_deref())?;
    let last = folder.frames.last().copied().unwrap_or(0);
    let wanted = select_frames(
        args.frames,
        args.every,
        last,
        &format!("the recorded frames in `{}`", folder.dir.display()),
    )?;
    let missing: Vec<u32> = wanted
        .iter()
        .copied()
        .filter(|f| folder.frames.binary_search(f).is_err())
        .collect();
    if !missing.is_empty() {
        anyhow::bail!(
            "frames {missing:?} are not recorded in `{}`",
            folder.dir.display()
        );
    }
    let world = World::from_scene(folder.scene.clone(), WorldOptions::default())?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&folder.scene_path, &folder.scene.name));
    let settings = RenderSettings {
        width,
        height,
        out_dir: out_dir.clone(),
        overrides,
        sheet: args.sheet.is_some(),
    };
    let mut painter = FramePainter::new(&world, settings)?;
    let start = std::time::Instant::now();
    let pb = super::command::bar(multi, quiet, wanted.len());
    let result = render_records(
        &wanted,
        |f| folder.read_frame(f),
        &mut painter,
        |_| pb.inc(1),
    );
    pb.finish_and_clear();
    result.with_context(|| format!("rendering {}", folder.dir.display()))?;
    finish(&painter, args.sheet.as_ref(), &out_dir, start, false)
}
