//! What the laser sees of the store at one instant: the static map, the boxes and the people,
//! as a [`Scene`] the fake UTM-30LX scans.

use crate::world::boxes::BoxObstacle;
use crate::world::scene::Scene;
use crate::world::store::WallMap;
use shared::geometry::{Point2, Pose2};
use shared::raycast::{cast_to_surface, occupied};
use std::sync::Arc;

/// The UTM-30LX's guaranteed range (datasheet); farther surfaces give no return.
pub const MAX_RANGE_M: f64 = 30.0;

/// A person as the laser sees them at its mounting height (legs and torso): a circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub center: Point2,
    pub radius: f64,
}

impl Circle {
    /// Distance along the ray to the circle, `Some(0.0)` from inside.
    pub fn ray(&self, from: Point2, angle: f64) -> Option<f64> {
        let (s, c) = angle.sin_cos();
        let o = from - self.center;
        let b = o.x * c + o.y * s;
        let k = o.dot(o) - self.radius * self.radius;
        if k <= 0.0 {
            return Some(0.0);
        }
        let disc = b * b - k;
        if b >= 0.0 || disc < 0.0 {
            return None;
        }
        Some(-b - disc.sqrt())
    }
}

/// Free stretches shorter than this many cells are left to the grid walk: a jump costs about as
/// much as walking a few cells.
const MIN_JUMP_CELLS: f64 = 3.0;
/// Cells walked exactly before trying to jump again.
const WALK_CELLS: f64 = 8.0;

/// A snapshot cheap to make (the map is shared) and to hand to the laser fake.
#[derive(Debug, Clone)]
pub struct LidarScene {
    walls: Arc<WallMap>,
    laser: Pose2,
    boxes: Arc<[BoxObstacle]>,
    people: Vec<Circle>,
}

impl LidarScene {
    /// The laser at `laser` (map frame) looking at the map in `walls`, `boxes` and `people`.
    pub fn new(
        walls: Arc<WallMap>,
        laser: Pose2,
        boxes: Arc<[BoxObstacle]>,
        people: Vec<Circle>,
    ) -> Self {
        Self {
            walls,
            laser,
            boxes,
            people,
        }
    }

    pub fn laser_pose(&self) -> Pose2 {
        self.laser
    }
}

impl Scene for LidarScene {
    fn range(&self, angle_rad: f64) -> Option<f64> {
        let from = self.laser.position();
        let a = self.laser.theta + angle_rad;
        if !(a.is_finite() && from.x.is_finite() && from.y.is_finite()) {
            // No direction to look in (and the grid walk needs one to end).
            return None;
        }
        let objects = self
            .boxes
            .iter()
            .filter_map(|b| b.ray(from, a))
            .chain(self.people.iter().filter_map(|p| p.ray(from, a)))
            .filter(|t| *t <= MAX_RANGE_M)
            .reduce(f64::min);
        // The walk through the grid stops at the nearest object: shorter rays, less work.
        let limit = objects.unwrap_or(MAX_RANGE_M);
        self.map_range(from, a, limit).or(objects)
    }
}

impl LidarScene {
    /// The first wall surface (the middle of an occupied cell) along the ray within `limit`. The stretch of the ray the
    /// distance field proves free is jumped (sphere tracing); the rest is walked cell by cell by
    /// `shared::raycast::cast_to_surface`, a few cells at a time so that a beam grazing a shelf face can
    /// jump again once it is clear. Outside the grid nothing is occupied: the ray is clipped to
    /// the grid's rectangle first.
    fn map_range(&self, from: Point2, angle: f64, limit: f64) -> Option<f64> {
        let walls = &self.walls;
        let grid = walls.grid();
        let res = grid.resolution();
        let g0 = walls.to_grid(from);
        let d = walls.grid_direction(angle);
        let (t_in, t_out) = clip(g0, d, grid.width() as f64, grid.height() as f64)?;
        // In cells from here on.
        let limit = (limit / res).min(t_out);
        let step = {
            let (s, c) = angle.sin_cos();
            Point2::new(c, s) * res
        };
        let mut done = t_in;
        loop {
            loop {
                let r = walls.free_radius_cells(g0 + d * done);
                if r < MIN_JUMP_CELLS || done >= limit {
                    break;
                }
                done += r;
            }
            if done >= limit {
                return None;
            }
            let last = limit - done <= WALK_CELLS;
            let chunk = if last { limit - done } else { WALK_CELLS };
            let start = from + step * done;
            if let Some(hit) = cast_to_surface(grid, start, angle, chunk * res, occupied) {
                return Some(done * res + hit);
            }
            if last {
                return None;
            }
            done += chunk;
        }
    }
}

/// The ray parameters (cells) between which the ray `g0 + t·d`, t ≥ 0, is inside the grid
/// rectangle [0, w] × [0, h], or `None` when it never is.
fn clip(g0: Point2, d: Point2, w: f64, h: f64) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for (pos, dir, size) in [(g0.x, d.x, w), (g0.y, d.y, h)] {
        if dir.abs() < 1e-15 {
            if pos < 0.0 || pos > size {
                return None;
            }
        } else {
            let (a, b) = ((0.0 - pos) / dir, (size - pos) / dir);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn ray_meets_a_circle_from_outside_and_inside() {
        let c = Circle {
            center: Point2::new(3.0, 0.0),
            radius: 0.25,
        };
        let o = Point2::new(0.0, 0.0);
        assert!((c.ray(o, 0.0).unwrap() - 2.75).abs() < 1e-12);
        // Tangent at y = 0.25 is missed just above, hit just below.
        assert_eq!(c.ray(Point2::new(0.0, 0.2501), 0.0), None);
        assert!(c.ray(Point2::new(0.0, 0.2499), 0.0).is_some());
        // Pointing away.
        assert_eq!(c.ray(o, FRAC_PI_2 * 2.0), None);
        assert_eq!(c.ray(Point2::new(3.1, 0.0), 1.0), Some(0.0));
    }

    #[test]
    fn beams_from_off_the_grid_and_bad_angles() {
        let mut g = shared::map::OccupancyGrid::new(
            100,
            40,
            0.05,
            Pose2::new(1.0, 1.0, 0.0),
            shared::map::Cell::Free,
        );
        for cy in 0..40 {
            g.set(99, cy, shared::map::Cell::Occupied);
        }
        let walls = Arc::new(WallMap::new(Arc::new(g)));
        let scene = |p: Pose2| LidarScene::new(Arc::clone(&walls), p, Arc::from([]), Vec::new());
        // From 2 m left of the grid: the wall's surface, the middle of its cells, at
        // x = 1 + 99.5 · 0.05.
        let outside = scene(Pose2::new(-1.0, 2.0, 0.0));
        let d = outside.range(0.0).unwrap();
        assert!((d - 6.975).abs() < 1e-9, "{d}");
        assert_eq!(outside.range(FRAC_PI_2), None);
        assert_eq!(outside.range(f64::NAN), None);
        // Past the wall, looking on: nothing.
        assert_eq!(scene(Pose2::new(7.0, 2.0, 0.0)).range(0.0), None);
        assert_eq!(scene(Pose2::new(f64::INFINITY, 2.0, 0.0)).range(0.0), None);
    }
}
