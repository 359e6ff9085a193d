//! The Maya particle disk cache (`.pdc`) encoder: one file per fluid and recorded frame
//! (contract: `shared/spec/scene-format.md`, section "Maya particle cache"; the thesis's
//! appendix "Maya PDC format").
//!
//! Entry points: [`write_pdc`] and its inverse [`read_pdc`]. File naming (`<FluidName>.<tick>.pdc`) is
//! [`super::OutputLayout::pdc_path`]'s business, not this module's.
//!
//! # Byte layout
//!
//! Every number is big-endian; "int" is a 32-bit signed integer, "double" an IEEE-754
//! 64-bit float. `n` is the particle count.
//!
//! | bytes        | type   | value                                             |
//! |--------------|--------|---------------------------------------------------|
//! | 4            | chars  | `'P' 'D' 'C' ' '` (magic)                          |
//! | 4            | int    | 1 (format version)                                |
//! | 4            | int    | 1 (byte-order flag: big-endian)                   |
//! | 4            | int    | 0 (extra 1)                                       |
//! | 4            | int    | 0 (extra 2)                                       |
//! | 4            | int    | `n` (particle count)                              |
//! | 4            | int    | 3 (attribute count)                               |
//! | then, per attribute:                                                       |||
//! | 4            | int    | name length `L` (bytes, no terminating NUL)       |
//! | `L`          | chars  | name (ASCII)                                      |
//! | 4            | int    | type code: 0 int, 1 int array, 2 double, 3 double array, 4 vector, 5 vector array |
//! | data         |        | by type: 5 → `n` × 3 doubles (x y z per particle); 3 → `n` doubles |
//!
//! Attributes, in this order:
//!
//! | name         | type code        | data                                           |
//! |--------------|------------------|------------------------------------------------|
//! | `position`   | 5 (vector array) | positions (length)                             |
//! | `velocity`   | 5 (vector array) | velocities (length/time)                       |
//! | `particleId` | 3 (double array) | the particle's global scene index, `first_id + k` |
//!
//! A file is therefore `28 + (4+8+4 + 24n) + (4+8+4 + 24n) + (4+10+4 + 8n)` =
//! `78 + 56n` bytes. Positions and velocities are stored as `f32` in memory and widened
//! to double exactly.

use std::io::{self, BufWriter, Write};

use byteorder::{BigEndian, ReadBytesExt, WriteBytesExt};

use super::frame::FluidFrame;

/// Maya's type code for an int.
pub const TYPE_INT: i32 = 0;
/// Maya's type code for an int array.
pub const TYPE_INT_ARRAY: i32 = 1;
/// Maya's type code for a double.
pub const TYPE_DOUBLE: i32 = 2;
/// Maya's type code for a double array.
pub const TYPE_DOUBLE_ARRAY: i32 = 3;
/// Maya's type code for a vector (3 doubles).
pub const TYPE_VECTOR: i32 = 4;
/// Maya's type code for a vector array.
pub const TYPE_VECTOR_ARRAY: i32 = 5;

/// Size in bytes of the `.pdc` file [`write_pdc`] writes for `n` particles.
pub fn pdc_size(n: usize) -> u64 {
    78 + 56 * n as u64
}

/// Writes `fluid` as a Maya PDC file to `out` (layout: see the module docs).
///
/// The encoder buffers internally (64 KiB), so `out` may be an unbuffered `File`.
/// Everything is flushed before returning `Ok`.
///
/// Errors: any I/O error of `out`; `InvalidInput` when `positions` and `velocities`
/// differ in length, or the count does not fit Maya's 32-bit int (both checked before
/// anything is written). `particleId`s are doubles: every `u32` id is exact.
pub fn write_pdc(fluid: &FluidFrame, out: &mut impl Write) -> io::Result<()> {
    let n = fluid.positions.len();
    if fluid.velocities.len() != n {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "fluid \"{}\" has {n} positions but {} velocities",
                fluid.name,
                fluid.velocities.len()
            ),
        ));
    }
    let count = i32::try_from(n).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "fluid \"{}\": {n} particles exceed a PDC file's 32-bit count",
                fluid.name
            ),
        )
    })?;

    let mut w = BufWriter::with_capacity(1 << 16, out);
    w.write_all(b"PDC ")?;
    w.write_i32::<BigEndian>(1)?; // format version
    w.write_i32::<BigEndian>(1)?; // byte-order flag
    w.write_i32::<BigEndian>(0)?; // extra 1
    w.write_i32::<BigEndian>(0)?; // extra 2
    w.write_i32::<BigEndian>(count)?;
    w.write_i32::<BigEndian>(3)?; // attribute count

    write_attribute_header(&mut w, "position", TYPE_VECTOR_ARRAY)?;
    write_vectors(&mut w, &fluid.positions)?;
    write_attribute_header(&mut w, "velocity", TYPE_VECTOR_ARRAY)?;
    write_vectors(&mut w, &fluid.velocities)?;
    write_attribute_header(&mut w, "particleId", TYPE_DOUBLE_ARRAY)?;
    for k in 0..n as u64 {
        w.write_f64::<BigEndian>((fluid.first_id as u64 + k) as f64)?;
    }
    w.flush()
}

fn write_attribute_header(w: &mut impl Write, name: &str, type_code: i32) -> io::Result<()> {
    // Names are the fixed ASCII literals above: their length always fits an i32.
    w.write_i32::<BigEndian>(name.len() as i32)?;
    w.write_all(name.as_bytes())?;
    w.write_i32::<BigEndian>(type_code)
}

