//! Colour layouts: the chromaticity of a product's face on a coarse grid, to tell apart the
//! variants of one brand family that dense SIFT, which sees only luminance gradients, takes for
//! each other. Variants of a product share the whole design but for a band of colour and its
//! text (flavours, strengths); at 640×480 the text is a few pixels high, the band's hue is not.
//!
//! Chromaticity (r, g) = (R, G) / (R + G + B) is unchanged by the camera's gain and by the
//! shading of a face, and comparing layouts relative to their means removes a colour cast.

use image::{GrayImage, RgbImage};

/// Grid rows: variant bands span a sixth of a face's height, so a row of an eighth holds most
/// of one.
pub const ROWS: usize = 8;
/// Grid columns.
pub const COLS: usize = 2;
pub const CELLS: usize = ROWS * COLS;

/// Pixels darker than this (R + G + B) carry no reliable chromaticity (text, shadow, noise).
const MIN_BRIGHTNESS: u32 = 90;
/// A cell must be this fraction covered by usable pixels to count.
const MIN_COVER: f32 = 0.25;
/// Pixels sampled along a cell's side, at most: the mean of a 12×12 sample is as good as all.
const SAMPLES: usize = 12;

/// Per cell: mean (r, g) chromaticity and the fraction of the cell that gave it (0: no data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourLayout {
    pub cells: [[f32; 3]; CELLS],
}

impl ColourLayout {
    /// The layout of `img` inside `rect` (x, y, width, height in pixels; it may reach past the
    /// image, whose missing cells then carry no data), reading only where `mask` is non-zero.
    pub fn of(img: &RgbImage, rect: [f32; 4], mask: Option<&GrayImage>) -> Self {
        let [x0, y0, w, h] = rect;
        let mut cells = [[0.0f32; 3]; CELLS];
        if !(w > 0.0 && h > 0.0) {
            return Self { cells };
        }
        let (cw, ch) = (w / COLS as f32, h / ROWS as f32);
        for row in 0..ROWS {
            for col in 0..COLS {
                let (mut r, mut g, mut used, mut total) = (0.0f32, 0.0f32, 0u32, 0u32);
                for sy in 0..SAMPLES {
                    let y = y0 + ch * (row as f32 + (sy as f32 + 0.5) / SAMPLES as f32);
                    for sx in 0..SAMPLES {
                        let x = x0 + cw * (col as f32 + (sx as f32 + 0.5) / SAMPLES as f32);
                        total += 1;
                        if x < 0.0 || y < 0.0 {
                            continue;
                        }
                        let (xi, yi) = (x as u32, y as u32);
                        let Some(p) = img.get_pixel_checked(xi, yi) else {
                            continue;
                        };
                        if mask.is_some_and(|m| {
                            m.get_pixel_checked(xi, yi).is_none_or(|v| v.0[0] == 0)
                        }) {
                            continue;
                        }
                        let [pr, pg, pb] = p.0.map(u32::from);
                        let sum = pr + pg + pb;
                        if sum < MIN_BRIGHTNESS {
                            continue;
                        }
                        r += pr as f32 / sum as f32;
                        g += pg as f32 / sum as f32;
                        used += 1;
                    }
                }
                let cover = used as f32 / total.max(1) as f32;
                if cover >= MIN_COVER {
                    cells[row * COLS + col] = [r / used as f32, g / used as f32, cover];
                }
            }
        }
        Self { cells }
    }

    /// Mean squared difference of the two layouts' chromaticities, each taken relative to its
    /// own mean over the cells both have (weighted by their cover): a colour cast of the camera
    /// or the store's light moves every cell alike and cancels, a variant's band does not.
    /// `None` when they share less than a quarter of the grid. Measured on the Grocery Store
    /// photos (phone cameras, varied light): without the centring, weighing by colour cost 13
    /// points of top-1 accuracy; with it, none.
    pub fn distance(&self, other: &Self) -> Option<f32> {
        let (mut weight, mut ma, mut mb) = (0.0f32, [0.0f32; 2], [0.0f32; 2]);
        for (a, b) in self.cells.iter().zip(&other.cells) {
            let w = a[2] * b[2];
            for k in 0..2 {
                ma[k] += w * a[k];
                mb[k] += w * b[k];
            }
            weight += w;
        }
        if weight < 0.25 * CELLS as f32 * MIN_COVER {
            return None;
        }
        let (da, db) = (ma.map(|v| v / weight), mb.map(|v| v / weight));
        let mut sum = 0.0f32;
        for (a, b) in self.cells.iter().zip(&other.cells) {
            let w = a[2] * b[2];
            sum +=
                w * ((a[0] - da[0] - b[0] + db[0]).powi(2) + (a[1] - da[1] - b[1] + db[1]).powi(2));
        }
        Some(sum / weight)
    }

