//! The per-frame dispatch of the formats other applications read (`usd`, `ply`, `vtk`),
//! with the state they keep across frames (the USD stage's span, the `.pvd` listing).
//!
//! Entry point: [`InterchangeWriters`], owned by the writer thread
//! ([`super::FrameWriter`]) or by one call of [`super::write_frame_files`]. Per frame the
//! writer calls [`InterchangeWriters::write_frame`] (PLY, VTP, the USD clip) before the
//! `.sim`, then [`InterchangeWriters::finish_frame`] (the `.pvd` and the USD stage, which
//! name the frame only once its files are all on disk).

use std::path::Path;

use super::error::OutputError;
use super::frame::FrameRecord;
use super::layout::OutputLayout;
use super::ply;
use super::save::Save;
use super::usd::{StageWriter, SurfaceMesh};
use super::vtk::{PvdFrame, pvd_path, vtp_name, vtp_path};

/// The state of the `usd`, `ply` and `vtk` outputs of one run.
#[derive(Debug, Default)]
pub struct InterchangeWriters {
    usd: StageWriter,
    /// The frames the `.pvd` lists, in order.
    pvd: Vec<PvdFrame>,
    /// The last frame listed in `pvd`.
    pvd_last: Option<u32>,
}

impl InterchangeWriters {
    /// Writers that have written nothing yet.
    pub fn new() -> InterchangeWriters {
        InterchangeWriters::default()
    }

    /// Writes `frame`'s PLY and VTP files (one per fluid) and its USD clip, as the
    /// layout's formats ask, each atomically. Fluid names must have been checked
    /// ([`super::layout::check_file_component`], distinct). Returns (files, bytes).
    pub fn write_frame(
        &mut self,
        layout: &OutputLayout,
        save: Save<'_>,
        frame: &FrameRecord,
        surfaces: &[SurfaceMesh<'_>],
    ) -> Result<(usize, u64), OutputError> {
        let formats = layout.formats();
        let n = frame.number;
        let mut files = 0;
        let mut bytes = 0;
        if formats.ply {
            create_dir(&layout.ply_dir())?;
            for fluid in &frame.fluids {
                bytes += save(&ply::ply_path(layout, &fluid.name, n), n, &mut |f| {
                    ply::write_ply(fluid, n, frame.time, f)
                })?;
                files += 1;
            }
        }
        if formats.vtk {
            create_dir(&layout.vtk_dir())?;
            for fluid in &frame.fluids {
                bytes += save(&vtp_path(layout, &fluid.name, n), n, &mut |f| {
                    super::vtk::write_vtp(fluid, f)
                })?;
                files += 1;
            }
        }
        if formats.usd {
            let (f, b) = self.usd.write_frame(layout, save, frame, surfaces)?;
            files += f;
            bytes += b;
        }
        Ok((files, bytes))
    }

    /// After all of `frame`'s files are written: rewrites the `.pvd` (listing every
    /// frame up to this one) and the USD stage (ending at this one). Returns the bytes
    /// written (the two files are rewritten, not new, so they are not counted as files).
    pub fn finish_frame(
        &mut self,
        layout: &OutputLayout,
        save: Save<'_>,
        frame: &FrameRecord,
    ) -> Result<u64, OutputError> {
        let formats = layout.formats();
        let n = frame.number;
        let mut bytes = 0;
        if formats.vtk {
            let names: Vec<&str> = frame.fluids.iter().map(|f| f.name.as_str()).collect();
            let follows = self.pvd_last.and_then(|l| l.checked_add(1)) == Some(n);
            if !follows {
                // First frame (or after a gap): list the frames before it whose files
                // are all on disk, so an export of a later range joins an earlier one.
                self.pvd.clear();
                let mut first = n;
                while first > 0
                    && names
                        .iter()
                        .all(|name| vtp_path(layout, name, first - 1).is_file())
                {
                    first -= 1;
                }
                for f in first..n {
                    self.pvd.push(PvdFrame {
                        // As the run computes a frame's time: n × (1 / fps).
                        time: f64::from(f) * (1.0 / layout.frames_per_second()),
                        files: names.iter().map(|name| vtp_name(name, f)).collect(),
                    });
                }
            }
            self.pvd.push(PvdFrame {
                time: frame.time,
                files: names.iter().map(|name| vtp_name(name, n)).collect(),
            });
            self.pvd_last = Some(n);
            bytes += save(&pvd_path(layout), n, &mut |f| {
                super::vtk::write_pvd(&self.pvd, f)
            })?;
        }
        if formats.usd {
            bytes += self.usd.finish_frame(layout, save, n)?;
        }
        Ok(bytes)
    }
}

fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })
}
