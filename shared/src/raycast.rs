//! Where a ray through an occupancy grid first meets a blocking cell: what a laser beam sees of
//! the static map. The simulator's laser and the localization tests both cast through it.
//!
//! The walk visits every cell the ray crosses, in order (Amanatides & Woo's grid traversal), so
//! a thin wall one cell wide is never skipped, whatever the angle.

use crate::geometry::Point2;
use crate::map::{Cell, OccupancyGrid};

/// Distance in metres from `from` along the map-frame direction `angle` to the boundary of the
/// first cell for which `blocks` holds, or `None` when there is none within `max_range`.
///
/// A ray that starts inside a blocking cell returns `Some(0.0)`. Cells outside the grid read as
/// [`Cell::Unknown`], so whether the map's edge stops a ray is the caller's choice too.
pub fn cast(
    grid: &OccupancyGrid,
    from: Point2,
    angle: f64,
    max_range: f64,
    blocks: impl Fn(Cell) -> bool,
) -> Option<f64> {
    let res = grid.resolution();
    let g = grid.world_to_grid(from);
    // Direction in grid coordinates: the origin's yaw rotates the map frame into the grid.
    let a = angle - grid.origin().theta;
    let (dy, dx) = libm::sincos(a);
    let (mut cx, mut cy) = (libm::floor(g.x) as i64, libm::floor(g.y) as i64);
    if blocks(grid.get(cx, cy)) {
        return Some(0.0);
    }
    let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
    // Ray parameter (in cells) at which the next vertical / horizontal cell boundary is crossed,
    // and how much it grows per cell.
    let boundary = |pos: f64, cell: i64, dir: f64| -> (f64, f64) {
        if dir == 0.0 {
            (f64::INFINITY, f64::INFINITY)
        } else {
            let next = if dir > 0.0 {
                cell as f64 + 1.0
            } else {
                cell as f64
            };
            ((next - pos) / dir, 1.0 / libm::fabs(dir))
        }
    };
    let (mut t_x, dt_x) = boundary(g.x, cx, dx);
    let (mut t_y, dt_y) = boundary(g.y, cy, dy);
    let max_t = max_range / res;
    // Leaving the grid on the far side of every cell still unknown: bound the walk by what can
    // matter, the range or the grid's extent.
    let cells_limit = (grid.width() + grid.height()) as f64 + 2.0;
    let limit = max_t.min(cells_limit * 2.0);
    loop {
        let t = if t_x < t_y {
            cx += step_x;
            let t = t_x;
            t_x += dt_x;
            t
        } else {
            cy += step_y;
            let t = t_y;
            t_y += dt_y;
            t
        };
        if t > limit {
            return None;
        }
        if blocks(grid.get(cx, cy)) {
            return Some(t * res);
        }
    }
}

/// The usual rule for a laser against a map: occupied cells stop the beam, free and unknown
/// cells let it through (an unknown cell in a real map is space the mapping laser never saw,
/// not a surface).
pub fn occupied(cell: Cell) -> bool {
    cell == Cell::Occupied
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use core::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    /// A 10 m × 6 m room (0.05 m cells) with one-cell walls on its border.
    fn room() -> OccupancyGrid {
        let (w, h) = (200, 120);
        let mut g = OccupancyGrid::new(w, h, 0.05, Pose2::new(-1.0, -2.0, 0.0), Cell::Free);
        for x in 0..w as i64 {
            g.set(x, 0, Cell::Occupied);
            g.set(x, h as i64 - 1, Cell::Occupied);
        }
        for y in 0..h as i64 {
            g.set(0, y, Cell::Occupied);
            g.set(w as i64 - 1, y, Cell::Occupied);
        }
        g
    }

    #[test]
    fn distances_to_the_walls() {
        let g = room();
        // Inner faces: x ∈ [-0.95, 8.95], y ∈ [-1.95, 3.95].
        let p = Point2::new(1.0, 1.0);
        let d = |a: f64| cast(&g, p, a, 30.0, occupied).unwrap_or(f64::NAN);
        assert!((d(0.0) - 7.95).abs() < 1e-9);
        assert!((d(PI) - 1.95).abs() < 1e-9);
        assert!((d(FRAC_PI_2) - 2.95).abs() < 1e-9);
        assert!((d(-FRAC_PI_2) - 2.95).abs() < 1e-9);
        // Diagonal: hits y = 3.95 after 2.95·√2 (x reaches 3.95 < 8.95 first).
        assert!((d(FRAC_PI_4) - 2.95 * 2f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn range_limit_and_open_edge() {
        let g = room();
        let p = Point2::new(1.0, 1.0);
        assert_eq!(cast(&g, p, 0.0, 5.0, occupied), None);
        // Outside the grid nothing is occupied: a ray from outside pointing away finds nothing.
        assert_eq!(cast(&g, Point2::new(-5.0, 0.0), PI, 100.0, occupied), None);
        // ... but one pointing at the room hits its outer wall face at x = -1.
        let hit = cast(&g, Point2::new(-5.0, 0.0), 0.0, 100.0, occupied);
        assert!(hit.is_some_and(|d| (d - 4.0).abs() < 1e-9), "{hit:?}");
        // Inside a wall: zero.
        assert_eq!(
            cast(&g, Point2::new(-0.98, 0.0), 0.0, 10.0, occupied),
            Some(0.0)
        );
    }

    #[test]
    fn thin_walls_are_not_skipped_at_any_angle() {
        let mut g = OccupancyGrid::new(100, 100, 0.05, Pose2::default(), Cell::Free);
        // A diagonal wall one cell thick, touching only at corners.
        for i in 0..100 {
            g.set(i, 99 - i, Cell::Occupied);
        }
        let p = Point2::new(0.6, 0.6);
        // Every ray between the axes meets the wall x + y = 5 inside the grid.
        for k in 0..=900 {
            let a = f64::from(k) * PI / 1800.0;
            let (s, c) = libm::sincos(a);
            let d = cast(&g, p, a, 20.0, occupied);
            let d = d.unwrap_or(f64::INFINITY);
            // The wall's cells lie between the lines x + y = 4.95 and x + y = 5.05 (corners).
            let q = Point2::new(p.x + d * c, p.y + d * s);
            assert!(q.x + q.y > 4.9 && q.x + q.y < 5.06, "angle {k}: {q:?}");
        }
    }

    #[test]
    fn rotated_origin() {
        let g = room();
        let rotated = OccupancyGrid::from_cells(
            g.width(),
            g.height(),
            g.resolution(),
            Pose2::new(0.0, 0.0, FRAC_PI_2),
            g.cells().to_vec(),
        )
        .unwrap();
        // The grid's x axis points along map +y: from grid point (1, 1)·… looking along map +y is
        // looking along grid +x.
        let inside = rotated.grid_to_world(Point2::new(40.0, 60.0));
        let d = cast(&rotated, inside, FRAC_PI_2, 30.0, occupied).unwrap();
        assert!((d - (199.0 - 40.0) * 0.05).abs() < 1e-9, "{d}");
    }
}
