//! VTK XML PolyData (`--format vtk`) for ParaView (contract:
//! `shared/spec/scene-format.md`, "Other outputs"): per fluid per frame
//! `<dir>/vtk/<FluidName>.<frame:04>.vtp`, and one collection `<dir>/vtk/<SceneName>.pvd`
//! listing every frame (one `DataSet` per fluid, `timestep` = the frame's time in
//! seconds, `part` = the fluid's index) so ParaView's time slider steps through them.
//!
//! Entry points: [`write_vtp`] (one fluid at one frame), [`write_pvd`] (the
//! collection), [`vtp_path`], [`pvd_path`], [`OutputLayout::vtk_dir`].
//!
//! A `.vtp` holds the particles as points with one vertex cell each (so ParaView's
//! Surface and Points representations draw them), point data `velocity` (3 components,
//! left out when unknown) and `id` (the `particleId`, Int32), all in raw appended
//! binary (`header_type="UInt64"`, little-endian). Written by hand, not with `vtkio`
//! (0.7.0-rc2, a release candidate; its stable 0.6 dates from 2021): the file is one
//! small XML header and four arrays.

use std::io::{self, Write};
use std::path::PathBuf;

use super::frame::FluidFrame;
use super::layout::OutputLayout;

/// `<sim dir>/vtk/<fluid_name>.<frame:04>.vtp`.
pub fn vtp_path(layout: &OutputLayout, fluid_name: &str, frame: u32) -> PathBuf {
    layout.vtk_dir().join(vtp_name(fluid_name, frame))
}

/// `<fluid_name>.<frame:04>.vtp`, the file name [`vtp_path`] uses.
pub fn vtp_name(fluid_name: &str, frame: u32) -> String {
    format!("{fluid_name}.{frame:04}.vtp")
}

/// `<sim dir>/vtk/<SceneName>.pvd`.
pub fn pvd_path(layout: &OutputLayout) -> PathBuf {
    layout
        .vtk_dir()
        .join(format!("{}.pvd", layout.scene_name()))
}

