//! Dense SIFT on a regular grid, computed the way VLFeat's fast dense SIFT does it.
//!
//! Per pixel the gradient is split between the two nearest of 8 orientation planes (linear
//! interpolation in angle). SIFT's spatial interpolation of a pixel between neighbouring bins is
//! a tent of half-width `bin_size` centred on each bin centre, so every plane is smoothed once with
//! a separable tent, built as two box filters by running sums (cost independent of the bin size),
//! and each descriptor reads its 4×4 bins off the smoothed planes at the bin centres.
//!
//! Layout: the 8 planes are interleaved (`[f32; 8]` per pixel), so the horizontal running sums
//! work on all orientations at once and the vertical ones on whole contiguous rows; the vertical
//! tent is streamed row by row through two small ring buffers, so a horizontal strip of any height
//! stays in cache. Strips are processed in parallel with rayon.
//!
//! Conventions:
//! - Intensities are expected in `[0, 1]` (see [`luma_to_f32`]); gradients are central
//!   differences (one-sided at the image border), orientation `k` (0..8) is the angle `k·45°` from
//!   the +x axis towards +y (image down).
//! - Descriptor element `(by * 4 + bx) * 8 + k`: spatial bin row `by`, column `bx`, orientation `k`.
//! - A descriptor only reads pixels inside the image: bin centres lie at least `bin_size - 1`
//!   pixels from the border, the grid (every `step` pixels) is centred in the remaining room.

use rayon::prelude::*;
use thiserror::Error;

/// Spatial bins per side of a descriptor.
const NBINS: usize = 4;
/// Orientation bins.
const NORI: usize = 8;
/// Length of a descriptor.
pub const DESCRIPTOR_DIM: usize = NBINS * NBINS * NORI;
/// SIFT's clamp of normalised descriptor elements (Lowe 2004, section 6.1).
const CLAMP: f32 = 0.2;

/// Parameters of [`dense_sift`].
#[derive(Debug, Clone, PartialEq)]
pub struct DsiftParams {
    /// Grid spacing in pixels (the paper: 5).
    pub step: usize,
    /// Width of a spatial bin in pixels; a descriptor covers 4×4 bins.
    pub bin_size: usize,
    /// Standard deviation, in bins, of the Gaussian weighting of the 4×4 bins around the
    /// descriptor centre, applied per bin as VLFeat's fast mode does; SIFT and VLFeat use 2.
    /// 0 disables the weighting (flat window).
    pub window_size: f32,
    /// Descriptors whose pre-normalisation norm is below this are zeroed (SIFT/VLFeat
    /// behaviour) and flagged `low_contrast`. The norm is in units of intensity gradient per
    /// pixel (a uniform gradient `g` along one orientation gives a norm near `4g` with no window
    /// weighting); VLFeat's PHOW default 0.005 on `[0, 1]` images is kept.
    pub contrast_threshold: f32,
    /// Gaussian smoothing of the image before extraction, in pixels (0 = none). VLFeat's PHOW
    /// smooths with `bin_size / 6` per scale; [`DsiftParams::for_bin_size`] does the same.
    pub smooth_sigma: f32,
}

impl Default for DsiftParams {
    fn default() -> Self {
        Self {
            step: 5,
            bin_size: 4,
            window_size: 2.0,
            contrast_threshold: 0.005,
            smooth_sigma: 0.0,
        }
    }
}

impl DsiftParams {
    /// Step 5 and one scale of a multi-scale extraction: the image is smoothed with
    /// `bin_size / 6` (VLFeat PHOW's magnification factor 6) so the bins see comparable detail.
    pub fn for_bin_size(bin_size: usize) -> Self {
        Self {
            bin_size,
            smooth_sigma: bin_size as f32 / 6.0,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), DsiftError> {
        if self.step == 0 {
            return Err(DsiftError::ZeroStep);
        }
        if self.bin_size == 0 {
            return Err(DsiftError::ZeroBinSize);
        }
        if !(self.window_size.is_finite() && self.window_size >= 0.0) {
            return Err(DsiftError::BadWindowSize(self.window_size));
        }
        if !(self.contrast_threshold.is_finite() && self.contrast_threshold >= 0.0) {
            return Err(DsiftError::BadContrastThreshold(self.contrast_threshold));
        }
        if !(self.smooth_sigma.is_finite() && self.smooth_sigma >= 0.0) {
            return Err(DsiftError::BadSmoothSigma(self.smooth_sigma));
        }
        Ok(())
    }
}

/// Bad input to [`dense_sift`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DsiftError {
    #[error("dense SIFT step must be at least 1 pixel")]
    ZeroStep,
    #[error("dense SIFT bin size must be at least 1 pixel")]
    ZeroBinSize,
    #[error("dense SIFT window size must be finite and >= 0, got {0}")]
    BadWindowSize(f32),
    #[error("dense SIFT contrast threshold must be finite and >= 0, got {0}")]
    BadContrastThreshold(f32),
    #[error("dense SIFT smoothing sigma must be finite and >= 0, got {0}")]
    BadSmoothSigma(f32),
    #[error("image of {width}x{height} needs {} pixels, got {len}", width * height)]
    SizeMismatch {
        width: usize,
        height: usize,
        len: usize,
    },
}

