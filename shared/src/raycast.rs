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
    let Some(mut walk) = Walk::outside(grid, from, angle, max_range, &blocks) else {
        return Some(0.0);
    };
    walk.find(|c| blocks(c.cell)).map(|c| c.enter * walk.res)
}

/// How far past the boundary a ray is followed to the middle of a wall: incidences shallower
/// than about 14° stop short of it rather than walk along the wall.
const MAX_DEPTH_CELLS: f64 = 2.0;

/// Like [`cast`], but to the surface a map built from laser hits stands for: a cell is marked
/// occupied where hits landed in it, so a wall's surface runs through the middle of its cells,
/// not along their edges. The ray meets it half a cell past the boundary it entered by (across
/// that boundary), unless it leaves the blocking cells before (a corner). A simulated laser
/// that stopped at cell edges put every return half a cell short, and a filter scoring
/// endpoints against cell centres then pulled its estimate toward the walls it looked at
/// (measured: the estimate 1–2 cm ahead of the forward-looking robot).
pub fn cast_to_surface(
    grid: &OccupancyGrid,
    from: Point2,
    angle: f64,
    max_range: f64,
    blocks: impl Fn(Cell) -> bool,
) -> Option<f64> {
    let Some(mut walk) = Walk::outside(grid, from, angle, max_range, &blocks) else {
        return Some(0.0);
    };
    let hit = walk.find(|c| blocks(c.cell))?;
    let surface = hit.enter + (0.5 * hit.across).min(MAX_DEPTH_CELLS);
    // Cells the ray enters before reaching the surface: leaving the wall ends it there.
    let mut end = surface;
    for c in walk.by_ref() {
        if c.enter >= surface {
            break;
        }
        if !blocks(c.cell) {
            end = c.enter;
            break;
        }
    }
    Some(end * walk.res)
}

/// One cell a ray enters: its value, the ray parameter (cells) where it enters, and how much
/// the ray parameter grows per cell across the boundary it entered by.
struct Entered {
    cell: Cell,
    enter: f64,
    across: f64,
}

/// The cells a ray crosses after its first, in order, up to the range or the grid's extent.
struct Walk<'a> {
    grid: &'a OccupancyGrid,
    res: f64,
    cx: i64,
    cy: i64,
    step_x: i64,
    step_y: i64,
    t_x: f64,
    t_y: f64,
    dt_x: f64,
    dt_y: f64,
    limit: f64,
}

impl<'a> Walk<'a> {
    fn new(grid: &'a OccupancyGrid, from: Point2, angle: f64, max_range: f64) -> Self {
        let res = grid.resolution();
        let g = grid.world_to_grid(from);
        // Direction in grid coordinates: the origin's yaw rotates the map frame into the grid.
        let a = angle - grid.origin().theta;
        let (dy, dx) = libm::sincos(a);
        let (cx, cy) = (libm::floor(g.x) as i64, libm::floor(g.y) as i64);
        // Ray parameter (in cells) at which the next vertical / horizontal cell boundary is
        // crossed, and how much it grows per cell.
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
        let (t_x, dt_x) = boundary(g.x, cx, dx);
        let (t_y, dt_y) = boundary(g.y, cy, dy);
        // Leaving the grid on the far side of every cell still unknown: bound the walk by what
        // can matter, the range or the grid's extent.
        let cells_limit = (grid.width() + grid.height()) as f64 + 2.0;
        Self {
            grid,
            res,
            cx,
            cy,
            step_x: if dx > 0.0 { 1 } else { -1 },
            step_y: if dy > 0.0 { 1 } else { -1 },
            t_x,
            t_y,
            dt_x,
            dt_y,
            limit: (max_range / res).min(cells_limit * 2.0),
        }
    }

    /// The walk from `from`, or `None` when it starts inside a blocking cell.
    fn outside(
        grid: &'a OccupancyGrid,
        from: Point2,
        angle: f64,
        max_range: f64,
        blocks: impl Fn(Cell) -> bool,
    ) -> Option<Self> {
        let walk = Self::new(grid, from, angle, max_range);
        (!blocks(grid.get(walk.cx, walk.cy))).then_some(walk)
    }
}

impl Iterator for Walk<'_> {
    type Item = Entered;

    fn next(&mut self) -> Option<Entered> {
        let (enter, across) = if self.t_x < self.t_y {
            self.cx += self.step_x;
            let t = self.t_x;
            self.t_x += self.dt_x;
            (t, self.dt_x)
        } else {
            self.cy += self.step_y;
            let t = self.t_y;
            self.t_y += self.dt_y;
            (t, self.dt_y)
        };
        (enter <= self.limit).then(|| Entered {
            cell: self.grid.get(self.cx, self.cy),
            enter,
            across,
        })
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
    fn surfaces_run_through_the_middle_of_wall_cells() {
        let g = room();
        let p = Point2::new(1.0, 1.0);
        let d = |a: f64| cast_to_surface(&g, p, a, 30.0, occupied).unwrap_or(f64::NAN);
        // Wall cells' middles: x = -0.975 and 8.975, y = -1.975 and 3.975.
        assert!((d(0.0) - 7.975).abs() < 1e-9, "{}", d(0.0));
        assert!((d(PI) - 1.975).abs() < 1e-9);
        assert!((d(FRAC_PI_2) - 2.975).abs() < 1e-9);
        // 30° up from (1.01, 1.0): meets y = 3.975, half a cell into the top wall.
        let q = Point2::new(1.01, 1.0);
        let a = PI / 6.0;
        let t = cast_to_surface(&g, q, a, 30.0, occupied).unwrap_or(f64::NAN);
        assert!((q.y + t * a.sin() - 3.975).abs() < 1e-9, "{t}");
        // A grazing ray is followed at most two cells into the wall.
        let graze = 0.01;
        let from = Point2::new(1.0, 3.94);
        let t = cast_to_surface(&g, from, graze, 30.0, occupied).unwrap_or(f64::NAN);
        let edge = cast(&g, from, graze, 30.0, occupied).unwrap_or(f64::NAN);
        assert!((t - edge - 0.1).abs() < 1e-9, "{t} vs {edge}");
        // Through the corner of a lone cell: out of it before its middle, so stopped there.
        let mut lone = OccupancyGrid::new(20, 20, 0.05, Pose2::default(), Cell::Free);
        lone.set(10, 10, Cell::Occupied);
        let from = Point2::new(0.45, 0.53);
        let t = cast_to_surface(&lone, from, 0.3, 30.0, occupied).unwrap_or(f64::NAN);
        let y = from.y + t * 0.3f64.sin();
        assert!(
            (y - 0.55).abs() < 1e-9,
            "left through the top at y = 0.55, got {y}"
        );
        // Inside a wall: still zero.
        assert_eq!(
            cast_to_surface(&g, Point2::new(-0.98, 0.0), 0.0, 10.0, occupied),
            Some(0.0)
        );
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
