//! `softsub export SIMDIR --format usd,ply,vtk [--frames A..B] [--out DIR]`: the USD,
//! PLY and VTK files of a run already on disk, from its `.sim` frames (velocities from
//! the `.pdc` caches where present, else none).
//!
//! Entry points: [`RecordedFrames::open`] (the frames of a run folder),
//! [`RecordedFrames::read_frame`], [`FrameSpan`] (`--frames A..B`), [`export`] (writes
//! them through the same [`super::FrameWriter`] as `run --format`, so an export's files
//! equal those of the run; a range's files equal those frames of a full export).
//!
//! The reader here is the small one this module needs until the shared
//! `softsub::recorded::RecordedRun` lands on main; it reads the contract's `.sim` and
//! `.pdc` layouts only.

use std::collections::BTreeSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use quick_xml::XmlVersion;
use quick_xml::events::Event;
use quick_xml::reader::Reader;

use super::usd::{ObjectInfo, StageInfo};
use super::writer::OutputError;
use super::{
    FluidFrame, FrameRecord, FrameWriter, ObjectFrame, OutputFormats, OutputLayout, WriteStats,
};
use crate::scene::SceneDesc;

/// Everything that can stop an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The folder has no `<SceneName>.<frame>.sim` file.
    #[error("{}: no .sim frames in this folder", dir.display())]
    NoFrames {
        /// The folder.
        dir: PathBuf,
    },
    /// The folder holds frames of more than one scene.
    #[error("{}: .sim frames of several scenes ({}); export one scene's folder", dir.display(), names.join(", "))]
    SeveralScenes {
        /// The folder.
        dir: PathBuf,
        /// The scene names found.
        names: Vec<String>,
    },
    /// A file could not be read or does not follow the contract.
    #[error("{}: {reason}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// `--frames` asks for frames that are not on disk.
    #[error("frames {first}..{last}: none of them is on disk in {} (frames there: {have})", dir.display())]
    EmptyRange {
        /// First frame asked for.
        first: u32,
        /// Last frame asked for.
        last: u32,
        /// The folder.
        dir: PathBuf,
        /// The frames on disk, summarised.
        have: String,
    },
    /// `--format` names a format export cannot write.
    #[error("export writes usd, ply and vtk; `{0}` is the run's own input format")]
    InputFormat(&'static str),
    /// Writing failed.
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// `--frames A..B` (inclusive) or `--frames A`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSpan {
    /// First frame.
    pub first: u32,
    /// Last frame (inclusive).
    pub last: u32,
}

impl FromStr for FrameSpan {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let num = |t: &str| {
            t.trim().parse::<u32>().map_err(|e| {
                format!("`{s}`: `{t}` is not a frame number ({e}); expected A..B or A")
            })
        };
        let (first, last) = match s.split_once("..") {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let n = num(s)?;
                (n, n)
            }
        };
        if first > last {
            return Err(format!("`{s}`: the first frame is after the last"));
        }
        Ok(FrameSpan { first, last })
    }
}

/// The frames of a recorded run folder.
#[derive(Debug, Clone)]
pub struct RecordedFrames {
    /// The folder of the `.sim` files.
    pub sim_dir: PathBuf,
    /// The scene's name (prefix of the `.sim` files).
    pub scene_name: String,
    /// The scene, when given (widths and colours for USD).
    pub scene: Option<SceneDesc>,
    /// Frame numbers on disk, sorted.
    pub frames: Vec<u32>,
}

