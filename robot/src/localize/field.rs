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

/// Largest field we build: 2²⁸ cells (512 MiB of `u16`), far beyond any store map.
const MAX_CELLS: usize = 1 << 28;

#[derive(Debug, Clone)]
pub(crate) struct LikelihoodField {
    width: usize,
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
        let cells = w
            .checked_mul(h)
            .filter(|&c| c <= MAX_CELLS && w <= u32::MAX as usize && h <= u32::MAX as usize)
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
        let mut values = Vec::with_capacity(cells);
        for px in sq.pixels() {
            // Centre-to-centre distance less half a cell: distance to the obstacle cell's edge,
            // where a ray cast against the grid (or a real surface, on average) ends.
            let d = ((px.0[0].sqrt() - 0.5).max(0.0) * res).min(p.likelihood_max_dist);
            let d = if d.is_finite() {
                d
            } else {
                p.likelihood_max_dist
            };
            values.push(quantise(term(p, d)));
        }
        Ok(Self {
            width: w,
            values,
            lo,
            step,
            origin: grid.origin(),
            origin_cos_sin: (grid.origin().theta.cos(), grid.origin().theta.sin()),
            inv_res: 1.0 / res,
            margin: margin as f64,
            max_x: (w - 1) as f32,
            max_y: (h - 1) as f32,
        })
    }

    /// A base at map pose `(x, y, theta)` as field cells and the cosine and sine of its heading
    /// in the field, ready for [`Self::score`].
    #[inline]
    pub(crate) fn place(&self, x: f64, y: f64, theta: f64) -> (f32, f32, f32, f32) {
        let (dx, dy) = (x - self.origin.x, y - self.origin.y);
        let (oc, os) = self.origin_cos_sin;
        let gx = (oc * dx + os * dy) * self.inv_res + self.margin;
        let gy = (-os * dx + oc * dy) * self.inv_res + self.margin;
        let (s, c) = (theta - self.origin.theta).sin_cos();
        (gx as f32, gy as f32, c as f32, s as f32)
    }

    pub(crate) fn inv_res(&self) -> f64 {
        self.inv_res
    }

    /// Sum of the quantised terms of the endpoints `(bx[j], by[j])` (base frame, in cells) seen
    /// from a base at field cell `(gx, gy)` with heading cos/sin `(c, s)`.
    #[inline]
    pub(crate) fn score(&self, gx: f32, gy: f32, c: f32, s: f32, bx: &[f32], by: &[f32]) -> u32 {
        let mut acc = 0u32;
        for (&x, &y) in bx.iter().zip(by) {
            // `max` first: it also maps NaN to 0, so the cast below is always in range.
            let ex = (gx + c * x - s * y).max(0.0).min(self.max_x);
            let ey = (gy + s * x + c * y).max(0.0).min(self.max_y);
            let i = ey as usize * self.width + ex as usize;
            acc += u32::from(self.values[i]);
        }
        acc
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
        let (gx, gy, c, s) = f.place(p.x, p.y, 0.0);
        let q = f.score(gx, gy, c, s, &[0.0], &[0.0]);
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
        assert!(f.values.len() >= (100 + 40) * (60 + 40));
    }

    #[test]
    fn score_sums_the_beams() {
        let p = AmclParams::default();
        let g = wall_map();
        let f = LikelihoodField::new(&g, &p).unwrap();
        // Base at (1.0, 3.0) facing +x: a beam 0.52 m ahead ends in the wall, one 0.375 m ahead
        // 0.125 m short of it; a NaN endpoint reads a corner cell, far from the wall.
        let (gx, gy, c, s) = f.place(1.0, 3.0, 0.0);
        let r = f.inv_res() as f32;
        let q = f.score(gx, gy, c, s, &[0.52 * r, 0.375 * r, f32::NAN], &[0.0; 3]);
        let want = beam_likelihood(&p, 0.0).ln()
            + beam_likelihood(&p, 0.125).ln()
            + beam_likelihood(&p, p.likelihood_max_dist).ln();
        assert!((f.decode(q, 3) - want).abs() < 3e-3);
    }
}