/// A borrowed row-major grey image, intensities in `[0, 1]`.
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a> {
    width: usize,
    height: usize,
    pixels: &'a [f32],
}

impl<'a> ImageView<'a> {
    /// Checks that `pixels` holds exactly `width × height` values.
    pub fn new(width: usize, height: usize, pixels: &'a [f32]) -> Result<Self, DsiftError> {
        if width.checked_mul(height) != Some(pixels.len()) {
            return Err(DsiftError::SizeMismatch {
                width,
                height,
                len: pixels.len(),
            });
        }
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn pixels(&self) -> &'a [f32] {
        self.pixels
    }

    fn row(&self, y: usize) -> &'a [f32] {
        &self.pixels[y * self.width..(y + 1) * self.width]
    }
}

/// 8-bit luminance scaled to `[0, 1]`, the intensity range the contrast threshold assumes.
pub fn luma_to_f32(img: &image::GrayImage) -> Vec<f32> {
    img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect()
}

/// One grid point of a dense SIFT extraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Descriptor centre in pixel coordinates (pixel centres at integers).
    pub x: f32,
    pub y: f32,
    /// The bin size in pixels (the descriptor spans four of them).
    pub scale: f32,
    /// Norm of the descriptor before normalisation: its gradient energy.
    pub norm: f32,
    /// `norm` was below the contrast threshold: the descriptor is all zeros.
    pub low_contrast: bool,
}

/// Descriptors of one extraction, on a `cols × rows` grid in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptors {
    /// Elements per descriptor: [`DESCRIPTOR_DIM`] (128).
    pub dim: usize,
    /// `len() × dim` row-major: L2-normalised, clamped at 0.2, renormalised (or zero).
    pub data: Vec<f32>,
    pub keypoints: Vec<Keypoint>,
    /// Grid columns and rows (`cols × rows == len()`).
    pub cols: usize,
    pub rows: usize,
}