impl RecordedFrames {
    /// The `.sim` frames in `sim_dir`, with the scene `scene` (its fluids' widths and
    /// colours; optional).
    pub fn open(sim_dir: &Path, scene: Option<SceneDesc>) -> Result<RecordedFrames, ExportError> {
        let entries = std::fs::read_dir(sim_dir).map_err(|e| ExportError::Read {
            path: sim_dir.to_path_buf(),
            reason: e.to_string(),
        })?;
        let mut names = BTreeSet::new();
        let mut frames = Vec::new();
        for entry in entries.flatten() {
            let file = entry.file_name();
            let Some(file) = file.to_str() else { continue };
            let Some(stem) = file.strip_suffix(".sim") else {
                continue;
            };
            let Some((name, number)) = stem.rsplit_once('.') else {
                continue;
            };
            if number.len() < 4 || !number.bytes().all(|b| b.is_ascii_digit()) {
                continue;
            }
            if let Ok(n) = number.parse::<u32>() {
                names.insert(name.to_string());
                frames.push(n);
            }
        }
        let scene_name = match names.len() {
            0 => {
                return Err(ExportError::NoFrames {
                    dir: sim_dir.to_path_buf(),
                });
            }
            1 => names.into_iter().next().unwrap_or_default(),
            _ => {
                return Err(ExportError::SeveralScenes {
                    dir: sim_dir.to_path_buf(),
                    names: names.into_iter().collect(),
                });
            }
        };
        frames.sort_unstable();
        frames.dedup();
        Ok(RecordedFrames {
            sim_dir: sim_dir.to_path_buf(),
            scene_name,
            scene,
            frames,
        })
    }

    /// The frames in `span` (all without one).
    pub fn select(&self, span: Option<FrameSpan>) -> Result<Vec<u32>, ExportError> {
        let Some(span) = span else {
            return Ok(self.frames.clone());
        };
        let chosen: Vec<u32> = self
            .frames
            .iter()
            .copied()
            .filter(|n| (span.first..=span.last).contains(n))
            .collect();
        if chosen.is_empty() {
            return Err(ExportError::EmptyRange {
                first: span.first,
                last: span.last,
                dir: self.sim_dir.clone(),
                have: match (self.frames.first(), self.frames.last()) {
                    (Some(a), Some(b)) => format!("{a}..{b}"),
                    _ => "none".into(),
                },
            });
        }
        Ok(chosen)
    }

    /// `<sim dir>/<SceneName>.<n:04>.sim`.
    pub fn sim_path(&self, n: u32) -> PathBuf {
        self.sim_dir.join(format!("{}.{n:04}.sim", self.scene_name))
    }

    /// Frames per second: the scene's, else from a frame's `Number / Time`, else 24.
    pub fn frames_per_second(&self) -> Result<f64, ExportError> {
        if let Some(s) = &self.scene {
            return Ok(s.frames_per_second);
        }
        for &n in self.frames.iter().filter(|&&n| n > 0).take(1) {
            let f = self.read_sim(n)?;
            if f.time > 0.0 {
                // Frame rates are usually whole: undo the rounding of n × (1/fps).
                let fps = f64::from(n) / f.time;
                let whole = fps.round();
                return Ok(if (fps - whole).abs() < 1e-6 * whole {
                    whole
                } else {
                    fps
                });
            }
        }
        Ok(24.0)
    }

    /// Frame `n`: its `.sim`, with each fluid's velocities from its `.pdc` when that
    /// exists (`<sim dir>/pdc/<Fluid>.<tick>.pdc`), else none.
    pub fn read_frame(&self, n: u32, layout: &OutputLayout) -> Result<FrameRecord, ExportError> {
        let mut frame = self.read_sim(n)?;
        for fluid in &mut frame.fluids {
            let path = layout.pdc_path(&fluid.name, n);
            if path.is_file() {
                fluid.velocities = read_pdc_velocities(&path, fluid.positions.len())?;
            }
        }
        Ok(frame)
    }

