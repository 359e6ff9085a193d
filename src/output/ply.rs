//! PLY point clouds (`--format ply`), one per fluid per frame (contract:
//! `shared/spec/scene-format.md`, "Other outputs"): `<dir>/ply/<FluidName>.<frame:04>.ply`,
//! `binary_little_endian 1.0`, one `vertex` element with `float x, y, z`,
//! `float vx, vy, vz` and `int id` (the `particleId`), in scene order.
//!
//! Entry points: [`write_ply`] (the encoder), [`ply_path`] and [`OutputLayout::ply_dir`] (where the
//! files go). Opens in Blender (File > Import > Stanford PLY), Houdini (File SOP),
//! CloudCompare, MeshLab and ParaView. When the velocities are not known (an export of
//! a run recorded without `.pdc`), the `vx, vy, vz` properties are left out rather than
//! written as zeros.
//!
//! Written by hand, not with the `ply-rs` crate: that crate (0.1.3, last released 2020)
//! builds one ordered hash map per vertex, and the format is a 10-line header followed
//! by 28 bytes per particle.

use std::io::{self, Write};
use std::path::PathBuf;

use super::frame::FluidFrame;
use super::layout::OutputLayout;

/// `<sim dir>/ply/<fluid_name>.<frame:04>.ply`.
pub fn ply_path(layout: &OutputLayout, fluid_name: &str, frame: u32) -> PathBuf {
    layout
        .ply_dir()
        .join(format!("{fluid_name}.{frame:04}.ply"))
}

/// Encodes `fluid` as a binary little-endian PLY into `out` (buffered here). `frame` and
/// `time` (seconds) only go into a `comment` line.
///
/// Errors: the writer's; [`io::ErrorKind::InvalidData`] when the velocities are neither
/// empty nor one per position, or a `particleId` does not fit PLY's 32-bit `int`.
pub fn write_ply(fluid: &FluidFrame, frame: u32, time: f64, out: impl Write) -> io::Result<()> {
    let n = fluid.positions.len();
    // An empty fluid (a pour before its first birth) declares velocities like the
    // frames after it.
    let with_velocity = !fluid.velocities.is_empty() || n == 0;
    if with_velocity && fluid.velocities.len() != n {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "fluid {:?}: {} velocities for {n} positions",
                fluid.name,
                fluid.velocities.len()
            ),
        ));
    }
    let last_id = fluid.last_id().map_or(0, |i| i + 1);
    if n > 0 && last_id - 1 > i32::MAX as u64 {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "fluid {:?}: particle ids up to {} do not fit a PLY int",
                fluid.name,
                last_id - 1
            ),
        ));
    }
    let mut w = io::BufWriter::with_capacity(1 << 20, out);
    let mut header = String::with_capacity(256);
    header.push_str("ply\nformat binary_little_endian 1.0\n");
    // A comment must stay on one line.
    let name: String = fluid.name.chars().filter(|c| !c.is_control()).collect();
    header.push_str(&format!(
        "comment softsub fluid {name} frame {frame} time {time}\n"
    ));
    header.push_str(&format!("element vertex {n}\n"));
    header.push_str("property float x\nproperty float y\nproperty float z\n");
    if with_velocity {
        header.push_str("property float vx\nproperty float vy\nproperty float vz\n");
    }
    header.push_str("property int id\nend_header\n");
    w.write_all(header.as_bytes())?;
    let mut record = [0u8; 28];
    for (k, p) in fluid.positions.iter().enumerate() {
        let mut at = 0;
        for c in p {
            record[at..at + 4].copy_from_slice(&c.to_le_bytes());
            at += 4;
        }
        if with_velocity {
            for c in &fluid.velocities[k] {
                record[at..at + 4].copy_from_slice(&c.to_le_bytes());
                at += 4;
            }
        }
        // Checked above: every id ≤ i32::MAX (ids ascend).
        let id = fluid.id(k) as i32;
        record[at..at + 4].copy_from_slice(&id.to_le_bytes());
        at += 4;
        w.write_all(&record[..at])?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fluid(vel: bool) -> FluidFrame {
        FluidFrame {
            name: "jam".into(),
            positions: vec![[1.0, 2.0, 3.0], [-0.5, 0.25, 1e-7]],
            velocities: if vel {
                vec![[0.1, 0.2, 0.3], [4.0, 5.0, 6.0]]
            } else {
                vec![]
            },
            first_id: 7,
            ids: Vec::new(),
        }
    }

    #[test]
    fn header_and_records() {
        let mut out = Vec::new();
        write_ply(&fluid(true), 3, 0.125, &mut out).unwrap();
        let end = b"end_header\n";
        let at = out.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&out[..at]).unwrap();
        assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(header.contains("element vertex 2\n"));
        assert!(header.contains("property float vx\n"));
        assert_eq!(out.len() - at, 2 * 28);
        let body = &out[at..];
        assert_eq!(f32::from_le_bytes(body[4..8].try_into().unwrap()), 2.0);
        assert_eq!(i32::from_le_bytes(body[24..28].try_into().unwrap()), 7);
        assert_eq!(i32::from_le_bytes(body[52..56].try_into().unwrap()), 8);
    }

    #[test]
    fn without_velocities_the_properties_are_left_out() {
        let mut out = Vec::new();
        write_ply(&fluid(false), 0, 0.0, &mut out).unwrap();
        let text = String::from_utf8_lossy(&out);
        assert!(!text.contains("property float vx"));
        let end = b"end_header\n";
        let at = out.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        assert_eq!(out.len() - at, 2 * 16);
    }

    #[test]
    fn mismatched_velocities_are_refused() {
        let mut f = fluid(true);
        f.velocities.pop();
        let e = write_ply(&f, 0, 0.0, Vec::new()).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
    }
}
