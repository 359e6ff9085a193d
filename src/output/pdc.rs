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

use byteorder::{BigEndian, WriteBytesExt};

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

/// Bytes of a [`write_pdc`] file before and between its particles' data: the 28-byte
/// header and the three attributes' names and type codes.
const PDC_FIXED_BYTES: u64 = 78;

/// Bytes a particle adds to a [`write_pdc`] file: `position` and `velocity` (3 doubles
/// each) and `particleId` (1 double).
const PDC_BYTES_PER_PARTICLE: u64 = 56;

/// Size in bytes of the `.pdc` file [`write_pdc`] writes for `n` particles.
pub fn pdc_size(n: usize) -> u64 {
    PDC_FIXED_BYTES + PDC_BYTES_PER_PARTICLE * n as u64
}

/// The particle count whose [`write_pdc`] file is `len` bytes, if any ([`pdc_size`]'s
/// inverse).
pub fn pdc_count_of_size(len: u64) -> Option<usize> {
    len.checked_sub(PDC_FIXED_BYTES)
        .filter(|rest| rest % PDC_BYTES_PER_PARTICLE == 0)
        .and_then(|rest| usize::try_from(rest / PDC_BYTES_PER_PARTICLE).ok())
}

/// Bytes of a PDC header: magic, version, byte order, two extra ints, the particle
/// count and the attribute count.
pub const PDC_HEADER_BYTES: usize = 28;

/// Whether a PDC file of `size` bytes whose first [`PDC_HEADER_BYTES`] are `head` is
/// laid out as [`write_pdc`] writes one of `n` particles: its header's particle count
/// `n`, three attributes, and [`pdc_size`]`(n)` bytes (a reader may then trust its
/// layout; any other file is read in full).
pub fn is_written_layout(head: &[u8; PDC_HEADER_BYTES], size: u64, n: usize) -> bool {
    head[24..28] == 3i32.to_be_bytes()
        && i32::try_from(n).is_ok_and(|c| head[20..24] == c.to_be_bytes())
        && size == pdc_size(n)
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
    for k in 0..n {
        w.write_f64::<BigEndian>(fluid.id(k) as f64)?;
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
/// `velocity` and `particleId` are skipped, but read: every double in the file must be
/// finite).
///
/// Errors: `InvalidData` for a bad magic, byte order, type code or name length, a
/// missing attribute, an id that is not a whole number in `u32` range, a non-finite
/// number (naming the attribute, the particle, the value and the byte), a file that ends
/// before the data its header announces (truncated: what was expected at which byte), or
/// bytes left after the last attribute (the particle count does not match the data).
pub fn read_pdc(bytes: &[u8]) -> io::Result<PdcParticles> {
    let mut r = PdcCursor { bytes, at: 0 };
    let magic = r.take(4, "the magic `PDC `")?;
    if magic != b"PDC " {
        return Err(bad(format!("not a PDC file (magic {magic:?} at byte 0)")));
    }
    let _version = r.int("the format version")?;
    if r.int("the byte-order flag")? != 1 {
        return Err(bad(
            "only big-endian PDC files are read (byte-order flag at byte 8)".into(),
        ));
    }
    let _extra1 = r.int("the first extra int")?;
    let _extra2 = r.int("the second extra int")?;
    let n = usize::try_from(r.int("the particle count")?)
        .map_err(|_| bad("negative particle count at byte 20".into()))?;
    // A file this short cannot hold n particles: refuse before allocating.
    if n.saturating_mul(8) > bytes.len() {
        return Err(bad(format!(
            "the header (byte 20) claims {n} particles, which need at least {} bytes; the file has {}",
            n.saturating_mul(8),
            bytes.len()
        )));
    }
    let attributes = r.int("the attribute count")?;
    let (mut pos, mut vel, mut ids) = (None, None, None);
    for k in 0..attributes {
        let name_at = r.at;
        let len = r.int(&format!(
            "the name length of attribute {} of {attributes}",
            k + 1
        ))?;
        let len = usize::try_from(len)
            .ok()
            .filter(|&l| (1..=1024).contains(&l))
            .ok_or_else(|| {
                bad(format!(
                    "byte {name_at}: the name length of attribute {} of {attributes} is {len}, not in 1..=1024; \
                     the header's particle count ({n}) or attribute count may not match the data{}",
                    k + 1,
                    count_hint(bytes.len(), n)
                ))
            })?;
        let name_bytes = r.take(
            len,
            &format!("the name of attribute {} ({len} bytes)", k + 1),
        )?;
        let name = std::str::from_utf8(name_bytes)
            .ok()
            .filter(|s| s.chars().all(|c| c.is_ascii_graphic()))
            .ok_or_else(|| {
                bad(format!(
                    "byte {}: the name of attribute {} of {attributes} is not ASCII ({:?}); \
                     the header's particle count ({n}) may not match the data{}",
                    name_at + 4,
                    k + 1,
                    String::from_utf8_lossy(name_bytes),
                    count_hint(bytes.len(), n)
                ))
            })?
            .to_string();
        let ty = r.int(&format!("the type code of `{name}`"))?;
        let (count, per_particle) = match ty {
            TYPE_INT | TYPE_DOUBLE => (1, 1),
            TYPE_VECTOR => (3, 3),
            TYPE_INT_ARRAY | TYPE_DOUBLE_ARRAY => (n, 1),
            TYPE_VECTOR_ARRAY => (3 * n, 3),
            other => {
                return Err(bad(format!(
                    "byte {}: unknown PDC type code {other} for `{name}`",
                    r.at - 4
                )));
            }
        };
        let width = if ty == TYPE_INT || ty == TYPE_INT_ARRAY {
            4
        } else {
            8
        };
        let data_at = r.at;
        let data = r.take(
            count * width,
            &format!("the data of `{name}` ({count} values of {width} bytes)"),
        )?;
        let mut values = Vec::with_capacity(count);
        for (i, c) in data.chunks_exact(width).enumerate() {
            let v = if width == 4 {
                f64::from(i32::from_be_bytes([c[0], c[1], c[2], c[3]]))
            } else {
                f64::from_be_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])
            };
            if !v.is_finite() {
                let particle = if count == n || count == 3 * n {
                    format!("particle {}", i / per_particle)
                } else {
                    "its value".to_string()
                };
                return Err(bad(format!(
                    "byte {}: `{name}` of {particle} is {v}; every number in a PDC file must be finite",
                    data_at + i * width
                )));
            }
            values.push(v);
        }
        let vectors = |v: &[f64]| -> Vec<[f32; 3]> {
            v.chunks_exact(3)
                .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
                .collect()
        };
        match (name.as_str(), ty) {
            ("position", TYPE_VECTOR_ARRAY) => pos = Some(vectors(&values)),
            ("velocity", TYPE_VECTOR_ARRAY) => vel = Some(vectors(&values)),
            ("particleId", TYPE_DOUBLE_ARRAY | TYPE_INT_ARRAY) => {
                let mut out = Vec::with_capacity(n);
                for (i, v) in values.into_iter().enumerate() {
                    if !(0.0..=f64::from(u32::MAX)).contains(&v) || v.fract() != 0.0 {
                        return Err(bad(format!(
                            "byte {}: particleId {v} of particle {i} is not a whole number in 0..={}",
                            data_at + i * width,
                            u32::MAX
                        )));
                    }
                    out.push(v as u32);
                }
                ids = Some(out);
            }
            _ => {}
        }
    }
    if r.at != bytes.len() {
        return Err(bad(format!(
            "{} bytes follow the last attribute (it ends at byte {}, the file at byte {}); \
             the header's particle count ({n}) or attribute count ({attributes}) does not match the data{}",
            bytes.len() - r.at,
            r.at,
            bytes.len(),
            count_hint(bytes.len(), n)
        )));
    }
    let missing = |what: &str| bad(format!("no `{what}` attribute"));
    Ok(PdcParticles {
        positions: pos.ok_or_else(|| missing("position"))?,
        velocities: vel.ok_or_else(|| missing("velocity"))?,
        ids: ids.ok_or_else(|| missing("particleId"))?,
    })
}