impl Descriptors {
    fn empty() -> Self {
        Self {
            dim: DESCRIPTOR_DIM,
            data: Vec::new(),
            keypoints: Vec::new(),
            cols: 0,
            rows: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Descriptor `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<&[f32]> {
        self.data.get(i * self.dim..(i + 1) * self.dim)
    }

    /// SIFT's 8-bit quantisation (`min(512·v, 255)`, as VLFeat and Lowe's code store them) for
    /// integer matching paths.
    pub fn to_u8(&self) -> Vec<u8> {
        self.data
            .iter()
            .map(|&v| (v * 512.0).clamp(0.0, 255.0) as u8)
            .collect()
    }
}

/// Grid positions along one axis: first bin centre of the first descriptor and count.
fn grid_axis(len: usize, bin: usize, step: usize) -> (usize, usize) {
    // First bin centre in [bin-1, len-4·bin]: the tents of all four bins stay in the image.
    let lo = bin - 1;
    let Some(hi) = bin
        .checked_mul(NBINS)
        .and_then(|extent| len.checked_sub(extent))
    else {
        return (0, 0);
    };
    if hi < lo {
        return (0, 0);
    }
    let span = hi - lo;
    let count = span / step + 1;
    let leftover = span - (count - 1) * step;
    (lo + leftover / 2, count)
}

/// Dense SIFT descriptors of `img` on a grid every `p.step` pixels. An image too small for one
/// descriptor (fewer than `5·bin_size − 1` pixels on a side) gives an empty result.
pub fn dense_sift(img: ImageView<'_>, p: &DsiftParams) -> Result<Descriptors, DsiftError> {
    p.validate()?;
    let b = p.bin_size;
    let (x_start, cols) = grid_axis(img.width, b, p.step);
    let (y_start, rows) = grid_axis(img.height, b, p.step);
    if cols == 0 || rows == 0 {
        return Ok(Descriptors::empty());
    }
    let smoothed;
    let img = if p.smooth_sigma > 0.0 {
        smoothed = gaussian_blur(img, p.smooth_sigma);
        ImageView::new(img.width, img.height, &smoothed)?
    } else {
        img
    };
    let geom = Geometry {
        bin: b,
        step: p.step,
        x_start,
        y_start,
        cols,
        weights: bin_weights(p.window_size, b),
        threshold: p.contrast_threshold,
    };

    let mut data = vec![0.0f32; rows * cols * DESCRIPTOR_DIM];
    let mut keypoints = vec![
        Keypoint {
            x: 0.0,
            y: 0.0,
            scale: b as f32,
            norm: 0.0,
            low_contrast: false,
        };
        rows * cols
    ];
    let threads = rayon::current_num_threads();
    // One strip per thread loses nothing to load imbalance only on an idle machine; three per
    // thread keep all cores busy while the strips' overlap (5·bin rows each) stays small.
    let strips = if threads <= 1 { 1 } else { threads * 3 };
    let strip_rows = rows.div_ceil(strips).max(1);
    data.par_chunks_mut(strip_rows * cols * DESCRIPTOR_DIM)
        .zip(keypoints.par_chunks_mut(strip_rows * cols))
        .enumerate()
        .for_each(|(s, (out, kps))| {
            let j0 = s * strip_rows;
            let j1 = (j0 + strip_rows).min(rows);
            geom.strip(img, j0, j1, out);
            geom.finish(j0, out, kps);
        });
    Ok(Descriptors {
        dim: DESCRIPTOR_DIM,
        data,
        keypoints,
        cols,
        rows,
    })
}

/// Per-bin factor: the Gaussian window around the descriptor centre times the tents'
/// normalisation `1/bin⁴` (the running sums leave it out).
fn bin_weights(window_size: f32, bin: usize) -> [f32; NBINS * NBINS] {
    let norm = 1.0 / (bin as f32).powi(4);
    let centre = (NBINS as f32 - 1.0) / 2.0;
    let mut w = [norm; NBINS * NBINS];
    if window_size > 0.0 {
        for by in 0..NBINS {
            for bx in 0..NBINS {
                let dx = bx as f32 - centre;
                let dy = by as f32 - centre;
                let g = (-(dx * dx + dy * dy) / (2.0 * window_size * window_size)).exp();
                w[by * NBINS + bx] = norm * g;
            }
        }
    }
    w
}

struct Geometry {
    bin: usize,
    step: usize,
    x_start: usize,
    y_start: usize,
    cols: usize,
    weights: [f32; NBINS * NBINS],
    threshold: f32,
}

type Px = [f32; NORI];

impl Geometry {
    /// Raw (unnormalised) histograms of grid rows `j0..j1` into `out`.
    fn strip(&self, img: ImageView<'_>, j0: usize, j1: usize, out: &mut [f32]) {
        let b = self.bin;
        // Columns read: from the first tent's left end to the last one's right end.
        let xa = self.x_start - (b - 1);
        let wt = (self.cols - 1) * self.step + (NBINS - 1) * b + 1;
        let wc = wt + 2 * (b - 1);
        // Rows whose smoothed planes are sampled, and the image rows their tents read.
        let ya = self.y_start + j0 * self.step;
        let yb = self.y_start + (j1 - 1) * self.step + (NBINS - 1) * b;
        let (r0, r1) = (ya - (b - 1), yb + (b - 1));

        let mut planes = vec![[0.0f32; NORI]; wc];
        let mut boxed = vec![[0.0f32; NORI]; wc - b + 1];
        let mut hrow = vec![[0.0f32; NORI]; wt];
        let mut ring_h = vec![vec![[0.0f32; NORI]; wt]; b];
        let mut ring_v = vec![vec![[0.0f32; NORI]; wt]; b];
        let mut acc1 = vec![[0.0f32; NORI]; wt];
        let mut acc2 = vec![[0.0f32; NORI]; wt];

        for (n, r) in (r0..=r1).enumerate() {
            orientation_planes(img, r, xa, &mut planes);
            box_filter(&planes, b, &mut boxed);
            box_filter(&boxed, b, &mut hrow);
            // First vertical box: acc1 = sum of the last `b` horizontally smoothed rows.
            let slot = &mut ring_h[n % b];
            running_update(&mut acc1, &hrow, slot);
            std::mem::swap(slot, &mut hrow);
            if n + 1 < b {
                continue;
            }
            // acc1 is now the box of rows r0+m ..= r; the second vertical box over the last `b`
            // of those gives the full tent of row r0+m, whose support starts b-1 rows earlier.
            let m = n + 1 - b;
            running_update_copy(&mut acc2, &acc1, &mut ring_v[m % b]);
            if m + 1 < b {
                continue;
            }
            self.scatter(r0 + m, j0, j1, &acc2, out);
        }
    }

    /// Copies the tent-smoothed row `q` into every descriptor bin centred on it.
    fn scatter(&self, q: usize, j0: usize, j1: usize, row: &[Px], out: &mut [f32]) {
        let b = self.bin;
        for by in 0..NBINS {
            let Some(off) = q.checked_sub(self.y_start + by * b) else {
                continue;
            };
            if off % self.step != 0 {
                continue;
            }
            let j = off / self.step;
            if j < j0 || j >= j1 {
                continue;
            }
            let base = (j - j0) * self.cols;
            for i in 0..self.cols {
                let desc = &mut out[(base + i) * DESCRIPTOR_DIM..(base + i + 1) * DESCRIPTOR_DIM];
                for bx in 0..NBINS {
                    let w = self.weights[by * NBINS + bx];
                    let px = &row[i * self.step + bx * b];
                    let dst = &mut desc[(by * NBINS + bx) * NORI..(by * NBINS + bx + 1) * NORI];
                    for k in 0..NORI {
                        dst[k] = px[k] * w;
                    }
                }
            }
        }
    }

    /// Keypoints and SIFT normalisation of a strip's descriptors.
    fn finish(&self, j0: usize, out: &mut [f32], kps: &mut [Keypoint]) {
        let half = (NBINS as f32 - 1.0) / 2.0 * self.bin as f32;
        for (idx, (desc, kp)) in out
            .chunks_exact_mut(DESCRIPTOR_DIM)
            .zip(kps.iter_mut())
            .enumerate()
        {
            let j = j0 + idx / self.cols;
            let i = idx % self.cols;
            kp.x = (self.x_start + i * self.step) as f32 + half;
            kp.y = (self.y_start + j * self.step) as f32 + half;
            kp.norm = normalize(desc, self.threshold);
            kp.low_contrast = kp.norm < self.threshold || kp.norm == 0.0;
        }
    }
}

/// SIFT normalisation in place: L2, clamp at 0.2, L2 again; a descriptor whose norm is below
/// `threshold` (or zero) is zeroed. Returns the norm before normalisation.
fn normalize(desc: &mut [f32], threshold: f32) -> f32 {
    let norm = desc.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm < threshold || norm == 0.0 {
        desc.fill(0.0);
        return norm;
    }
    let inv = 1.0 / norm;
    let mut sq = 0.0f32;
    for v in desc.iter_mut() {
        // Running sums can leave rounding residue just below zero where the gradient vanishes.
        *v = (*v * inv).clamp(0.0, CLAMP);
        sq += *v * *v;
    }
    let inv = 1.0 / sq.sqrt();
    for v in desc.iter_mut() {
        *v *= inv;
    }
    norm
}

/// `acc += new − slot` element-wise (slot holds the row leaving the running window).
fn running_update(acc: &mut [Px], new: &[Px], slot: &[Px]) {
    for ((a, n), o) in acc
        .as_flattened_mut()
        .iter_mut()
        .zip(new.as_flattened())
        .zip(slot.as_flattened())
    {
        *a += n - o;
    }
}

/// `acc += new − slot; slot = new`, for a `new` row that must stay in place.
fn running_update_copy(acc: &mut [Px], new: &[Px], slot: &mut [Px]) {
    for ((a, n), o) in acc
        .as_flattened_mut()
        .iter_mut()
        .zip(new.as_flattened())
        .zip(slot.as_flattened_mut())
    {
        *a += n - *o;
        *o = *n;
    }
}

/// Forward box sums of width `b` over 8-orientation pixels: `out[u] = Σ_{i<b} input[u+i]`.
fn box_filter(input: &[Px], b: usize, out: &mut [Px]) {
    let mut acc = [0.0f32; NORI];
    for px in &input[..b] {
        add8(&mut acc, px);
    }
    out[0] = acc;
    for u in 1..out.len() {
        let (add, sub) = (&input[u + b - 1], &input[u - 1]);
        for k in 0..NORI {
            acc[k] += add[k] - sub[k];
        }
        out[u] = acc;
    }
}

fn add8(acc: &mut Px, px: &Px) {
    for k in 0..NORI {
        acc[k] += px[k];
    }
}

/// Gradient magnitude of row `r`, columns `xa..xa+planes.len()`, split between the two nearest
/// orientation planes.
fn orientation_planes(img: ImageView<'_>, r: usize, xa: usize, planes: &mut [Px]) {
    let w = img.width;
    let mid = img.row(r);
    let (up, down, sy) = match (r.checked_sub(1), r + 1 < img.height) {
        (Some(u), true) => (img.row(u), img.row(r + 1), 0.5),
        (Some(u), false) => (img.row(u), mid, 1.0),
        (None, true) => (mid, img.row(r + 1), 1.0),
        (None, false) => (mid, mid, 0.0),
    };
    for (c, px) in planes.iter_mut().enumerate() {
        let x = xa + c;
        let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let sx = match xr - xl {
            2 => 0.5,
            1 => 1.0,
            _ => 0.0,
        };
        let gx = (mid[xr] - mid[xl]) * sx;
        let gy = (down[x] - up[x]) * sy;
        let mag = (gx * gx + gy * gy).sqrt();
        let t = orientation_bin(gx, gy);
        let k0 = t as usize;
        let f = t - k0 as f32;
        *px = [0.0; NORI];
        px[k0 & (NORI - 1)] = (1.0 - f) * mag;
        px[(k0 + 1) & (NORI - 1)] += f * mag;
    }
}

/// Gradient angle in units of 45° in `[0, 8]` (8 only for angles rounding to a full turn).
fn orientation_bin(gx: f32, gy: f32) -> f32 {
    let (ax, ay) = (gx.abs(), gy.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    let z = if hi > 0.0 { lo / hi } else { 0.0 };
    // Octant angle in units of 45°.
    let mut t = atan_unit(z) * (4.0 / std::f32::consts::PI);
    if ay > ax {
        t = 2.0 - t;
    }
    if gx < 0.0 {
        t = 4.0 - t;
    }
    if gy < 0.0 {
        t = 8.0 - t;
    }
    t
}

/// atan(z) for z in [0, 1]: Abramowitz & Stegun, Handbook of Mathematical Functions, 4.4.47
/// (|error| ≤ 1e-5 rad), far cheaper than `f32::atan2` per pixel.
fn atan_unit(z: f32) -> f32 {
    let z2 = z * z;
    z * (0.999_866 + z2 * (-0.330_299_5 + z2 * (0.180_141 + z2 * (-0.085_133 + z2 * 0.020_835_1))))
}

/// Separable Gaussian blur with edge clamping, radius ⌈3σ⌉.
fn gaussian_blur(img: ImageView<'_>, sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as usize;
    let mut kernel: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f32 - radius as f32;
            (-(d * d) / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let (w, h) = (img.width, img.height);
    let mut tmp = vec![0.0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let row = img.row(y);
        for (x, o) in out.iter_mut().enumerate() {
            *o = kernel
                .iter()
                .enumerate()
                .map(|(i, k)| k * row[(x + i).saturating_sub(radius).min(w - 1)])
                .sum();
        }
    });
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        o.fill(0.0);
        for (i, k) in kernel.iter().enumerate() {
            let src = (y + i).saturating_sub(radius).min(h - 1);
            for (v, s) in o.iter_mut().zip(&tmp[src * w..(src + 1) * w]) {
                *v += k * s;
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Noise plus a few sinusoids, so gradients take every orientation and magnitude.
    fn textured(w: usize, h: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let waves: Vec<(f32, f32, f32)> = (0..4)
            .map(|_| {
                (
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(0.0..6.0),
                )
            })
            .collect();
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let s: f32 = waves
                    .iter()
                    .map(|(fx, fy, ph)| (fx * x + fy * y + ph).sin())
                    .sum();
                0.5 + 0.08 * s + rng.random_range(-0.1..0.1)
            })
            .collect()
    }

    fn params(bin: usize, step: usize, window: f32) -> DsiftParams {
        DsiftParams {
            step,
            bin_size: bin,
            window_size: window,
            contrast_threshold: 0.0,
            smooth_sigma: 0.0,
        }
    }

    /// Direct per-pixel accumulation with the tent weights and exact atan2.
    fn reference(
        img: &[f32],
        w: usize,
        h: usize,
        x0: usize,
        y0: usize,
        p: &DsiftParams,
    ) -> Vec<f32> {
        let b = p.bin_size as i64;
        let at = |x: i64, y: i64| img[y as usize * w + x as usize];
        let grad = |x: i64, y: i64| {
            let (xl, xr) = ((x - 1).max(0), (x + 1).min(w as i64 - 1));
            let (yu, yd) = ((y - 1).max(0), (y + 1).min(h as i64 - 1));
            let gx = (at(xr, y) - at(xl, y)) / (xr - xl) as f32;
            let gy = (at(x, yd) - at(x, yu)) / (yd - yu) as f32;
            (gx, gy)
        };
        let mut hist = vec![0.0f32; DESCRIPTOR_DIM];
        for by in 0..4i64 {
            for bx in 0..4i64 {
                let (cx, cy) = (x0 as i64 + bx * b, y0 as i64 + by * b);
                let window = if p.window_size > 0.0 {
                    let (dx, dy) = (bx as f32 - 1.5, by as f32 - 1.5);
                    (-(dx * dx + dy * dy) / (2.0 * p.window_size * p.window_size)).exp()
                } else {
                    1.0
                };
                for py in cy - (b - 1)..=cy + (b - 1) {
                    for px in cx - (b - 1)..=cx + (b - 1) {
                        let wx = (1.0 - (px - cx).abs() as f32 / b as f32) / b as f32;
                        let wy = (1.0 - (py - cy).abs() as f32 / b as f32) / b as f32;
                        let (gx, gy) = grad(px, py);
                        let mag = (gx * gx + gy * gy).sqrt();
                        let angle = gy.atan2(gx).rem_euclid(2.0 * std::f32::consts::PI);
                        let t = angle / (2.0 * std::f32::consts::PI) * 8.0;
                        let k0 = t.floor();
                        let f = t - k0;
                        let base = ((by * 4 + bx) * 8) as usize;
                        let k0 = k0 as usize % 8;
                        hist[base + k0] += (1.0 - f) * mag * wx * wy * window;
                        hist[base + (k0 + 1) % 8] += f * mag * wx * wy * window;
                    }
                }
            }
        }
        let norm = hist.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm <= p.contrast_threshold || norm == 0.0 {
            return vec![0.0; DESCRIPTOR_DIM];
        }
        let clamped: Vec<f32> = hist.iter().map(|v| (v / norm).min(0.2)).collect();
        let n2 = clamped.iter().map(|v| v * v).sum::<f32>().sqrt();
        clamped.iter().map(|v| v / n2).collect()
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn matches_direct_accumulation() {
        let (w, h) = (71, 58);
        let img = textured(w, h, 7);
        let view = ImageView::new(w, h, &img).unwrap();
        for &(bin, step, window) in &[
            (4, 5, 2.0),
            (8, 5, 2.0),
            (3, 2, 0.0),
            (5, 7, 1.5),
            (1, 3, 2.0),
        ] {
            let p = params(bin, step, window);
            let d = dense_sift(view, &p).unwrap();
            assert!(!d.is_empty(), "bin {bin}");
            let half = 1.5 * bin as f32;
            let mut worst = 0.0f32;
            for (i, kp) in d.keypoints.iter().enumerate() {
                let (x0, y0) = ((kp.x - half) as usize, (kp.y - half) as usize);
                let r = reference(&img, w, h, x0, y0, &p);
                worst = worst.max(max_diff(d.get(i).unwrap(), &r));
                assert!(kp.norm > 0.0);
            }
            assert!(
                worst < 1e-4,
                "bin {bin} step {step}: max difference {worst}"
            );
        }
    }

    #[test]
    fn parallel_strips_match_single_strip() {
        let (w, h) = (90, 131);
        let img = textured(w, h, 3);
        let view = ImageView::new(w, h, &img).unwrap();
        let p = params(4, 5, 2.0);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let four = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap();
        let a = one.install(|| dense_sift(view, &p).unwrap());
        let b = four.install(|| dense_sift(view, &p).unwrap());
        assert_eq!(a.keypoints.len(), b.keypoints.len());
        assert!(max_diff(&a.data, &b.data) < 1e-5);
    }

    #[test]
    fn grid_positions_and_counts() {
        // 30 wide, bin 4: first bin centres in [3, 14], step 5 → 3 columns, 1 pixel left over.
        // 23 high: centres in [3, 7] → 1 row, centred in the 4 spare pixels.
        let img = vec![0.5f32; 30 * 23];
        let d = dense_sift(ImageView::new(30, 23, &img).unwrap(), &params(4, 5, 2.0)).unwrap();
        assert_eq!((d.cols, d.rows, d.len()), (3, 1, 3));
        let xs: Vec<f32> = d.keypoints.iter().map(|k| k.x).collect();
        assert_eq!(xs, vec![9.0, 14.0, 19.0]);
        assert!(d.keypoints.iter().all(|k| k.y == 11.0 && k.scale == 4.0));
        assert_eq!(d.data.len(), 3 * 128);

        // Exactly one descriptor fits in 5·bin − 1 pixels, none in one pixel less.
        for bin in [2usize, 4, 8] {
            let n = 5 * bin - 1;
            let img = vec![0.5f32; n * n];
            let d = dense_sift(ImageView::new(n, n, &img).unwrap(), &params(bin, 5, 2.0)).unwrap();
            assert_eq!(d.len(), 1, "bin {bin}");
            assert_eq!(d.keypoints[0].x, (n - 1) as f32 / 2.0);
            let img = vec![0.5f32; (n - 1) * n];
            let d = dense_sift(
                ImageView::new(n - 1, n, &img).unwrap(),
                &params(bin, 5, 2.0),
            );
            assert!(d.unwrap().is_empty());
        }
    }

    #[test]
    fn tiny_images_give_empty_results() {
        for (w, h) in [(0, 0), (1, 1), (10, 10), (18, 400), (400, 18)] {
            let img = vec![0.3f32; w * h];
            let mut p = DsiftParams::for_bin_size(4);
            let d = dense_sift(ImageView::new(w, h, &img).unwrap(), &p).unwrap();
            assert!(d.is_empty() && d.data.is_empty(), "{w}x{h}");
            p.bin_size = usize::MAX / 2;
            assert!(dense_sift(ImageView::new(w, h, &img).unwrap(), &p)
                .unwrap()
                .is_empty());
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(
            ImageView::new(10, 10, &[0.0; 99]),
            Err(DsiftError::SizeMismatch { .. })
        ));
        let img = vec![0.0f32; 100];
        let view = ImageView::new(10, 10, &img).unwrap();
        let bad = [
            DsiftParams {
                step: 0,
                ..DsiftParams::default()
            },
            DsiftParams {
                bin_size: 0,
                ..DsiftParams::default()
            },
            DsiftParams {
                window_size: f32::NAN,
                ..DsiftParams::default()
            },
            DsiftParams {
                contrast_threshold: -1.0,
                ..DsiftParams::default()
            },
            DsiftParams {
                smooth_sigma: f32::INFINITY,
                ..DsiftParams::default()
            },
        ];
        for p in bad {
            assert!(dense_sift(view, &p).is_err(), "{p:?}");
        }
    }

    #[test]
    fn horizontal_flip_permutes_the_descriptor() {
        // Spare room 30 (cols) and 22 (rows) px: even, so the centred grid is symmetric.
        let (w, h) = (49, 41);
        let img = textured(w, h, 11);
        let flipped: Vec<f32> = (0..w * h)
            .map(|i| img[(i / w) * w + (w - 1 - i % w)])
            .collect();
        let p = params(4, 5, 2.0);
        let a = dense_sift(ImageView::new(w, h, &img).unwrap(), &p).unwrap();
        let b = dense_sift(ImageView::new(w, h, &flipped).unwrap(), &p).unwrap();
        assert_eq!((a.cols, a.rows), (b.cols, b.rows));
        assert!(a.cols > 1);
        let mut worst = 0.0f32;
        for j in 0..a.rows {
            for i in 0..a.cols {
                let da = a.get(j * a.cols + i).unwrap();
                let m = j * a.cols + (a.cols - 1 - i);
                let db = b.get(m).unwrap();
                assert_eq!(
                    a.keypoints[j * a.cols + i].x,
                    (w - 1) as f32 - b.keypoints[m].x
                );
                for by in 0..4 {
                    for bx in 0..4 {
                        for k in 0..8 {
                            // x → −x maps angle θ to π − θ: orientation k to 4 − k (mod 8).
                            let fk = (12 - k) % 8;
                            let va = da[(by * 4 + bx) * 8 + k];
                            let vb = db[(by * 4 + 3 - bx) * 8 + fk];
                            worst = worst.max((va - vb).abs());
                        }
                    }
                }
            }
        }
        assert!(worst < 1e-4, "max difference {worst}");
    }

    #[test]
    fn brightness_scale_leaves_descriptors_unchanged() {
        let (w, h) = (60, 45);
        let img = textured(w, h, 5);
        let bright: Vec<f32> = img.iter().map(|v| v * 3.0).collect();
        let p = DsiftParams::default();
        let a = dense_sift(ImageView::new(w, h, &img).unwrap(), &p).unwrap();
        let b = dense_sift(ImageView::new(w, h, &bright).unwrap(), &p).unwrap();
        assert!(!a.is_empty());
        assert!(max_diff(&a.data, &b.data) < 1e-5);
        for (ka, kb) in a.keypoints.iter().zip(&b.keypoints) {
            assert!((kb.norm - 3.0 * ka.norm).abs() < 1e-4 * kb.norm);
        }
    }

    #[test]
    fn constant_and_faint_images_are_flagged_and_zeroed() {
        let (w, h) = (50, 50);
        let flat = vec![0.6f32; w * h];
        let p = DsiftParams::default();
        let d = dense_sift(ImageView::new(w, h, &flat).unwrap(), &p).unwrap();
        assert!(!d.is_empty());
        assert!(d.keypoints.iter().all(|k| k.low_contrast && k.norm == 0.0));
        assert!(d.data.iter().all(|&v| v == 0.0));

        // Texture far below the threshold is dropped; the same texture at full contrast is not.
        let img = textured(w, h, 9);
        let faint: Vec<f32> = img.iter().map(|v| 0.5 + (v - 0.5) * 1e-3).collect();
        let d = dense_sift(ImageView::new(w, h, &faint).unwrap(), &p).unwrap();
        assert!(d.keypoints.iter().all(|k| k.low_contrast && k.norm > 0.0));
        assert!(d.data.iter().all(|&v| v == 0.0));
        let d = dense_sift(ImageView::new(w, h, &img).unwrap(), &p).unwrap();
        assert!(d.keypoints.iter().all(|k| !k.low_contrast));
        for i in 0..d.len() {
            let v = d.get(i).unwrap();
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((n - 1.0).abs() < 1e-4);
            assert!(v.iter().all(|&x| x >= 0.0));
        }
    }

    #[test]
    fn smoothing_matches_a_direct_gaussian_convolution() {
        let (w, h) = (40, 37);
        let img = textured(w, h, 13);
        let sigma = 1.3f32;
        let r = (3.0 * sigma).ceil() as i64;
        let k: Vec<f32> = (-r..=r)
            .map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let ks: f32 = k.iter().sum();
        let mut blurred = vec![0.0f32; w * h];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let mut s = 0.0;
                for (i, ki) in k.iter().enumerate() {
                    for (j, kj) in k.iter().enumerate() {
                        let yy = (y + i as i64 - r).clamp(0, h as i64 - 1) as usize;
                        let xx = (x + j as i64 - r).clamp(0, w as i64 - 1) as usize;
                        s += ki * kj * img[yy * w + xx];
                    }
                }
                blurred[y as usize * w + x as usize] = s / (ks * ks);
            }
        }
        let mut p = params(4, 5, 2.0);
        let direct = dense_sift(ImageView::new(w, h, &blurred).unwrap(), &p).unwrap();
        p.smooth_sigma = sigma;
        let ours = dense_sift(ImageView::new(w, h, &img).unwrap(), &p).unwrap();
        assert!(!ours.is_empty());
        assert!(max_diff(&ours.data, &direct.data) < 1e-4);
        let unsmoothed =
            dense_sift(ImageView::new(w, h, &img).unwrap(), &params(4, 5, 2.0)).unwrap();
        assert!(max_diff(&ours.data, &unsmoothed.data) > 1e-2);
    }

    #[test]
    fn atan_approximation_is_within_its_bound() {
        let worst = (0..=10_000)
            .map(|i| {
                let z = i as f32 / 10_000.0;
                (atan_unit(z) - z.atan()).abs()
            })
            .fold(0.0f32, f32::max);
        assert!(worst < 1.5e-5, "{worst}");
    }

    #[test]
    fn quantisation_follows_sift() {
        let (w, h) = (40, 40);
        let img = textured(w, h, 1);
        let d = dense_sift(ImageView::new(w, h, &img).unwrap(), &DsiftParams::default()).unwrap();
        let q = d.to_u8();
        assert_eq!(q.len(), d.data.len());
        for (&v, &u) in d.data.iter().zip(&q) {
            assert_eq!(u, (v * 512.0).min(255.0) as u8);
        }
        assert!(q.iter().any(|&u| u > 64));
    }
}
