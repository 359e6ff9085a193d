//! Contact sheets: the rendered frames as a grid of thumbnails, each with its frame
//! number drawn in a built-in 3×5 digit font.
//!
//! Entry points: [`contact_sheet`], [`thumbnail`], [`draw_number`], and
//! [`check_sheet_memory`] (a sheet's memory, checked before any frame is drawn).

use super::{Image, RenderError};

/// Widest and tallest thumbnail (pixels): a frame is scaled down to fit a square of
/// this side.
pub const THUMB_WIDTH: u32 = 320;
/// Gap between thumbnails and around the sheet (pixels).
pub const GAP: u32 = 6;
/// Size of one font pixel (pixels).
pub const FONT_SCALE: u32 = 3;

/// The digits 0-9, 3 columns × 5 rows, one `u16` per digit (bit 14 = top-left).
const DIGITS: [u16; 10] = [
    0b111_101_101_101_111,
    0b010_110_010_010_111,
    0b111_001_111_100_111,
    0b111_001_111_001_111,
    0b101_101_111_001_001,
    0b111_100_111_001_111,
    0b111_100_111_101_111,
    0b111_001_010_010_010,
    0b111_101_111_101_111,
    0b111_101_111_001_111,
];

/// Whether font pixel (`col`, `row`) of digit `d` is set.
pub fn digit_pixel(d: u32, col: u32, row: u32) -> bool {
    let bits = DIGITS[(d % 10) as usize];
    (bits >> (14 - (row * 3 + col))) & 1 == 1
}

/// Draws `n` at (`x`, `y`) (top-left), white on a dark box, `scale` pixels per font pixel.
pub fn draw_number(img: &mut Image, n: u32, x: i64, y: i64, scale: u32) {
    let text = n.to_string();
    let s = scale as i64;
    let w = text.len() as i64 * 4 * s + s;
    for yy in 0..7 * s {
        for xx in 0..w {
            img.set(x + xx, y + yy, [0, 0, 0, 255]);
        }
    }
    for (i, ch) in text.chars().enumerate() {
        let d = ch.to_digit(10).unwrap_or(0);
        for row in 0..5 {
            for col in 0..3 {
                if digit_pixel(d, col, row) {
                    for dy in 0..s {
                        for dx in 0..s {
                            img.set(
                                x + s + (i as i64 * 4 + col as i64) * s + dx,
                                y + s + row as i64 * s + dy,
                                [255, 255, 255, 255],
                            );
                        }
                    }
                }
            }
        }
    }
}

/// The size of [`thumbnail`]'s image of a `width × height` frame: scaled down (aspect
/// kept) to fit a `max_side × max_side` square, at least 1 pixel each way.
pub fn thumb_size(width: u32, height: u32, max_side: u32) -> (u32, u32) {
    let max = max_side.max(1) as u64;
    let (w, h) = (width.max(1) as u64, height.max(1) as u64);
    if w <= max && h <= max {
        return (w as u32, h as u32);
    }
    if w >= h {
        (max as u32, (h * max / w).max(1) as u32)
    } else {
        ((w * max / h).max(1) as u32, max as u32)
    }
}

/// `img` scaled down (box filter) to fit a `max_side × max_side` square
/// ([`thumb_size`]).
pub fn thumbnail(img: &Image, max_side: u32) -> Image {
    let (w, h) = thumb_size(img.width, img.height, max_side);
    if (w, h) == (img.width, img.height) {
        return img.clone();
    }
    let mut out = Image::filled(w, h, [0, 0, 0, 255]);
    for y in 0..h {
        let y0 = y * img.height / h;
        let y1 = ((y + 1) * img.height / h).max(y0 + 1);
        for x in 0..w {
            let x0 = x * img.width / w;
            let x1 = ((x + 1) * img.width / w).max(x0 + 1);
            let mut acc = [0u32; 4];
            for sy in y0..y1 {
                for sx in x0..x1 {
                    let p = img.pixel(sx, sy);
                    for c in 0..4 {
                        acc[c] += p[c] as u32;
                    }
                }
            }
            let n = (y1 - y0) * (x1 - x0);
            out.set(x as i64, y as i64, acc.map(|a| (a / n) as u8));
        }
    }
    out
}

/// The grid of a sheet of `n` thumbnails: `ceil(sqrt(n))` columns, and rows.
fn grid(n: usize) -> (u64, u64) {
    let n = n.max(1) as u64;
    let cols = (n as f64).sqrt().ceil() as u64;
    (cols, n.div_ceil(cols))
}

/// The size (pixels) of a sheet of `n` thumbnails of `tw × th` ([`grid`], [`GAP`]s).
fn sheet_dims(n: usize, tw: u32, th: u32) -> (u64, u64) {
    let (cols, rows) = grid(n);
    (
        cols * (tw as u64 + GAP as u64) + GAP as u64,
        rows * (th as u64 + GAP as u64) + GAP as u64,
    )
}

/// The size (pixels) of the sheet of `frames` frames of `width × height`.
pub fn sheet_size(frames: usize, width: u32, height: u32) -> (u64, u64) {
    let (tw, th) = thumb_size(width, height, THUMB_WIDTH);
    sheet_dims(frames, tw, th)
}

/// Bytes a sheet of `frames` frames of `width × height` holds at once: the sheet, every
/// thumbnail, and the frame being drawn with its read-back (4 bytes a pixel each).
pub fn sheet_bytes(frames: usize, width: u32, height: u32) -> u64 {
    let (sw, sh) = sheet_size(frames, width, height);
    let (tw, th) = thumb_size(width, height, THUMB_WIDTH);
    4 * (sw * sh + frames as u64 * tw as u64 * th as u64 + 2 * width as u64 * height as u64)
}