/// ", but its size fits softsub's layout for M particles" when `len` is [`pdc_size`] of
/// another count than `n`, else nothing.
fn count_hint(len: usize, n: usize) -> String {
    match pdc_count_of_size(len as u64) {
        Some(m) if m != n => format!(
            " (its {len} bytes are softsub's layout for {m} particles: \
             {PDC_FIXED_BYTES} + {PDC_BYTES_PER_PARTICLE} × {m})"
        ),
        _ => String::new(),
    }
}

fn bad(m: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, m)
}

/// A position in a PDC file's bytes; every read says what it expected where the file
/// ends short.
struct PdcCursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> PdcCursor<'a> {
    fn take(&mut self, len: usize, what: &str) -> io::Result<&'a [u8]> {
        let end = self.at.checked_add(len).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else {
            return Err(bad(format!(
                "truncated: expected {what} at bytes {}..{}, but the file ends at byte {}",
                self.at,
                self.at.saturating_add(len),
                self.bytes.len()
            )));
        };
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn int(&mut self, what: &str) -> io::Result<i32> {
        let b = self.take(4, what)?;
        Ok(i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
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
                ids: Vec::new(),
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
            ids: Vec::new(),
        };
        let mut v = Vec::new();
        let err = write_pdc(&fluid, &mut v).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(v.is_empty());
    }

    #[test]
    fn non_finite_truncated_and_miscounted_files_say_what_is_wrong() {
        let fluid = FluidFrame {
            name: "f".into(),
            positions: vec![[1.0, 2.0, 3.0]; 4],
            velocities: vec![[0.5; 3]; 4],
            first_id: 0,
            ids: Vec::new(),
        };
        let mut good = Vec::new();
        write_pdc(&fluid, &mut good).unwrap();
        assert_eq!(read_pdc(&good).unwrap().velocities, fluid.velocities);
        // velocity of particle 2, y: after the header, `position`, `velocity`'s header
        let at = 28 + 16 + 24 * 4 + 16 + 24 * 2 + 8;
        let mut nan = good.clone();
        nan[at..at + 8].copy_from_slice(&f64::NAN.to_be_bytes());
        let e = read_pdc(&nan).unwrap_err().to_string();
        assert!(
            e.contains(&format!("byte {at}: `velocity` of particle 2 is NaN")),
            "{e}"
        );
        let e = read_pdc(&good[..200]).unwrap_err().to_string();
        assert!(
            e.contains("truncated") && e.contains("the file ends at byte 200"),
            "{e}"
        );
        let mut short = good.clone();
        short[20..24].copy_from_slice(&3i32.to_be_bytes());
        let e = read_pdc(&short).unwrap_err().to_string();
        assert!(
            e.contains("particle count (3)") && e.contains("layout for 4 particles"),
            "{e}"
        );
        let mut long = good.clone();
        long.extend_from_slice(&[0; 8]);
        let e = read_pdc(&long).unwrap_err().to_string();
        assert!(e.contains("8 bytes follow the last attribute"), "{e}");
    }
}
