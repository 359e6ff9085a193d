//! How many bytes one frame's files take in the chosen formats, known before a run
//! (`softsub check` prints it): [`frame_sizes`].
//!
//! Each format's encoder writes the frame into a byte counter, so the figures are the
//! encoders' own, not a formula: exact for the binary formats (`.pdc`, PLY), and frame
//! 0's size for the text ones (`.sim`, USD, VTK), whose numbers' digits vary a little
//! from frame to frame. Surface meshes depend on the shape of the substance and are not
//! predicted.

use super::frame::FrameRecord;
use super::layout::OutputFormats;
use super::stage_info::StageInfo;
use super::{pdc, ply, sim, usd, vtk};
use std::io::{self, Write};

/// One format's files for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormatSize {
    /// The format's name as `--format` spells it.
    pub format: &'static str,
    /// Bytes of the frame's files in that format.
    pub bytes: u64,
}

/// A [`Write`] that only counts.
#[derive(Debug, Default)]
struct Counter(u64);

impl Write for Counter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0 += buf.len() as u64;
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fn count(encode: impl FnOnce(&mut Counter) -> io::Result<()>) -> io::Result<u64> {
    let mut c = Counter::default();
    encode(&mut c)?;
    Ok(c.0)
}

/// The bytes of `frame`'s files in each of `formats` but `surface` (in the order of
/// the spec's format list), encoded by the writers a run uses; `scene_name` and `stage`
/// as the USD writer gets them. Errors: an encoder's (a non-finite value).
pub fn frame_sizes(
    formats: OutputFormats,
    frame: &FrameRecord,
    scene_name: &str,
    stage: Option<&StageInfo>,
) -> io::Result<Vec<FormatSize>> {
    let mut out = Vec::new();
    let mut push = |format, bytes| out.push(FormatSize { format, bytes });
    if formats.sim {
        push("sim", count(|c| sim::write_sim(frame, c))?);
    }
    if formats.pdc {
        let n: u64 = frame
            .fluids
            .iter()
            .map(|f| pdc::pdc_size(f.positions.len()))
            .sum();
        push("pdc", n);
    }
    if formats.usd {
        push(
            "usd",
            count(|c| usd::write_clip(scene_name, stage, frame, &[], c))?,
        );
    }
    if formats.ply {
        let mut n = 0;
        for f in &frame.fluids {
            n += count(|c| ply::write_ply(f, frame.number, frame.time, c))?;
        }
        push("ply", n);
    }
    if formats.vtk {
        let mut n = 0;
        for f in &frame.fluids {
            n += count(|c| vtk::write_vtp(f, c))?;
        }
        push("vtk", n);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::frame::FluidFrame;

    fn frame(n: usize) -> FrameRecord {
        FrameRecord {
            number: 0,
            time: 0.0,
            fluids: vec![FluidFrame {
                name: "water".into(),
                positions: (0..n).map(|i| [i as f32, 0.5, -1.25]).collect(),
                velocities: vec![[0.0, -1.0, 0.0]; n],
                first_id: 0,
                ids: Vec::new(),
            }],
            objects: Vec::new(),
        }
    }

    #[test]
    fn counts_what_the_encoders_write() {
        let all = OutputFormats {
            sim: true,
            pdc: true,
            usd: true,
            ply: true,
            vtk: true,
            surface: true,
        };
        let f = frame(37);
        let sizes = frame_sizes(all, &f, "s", None).unwrap();
        let names: Vec<_> = sizes.iter().map(|s| s.format).collect();
        assert_eq!(names, ["sim", "pdc", "usd", "ply", "vtk"]);
        let mut pdc_bytes = Vec::new();
        pdc::write_pdc(&f.fluids[0], &mut pdc_bytes).unwrap();
        assert_eq!(sizes[1].bytes, pdc_bytes.len() as u64);
        let mut ply_bytes = Vec::new();
        ply::write_ply(&f.fluids[0], 0, 0.0, &mut ply_bytes).unwrap();
        assert_eq!(sizes[3].bytes, ply_bytes.len() as u64);
        let mut sim_bytes = Vec::new();
        sim::write_sim(&f, &mut sim_bytes).unwrap();
        assert_eq!(sizes[0].bytes, sim_bytes.len() as u64);
        // More particles, larger files, in every format.
        let bigger = frame_sizes(all, &frame(74), "s", None).unwrap();
        for (a, b) in sizes.iter().zip(&bigger) {
            assert!(b.bytes > a.bytes, "{a:?} vs {b:?}");
        }
    }
}
