//! Package text in the shared 5 × 7 font (`shared::font`), fitted to a box.

use image::{Rgb, RgbImage};
use shared::font;

/// Glyph cell: 5 columns of ink and one of spacing, 7 rows of ink and one of spacing.
pub const CELL_W: u32 = 6;
pub const CELL_H: u32 = 8;

/// Characters the font lacks are drawn as a space.
fn glyph(c: char) -> [u8; 7] {
    font::glyph(c).unwrap_or([0; 7])
}

/// Draws `text` as large as fits in the box (`x`, `y`, `w`, `h` pixels), centred; characters
/// that do not fit even at scale 1 are cut off the end. Returns the scale used (0: nothing fit).
pub fn draw_fitted(
    img: &mut RgbImage,
    text: &str,
    x: u32,
    y: u32,
    w: u32,
    h: u32,
    ink: Rgb<u8>,
) -> u32 {
    let n = text.chars().count() as u32;
    if n == 0 {
        return 0;
    }
    let scale = (w / (n * CELL_W)).min(h / CELL_H);
    let (scale, shown) = if scale == 0 {
        (u32::from(h >= CELL_H), (w / CELL_W).min(n))
    } else {
        (scale, n)
    };
    if scale == 0 || shown == 0 {
        return 0;
    }
    // The trailing spacing column does not count for centring.
    let tw = shown * CELL_W * scale - scale;
    let th = 7 * scale;
    let x0 = x + (w.saturating_sub(tw)) / 2;
    let y0 = y + (h.saturating_sub(th)) / 2;
    for (i, c) in text.chars().take(shown as usize).enumerate() {
        let gx = x0 + i as u32 * CELL_W * scale;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..5u32 {
                if bits & (0x10 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = gx + col * scale + dx;
                        let py = y0 + row as u32 * scale + dy;
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, ink);
                        }
                    }
                }
            }
        }
    }
    scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_is_distinct_and_unknown_characters_are_blank() {
        let chars: Vec<char> = ('A'..='Z')
            .chain('0'..='9')
            .chain("-.%+&/".chars())
            .collect();
        for (i, a) in chars.iter().enumerate() {
            assert_ne!(glyph(*a), [0; 7], "{a} is blank");
            for b in &chars[i + 1..] {
                assert_ne!(glyph(*a), glyph(*b), "{a} and {b} look the same");
            }
        }
        assert_eq!(glyph('~'), [0; 7]);
        assert_eq!(glyph('q'), glyph('Q'));
    }

    #[test]
    fn text_is_scaled_to_fit_and_cut_when_too_long() {
        let white = Rgb([255, 255, 255]);
        let mut img = RgbImage::new(100, 40);
        assert_eq!(draw_fitted(&mut img, "AB", 0, 0, 100, 40, white), 5);
        let inked = |img: &RgbImage| img.pixels().filter(|p| p.0[0] == 255).count();
        // "A" is 5*7 cells with 18 inked at scale 5 → 25 px each.
        assert!(inked(&img) > 20 * 25, "{}", inked(&img));
        let mut small = RgbImage::new(20, 8);
        assert_eq!(draw_fitted(&mut small, "ABCDEFGH", 0, 0, 20, 8, white), 1);
        // Only three characters fit in 20 px.
        let cols_used = (0..20)
            .filter(|x| (0..8).any(|y| small.get_pixel(*x, y).0[0] == 255))
            .max();
        assert!(cols_used.unwrap_or(0) < 18);
        let mut tiny = RgbImage::new(20, 5);
        assert_eq!(draw_fitted(&mut tiny, "A", 0, 0, 20, 5, white), 0);
        assert_eq!(inked(&tiny), 0);
    }
}
