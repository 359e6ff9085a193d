//! The Wavefront OBJ encoder of a surface mesh.
//!
//! Entry point: [`write_obj`]: `v x y z` per vertex, `vn nx ny nz` per vertex (same
//! order), `f a//a b//b c//c` per triangle (1-based, counter-clockwise seen from outside).
//!
//! The text is the one `format!` gives (`{}` of the `f32` position, `{:.4}` of the
//! normal, `{}` of the index; but for [`push_f32`]'s ties), written by faster means: `zmij` for the shortest
//! round-trip digits, a fixed-point formatter for the 4-decimal normals, `itoa` for the
//! indices, lines formatted in chunks on rayon's threads and written in order.

use std::io::{self, BufWriter, Write};

use rayon::prelude::*;

use super::marching_cubes::TriMesh;

/// Lines formatted by one task.
const CHUNK_LINES: usize = 8192;

/// Chunks formatted before they are written (bounds the text held at once).
const BATCH_CHUNKS: usize = 32;

/// Appends `x` as `format!("{x}")` writes it: the shortest digits that read back as `x`,
/// never in exponent notation, no `.0` for whole numbers. Where two texts of that length
/// lie equally near `x` (`495174.625` as `495174.62` or `495174.63`), the last digit
/// may be the other one than `format!`'s.
pub fn push_f32(out: &mut Vec<u8>, x: f32) {
    let mut buf = zmij::Buffer::new();
    let s = buf.format(x);
    if s.contains(['e', 'N', 'i']) {
        // Exponent notation (very large or small magnitudes) and non-finite values: the
        // standard formatter (its text differs from zmij's there).
        let _ = write!(out, "{x}");
        return;
    }
    out.extend_from_slice(s.strip_suffix(".0").unwrap_or(s).as_bytes());
}

/// Appends `x` as `format!("{x:.4}")` writes it (rounded half to even on the exact value,
/// the sign kept on a negative value that rounds to zero).
pub fn push_f32_4(out: &mut Vec<u8>, x: f32) {
    // Exact: 24 bits of mantissa times 14 bits of 10⁴ fit in an f64's 53.
    let scaled = (x as f64) * 10_000.0;
    if scaled.is_nan() || scaled.abs() >= 1e15 {
        let _ = write!(out, "{x:.4}");
        return;
    }
    let r = scaled.abs().round_ties_even() as u64;
    if x.is_sign_negative() {
        out.push(b'-');
    }
    let mut ib = itoa::Buffer::new();
    out.extend_from_slice(ib.format(r / 10_000).as_bytes());
    let frac = (r % 10_000) as u32;
    out.extend_from_slice(&[
        b'.',
        b'0' + (frac / 1000) as u8,
        b'0' + (frac / 100 % 10) as u8,
        b'0' + (frac / 10 % 10) as u8,
        b'0' + (frac % 10) as u8,
    ]);
}

