//! Line of sight for the robot's disc: a straight move is allowed only when every map cell it
//! crosses lets the disc fit, so paths never clip a shelf corner between two sample points.

use crate::plan::clearance::Clearance;
use shared::geometry::Point2;

/// Which map cells the robot's centre may occupy (clearance ≥ radius), one byte a cell so the
/// many line-of-sight walks stay in cache.
#[derive(Debug, Clone)]
pub(super) struct FitMask {
    width: usize,
    height: usize,
    fits: Vec<bool>,
}

/// Tolerance for "the segment crosses a cell corner exactly" and "runs along a cell border".
const TIE: f64 = 1e-9;

impl FitMask {
    /// Outside the map counts as unknown, so as an obstacle, like unknown cells inside it. The
    /// clearance field measures only to obstacles inside the map, so the border is added here.
    pub(super) fn new(clearance: &Clearance, radius: f64) -> Self {
        let (width, height) = (clearance.width(), clearance.height());
        let res = clearance.resolution();
        let inside = |c: i64, n: usize| (c as f64 + 0.5).min(n as f64 - c as f64 - 0.5) * res;
        let mut fits = Vec::with_capacity(width * height);
        for cy in 0..height as i64 {
            for cx in 0..width as i64 {
                fits.push(
                    clearance.cell_fits(cx, cy, radius)
                        && inside(cx, width) >= radius
                        && inside(cy, height) >= radius,
                );
            }
        }
        Self {
            width,
            height,
            fits,
        }
    }

    pub(super) fn width(&self) -> usize {
        self.width
    }
    pub(super) fn height(&self) -> usize {
        self.height
    }

    /// Whether the disc fits in cell `(cx, cy)`; never outside the map.
    pub(super) fn fits(&self, cx: i64, cy: i64) -> bool {
        if cx < 0 || cy < 0 || cx as usize >= self.width || cy as usize >= self.height {
            return false;
        }
        self.fits[cy as usize * self.width + cx as usize]
    }

    /// Whether the segment between grid points `a` and `b` (cell units, cell centres at `.5`)
    /// touches only cells that fit.
    ///
    /// Walks every cell the segment enters (Amanatides–Woo traversal). Where it passes exactly
    /// through a cell corner both side cells must fit, and a segment lying on a cell border needs
    /// the cells on both sides, so no sampling of the segment can find a point the walk missed.
    pub(super) fn segment_clear(&self, a: Point2, b: Point2) -> bool {
        if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
            return false;
        }
        let (mut cx, mut cy) = (a.x.floor() as i64, a.y.floor() as i64);
        let (ex, ey) = (b.x.floor() as i64, b.y.floor() as i64);
        if !self.fits(cx, cy) || !self.fits(ex, ey) {
            return false;
        }
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        if dx == 0.0 && on_border(a.x) && !self.column_clear(cx - 1, cy.min(ey), cy.max(ey)) {
            return false;
        }
        if dy == 0.0 && on_border(a.y) && !self.row_clear(cy - 1, cx.min(ex), cx.max(ex)) {
            return false;
        }
        let sx = (ex - cx).signum();
        let sy = (ey - cy).signum();
        // Segment parameter t ∈ [0, 1] at which the walk next crosses a vertical / horizontal
        // cell border, and the parameter step between borders.
        let (mut next_x, step_x) = border_params(a.x, dx, cx, sx);
        let (mut next_y, step_y) = border_params(a.y, dy, cy, sy);
        while cx != ex || cy != ey {
            let move_x = if cx == ex {
                false
            } else if cy == ey {
                true
            } else if (next_x - next_y).abs() <= TIE {
                // Exactly through a corner: the cells on both sides are touched.
                if !self.fits(cx + sx, cy) || !self.fits(cx, cy + sy) {
                    return false;
                }
                cx += sx;
                cy += sy;
                next_x += step_x;
                next_y += step_y;
                if !self.fits(cx, cy) {
                    return false;
                }
                continue;
            } else {
                next_x < next_y
            };
            if move_x {
                cx += sx;
                next_x += step_x;
            } else {
                cy += sy;
                next_y += step_y;
            }
            if !self.fits(cx, cy) {
                return false;
            }
        }
        true
    }

    fn column_clear(&self, cx: i64, y0: i64, y1: i64) -> bool {
        (y0..=y1).all(|cy| self.fits(cx, cy))
    }

    fn row_clear(&self, cy: i64, x0: i64, x1: i64) -> bool {
        (x0..=x1).all(|cx| self.fits(cx, cy))
    }
}