fn write_vectors(w: &mut impl Write, vectors: &[[f32; 3]]) -> io::Result<()> {
    // Encode a chunk of vectors into a stack buffer, then hand it over in one call:
    // much cheaper than three `write_f64` calls through the BufWriter per particle.
    const PER_CHUNK: usize = 256;
    let mut buf = [0u8; PER_CHUNK * 24];
    for chunk in vectors.chunks(PER_CHUNK) {
        let mut at = 0;
        for v in chunk {
            for &c in v {
                buf[at..at + 8].copy_from_slice(&f64::from(c).to_be_bytes());
                at += 8;
            }
        }
        w.write_all(&buf[..at])?;
    }
    Ok(())
}

/// What [`read_pdc`] found in a cache: the particles' positions (length), velocities
/// (length/time) and `particleId`s, in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct PdcParticles {
    /// `position`, narrowed to `f32` (the writer widened `f32`s, so this is exact).
    pub positions: Vec<[f32; 3]>,
    /// `velocity`, narrowed to `f32`.
    pub velocities: Vec<[f32; 3]>,
    /// `particleId`.
    pub ids: Vec<u32>,
}

/// Reads a Maya PDC file (any attribute order; attributes other than `position`,
/// `velocity` and `particleId` are skipped). Errors: `InvalidData` for a bad magic,
/// byte order, type code, a truncated file, a missing attribute, or an id that is not a
/// whole number in `u32` range.
pub fn read_pdc(bytes: &[u8]) -> io::Result<PdcParticles> {
    let bad = |m: String| io::Error::new(io::ErrorKind::InvalidData, m);
    let mut r = io::Cursor::new(bytes);
    let mut magic = [0u8; 4];
    io::Read::read_exact(&mut r, &mut magic)?;
    if &magic != b"PDC " {
        return Err(bad(format!("not a PDC file (magic {magic:?})")));
    }
    let _version = r.read_i32::<BigEndian>()?;
    if r.read_i32::<BigEndian>()? != 1 {
        return Err(bad("only big-endian PDC files are read".into()));
    }
    let _extra1 = r.read_i32::<BigEndian>()?;
    let _extra2 = r.read_i32::<BigEndian>()?;
    let n = usize::try_from(r.read_i32::<BigEndian>()?)
        .map_err(|_| bad("negative particle count".into()))?;
    // A file this short cannot hold n particles: refuse before allocating.
    if n.saturating_mul(8) > bytes.len() {
        return Err(bad(format!(
            "{n} particles claimed in {} bytes",
            bytes.len()
        )));
    }
    let attributes = r.read_i32::<BigEndian>()?;
    let (mut pos, mut vel, mut ids) = (None, None, None);
    for _ in 0..attributes {
        let len = usize::try_from(r.read_i32::<BigEndian>()?)
            .ok()
            .filter(|&l| l <= 1024)
            .ok_or_else(|| bad("bad attribute name length".into()))?;
        let mut name = vec![0u8; len];
        io::Read::read_exact(&mut r, &mut name)?;
        let ty = r.read_i32::<BigEndian>()?;
        let count = match ty {
            TYPE_INT | TYPE_DOUBLE => 1,
            TYPE_VECTOR => 3,
            TYPE_INT_ARRAY | TYPE_DOUBLE_ARRAY => n,
            TYPE_VECTOR_ARRAY => 3 * n,
            other => return Err(bad(format!("unknown PDC type code {other}"))),
        };
        let width = if ty == TYPE_INT || ty == TYPE_INT_ARRAY {
            4
        } else {
            8
        };
        let mut values = Vec::with_capacity(count);
        for _ in 0..count {
            values.push(if width == 4 {
                f64::from(r.read_i32::<BigEndian>()?)
            } else {
                r.read_f64::<BigEndian>()?
            });
        }
        let vectors = |v: &[f64]| -> Vec<[f32; 3]> {
            v.chunks_exact(3)
                .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
                .collect()
        };
        match (name.as_slice(), ty) {
            (b"position", TYPE_VECTOR_ARRAY) => pos = Some(vectors(&values)),
            (b"velocity", TYPE_VECTOR_ARRAY) => vel = Some(vectors(&values)),
            (b"particleId", TYPE_DOUBLE_ARRAY | TYPE_INT_ARRAY) => {
                let mut out = Vec::with_capacity(n);
                for v in values {
                    if !(0.0..=f64::from(u32::MAX)).contains(&v) || v.fract() != 0.0 {
                        return Err(bad(format!("particleId {v} is not a u32")));
                    }
                    out.push(v as u32);
                }
                ids = Some(out);
            }
            _ => {}
        }
    }
    let missing = |what: &str| bad(format!("no `{what}` attribute"));
    Ok(PdcParticles {
        positions: pos.ok_or_else(|| missing("position"))?,
        velocities: vel.ok_or_else(|| missing("velocity"))?,
        ids: ids.ok_or_else(|| missing("particleId"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_formula_matches() {
        for n in [0usize, 1, 5] {
            let fluid = FluidFrame {
                name: "f".into(),
                positions: vec![[1.0, 2.0, 3.0]; n],
                velocities: vec![[0.0; 3]; n],
                first_id: 10,
            };
            let mut v = Vec::new();
            write_pdc(&fluid, &mut v).unwrap();
            assert_eq!(v.len() as u64, pdc_size(n));
        }
    }

    #[test]
    fn mismatched_lengths_refused() {
        let fluid = FluidFrame {
            name: "f".into(),
            positions: vec![[0.0; 3]; 2],
            velocities: vec![[0.0; 3]; 1],
            first_id: 0,
        };
        let mut v = Vec::new();
        let err = write_pdc(&fluid, &mut v).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(v.is_empty());
    }
}