/// Formats `items` line by line with `line` in parallel chunks and writes the text in
/// order.
fn write_lines<T: Sync>(
    w: &mut impl Write,
    items: &[T],
    line: impl Fn(&mut Vec<u8>, &T) + Sync,
) -> io::Result<()> {
    for batch in items.chunks(CHUNK_LINES * BATCH_CHUNKS) {
        let texts: Vec<Vec<u8>> = batch
            .par_chunks(CHUNK_LINES)
            .map(|chunk| {
                let mut text = Vec::with_capacity(chunk.len() * 40);
                for item in chunk {
                    line(&mut text, item);
                }
                text
            })
            .collect();
        for t in &texts {
            w.write_all(t)?;
        }
    }
    Ok(())
}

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
    write_lines(&mut w, &mesh.positions, |t, p| {
        t.extend_from_slice(b"v ");
        push_f32(t, p[0] as f32);
        t.push(b' ');
        push_f32(t, p[1] as f32);
        t.push(b' ');
        push_f32(t, p[2] as f32);
        t.push(b'\n');
    })?;
    write_lines(&mut w, &mesh.normals, |t, n| {
        t.extend_from_slice(b"vn ");
        push_f32_4(t, n[0]);
        t.push(b' ');
        push_f32_4(t, n[1]);
        t.push(b' ');
        push_f32_4(t, n[2]);
        t.push(b'\n');
    })?;
    write_lines(&mut w, &mesh.triangles, |t, tri| {
        let mut ib = itoa::Buffer::new();
        t.push(b'f');
        for &v in tri {
            let s = ib.format(v as u64 + 1).as_bytes();
            t.push(b' ');
            t.extend_from_slice(s);
            t.extend_from_slice(b"//");
            t.extend_from_slice(s);
        }
        t.push(b'\n');
    })?;
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values the standard formatter's text is checked on: edge cases and a spread of
    /// magnitudes and bit patterns.
    fn samples() -> Vec<f32> {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            0.00005,
            -0.00005,
            0.00015,
            0.99995,
            -0.99995,
            0.12345,
            1e-5,
            1e-7,
            1e-20,
            1e7,
            1.5e16,
            3.4e38,
            f32::MIN_POSITIVE,
            1e-45,
            123456.79,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut state = 12345u64;
        for i in 0..200_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let bits = (state >> 32) as u32;
            let x = match i % 3 {
                0 => f32::from_bits(bits),
                1 => (bits as f32 / u32::MAX as f32) * 2.0 - 1.0,
                _ => ((bits as f32 / u32::MAX as f32) - 0.5) * 400.0,
            };
            v.push(x);
        }
        v
    }

    #[test]
    fn shortest_text_is_the_standard_one_but_for_ties() {
        let mut ties = 0;
        let xs = samples();
        for &x in &xs {
            let mut out = Vec::new();
            push_f32(&mut out, x);
            let got = String::from_utf8(out).unwrap();
            let want = format!("{x}");
            if got == want {
                continue;
            }
            // The same length, the same value read back, and the other digit of a tie.
            assert_eq!(got.len(), want.len(), "{x:e}: {got} vs {want}");
            assert_eq!(got.parse::<f32>().unwrap(), x, "{x:e}: {got} vs {want}");
            let (g, w) = (got.parse::<f64>().unwrap(), want.parse::<f64>().unwrap());
            assert_eq!(
                (g - x as f64).abs(),
                (w - x as f64).abs(),
                "{got} vs {want}"
            );
            ties += 1;
        }
        assert!(ties < xs.len() / 100, "{ties} ties");
    }

    #[test]
    fn four_decimals_are_the_standard_ones() {
        for x in samples() {
            let mut out = Vec::new();
            push_f32_4(&mut out, x);
            assert_eq!(String::from_utf8(out).unwrap(), format!("{x:.4}"), "{x:e}");
        }
    }

    #[test]
    fn obj_text_is_the_formatted_one() {
        let mesh = TriMesh {
            positions: vec![[0.1, -2.0, 1e-9], [3.25, 4.0, -0.0], [1e9, 0.5, 7.0]],
            normals: vec![[0.0, -1.0, 0.0], [0.6, 0.8, 0.0], [-0.00004, 0.6, -0.79995]],
            triangles: vec![[0, 1, 2], [2, 1, 0]],
        };
        let mut out = Vec::new();
        write_obj(&mesh, "a b", &mut out).unwrap();
        let mut want = String::from("# softsub surface: 3 vertices, 2 triangles\no a_b\n");
        for p in &mesh.positions {
            want += &format!("v {} {} {}\n", p[0] as f32, p[1] as f32, p[2] as f32);
        }
        for n in &mesh.normals {
            want += &format!("vn {:.4} {:.4} {:.4}\n", n[0], n[1], n[2]);
        }
        want += "f 1//1 2//2 3//3\nf 3//3 2//2 1//1\n";
        assert_eq!(String::from_utf8(out).unwrap(), want);
    }
}
