//! The simulated store: the static map, the robot's body, the boxes on its route and the people
//! walking about, with the bookkeeping of how close the robot came to anything and when it hit
//! something.
//!
//! The body cannot drive into things: a step that would push the footprint into an obstacle
//! ends where it first touches (the wheels keep turning, so the encoders run on while the robot
//! stands, as a stalled robot's do). People are moved by their own simulation and copied in with
//! [`World::set_people`] before each step.

use crate::world::body::{Body, BodyError, SlipParams, TrueWheels};
use crate::world::boxes::{place_boxes, BadBoxParams, BoxObstacle, BoxParams};
use crate::world::lidar::{Circle, LidarScene};
use image::{GrayImage, Luma};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use robot::plan::clearance::Clearance;
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::tour::Tour;
use std::sync::Arc;

/// Below this forward speed the robot counts as standing: a contact that starts then was made
/// by whatever moved into it.
const MOVING_MPS: f64 = 0.01;
/// Map distances up to this are exact (distance to the nearest occupied cell's square); beyond
/// it they are the distance transform's, good to about 0.7 cell.
const EXACT_WITHIN_M: f64 = 1.5;
/// Bisection steps for the point of first contact within a step: 2^-24 of a step.
/// Rounding slack in the contact test: far below anything a wheel step moves.
const CONTACT_SLACK_M: f64 = 1e-9;
const CONTACT_BISECTIONS: usize = 24;

/// Everything the world can be told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldParams {
    /// Seeds the slip (stream 0) and the box placement (stream 1).
    pub seed: u64,
    /// Boxes to place; their `robot_radius_m` is replaced by the footprint radius.
    pub boxes: BoxParams,
    pub wheels: TrueWheels,
    pub slip: SlipParams,
    /// Laser pose in the robot's base frame.
    pub laser_mount: Pose2,
    /// The robot's footprint: a circle centred on the base frame's origin.
    pub footprint_radius_m: f64,
}