/// Refuses a contact sheet of `frames` frames of `width × height` (pixels) that would
/// not fit in the memory this process may still allocate
/// ([`crate::host::memory::memory_limit`]) or in a PNG (at most 2³¹ − 1 pixels a side),
/// before anything is drawn.
pub fn check_sheet_memory(frames: usize, width: u32, height: u32) -> Result<(), RenderError> {
    let (sw, sh) = sheet_size(frames, width, height);
    let needed = sheet_bytes(frames, width, height);
    let too_large = |why: String| {
        RenderError::Args(format!(
            "--sheet: a contact sheet of {frames} frames at {width}x{height} would be {sw}x{sh} pixels; {why}; draw fewer frames (--frames, --every) or leave out --sheet"
        ))
    };
    if sw > i32::MAX as u64 || sh > i32::MAX as u64 {
        return Err(too_large(
            "more than a PNG holds (2147483647 pixels a side)".into(),
        ));
    }
    if let Some(limit) = crate::host::memory::memory_limit()
        && needed > limit.bytes
    {
        return Err(too_large(format!(
            "it needs about {:.1} GB of memory with its thumbnails, more than the {:.1} GB available ({limit})",
            needed as f64 / 1e9,
            limit.bytes as f64 / 1e9
        )));
    }
    Ok(())
}

/// A grid of `thumbs` (frame number, thumbnail; all the same size), `ceil(sqrt(n))`
/// columns, the frame number in each thumbnail's top-left corner.
pub fn contact_sheet(thumbs: &[(u32, Image)]) -> Image {
    let cols = grid(thumbs.len()).0 as u32;
    let (tw, th) = thumbs
        .first()
        .map(|(_, t)| (t.width, t.height))
        .unwrap_or((1, 1));
    // check_sheet_memory refused any sheet wider or taller than a u32 before drawing.
    let (sw, sh) = sheet_dims(thumbs.len(), tw, th);
    let mut sheet = Image::filled(sw as u32, sh as u32, [24, 24, 28, 255]);
    for (i, (number, t)) in thumbs.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        let (x0, y0) = (GAP + c * (tw + GAP), GAP + r * (th + GAP));
        for y in 0..t.height.min(th) {
            for x in 0..t.width.min(tw) {
                sheet.set((x0 + x) as i64, (y0 + y) as i64, t.pixel(x, y));
            }
        }
        draw_number(
            &mut sheet,
            *number,
            x0 as i64 + 2,
            y0 as i64 + 2,
            FONT_SCALE,
        );
    }
    sheet
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digits_are_distinct_and_drawn() {
        for (a, da) in DIGITS.iter().enumerate() {
            for (b, db) in DIGITS.iter().enumerate().take(a) {
                assert_ne!(da, db, "{a} and {b} look alike");
            }
        }
        let mut img = Image::filled(40, 20, [0, 0, 0, 255]);
        draw_number(&mut img, 1, 0, 0, 1);
        // "1": the middle column is set in every row.
        for row in 0..5 {
            assert_eq!(img.pixel(1 + 1, 1 + row), [255, 255, 255, 255]);
        }
        assert_eq!(img.pixel(1, 1 + 4), [255, 255, 255, 255]);
        assert_eq!(img.pixel(1, 1), [0, 0, 0, 255]);
    }

    #[test]
    fn sheet_has_a_cell_per_frame() {
        let t = Image::filled(40, 30, [200, 0, 0, 255]);
        let thumbs: Vec<_> = (0..5).map(|i| (i, t.clone())).collect();
        let s = contact_sheet(&thumbs);
        // 3 columns, 2 rows.
        assert_eq!(s.width, 3 * (40 + GAP) + GAP);
        assert_eq!(s.height, 2 * (30 + GAP) + GAP);
        // The fifth cell is red (beside its label), the sixth empty background.
        let cell = |i: u32| {
            (
                GAP + (i % 3) * (40 + GAP) + 35,
                GAP + (i / 3) * (30 + GAP) + 25,
            )
        };
        let (x, y) = cell(4);
        assert_eq!(s.pixel(x, y), [200, 0, 0, 255]);
        let (x, y) = cell(5);
        assert_eq!(s.pixel(x, y), [24, 24, 28, 255]);
        // The label: white font pixels on black in the top-left corner of each cell.
        let (x0, y0) = (GAP + 2, GAP + 2);
        assert_eq!(s.pixel(x0, y0), [0, 0, 0, 255]);
    }

    #[test]
    fn thumbnails_fit_a_square_whatever_the_frame() {
        assert_eq!(thumb_size(1280, 720, THUMB_WIDTH), (320, 180));
        assert_eq!(thumb_size(320, 16384, THUMB_WIDTH), (6, 320));
        assert_eq!(thumb_size(1, 16384, THUMB_WIDTH), (1, 320));
        assert_eq!(thumb_size(64, 36, THUMB_WIDTH), (64, 36));
        let t = thumbnail(&Image::filled(320, 1000, [9, 9, 9, 255]), THUMB_WIDTH);
        assert_eq!((t.width, t.height), (102, 320));
        // 100 frames of 320 × 16384 (the reproducer): thumbnails, not full frames.
        assert!(sheet_bytes(100, 320, 16384) < 100 << 20);
    }

    #[test]
    fn thumbnail_averages() {
        let mut img = Image::filled(4, 2, [0, 0, 0, 255]);
        img.set(0, 0, [255, 255, 255, 255]);
        img.set(1, 0, [255, 255, 255, 255]);
        let t = thumbnail(&img, 2);
        assert_eq!((t.width, t.height), (2, 1));
        assert_eq!(t.pixel(0, 0)[0], 127);
        assert_eq!(t.pixel(1, 0)[0], 0);
    }
}