    fn read_sim(&self, n: u32) -> Result<FrameRecord, ExportError> {
        let path = self.sim_path(n);
        let bad = |reason: String| ExportError::Read {
            path: path.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
        parse_sim(&text).map_err(bad)
    }

    /// What the USD stage needs: the scene's widths and colours (when given) and each
    /// object's mesh, read from the `Filename` of frame `first`'s objects (relative to
    /// the folder above the sim folder, where `run` writes `<SceneName>Geo/`).
    pub fn stage_info(&self, first: &FrameRecord) -> StageInfo {
        let mut info = match &self.scene {
            Some(scene) => StageInfo::from_scene(scene, &[]),
            None => StageInfo::default(),
        };
        let base = self.sim_dir.parent().unwrap_or(Path::new(""));
        info.objects = first
            .objects
            .iter()
            .map(|o| {
                let path = base.join(&o.filename);
                let mesh = match crate::mesh::load_obj(&path) {
                    Ok(m) => Some(m),
                    Err(e) => {
                        log::warn!(
                            "object {:?}: no mesh for USD ({e}); its prim gets the transform only",
                            o.name
                        );
                        None
                    }
                };
                ObjectInfo {
                    name: o.name.clone(),
                    mesh,
                }
            })
            .collect();
        info
    }
}

/// Parses one `.sim` document (contract layout).
fn parse_sim(text: &str) -> Result<FrameRecord, String> {
    let mut reader = Reader::from_str(text);
    let mut frame = FrameRecord {
        number: 0,
        time: 0.0,
        fluids: Vec::new(),
        objects: Vec::new(),
    };
    let mut seen_frame = false;
    let mut in_particles = false;
    let mut next_id: u64 = 0;
    let mut counts: Vec<usize> = Vec::new();
    loop {
        let start = reader.buffer_position() as usize;
        let event = reader
            .read_event()
            .map_err(|e| format!("XML error at byte {}: {e}", reader.error_position()))?;
        let end = reader.buffer_position() as usize;
        match event {
            Event::Start(e) | Event::Empty(e) => {
                let name = e.name().as_ref().to_string();
                let mut attrs = Vec::new();
                for a in e.attributes() {
                    let a = a.map_err(|err| format!("in <{name}>: {err}"))?;
                    let key = a.key.as_ref().to_string();
                    let value = a
                        .normalized_value(XmlVersion::Implicit1_0)
                        .map_err(|err| format!("in <{name}> attribute {key}: {err}"))?
                        .into_owned();
                    attrs.push((key, value));
                }
                let get = |key: &str| -> Result<&str, String> {
                    attrs
                        .iter()
                        .find(|(k, _)| k == key)
                        .map(|(_, v)| v.as_str())
                        .ok_or_else(|| format!("<{name}> has no {key}"))
                };
                let num = |key: &str| -> Result<f64, String> {
                    let v = get(key)?;
                    v.trim()
                        .parse::<f64>()
                        .map_err(|_| format!("<{name}> {key}=\"{v}\" is not a number"))
                };
                let nums = |key: &str, count: usize| -> Result<Vec<f64>, String> {
                    let v = get(key)?;
                    let out: Vec<f64> = v
                        .split_whitespace()
                        .map(str::parse::<f64>)
                        .collect::<Result<_, _>>()
                        .map_err(|_| format!("<{name}> {key}=\"{v}\" is not {count} numbers"))?;
                    if out.len() != count {
                        return Err(format!("<{name}> {key}=\"{v}\" is not {count} numbers"));
                    }
                    Ok(out)
                };
                match name.as_str() {
                    "Frame" => {
                        seen_frame = true;
                        frame.number = get("Number")?
                            .trim()
                            .parse()
                            .map_err(|_| "<Frame> Number is not a frame number".to_string())?;
                        frame.time = num("Time")?;
                    }
                    "Object" => {
                        let p = nums("Position", 3)?;
                        let q = nums("Rotation", 4)?;
                        frame.objects.push(ObjectFrame {
                            name: get("Name")?.to_string(),
                            uniform_scale: num("UniformScale")?,
                            position: [p[0], p[1], p[2]],
                            rotation: [q[0], q[1], q[2], q[3]],
                            filename: get("Filename").unwrap_or("").to_string(),
                        });
                    }
                    "Fluid" => {
                        let count: usize = get("ParticleNumber")?
                            .trim()
                            .parse()
                            .map_err(|_| "<Fluid> ParticleNumber is not a count".to_string())?;
                        let first_id = u32::try_from(next_id)
                            .map_err(|_| "more particles than 32-bit ids".to_string())?;
                        next_id += count as u64;
                        counts.push(count);
                        frame.fluids.push(FluidFrame {
                            name: get("Name")?.to_string(),
                            positions: Vec::with_capacity(count),
                            velocities: Vec::new(),
                            first_id,
                        });
                    }
                    "Particles" => in_particles = true,
                    other => return Err(format!("unexpected element <{other}>")),
                }
            }
            Event::Text(_) if in_particles => {
                let fluid = frame
                    .fluids
                    .last_mut()
                    .ok_or("<Particles> outside a <Fluid>")?;
                let mut values = text[start..end].split_whitespace().map(str::parse::<f32>);
                while let Some(x) = values.next() {
                    let (Some(y), Some(z)) = (values.next(), values.next()) else {
                        return Err(format!(
                            "fluid {:?}: particle coordinates are not a multiple of 3",
                            fluid.name
                        ));
                    };
                    let bad = || {
                        format!(
                            "fluid {:?}: a particle coordinate is not a number",
                            fluid.name
                        )
                    };
                    fluid.positions.push([
                        x.map_err(|_| bad())?,
                        y.map_err(|_| bad())?,
                        z.map_err(|_| bad())?,
                    ]);
                }
            }
            Event::End(e) if e.name().as_ref() == "Particles" => in_particles = false,
            Event::Eof => break,
            _ => {}
        }
    }
    if !seen_frame {
        return Err("no <Frame> element".into());
    }
    for (fluid, count) in frame.fluids.iter().zip(&counts) {
        if fluid.positions.len() != *count {
            return Err(format!(
                "fluid {:?}: ParticleNumber=\"{count}\" but {} particles",
                fluid.name,
                fluid.positions.len()
            ));
        }
    }
    Ok(frame)
}

/// The `velocity` attribute of a `.pdc` file (contract layout, big-endian), checked to
/// hold `count` particles.
fn read_pdc_velocities(path: &Path, count: usize) -> Result<Vec<[f32; 3]>, ExportError> {
    let bad = |reason: String| ExportError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let mut data = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut data))
        .map_err(|e| bad(e.to_string()))?;
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8], ExportError> {
        let s = data
            .get(at..at + n)
            .ok_or_else(|| bad(format!("truncated at byte {at}")))?;
        at += n;
        Ok(s)
    };
    let int = |b: &[u8]| i32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    if take(4)? != b"PDC " {
        return Err(bad("not a PDC file (no `PDC ` magic)".into()));
    }
    take(16)?; // version, byte order, two extra ints
    let n = int(take(4)?);
    let attrs = int(take(4)?);
    if usize::try_from(n).ok() != Some(count) {
        return Err(bad(format!("{n} particles, the .sim frame has {count}")));
    }
    for _ in 0..attrs {
        let len = usize::try_from(int(take(4)?)).map_err(|_| bad("negative name length".into()))?;
        let name = String::from_utf8_lossy(take(len)?).into_owned();
        let kind = int(take(4)?);
        let size = match kind {
            0 => 4,
            1 => 4 * count,
            2 => 8,
            3 => 8 * count,
            4 => 24,
            5 => 24 * count,
            other => return Err(bad(format!("attribute {name:?}: unknown type {other}"))),
        };
        let bytes = take(size)?;
        if name == "velocity" && kind == 5 {
            let f = |k: usize| {
                let b: [u8; 8] = bytes[8 * k..8 * k + 8].try_into().unwrap_or([0; 8]);
                f64::from_be_bytes(b) as f32
            };
            return Ok((0..count)
                .map(|i| [f(3 * i), f(3 * i + 1), f(3 * i + 2)])
                .collect());
        }
    }
    Err(bad("no `velocity` vector array".into()))
}

