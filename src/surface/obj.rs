//! The Wavefront OBJ encoder of a surface mesh.
//!
//! Entry point: [`write_obj`]: `v x y z` per vertex, `vn nx ny nz` per vertex (same
//! order), `f a//a b//b c//c` per triangle (1-based, counter-clockwise seen from outside).

use std::io::{self, BufWriter, Write};

use super::marching_cubes::TriMesh;

/// Writes `mesh` as OBJ text to `out` (buffered internally, flushed before `Ok`). Positions
/// are written as `f32` (shortest round-trip text), normals with 4 decimals.
pub fn write_obj(mesh: &TriMesh, name: &str, out: &mut impl Write) -> io::Result<()> {
    let mut w = BufWriter::with_capacity(1 << 16, out);
    writeln!(
        w,
        "# softsub surface: {} vertices, {} triangles",
        mesh.positions.len(),
        mesh.triangles.len()
    )?;
    let clean: String = name
        .chars()
        .map(|c| {
            if c.is_whitespace() || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    writeln!(w, "o {clean}")?;
    for p in &mesh.positions {
        writeln!(w, "v {} {} {}", p[0] as f32, p[1] as f32, p[2] as f32)?;
    }
    for n in &mesh.normals {
        writeln!(w, "vn {:.4} {:.4} {:.4}", n[0], n[1], n[2])?;
    }
    for t in &mesh.triangles {
        let (a, b, c) = (t[0] + 1, t[1] + 1, t[2] + 1);
        writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
    }
    w.flush()
}