/// Whether coordinate `v` lies on a cell border (an integer in cell units).
fn on_border(v: f64) -> bool {
    (v - v.round()).abs() <= TIE
}

/// First border crossing parameter and per-cell parameter step along one axis.
fn border_params(start: f64, delta: f64, cell: i64, step: i64) -> (f64, f64) {
    if step == 0 || delta == 0.0 {
        return (f64::INFINITY, f64::INFINITY);
    }
    let border = if step > 0 { cell + 1 } else { cell } as f64;
    ((border - start) / delta, 1.0 / delta.abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use shared::geometry::Pose2;
    use shared::map::{Cell, OccupancyGrid};

    /// Blocked exactly on the non-free cells (clearance zero there, positive elsewhere).
    fn mask_of(g: &OccupancyGrid) -> FitMask {
        FitMask::new(&Clearance::new(g), 1e-6)
    }

    /// Dense sampling must never find a blocked point on a segment the walk calls clear, and
    /// must find one on most segments it calls blocked.
    #[test]
    fn walk_agrees_with_dense_sampling() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        let mut g = OccupancyGrid::new(60, 60, 0.05, Pose2::default(), Cell::Free);
        for _ in 0..40 {
            g.set(
                rng.random_range(0..60),
                rng.random_range(0..60),
                Cell::Occupied,
            );
        }
        let m = mask_of(&g);
        let (mut clear, mut blocked, mut blocked_seen) = (0, 0, 0);
        for _ in 0..4000 {
            let a = Point2::new(rng.random_range(0.0..60.0), rng.random_range(0.0..60.0));
            let b = Point2::new(rng.random_range(0.0..60.0), rng.random_range(0.0..60.0));
            let hit = (0..=4000).any(|i| {
                let p = a.lerp(b, f64::from(i) / 4000.0);
                !m.fits(p.x.floor() as i64, p.y.floor() as i64)
            });
            if m.segment_clear(a, b) {
                clear += 1;
                assert!(!hit, "walk missed a blocked cell on {a:?}–{b:?}");
            } else {
                blocked += 1;
                blocked_seen += usize::from(hit);
            }
        }
        assert!(
            clear > 100 && blocked > 100,
            "{clear} clear, {blocked} blocked"
        );
        // Sampling can step over a cell the segment only grazes; nearly all must still agree.
        assert!(
            blocked_seen * 100 >= blocked * 98,
            "{blocked_seen}/{blocked}"
        );
    }

    #[test]
    fn the_map_border_counts_as_an_obstacle() {
        let g = OccupancyGrid::new(40, 30, 0.05, Pose2::default(), Cell::Free);
        let m = FitMask::new(&Clearance::new(&g), 0.25);
        // Cell 5's centre is 0.275 m from the border, cell 4's 0.225 m.
        assert!(m.fits(5, 5) && m.fits(34, 24));
        assert!(!m.fits(4, 10) && !m.fits(10, 4) && !m.fits(35, 10) && !m.fits(10, 25));
    }

    #[test]
    fn diagonal_through_a_corner_needs_both_side_cells() {
        let mut g = OccupancyGrid::new(10, 10, 0.1, Pose2::default(), Cell::Free);
        g.set(5, 4, Cell::Occupied);
        let m = mask_of(&g);
        // From (3, 3) to (7, 7) passes through the corner (5, 5) shared with cell (5, 4).
        assert!(!m.segment_clear(Point2::new(3.0, 3.0), Point2::new(7.0, 7.0)));
        assert!(m.segment_clear(Point2::new(2.5, 6.5), Point2::new(6.5, 9.5)));
    }

    #[test]
    fn border_lines_need_both_sides() {
        let mut g = OccupancyGrid::new(10, 10, 0.1, Pose2::default(), Cell::Free);
        g.set(4, 4, Cell::Occupied);
        let m = mask_of(&g);
        // Along y = 5 (border between rows 4 and 5) past cell (4, 4).
        assert!(!m.segment_clear(Point2::new(1.2, 5.0), Point2::new(8.7, 5.0)));
        assert!(m.segment_clear(Point2::new(1.2, 6.0), Point2::new(8.7, 6.0)));
        // Along x = 4 (border between columns 3 and 4) past it.
        assert!(!m.segment_clear(Point2::new(4.0, 1.5), Point2::new(4.0, 8.5)));
        assert!(m.segment_clear(Point2::new(3.0, 1.5), Point2::new(3.0, 8.5)));
        assert!(!m.segment_clear(Point2::new(f64::NAN, 1.0), Point2::new(3.0, 3.0)));
        assert!(!m.segment_clear(Point2::new(-1.0, 1.0), Point2::new(3.0, 3.0)));
    }
}
