//! The likelihood field (Thrun table 6.3) precomputed per cell, so scoring a beam is one table
//! read: no distance, no `exp`, no `ln` in the filter's inner loop.
//!
//! Each cell holds the per-beam term of the chosen [`BeamCombination`] (ln p or p³) for an
//! endpoint in that cell, quantised to `u16` (half the cache footprint of `f32`; integer sums
//! are exact, so the order of summation cannot change a result). The field extends past the
//! map by the saturation distance on every side and endpoints are clamped into it, so an
//! endpoint off the map lands in a border cell that already holds the saturated value: the
//! inner loop needs no bounds branch.

use super::{AmclError, AmclParams, BeamCombination};
use image::{GrayImage, Luma};
use shared::geometry::Pose2;
use shared::map::{Cell, OccupancyGrid};

/// Largest field we build: 2²⁸ cells (512 MiB of `u16`), far beyond any store map; indices
/// fit a `u32`.
const MAX_CELLS: usize = 1 << 28;
/// Longest side: cell coordinates must stay below 2²³ for the rounding trick in `score`.
const MAX_SIDE: usize = 1 << 22;
/// 2²³: a float in [0, 2²³) plus this has the nearest integer in its low 23 bits.
const ROUNDING: f32 = 8_388_608.0;
const MANTISSA: u32 = 0x7F_FFFF;

