//! Legend text for the semantic map in the shared 5 × 7 font (`shared::font`).

use image::{Rgb, RgbImage};

use shared::font;
pub use shared::font::{GLYPH_H, GLYPH_W};

/// Advance per character, in font pixels (one blank column).
const ADVANCE: u32 = GLYPH_W + 1;

/// Characters the font lacks are drawn as '?', so a missing glyph shows.
fn glyph(c: char) -> [u8; 7] {
    font::glyph(c)
        .or_else(|| font::glyph('?'))
        .unwrap_or([0; 7])
}

/// Width in image pixels of `text` drawn at `scale`.
pub fn text_width(text: &str, scale: u32) -> u32 {
    let n = text.chars().count() as u32;
    (n * ADVANCE).saturating_sub(1) * scale
}

/// Draws `text` with its top-left corner at `(x, y)`, each font pixel a `scale`-pixel square;
/// whatever falls outside the image is clipped.
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: u32, color: Rgb<u8>) {
    let s = i64::from(scale.max(1));
    for (k, c) in text.chars().enumerate() {
        let gx = x + k as i64 * i64::from(ADVANCE) * s;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..GLYPH_W {
                if bits & (1 << (GLYPH_W - 1 - col)) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = gx + i64::from(col) * s + dx;
                        let py = y + row as i64 * s + dy;
                        if px >= 0
                            && py >= 0
                            && px < i64::from(img.width())
                            && py < i64::from(img.height())
                        {
                            img.put_pixel(px as u32, py as u32, color);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ink(img: &RgbImage) -> Vec<(u32, u32)> {
        img.enumerate_pixels()
            .filter(|(_, _, p)| p.0 != [0, 0, 0])
            .map(|(x, y, _)| (x, y))
            .collect()
    }

    #[test]
    fn glyphs_draw_their_bits_scaled_and_clipped() {
        let white = Rgb([255, 255, 255]);
        let mut img = RgbImage::new(40, 20);
        draw_text(&mut img, 0, 0, "l", 1, white);
        // L: the left column (7 pixels) and the bottom row (4 more).
        assert_eq!(ink(&img).len(), 11);
        assert!(img.get_pixel(0, 6).0 == [255; 3] && img.get_pixel(4, 6).0 == [255; 3]);
        let mut big = RgbImage::new(40, 20);
        draw_text(&mut big, 0, 0, "L", 2, white);
        assert_eq!(ink(&big).len(), 44);
        // Different characters differ; unknown ones draw as '?'.
        let mut a = RgbImage::new(12, 8);
        let mut b = RgbImage::new(12, 8);
        draw_text(&mut a, 0, 0, "8", 1, white);
        draw_text(&mut b, 0, 0, "0", 1, white);
        assert_ne!(ink(&a), ink(&b));
        let mut q = RgbImage::new(12, 8);
        let mut u = RgbImage::new(12, 8);
        draw_text(&mut q, 0, 0, "?", 1, white);
        draw_text(&mut u, 0, 0, "é", 1, white);
        assert_eq!(ink(&q), ink(&u));
        // Off the edge: no panic, partly drawn.
        draw_text(&mut img, 37, 17, "MM", 1, white);
        assert_eq!(text_width("AB", 3), 33);
    }
}