/// Writes `formats` (only `usd`, `ply`, `vtk`) of the frames `span` (all without one)
/// of `source` into `out` (default: the sim folder itself), atomically per file, on a
/// writer thread while the next frame is read. `progress(done, total)` after each
/// frame. Returns what was written and the frames exported.
///
/// Errors: [`ExportError::InputFormat`] for `sim`/`pdc`; [`ExportError::EmptyRange`];
/// [`ExportError::Read`] naming a file that does not read (the frames before it are
/// written in full); [`ExportError::Output`] naming a file that does not write.
pub fn export(
    source: &RecordedFrames,
    formats: OutputFormats,
    span: Option<FrameSpan>,
    out: Option<PathBuf>,
    mut progress: impl FnMut(usize, usize),
) -> Result<(WriteStats, Vec<u32>), ExportError> {
    if formats.sim {
        return Err(ExportError::InputFormat("sim"));
    }
    if formats.pdc {
        return Err(ExportError::InputFormat("pdc"));
    }
    let frames = source.select(span)?;
    let fps = source.frames_per_second()?;
    let out_dir = out.unwrap_or_else(|| source.sim_dir.clone());
    // Reads .pdc from the source's folder, writes into `out_dir`.
    let source_layout = OutputLayout::new(
        &source.sim_dir.join("x"),
        &source.scene_name,
        fps,
        Some(source.sim_dir.clone()),
        OutputFormats::NONE,
    )?;
    let Some(&first_n) = frames.first() else {
        return Ok((WriteStats::default(), frames));
    };
    let first = source.read_frame(first_n, &source_layout)?;
    let layout = OutputLayout::new(
        &out_dir.join("x"),
        &source.scene_name,
        fps,
        Some(out_dir),
        formats,
    )?
    .with_stage_info(source.stage_info(&first));
    layout.prepare()?;
    let writer = FrameWriter::start(layout)?;
    let total = frames.len();
    let mut pending = Some(first);
    let mut result = Ok(());
    for (k, &n) in frames.iter().enumerate() {
        let frame = match pending.take() {
            Some(f) => f,
            None => match source.read_frame(n, &source_layout) {
                Ok(f) => f,
                Err(e) => {
                    result = Err(e);
                    break;
                }
            },
        };
        if let Err(e) = writer.submit(frame) {
            result = Err(e.into());
            break;
        }
        progress(k + 1, total);
    }
    let stats = writer.finish();
    result?;
    Ok((stats?, frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_parse() {
        assert_eq!("3..7".parse(), Ok(FrameSpan { first: 3, last: 7 }));
        assert_eq!("5".parse(), Ok(FrameSpan { first: 5, last: 5 }));
        assert!("7..3".parse::<FrameSpan>().is_err());
        assert!("a..3".parse::<FrameSpan>().is_err());
    }

    #[test]
    fn a_sim_document_parses() {
        let f = parse_sim(
            r#"<?xml version="1.0"?><Frame Number="2" Time="0.08333">
  <Object Name="b&amp;c" UniformScale="1" Position="0 3.2 0" Rotation="0 0 0 1" Filename="g/b.obj"/>
  <Fluid Name="a" ParticleNumber="2"><Particles>0 1 2  3 4 5</Particles></Fluid>
  <Fluid Name="z" ParticleNumber="1"><Particles>6 7 8</Particles></Fluid></Frame>"#,
        )
        .unwrap();
        assert_eq!(f.number, 2);
        assert_eq!(f.objects[0].name, "b&c");
        assert_eq!(f.fluids[1].first_id, 2);
        assert_eq!(f.fluids[0].positions[1], [3.0, 4.0, 5.0]);
    }
}