/// Escapes `s` for an XML attribute value.
pub(super) fn xml_attr(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 => out.push_str(&format!("&#{};", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// Encodes `fluid` as VTK XML PolyData with raw appended binary data into `out`.
///
/// Errors: the writer's; [`io::ErrorKind::InvalidData`] when the velocities are neither
/// empty nor one per position, or an id does not fit Int32.
pub fn write_vtp(fluid: &FluidFrame, out: impl Write) -> io::Result<()> {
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
    if fluid.last_id().is_some_and(|i| i > i32::MAX as u64) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("fluid {:?}: particle ids do not fit Int32", fluid.name),
        ));
    }
    // Connectivity and offsets of the vertex cells: Int32 while they fit, else Int64.
    let wide = n > i32::MAX as usize;
    let index_type = if wide { "Int64" } else { "Int32" };
    let index_size = if wide { 8 } else { 4 };
    // Appended blocks, each a UInt64 byte count then the bytes.
    let block = |bytes: usize| 8 + bytes as u64;
    let velocity_bytes = if with_velocity { 12 * n } else { 0 };
    let mut offset = 0u64;
    let mut next = |bytes: usize| {
        let at = offset;
        offset += block(bytes);
        at
    };
    let velocity_at = if with_velocity {
        Some(next(velocity_bytes))
    } else {
        None
    };
    let id_at = next(4 * n);
    let points_at = next(12 * n);
    let connectivity_at = next(index_size * n);
    let offsets_at = next(index_size * n);

    let mut w = io::BufWriter::with_capacity(1 << 20, out);
    writeln!(w, "<?xml version=\"1.0\"?>")?;
    writeln!(
        w,
        "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    )?;
    writeln!(w, "  <PolyData>")?;
    writeln!(
        w,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">"
    )?;
    if with_velocity {
        writeln!(w, "      <PointData Vectors=\"velocity\" Scalars=\"id\">")?;
    } else {
        writeln!(w, "      <PointData Scalars=\"id\">")?;
    }
    if let Some(at) = velocity_at {
        writeln!(
            w,
            "        <DataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{at}\"/>"
        )?;
    }
    writeln!(
        w,
        "        <DataArray type=\"Int32\" Name=\"id\" NumberOfComponents=\"1\" format=\"appended\" offset=\"{id_at}\"/>"
    )?;
    writeln!(w, "      </PointData>")?;
    writeln!(w, "      <Points>")?;
    writeln!(
        w,
        "        <DataArray type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{points_at}\"/>"
    )?;
    writeln!(w, "      </Points>")?;
    writeln!(w, "      <Verts>")?;
    writeln!(
        w,
        "        <DataArray type=\"{index_type}\" Name=\"connectivity\" format=\"appended\" offset=\"{connectivity_at}\"/>"
    )?;
    writeln!(
        w,
        "        <DataArray type=\"{index_type}\" Name=\"offsets\" format=\"appended\" offset=\"{offsets_at}\"/>"
    )?;
    writeln!(w, "      </Verts>")?;
    writeln!(w, "    </Piece>")?;
    writeln!(w, "  </PolyData>")?;
    write!(w, "  <AppendedData encoding=\"raw\">\n   _")?;
    let vec3 = |w: &mut io::BufWriter<_>, data: &[[f32; 3]]| -> io::Result<()> {
        w.write_all(&((12 * data.len()) as u64).to_le_bytes())?;
        for v in data {
            for c in v {
                w.write_all(&c.to_le_bytes())?;
            }
        }
        Ok(())
    };
    if with_velocity {
        vec3(&mut w, &fluid.velocities)?;
    }
    w.write_all(&((4 * n) as u64).to_le_bytes())?;
    for k in 0..n {
        // Checked above: every id ≤ i32::MAX (ids ascend).
        w.write_all(&(fluid.id(k) as i32).to_le_bytes())?;
    }
    vec3(&mut w, &fluid.positions)?;
    for start in [0usize, 1] {
        w.write_all(&((index_size * n) as u64).to_le_bytes())?;
        for k in start..n + start {
            if wide {
                w.write_all(&(k as i64).to_le_bytes())?;
            } else {
                w.write_all(&(k as i32).to_le_bytes())?;
            }
        }
    }
    write!(w, "\n  </AppendedData>\n</VTKFile>\n")?;
    w.flush()
}

/// One frame of a `.pvd` collection: its time (seconds) and the `.vtp` file name of
/// each fluid (relative to the `.pvd`'s folder), in scene order.
#[derive(Debug, Clone, PartialEq)]
pub struct PvdFrame {
    /// The frame's time (seconds).
    pub time: f64,
    /// The frame's `.vtp` file names, one per fluid in scene order.
    pub files: Vec<String>,
}

/// Encodes a `.pvd` collection of `frames` (in order) into `out`; fluid `k` of each
/// frame is `part="k"`.
pub fn write_pvd(frames: &[PvdFrame], out: impl Write) -> io::Result<()> {
    let mut w = io::BufWriter::new(out);
    writeln!(w, "<?xml version=\"1.0\"?>")?;
    writeln!(
        w,
        "<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">"
    )?;
    writeln!(w, "  <Collection>")?;
    for frame in frames {
        for (part, file) in frame.files.iter().enumerate() {
            writeln!(
                w,
                "    <DataSet timestep=\"{:?}\" group=\"\" part=\"{part}\" file=\"{}\"/>",
                frame.time,
                xml_attr(file)
            )?;
        }
    }
    writeln!(w, "  </Collection>")?;
    writeln!(w, "</VTKFile>")?;
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appended_offsets_match_the_blocks() {
        let fluid = FluidFrame {
            name: "a".into(),
            positions: vec![[1.0, 2.0, 3.0]; 5],
            velocities: vec![[0.5, 0.0, 0.0]; 5],
            first_id: 3,
            ids: Vec::new(),
        };
        let mut out = Vec::new();
        write_vtp(&fluid, &mut out).unwrap();
        let text = String::from_utf8_lossy(&out);
        // velocity 0, id 8+60, points +8+20, connectivity +8+60, offsets +8+20.
        for off in [
            "offset=\"0\"",
            "offset=\"68\"",
            "offset=\"96\"",
            "offset=\"164\"",
            "offset=\"192\"",
        ] {
            assert!(text.contains(off), "{off} missing");
        }
        let start = out.windows(2).position(|w| w == b" _").unwrap() + 2;
        let end = out.len() - "\n  </AppendedData>\n</VTKFile>\n".len();
        assert_eq!(end - start, 192 + 8 + 20);
    }

    #[test]
    fn pvd_lists_every_part() {
        let frames = vec![
            PvdFrame {
                time: 0.0,
                files: vec!["a.0000.vtp".into(), "b.0000.vtp".into()],
            },
            PvdFrame {
                time: 0.5,
                files: vec!["a.0001.vtp".into(), "b.0001.vtp".into()],
            },
        ];
        let mut out = Vec::new();
        write_pvd(&frames, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.matches("<DataSet").count(), 4);
        assert!(text.contains("timestep=\"0.5\" group=\"\" part=\"1\" file=\"b.0001.vtp\""));
    }

    #[test]
    fn attributes_are_escaped() {
        assert_eq!(xml_attr("a\"<&>'"), "a&quot;&lt;&amp;&gt;&apos;");
    }
}