impl Default for WorldParams {
    fn default() -> Self {
        Self {
            seed: 0,
            boxes: BoxParams::default(),
            wheels: TrueWheels::default(),
            slip: SlipParams::default(),
            laser_mount: Pose2::new(0.20, 0.0, 0.0),
            footprint_radius_m: 0.30,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error(
        "the start pose ({x:.2}, {y:.2}) leaves the robot (radius {radius} m) {clearance:.3} m \
         from the nearest obstacle: it must start clear of everything"
    )]
    StartInCollision {
        x: f64,
        y: f64,
        radius: f64,
        clearance: f64,
    },
    #[error("bad `{name}`: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error(transparent)]
    Body(#[from] BodyError),
    #[error(transparent)]
    Boxes(#[from] BadBoxParams),
}

/// What the robot is closest to or touching.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Obstacle {
    /// An occupied map cell: wall, shelf, pillar.
    Map,
    /// Index into [`World::boxes`].
    Box(usize),
    /// Index into the last [`World::set_people`] list.
    Person(usize),
}

/// A contact the robot drove into.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    pub time_s: f64,
    /// Where the robot stood.
    pub robot: Pose2,
    /// The touched point of the obstacle (or the robot's centre when not known).
    pub point: Point2,
    pub with: Obstacle,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Nearest {
    /// Footprint to obstacle; ≤ 0 is contact.
    clearance_m: f64,
    obstacle: Option<Obstacle>,
    point: Option<Point2>,
}

/// The simulated store.
pub struct World {
    walls: Arc<WallMap>,
    body: Body,
    boxes: Arc<[BoxObstacle]>,
    boxes_requested: usize,
    people: Vec<Circle>,
    laser_mount: Pose2,
    radius: f64,
    time_s: f64,
    nearest: Nearest,
    min_clearance_m: f64,
    collisions: Vec<Collision>,
    /// Whether the wheels drove the robot forwards or backwards in the last step.
    moving: bool,
}

impl World {
    /// A store with `map`, boxes on `tour`'s route and the robot at `start`.
    pub fn new(
        map: Arc<OccupancyGrid>,
        tour: &Tour,
        start: Pose2,
        params: WorldParams,
    ) -> Result<Self, WorldError> {
        let r = params.footprint_radius_m;
        if !(r.is_finite() && r > 0.0) {
            return Err(WorldError::BadParameter {
                name: "footprint_radius_m",
                msg: format!("{r} is not a positive number of metres"),
            });
        }
        let m = params.laser_mount;
        if ![m.x, m.y, m.theta, start.x, start.y, start.theta]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(WorldError::BadParameter {
                name: "laser_mount/start",
                msg: format!("poses must be finite: {m:?}, {start:?}"),
            });
        }
        let body = Body::new(start, params.wheels, params.slip, params.seed)?;
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        rng.set_stream(1);
        let box_params = BoxParams {
            robot_radius_m: r,
            ..params.boxes
        };
        let placement = place_boxes(
            &map,
            &Clearance::new(&map),
            tour,
            start.position(),
            &box_params,
            &mut rng,
        )?;
        let mut world = Self {
            walls: Arc::new(WallMap::new(map)),
            body,
            boxes: placement.boxes.into(),
            boxes_requested: placement.requested,
            people: Vec::new(),
            laser_mount: params.laser_mount,
            radius: r,
            time_s: 0.0,
            nearest: Nearest {
                clearance_m: f64::INFINITY,
                obstacle: None,
                point: None,
            },
            min_clearance_m: f64::INFINITY,
            collisions: Vec::new(),
            moving: false,
        };
        world.nearest = world.nearest_at(start);
        if world.nearest.clearance_m <= 0.0 {
            return Err(WorldError::StartInCollision {
                x: start.x,
                y: start.y,
                radius: r,
                clearance: world.nearest.clearance_m,
            });
        }
        world.min_clearance_m = world.nearest.clearance_m;
        Ok(world)
    }

    /// Replaces the people (centre, radius). Entries that are not finite circles are left out.
    /// Someone stepping into the robot while it stands makes a contact but not a collision;
    /// into the robot while it drives, a collision.
    pub fn set_people(&mut self, people: &[(Point2, f64)]) {
        self.people = people
            .iter()
            .filter(|(c, r)| c.x.is_finite() && c.y.is_finite() && r.is_finite() && *r > 0.0)
            .map(|&(center, radius)| Circle { center, radius })
            .collect();
        self.settle();
    }

    /// Advances `dt` seconds with the wheels at `wheel_pps` (left, right; encoder pulses per
    /// second, as the motor fake reports them).
    pub fn step(&mut self, dt: f64, wheel_pps: [f64; 2]) -> Result<(), WorldError> {
        let arc = self.body.plan(dt, wheel_pps)?;
        let now = self.nearest_at(arc.start).clearance_m;
        let end = self.nearest_at(arc.pose_at(1.0)).clearance_m;
        if end >= 0.0 || end >= now - CONTACT_SLACK_M {
            // Moving no deeper (within rounding) is free.
            self.body.follow(&arc, 1.0);
        } else if now > 0.0 {
            // Free now, into something by the end: stop where the footprint first touches.
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..CONTACT_BISECTIONS {
                let mid = 0.5 * (lo + hi);
                if self.nearest_at(arc.pose_at(mid)).clearance_m >= 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            self.body.follow(&arc, hi);
        } else {
            // Already touching and pushing further in: the wheels scrub, the robot turns on
            // the spot if they ask it to but goes no deeper (freezing it whole left a robot
            // whose turn carried a trace of forward speed stuck against a box for good).
            self.body.turn_only(&arc);
        }
        self.time_s += dt;
        self.moving = arc.twist.v_mps.abs() >= MOVING_MPS;
        self.settle();
        Ok(())
    }

    /// Updates the nearest obstacle and counts a contact that started while the robot drove.
    fn settle(&mut self) {
        let was_touching = self.nearest.clearance_m <= 0.0;
        let pose = self.body.pose();
        self.nearest = self.nearest_at(pose);
        self.min_clearance_m = self.min_clearance_m.min(self.nearest.clearance_m);
        if let (true, false, true, Some(with)) = (
            self.nearest.clearance_m <= 0.0,
            was_touching,
            self.moving,
            self.nearest.obstacle,
        ) {
            self.collisions.push(Collision {
                time_s: self.time_s,
                robot: pose,
                point: self.nearest.point.unwrap_or(pose.position()),
                with,
            });
        }
    }

    fn nearest_at(&self, pose: Pose2) -> Nearest {
        let p = pose.position();
        let (d, point) = self.walls.nearest(p);
        let mut best = Nearest {
            clearance_m: d - self.radius,
            obstacle: d.is_finite().then_some(Obstacle::Map),
            point,
        };
        let mut consider = |d: f64, what: Obstacle, at: Point2| {
            if d - self.radius < best.clearance_m {
                best = Nearest {
                    clearance_m: d - self.radius,
                    obstacle: Some(what),
                    point: Some(at),
                };
            }
        };
        for (k, b) in self.boxes.iter().enumerate() {
            let (d, at) = b.distance(p);
            consider(d, Obstacle::Box(k), at);
        }
        for (k, c) in self.people.iter().enumerate() {
            let off = p - c.center;
            let at = c.center + off.normalized() * c.radius;
            consider(off.norm() - c.radius, Obstacle::Person(k), at);
        }
        best
    }

    pub fn robot_pose(&self) -> Pose2 {
        self.body.pose()
    }

    /// The laser's pose in the map frame.
    pub fn laser_pose(&self) -> Pose2 {
        self.body.pose().compose(self.laser_mount)
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The body, for its twist, distance driven and slip.
    pub fn body(&self) -> &Body {
        &self.body
    }

    pub fn map(&self) -> &Arc<OccupancyGrid> {
        self.walls.grid()
    }

    /// The map with its distance field, for scenes made outside the world.
    pub fn walls(&self) -> &Arc<WallMap> {
        &self.walls
    }

    pub fn boxes(&self) -> &[BoxObstacle] {
        &self.boxes
    }

    /// Boxes asked for; more than [`World::boxes`] holds when the route had too few spots.
    pub fn boxes_requested(&self) -> usize {
        self.boxes_requested
    }

    pub fn footprint_radius_m(&self) -> f64 {
        self.radius
    }

    /// What the laser sees now.
    pub fn scene(&self) -> LidarScene {
        LidarScene::new(
            Arc::clone(&self.walls),
            self.laser_pose(),
            Arc::clone(&self.boxes),
            self.people.clone(),
        )
    }

    /// Distance from the footprint to the nearest occupied cell, box or person; ≤ 0 is contact.
    pub fn clearance_m(&self) -> f64 {
        self.nearest.clearance_m
    }

    /// The obstacle [`World::clearance_m`] is measured to (`None` in an empty world).
    pub fn nearest_obstacle(&self) -> Option<Obstacle> {
        self.nearest.obstacle
    }

    /// What the robot touches now.
    pub fn contact(&self) -> Option<Obstacle> {
        self.nearest
            .obstacle
            .filter(|_| self.nearest.clearance_m <= 0.0)
    }

    pub fn min_clearance_m(&self) -> f64 {
        self.min_clearance_m
    }

    /// Contacts the robot drove into (each counted once, when it starts).
    pub fn collisions(&self) -> usize {
        self.collisions.len()
    }

    pub fn collision_log(&self) -> &[Collision] {
        &self.collisions
    }

    pub fn last_collision(&self) -> Option<&Collision> {
        self.collisions.last()
    }
}

/// The static map and, for every cell, the distance to the nearest occupied cell (a Euclidean
/// distance transform): the footprint's clearance and the laser's free stretches come from it.
/// Unknown cells are not solid: they are space the mapping laser never saw.
#[derive(Debug)]
pub struct WallMap {
    grid: Arc<OccupancyGrid>,
    /// Cell centre to nearest occupied cell centre, in cells; infinite with no occupied cell.
    centre: Vec<f32>,
    /// Whole cells around each cell's every point free of occupied cells (saturating at 255):
    /// small, so the laser's jumps stay in cache.
    free: Vec<u8>,
    /// The grid's origin rotation and scale, precomputed: lookups are the laser's inner loop.
    cos: f64,
    sin: f64,
    per_m: f64,
}

impl WallMap {
    pub fn new(grid: Arc<OccupancyGrid>) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let any = grid.cells().contains(&Cell::Occupied);
        let centre = if any {
            let mut solid = GrayImage::new(w as u32, h as u32);
            for (i, c) in grid.cells().iter().enumerate() {
                if *c == Cell::Occupied {
                    solid.put_pixel((i % w) as u32, (i / w) as u32, Luma([255]));
                }
            }
            let sq = imageproc::distance_transform::euclidean_squared_distance_transform(&solid);
            sq.pixels().map(|p| p.0[0].sqrt() as f32).collect()
        } else {
            vec![f32::INFINITY; w * h]
        };
        let (sin, cos) = grid.origin().theta.sin_cos();
        let per_m = 1.0 / grid.resolution();
        // A point is within √½ of its cell's centre, the nearest occupied square within √½ of
        // that square's centre.
        let free = centre
            .iter()
            .map(|e| (f64::from(*e) - std::f64::consts::SQRT_2).clamp(0.0, 255.0) as u8)
            .collect();
        Self {
            grid,
            centre,
            free,
            cos,
            sin,
            per_m,
        }
    }

    /// Map point to continuous grid coordinates (cells), as `OccupancyGrid::world_to_grid`.
    pub(crate) fn to_grid(&self, p: Point2) -> Point2 {
        let o = self.grid.origin();
        let (dx, dy) = (p.x - o.x, p.y - o.y);
        Point2::new(
            (self.cos * dx + self.sin * dy) * self.per_m,
            (-self.sin * dx + self.cos * dy) * self.per_m,
        )
    }

    /// Map direction `angle` in grid coordinates (a unit vector).
    pub(crate) fn grid_direction(&self, angle: f64) -> Point2 {
        let (s, c) = (angle - self.grid.origin().theta).sin_cos();
        Point2::new(c, s)
    }

    pub fn grid(&self) -> &Arc<OccupancyGrid> {
        &self.grid
    }

    /// Metres from `p` to the nearest occupied cell: exact within [`EXACT_WITHIN_M`], the
    /// transform's estimate (good to about 0.7 cell) beyond.
    pub fn distance(&self, p: Point2) -> f64 {
        self.nearest(p).0
    }

    /// The cell holding `p` (clamped to the grid), the distance of `p` from its centre and that
    /// centre's transform value, both in cells.
    fn lookup(&self, p: Point2) -> Option<(i64, i64, Point2, f64, f64)> {
        let (w, h) = (self.grid.width(), self.grid.height());
        if w == 0 || h == 0 {
            return None;
        }
        let g = self.to_grid(p);
        let cx = (g.x.floor() as i64).clamp(0, w as i64 - 1);
        let cy = (g.y.floor() as i64).clamp(0, h as i64 - 1);
        let off = Point2::new(cx as f64 + 0.5, cy as f64 + 0.5).dist(g);
        let e = f64::from(self.centre[cy as usize * w + cx as usize]);
        Some((cx, cy, g, off, e))
    }

    /// A radius (cells) around grid point `g` with no occupied cell in it; zero off the grid.
    pub(crate) fn free_radius_cells(&self, g: Point2) -> f64 {
        let (w, h) = (self.grid.width(), self.grid.height());
        if !(g.x >= 0.0 && g.y >= 0.0 && g.x < w as f64 && g.y < h as f64) {
            // Off the grid the transform says nothing about the way back onto it.
            return 0.0;
        }
        f64::from(self.free[g.y as usize * w + g.x as usize])
    }

    /// Metres from `p` to the nearest wall surface and the point touched there (`None` beyond
    /// [`EXACT_WITHIN_M`], where the distance is the transform's estimate). Surfaces run through
    /// the middles of occupied cells, where the laser sees them (`raycast::cast_to_surface`):
    /// the footprint touches a wall where the robot's laser says it is.
    fn nearest(&self, p: Point2) -> (f64, Option<Point2>) {
        let Some((cx, cy, g, off, e)) = self.lookup(p) else {
            return (f64::INFINITY, None);
        };
        if !e.is_finite() {
            return (f64::INFINITY, None);
        }
        let res = self.grid.resolution();
        if (e - off) * res > EXACT_WITHIN_M {
            return (e * res, None);
        }
        // Any cell nearer to `p` than the one nearest the centre of p's cell lies within this
        // many cells of that centre.
        let reach = (e + 2.0 * off + 0.75).ceil() as i64;
        let (w, h) = (self.grid.width() as i64, self.grid.height() as i64);
        let (x0, x1) = ((cx - reach).max(0), (cx + reach).min(w - 1));
        let (y0, y1) = ((cy - reach).max(0), (cy + reach).min(h - 1));
        let cells = self.grid.cells();
        let mut best = (f64::INFINITY, g);
        for oy in y0..=y1 {
            let dy = (oy as f64 + 0.5 - g.y).abs();
            if dy >= best.0 {
                continue;
            }
            let row = &cells[(oy * w) as usize..((oy + 1) * w) as usize];
            for ox in x0..=x1 {
                if row[ox as usize] != Cell::Occupied {
                    continue;
                }
                let near = Point2::new(ox as f64 + 0.5, oy as f64 + 0.5);
                let d = near.dist(g);
                if d < best.0 {
                    best = (d, near);
                }
            }
        }
        (best.0 * res, Some(self.grid.grid_to_world(best.1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_distance_is_exact_near_and_close_far_and_free_radius_is_safe() {
        let mut g = OccupancyGrid::new(200, 60, 0.05, Pose2::new(-1.0, 0.5, 0.0), Cell::Free);
        for cy in 0..60 {
            g.set(0, cy, Cell::Occupied);
        }
        g.set(50, 30, Cell::Unknown);
        let g = Arc::new(g);
        let w = WallMap::new(Arc::clone(&g));
        // The wall's cells span x ∈ [-1.0, -0.95]; its surface is their middle, x = -0.975.
        for x in [-0.9, -0.5, 0.13, 0.4] {
            let (d, at) = w.nearest(Point2::new(x, 2.025));
            assert!((d - (x + 0.975)).abs() < 1e-9, "{x}: {d}");
            let at = at.unwrap();
            assert!((at.x + 0.975).abs() < 1e-9 && (at.y - 2.025).abs() < 1e-9);
        }
        let (far, at) = w.nearest(Point2::new(7.0, 2.0));
        assert!(at.is_none() && (far - 7.975).abs() < 0.05, "{far}");
        // Off the grid's left edge, measured to the same surface.
        let (out, _) = w.nearest(Point2::new(-1.5, 2.025));
        assert!((out - 0.525).abs() < 1e-9, "{out}");
        // Free around p: nothing occupied within the radius, something just beyond it.
        let free = |w: &WallMap, p: Point2| w.free_radius_cells(w.to_grid(p)) * 0.05;
        for x in [-0.5, 0.3, 2.0, 7.0] {
            let r = free(&w, Point2::new(x, 2.0));
            assert!(r <= x + 0.95 && r > x + 0.95 - 0.12, "{x}: {r}");
        }
        assert_eq!(free(&w, Point2::new(-1.5, 2.0)), 0.0);
        let empty = OccupancyGrid::new(10, 10, 0.05, Pose2::default(), Cell::Free);
        let e = WallMap::new(Arc::new(empty));
        assert_eq!(e.distance(Point2::new(0.2, 0.2)), f64::INFINITY);
        assert!(free(&e, Point2::new(0.2, 0.2)) >= 255.0 * 0.05);
    }
}