    /// As stored in a library: r, g, cover per cell.
    pub fn to_f32s(&self) -> [f32; 3 * CELLS] {
        let mut out = [0.0; 3 * CELLS];
        for (o, c) in out.chunks_exact_mut(3).zip(&self.cells) {
            o.copy_from_slice(c);
        }
        out
    }

    /// Reads [`Self::to_f32s`]; `None` if a value is out of range (a corrupt file).
    pub fn from_f32s(v: &[f32]) -> Option<Self> {
        if v.len() != 3 * CELLS || v.iter().any(|x| !(0.0..=1.0).contains(x)) {
            return None;
        }
        let mut cells = [[0.0; 3]; CELLS];
        for (c, o) in cells.iter_mut().zip(v.chunks_exact(3)) {
            c.copy_from_slice(o);
        }
        Some(Self { cells })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// A face in `base` with a band of `band` at 55–70 % of its height.
    fn face(w: u32, h: u32, base: [u8; 3], band: [u8; 3]) -> RgbImage {
        RgbImage::from_fn(w, h, |_, y| {
            let v = y as f32 / h as f32;
            Rgb(if (0.55..0.7).contains(&v) { band } else { base })
        })
    }

    #[test]
    fn variants_differ_and_gain_does_not_matter() {
        let a = face(60, 120, [200, 180, 60], [220, 40, 40]);
        let b = face(60, 120, [200, 180, 60], [40, 60, 220]);
        let rect = [0.0, 0.0, 60.0, 120.0];
        let la = ColourLayout::of(&a, rect, None);
        let lb = ColourLayout::of(&b, rect, None);
        // The same face at 60 % gain, in a frame at (30, 10).
        let mut frame = RgbImage::from_pixel(160, 160, Rgb([90, 90, 90]));
        for (x, y, p) in a.enumerate_pixels() {
            frame.put_pixel(30 + x, 10 + y, Rgb(p.0.map(|c| (f32::from(c) * 0.6) as u8)));
        }
        let lf = ColourLayout::of(&frame, [30.0, 10.0, 60.0, 120.0], None);
        let same = lf.distance(&la).unwrap();
        let other = lf.distance(&lb).unwrap();
        assert!(same < 1e-3, "{same}");
        assert!(other > 20.0 * same.max(1e-4), "{other} vs {same}");
        // Round trip through the stored form.
        assert_eq!(ColourLayout::from_f32s(&la.to_f32s()), Some(la));
        assert_eq!(ColourLayout::from_f32s(&[2.0; 3 * CELLS]), None);
    }

    #[test]
    fn cells_outside_the_image_or_the_mask_carry_nothing() {
        let a = face(60, 120, [200, 180, 60], [220, 40, 40]);
        // Only the top half is in the image.
        let half = ColourLayout::of(&a, [0.0, -120.0, 60.0, 240.0], None);
        let covered = half.cells.iter().filter(|c| c[2] > 0.0).count();
        assert_eq!(covered, CELLS / 2);
        // A mask of the left column only.
        let mask = GrayImage::from_fn(60, 120, |x, _| image::Luma([if x < 30 { 255 } else { 0 }]));
        let left = ColourLayout::of(&a, [0.0, 0.0, 60.0, 120.0], Some(&mask));
        for (k, c) in left.cells.iter().enumerate() {
            assert_eq!(c[2] > 0.0, k % COLS == 0, "cell {k}");
        }
        // Nothing shared: no distance.
        let none = ColourLayout::of(&a, [500.0, 500.0, 60.0, 120.0], None);
        assert_eq!(none.distance(&left), None);
    }
}