#[derive(Debug, Clone)]
pub(crate) struct LikelihoodField {
    /// Rows are `1 << shift` cells apart (the width rounded up to a power of two), so a cell's
    /// index is a shift and an or: cheap in every SIMD width, unlike a 32-bit multiply.
    shift: u32,
    values: Vec<u16>,
    /// A cell's term is `lo + step · value`.
    lo: f64,
    step: f64,
    /// Map frame → field cells: the grid's origin, 1 / resolution, and the margin in cells.
    origin: Pose2,
    origin_cos_sin: (f64, f64),
    inv_res: f64,
    margin: f64,
    /// Largest valid coordinate (in cells) along x and y, for clamping.
    max_x: f32,
    max_y: f32,
    /// The CPU runs AVX2.
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

/// The per-beam likelihood of an endpoint `d` metres from the nearest obstacle: a Gaussian
/// density of σ = `sigma_hit` (normalised, so z_hit and z_rand mix two densities in 1/m) plus
/// the uniform density of a random return.
pub(crate) fn beam_likelihood(p: &AmclParams, d: f64) -> f64 {
    let s = p.sigma_hit;
    let gauss = (-0.5 * (d / s) * (d / s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt());
    p.z_hit * gauss + p.z_rand / p.laser_max_range
}

fn term(p: &AmclParams, d: f64) -> f64 {
    let l = beam_likelihood(p, d);
    match p.beam_combination {
        BeamCombination::LogProduct => l.ln(),
        BeamCombination::SumOfCubes => l * l * l,
    }
}

impl LikelihoodField {
    pub(crate) fn new(grid: &OccupancyGrid, p: &AmclParams) -> Result<Self, AmclError> {
        let res = grid.resolution();
        let margin = (p.likelihood_max_dist / res).ceil() as usize + 1;
        let (w, h) = (grid.width() + 2 * margin, grid.height() + 2 * margin);
        let stride = w.next_power_of_two();
        let cells = stride
            .checked_mul(h)
            .filter(|&c| c <= MAX_CELLS && w <= MAX_SIDE && h <= MAX_SIDE)
            .ok_or(AmclError::MapTooLarge(
                grid.width().saturating_mul(grid.height()),
            ))?;
        let mut occupied = GrayImage::new(w as u32, h as u32);
        for (i, c) in grid.cells().iter().enumerate() {
            if *c == Cell::Occupied {
                let (cx, cy) = (i % grid.width() + margin, i / grid.width() + margin);
                occupied.put_pixel(cx as u32, cy as u32, Luma([255]));
            }
        }
        let sq = imageproc::distance_transform::euclidean_squared_distance_transform(&occupied);
        let (hi, lo) = (term(p, 0.0), term(p, p.likelihood_max_dist));
        let step = (hi - lo) / f64::from(u16::MAX);
        // `step` is 0 only when the model cannot tell near from far; every cell then scores 0.
        let quantise = |t: f64| {
            if step > 0.0 {
                ((t - lo) / step).round().clamp(0.0, f64::from(u16::MAX)) as u16
            } else {
                0
            }
        };
        let far = quantise(term(p, p.likelihood_max_dist));
        // A power-of-two length lets `score` mask its indices, which proves them in bounds.
        let mut values = vec![far; cells.next_power_of_two()];
        for (i, px) in sq.pixels().enumerate() {
            // Centre-to-centre distance less half a cell: distance to the obstacle cell's edge,
            // where a ray cast against the grid (or a real surface, on average) ends.
            let d = ((px.0[0].sqrt() - 0.5).max(0.0) * res).min(p.likelihood_max_dist);
            let d = if d.is_finite() {
                d
            } else {
                p.likelihood_max_dist
            };
            values[(i / w) * stride + i % w] = quantise(term(p, d));
        }
        Ok(Self {
            shift: stride.trailing_zeros(),
            values,
            lo,
            step,
            origin: grid.origin(),
            origin_cos_sin: (grid.origin().theta.cos(), grid.origin().theta.sin()),
            inv_res: 1.0 / res,
            margin: margin as f64,
            max_x: (w - 1) as f32,
            max_y: (h - 1) as f32,
            #[cfg(target_arch = "x86_64")]
            avx2: std::is_x86_feature_detected!("avx2"),
        })
    }

    /// A base at map position `(x, y)` with heading cos/sin `(c, s)` in field cells (shifted
    /// by half a cell) and the cosine and sine of its heading in the field, ready for
    /// [`Self::score`].
    #[inline]
    pub(crate) fn place(&self, x: f64, y: f64, c: f64, s: f64) -> (f32, f32, f32, f32) {
        let (dx, dy) = (x - self.origin.x, y - self.origin.y);
        let (oc, os) = self.origin_cos_sin;
        // Less half a cell: `score` rounds to nearest, which is then the floor.
        let gx = (oc * dx + os * dy) * self.inv_res + self.margin - 0.5;
        let gy = (-os * dx + oc * dy) * self.inv_res + self.margin - 0.5;
        // The heading less the origin's yaw.
        let (fc, fs) = (c * oc + s * os, s * oc - c * os);
        (gx as f32, gy as f32, fc as f32, fs as f32)
    }

    /// The quantised value of an endpoint `d` metres from the nearest obstacle: values at or
    /// above it are that near or nearer (the terms fall with distance).
    pub(crate) fn level(&self, p: &AmclParams, d: f64) -> u16 {
        if self.step > 0.0 {
            ((term(p, d) - self.lo) / self.step)
                .round()
                .clamp(0.0, f64::from(u16::MAX)) as u16
        } else {
            0
        }
    }

    /// The quantised value of one endpoint `(x, y)` (base frame, in cells) seen from a base
    /// placed by [`Self::place`].
    pub(crate) fn value(&self, placed: (f32, f32, f32, f32), x: f32, y: f32) -> u16 {
        let mut idx = [0u32];
        let q = self.score_portable(placed, &[x], &[y], &mut idx);
        u16::try_from(q).unwrap_or(u16::MAX)
    }

    pub(crate) fn inv_res(&self) -> f64 {
        self.inv_res
    }

    /// Sum of the quantised terms of the endpoints `(bx[j], by[j])` (base frame, in cells) seen
    /// from a base placed by [`Self::place`] at `(gx, gy)` with heading cos/sin `(c, s)`;
    /// `idx` is scratch of at least as many entries.
    ///
    /// Two passes so the first vectorises: endpoint → clamped cell → table index with no
    /// branch, no multiply and no saturating float-to-int cast (adding 2²³ to a float in [0, 2²³) leaves
    /// the nearest integer in its mantissa; `place` shifts by half a cell so nearest is
    /// floor), then the table reads.
    /// Sum of the quantised terms of the endpoints `(bx[j], by[j])` (base frame, in cells) seen
    /// from a base placed by [`Self::place`] at `(gx, gy)` with heading cos/sin `(c, s)`;
    /// `idx` is scratch of at least as many entries. Runs the AVX2 build of the same code where
    /// the CPU has it (identical results: no fused multiply-add either way).
    #[inline]
    pub(crate) fn score(
        &self,
        placed: (f32, f32, f32, f32),
        bx: &[f32],
        by: &[f32],
        idx: &mut [u32],
    ) -> u32 {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where `is_x86_feature_detected!("avx2")` said so.
            return unsafe { self.score_avx2(placed, bx, by, idx) };
        }
        self.score_portable(placed, bx, by, idx)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn score_avx2(
        &self,
        placed: (f32, f32, f32, f32),
        bx: &[f32],
        by: &[f32],
        idx: &mut [u32],
    ) -> u32 {
        self.score_portable(placed, bx, by, idx)
    }

    #[inline(always)]
    fn score_portable(
        &self,
        (gx, gy, c, s): (f32, f32, f32, f32),
        bx: &[f32],
        by: &[f32],
        idx: &mut [u32],
    ) -> u32 {
        let n = bx.len().min(by.len()).min(idx.len());
        let (shift, mx, my) = (self.shift, self.max_x, self.max_y);
        for ((i, &x), &y) in idx[..n].iter_mut().zip(&bx[..n]).zip(&by[..n]) {
            // `max` first: it also maps NaN to 0.
            let ex = (gx + c * x - s * y).max(0.0).min(mx);
            let ey = (gy + s * x + c * y).max(0.0).min(my);
            let cx = (ex + ROUNDING).to_bits() & MANTISSA;
            let cy = (ey + ROUNDING).to_bits() & MANTISSA;
            *i = (cy << shift) | cx;
        }
        let mask = self.values.len() - 1;
        let values = &self.values[..=mask];
        idx[..n]
            .iter()
            .map(|&i| u32::from(values[i as usize & mask]))
            .sum()
    }

    /// The summed term of `n` beams whose quantised values add up to `q`.
    pub(crate) fn decode(&self, q: u32, n: usize) -> f64 {
        self.lo * n as f64 + self.step * f64::from(q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Point2;

    /// The term for an endpoint at map point `p`.
    fn term_at(f: &LikelihoodField, p: Point2) -> f64 {
        let q = f.score(f.place(p.x, p.y, 1.0, 0.0), &[0.0], &[0.0], &mut [0]);
        f.decode(q, 1)
    }

    fn wall_map() -> OccupancyGrid {
        let mut g = OccupancyGrid::new(100, 60, 0.05, Pose2::new(-1.0, 2.0, 0.0), Cell::Free);
        for cy in 0..60 {
            g.set(50, cy, Cell::Occupied);
        }
        g
    }

    #[test]
    fn the_field_follows_the_distance_to_the_wall() {
        let p = AmclParams::default();
        let f = LikelihoodField::new(&wall_map(), &p).unwrap();
        // The wall occupies x ∈ [1.5, 1.55) in map coordinates.
        for (x, d) in [(1.52, 0.0), (1.475, 0.025), (1.375, 0.125), (1.225, 0.275)] {
            let got = term_at(&f, Point2::new(x, 3.0));
            let want = beam_likelihood(&p, d).ln();
            assert!((got - want).abs() < 1e-3, "x {x}: {got} vs {want}");
        }
        // Saturation far from the wall and off the map.
        let far = beam_likelihood(&p, p.likelihood_max_dist).ln();
        for q in [
            Point2::new(-0.9, 3.0),
            Point2::new(-50.0, 3.0),
            Point2::new(1.5, 90.0),
        ] {
            assert!((term_at(&f, q) - far).abs() < 1e-3, "{q:?}");
        }
        assert!(f.values.len() >= 256 * (60 + 40));
    }

    #[test]
    fn a_rotated_origin_is_honoured() {
        // The same wall, the grid's x axis along map +y: the wall is the line y = 1.5 + 2.
        let g = wall_map();
        let rotated = OccupancyGrid::from_cells(
            g.width(),
            g.height(),
            g.resolution(),
            Pose2::new(2.0, 0.0, std::f64::consts::FRAC_PI_2),
            g.cells().to_vec(),
        )
        .unwrap();
        let p = AmclParams::default();
        let f = LikelihoodField::new(&rotated, &p).unwrap();
        // Grid point (x_g, y_g) is map point (2 − y_g, x_g): the wall (x_g ∈ [2.5, 2.55)) is at
        // map y ∈ [2.5, 2.55); 0.125 m short of it is y = 2.375.
        let got = term_at(&f, Point2::new(1.0, 2.375));
        assert!(
            (got - beam_likelihood(&p, 0.125).ln()).abs() < 1e-3,
            "{got}"
        );
        let on = term_at(&f, Point2::new(1.0, 2.52));
        assert!((on - beam_likelihood(&p, 0.0).ln()).abs() < 1e-3, "{on}");
    }

    #[test]
    fn score_sums_the_beams() {
        let p = AmclParams::default();
        let g = wall_map();
        let f = LikelihoodField::new(&g, &p).unwrap();
        // Base at (1.0, 3.0) facing +x: a beam 0.52 m ahead ends in the wall, one 0.375 m ahead
        // 0.125 m short of it; a NaN endpoint reads a corner cell, far from the wall.
        let r = f.inv_res() as f32;
        let (bx, by) = ([0.52 * r, 0.375 * r, f32::NAN], [0.0; 3]);
        let q = f.score(f.place(1.0, 3.0, 1.0, 0.0), &bx, &by, &mut [0; 3]);
        let want = beam_likelihood(&p, 0.0).ln()
            + beam_likelihood(&p, 0.125).ln()
            + beam_likelihood(&p, p.likelihood_max_dist).ln();
        assert!((f.decode(q, 3) - want).abs() < 3e-3);
    }
}
