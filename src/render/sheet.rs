//! Contact sheets: the rendered frames as a grid of thumbnails, each with its frame
//! number drawn in a built-in 3×5 digit font.
//!
//! Entry points: [`contact_sheet`], [`thumbnail`], [`draw_number`].

use super::Image;

/// Widest thumbnail (pixels).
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

/// `img` scaled down (box filter) to at most `max_width` pixels wide.
pub fn thumbnail(img: &Image, max_width: u32) -> Image {
    if img.width <= max_width {
        return img.clone();
    }
    let w = max_width.max(1);
    let h = ((img.height as u64 * w as u64) / img.width as u64).max(1) as u32;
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

/// A grid of `thumbs` (frame number, thumbnail; all the same size), `ceil(sqrt(n))`
/// columns, the frame number in each thumbnail's top-left corner.
pub fn contact_sheet(thumbs: &[(u32, Image)]) -> Image {
    let n = thumbs.len().max(1) as u32;
    let cols = (n as f64).sqrt().ceil() as u32;
    let rows = n.div_ceil(cols);
    let (tw, th) = thumbs
        .first()
        .map(|(_, t)| (t.width, t.height))
        .unwrap_or((1, 1));
    let mut sheet = Image::filled(
        cols * (tw + GAP) + GAP,
        rows * (th + GAP) + GAP,
        [24, 24, 28, 255],
    );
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
