//! Keeping an output folder to complete frames: stale temporary files, frames after the
//! last complete one, old frames before a new run.
//!
//! Entry points: [`remove_stale_temporaries`], [`frame_files`], [`remove_frames`],
//! [`expected_files`] and [`incomplete_frames`] (what `--resume` checks before it
//! trusts the run state's complete frames).
//! Call them only while holding the folder's [`super::lock::OutputLock`], so no live
//! run's files are touched.
//!
//! The files this knows are every format's per-frame files ([`FrameKind`]): `.sim`,
//! `pdc/*.pdc`, `ply/*.ply`, `vtk/*.vtp`, `surface/*.obj` and the USD clips
//! `usd/<Scene>.<frame>.usda`. The files a run rewrites from the frames on disk (the USD
//! stage, its topology and manifest layers, the `.pvd`) are not frames.

use super::layout::OutputLayout;
use std::path::{Path, PathBuf};

/// Whether `name` is a writer temporary, `.<final name>.tmp-<pid>` (any pid: whoever
/// left it).
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rsplit_once(".tmp-")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Removes every writer temporary in `dirs` (missing folders are skipped). Returns how
/// many were removed.
pub fn remove_stale_temporaries(dirs: &[impl AsRef<Path>]) -> std::io::Result<usize> {
    let mut removed = 0;
    for dir in dirs {
        let entries = match std::fs::read_dir(dir.as_ref()) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name();
            if is_temporary(&name.to_string_lossy()) && entry.file_type()?.is_file() {
                std::fs::remove_file(entry.path())?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Which format a frame file is, and so what its name's owner and number are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// `<Scene>.<frame>.sim`.
    Sim,
    /// `pdc/<Fluid>.<tick>.pdc`: the number is Maya's tick.
    Pdc,
    /// `ply/<Fluid>.<frame>.ply`, `vtk/<Fluid>.<frame>.vtp`, `surface/<Fluid>.<frame>.obj`.
    PerFluid,
    /// `usd/<Scene>.<frame>.usda`, a frame's clip layer.
    UsdClip,
}

/// One frame file found in an output folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameFile {
    pub path: PathBuf,
    /// The scene (`.sim`, USD clip) or fluid (the others) its name starts with.
    pub owner: String,
    /// The frame number; for a `.pdc`, the tick.
    pub number: u64,
    pub kind: FrameKind,
}

/// Every `<name>.<digits>.<ext>` frame file of every format's folder ([`FrameKind`]),
/// whatever scene wrote them.
pub fn frame_files(layout: &OutputLayout) -> std::io::Result<Vec<FrameFile>> {
    let mut out = Vec::new();
    for (dir, ext, kind) in [
        (layout.sim_dir().to_path_buf(), ".sim", FrameKind::Sim),
        (layout.pdc_dir(), ".pdc", FrameKind::Pdc),
        (layout.ply_dir(), ".ply", FrameKind::PerFluid),
        (layout.vtk_dir(), ".vtp", FrameKind::PerFluid),
        (layout.surface_dir(), ".obj", FrameKind::PerFluid),
        (layout.usd_dir(), ".usda", FrameKind::UsdClip),
    ] {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(stem) = name.strip_suffix(ext) else {
                continue;
            };
            let Some((owner, digits)) = stem.rsplit_once('.') else {
                continue;
            };
            if owner.is_empty() || digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit())
            {
                continue;
            }
            let Ok(number) = digits.parse::<u64>() else {
                continue;
            };
            if entry.file_type()?.is_file() {
                out.push(FrameFile {
                    path: entry.path(),
                    owner: owner.to_string(),
                    number,
                    kind,
                });
            }
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(out)
}

/// Removes the frame files of this run's scene (its `.sim` files and USD clips, the
/// `.pdc`, `.ply`, `.vtp` and surface `.obj` files of `fluids`) after frame `keep_through` (`None`: all of them); with `everything`, every
/// frame file in the folder whoever wrote it. Returns how many were removed.
pub fn remove_frames(
    layout: &OutputLayout,
    fluids: &[String],
    keep_through: Option<u32>,
    everything: bool,
) -> std::io::Result<usize> {
    let mut removed = 0;
    for f in frame_files(layout)? {
        let ours = match f.kind {
            FrameKind::Sim | FrameKind::UsdClip => f.owner == layout.scene_name(),
            FrameKind::Pdc | FrameKind::PerFluid => fluids.contains(&f.owner),
        };
        let later = match keep_through {
            None => true,
            Some(last) if f.kind == FrameKind::Pdc => f.number > layout.tick(last),
            Some(last) => f.number > u64::from(last),
        };
        if (ours && later) || everything {
            std::fs::remove_file(&f.path)?;
            removed += 1;
            super::test_hook::reached("removed");
        }
    }
    Ok(removed)
}

/// Every file frame `frame` of a run has in `layout`'s formats, `fluids` being the
/// scene's fluids in order: its `.sim`, each fluid's `.pdc`, `.ply`, `.vtp` and surface
/// `.obj`, its USD clip. (The files every frame rewrites, the USD stage and the `.pvd`,
/// are not a frame's: a run rewrites them from the frames on disk.)
pub fn expected_files(layout: &OutputLayout, fluids: &[String], frame: u32) -> Vec<PathBuf> {
    let f = layout.formats();
    let mut out = Vec::new();
    if f.sim {
        out.push(layout.sim_path(frame));
    }
    for name in fluids {
        if f.pdc {
            out.push(layout.pdc_path(name, frame));
        }
        if f.ply {
            out.push(super::ply::ply_path(layout, name, frame));
        }
        if f.vtk {
            out.push(super::vtk::vtp_path(layout, name, frame));
        }
        if f.surface {
            out.push(super::surface::surface_path(layout, name, frame));
        }
    }
    if f.usd {
        out.push(super::usd::clip_path(layout, frame));
    }
    out
}

/// A frame that is not complete on disk: its number, the first of its files that is
/// missing or unusable, and why (`missing`, `empty`, `not a regular file`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IncompleteFrame {
    pub frame: u32,
    pub path: PathBuf,
    pub why: &'static str,
}

/// The frames of `0..=last` some of whose [`expected_files`] are missing, empty or not
/// regular files (a link, a folder, a device), in order. Every file is written under a
/// temporary name and renamed into place whole, so one that is there, regular and not
/// empty is one the run wrote complete.
pub fn incomplete_frames(
    layout: &OutputLayout,
    fluids: &[String],
    last: u32,
) -> std::io::Result<Vec<IncompleteFrame>> {
    let mut out = Vec::new();
    for frame in 0..=last {
        for path in expected_files(layout, fluids, frame) {
            let why = match std::fs::symlink_metadata(&path) {
                Ok(m) if !m.file_type().is_file() => Some("not a regular file"),
                Ok(m) if m.len() == 0 => Some("empty"),
                Ok(_) => None,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("missing"),
                Err(e) => return Err(e),
            };
            if let Some(why) = why {
                out.push(IncompleteFrame { frame, path, why });
                break;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporaries_are_recognised() {
        assert!(is_temporary(".honey.250.pdc.tmp-123"));
        assert!(is_temporary(".a.0001.sim.tmp-9"));
        assert!(!is_temporary("honey.250.pdc"));
        assert!(!is_temporary(".hidden"));
        assert!(!is_temporary(".x.tmp-"));
        assert!(!is_temporary(".x.tmp-12a"));
    }
}
