//! Movable objects: boxes of about one square foot left on the robot's route (the paper's
//! "movable object", section III-A), which the map does not show and the robot has to drive
//! around.

use rand::seq::SliceRandom;
use rand::Rng;
use robot::plan::clearance::Clearance;
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::tour::Tour;

/// A box on the floor: a rectangle of `size` (length along its yaw, width across) centred at
/// `center`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxObstacle {
    pub center: Point2,
    pub yaw: f64,
    pub size: [f64; 2],
}

impl BoxObstacle {
    fn frame(&self) -> Pose2 {
        Pose2::new(self.center.x, self.center.y, self.yaw)
    }

    /// Corners counter-clockwise, in the map frame.
    pub fn corners(&self) -> [Point2; 4] {
        let (hx, hy) = (0.5 * self.size[0], 0.5 * self.size[1]);
        let f = self.frame();
        [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            .map(|(x, y)| f.transform_point(Point2::new(x, y)))
    }

    /// Signed distance from `p` to the box's outline (negative inside) and the nearest point of
    /// the outline.
    pub fn distance(&self, p: Point2) -> (f64, Point2) {
        let f = self.frame();
        let q = f.inverse().transform_point(p);
        let (hx, hy) = (0.5 * self.size[0], 0.5 * self.size[1]);
        let (ex, ey) = (q.x.abs() - hx, q.y.abs() - hy);
        if ex > 0.0 || ey > 0.0 {
            let near = Point2::new(q.x.clamp(-hx, hx), q.y.clamp(-hy, hy));
            (
                Point2::new(ex.max(0.0), ey.max(0.0)).norm(),
                f.transform_point(near),
            )
        } else {
            // Inside: the nearer pair of sides.
            let near = if ex > ey {
                Point2::new(hx.copysign(q.x), q.y)
            } else {
                Point2::new(q.x, hy.copysign(q.y))
            };
            (ex.max(ey), f.transform_point(near))
        }
    }

    /// Distance along the ray from `from` in map direction `angle` to the box, `Some(0.0)` when
    /// `from` is inside (slab test in the box frame).
    pub fn ray(&self, from: Point2, angle: f64) -> Option<f64> {
        let f = self.frame();
        let o = f.inverse().transform_point(from);
        let (s, c) = (angle - self.yaw).sin_cos();
        let half = [0.5 * self.size[0], 0.5 * self.size[1]];
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for (pos, dir, h) in [(o.x, c, half[0]), (o.y, s, half[1])] {
            if dir.abs() < 1e-15 {
                if pos.abs() > h {
                    return None;
                }
            } else {
                let (a, b) = ((-h - pos) / dir, (h - pos) / dir);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        (t0 <= t1).then_some(t0)
    }

    /// Half the box's extent along the unit direction `u`.
    fn half_extent(&self, u: Point2) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let along = (u.x * c + u.y * s).abs();
        let across = (-u.x * s + u.y * c).abs();
        0.5 * (self.size[0] * along + self.size[1] * across)
    }
}

/// Where boxes may go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxParams {
    pub count: usize,
    /// Side lengths are drawn uniformly from this range, each side on its own.
    pub size_range_m: (f64, f64),
    /// The robot that has to get past.
    pub robot_radius_m: f64,
    /// Kept between the robot and both the box and the map while it gets past.
    pub margin_m: f64,
    /// No box this close (centre to centre) to the dock, the start or another box.
    pub spacing_m: f64,
    /// Distance between candidate spots along the route.
    pub candidate_step_m: f64,
}

impl Default for BoxParams {
    /// One square foot is 0.305 m a side; sizes around it.
    fn default() -> Self {
        Self {
            count: 3,
            size_range_m: (0.25, 0.40),
            robot_radius_m: 0.30,
            margin_m: 0.10,
            spacing_m: 2.0,
            candidate_step_m: 0.20,
        }
    }
}

impl BoxParams {
    fn is_valid(&self) -> bool {
        let (lo, hi) = self.size_range_m;
        [
            lo,
            hi,
            self.robot_radius_m,
            self.margin_m,
            self.spacing_m,
            self.candidate_step_m,
        ]
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0)
            && lo > 0.0
            && lo <= hi
            && self.candidate_step_m > 0.0
    }
}

/// The boxes placed and how many were asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxPlacement {
    pub boxes: Vec<BoxObstacle>,
    pub requested: usize,
}

impl BoxPlacement {
    /// Boxes asked for that found no spot the robot could still get past.
    pub fn missing(&self) -> usize {
        self.requested.saturating_sub(self.boxes.len())
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("box parameters out of range (finite, non-negative, 0 < smallest size ≤ largest): {0:?}")]
pub struct BadBoxParams(pub BoxParams);

/// Places `params.count` boxes at random spots on the tour's route (its waypoint polyline),
/// each centred on the route with a random size and yaw, keeping only spots where the robot can
/// still get past on at least one side. Every spot along the route is tried (in random order)
/// before giving up, so a shortfall means no spot was left.
pub fn place_boxes(
    grid: &OccupancyGrid,
    clearance: &Clearance,
    tour: &Tour,
    start: Point2,
    params: &BoxParams,
    rng: &mut impl Rng,
) -> Result<BoxPlacement, BadBoxParams> {
    if !params.is_valid() {
        return Err(BadBoxParams(*params));
    }
    let route: Vec<Point2> = tour
        .waypoints
        .iter()
        .map(|w| Point2::new(w.x, w.y))
        .collect();
    let mut spots = spots_along(&route, params.candidate_step_m);
    spots.shuffle(rng);
    let keep_away = [tour.dock.position(), start];
    let mut boxes: Vec<BoxObstacle> = Vec::new();
    for (at, dir) in spots {
        if boxes.len() >= params.count {
            break;
        }
        let (lo, hi) = params.size_range_m;
        let candidate = BoxObstacle {
            center: at,
            yaw: rng.random_range(0.0..std::f64::consts::PI),
            size: [rng.random_range(lo..=hi), rng.random_range(lo..=hi)],
        };
        let crowded = keep_away
            .iter()
            .chain(boxes.iter().map(|b| &b.center))
            .any(|p| p.dist(at) < params.spacing_m);
        if crowded || !on_free_floor(grid, &candidate) {
            continue;
        }
        if [1.0, -1.0]
            .iter()
            .any(|&side| passable(grid, clearance, &candidate, dir, side, &boxes, params))
        {
            boxes.push(candidate);
        }
    }
    Ok(BoxPlacement {
        boxes,
        requested: params.count,
    })
}

/// Points every `step` metres along a polyline with the unit direction of travel there.
fn spots_along(route: &[Point2], step: f64) -> Vec<(Point2, Point2)> {
    let mut out = Vec::new();
    let mut carry = 0.0;
    for w in route.windows(2) {
        let len = w[0].dist(w[1]);
        if len <= 0.0 {
            continue;
        }
        let dir = (w[1] - w[0]).normalized();
        let mut s = carry;
        while s < len {
            out.push((w[0].lerp(w[1], s / len), dir));
            s += step;
        }
        carry = s - len;
    }
    out
}

/// Whether every map cell under the box is free (none occupied, none unknown).
fn on_free_floor(grid: &OccupancyGrid, b: &BoxObstacle) -> bool {
    let h = 0.5 * grid.resolution();
    let n = [
        (b.size[0] / h).ceil() as usize,
        (b.size[1] / h).ceil() as usize,
    ];
    let f = b.frame();
    (0..=n[0]).all(|i| {
        (0..=n[1]).all(|j| {
            let local = Point2::new(
                b.size[0] * (i as f64 / n[0] as f64 - 0.5),
                b.size[1] * (j as f64 / n[1] as f64 - 0.5),
            );
            let (cx, cy) = grid.world_to_cell(f.transform_point(local));
            grid.get(cx, cy) == Cell::Free
        })
    })
}

/// Whether the robot can drive round the box on `side` (+1 left of `dir`, −1 right): off the
/// route before the box, along it at a distance, and back on after it, keeping
/// `radius + margin` from the map (the planner's clearance field), this box and the others.
fn passable(
    grid: &OccupancyGrid,
    clearance: &Clearance,
    b: &BoxObstacle,
    dir: Point2,
    side: f64,
    others: &[BoxObstacle],
    p: &BoxParams,
) -> bool {
    let need = p.robot_radius_m + p.margin_m;
    let normal = dir.perp() * side;
    let along = b.half_extent(dir) + need;
    let off = b.half_extent(normal) + need;
    let before = b.center - dir * along;
    let after = b.center + dir * along;
    let detour = [before, before + normal * off, after + normal * off, after];
    let step = 0.5 * grid.resolution();
    detour.windows(2).all(|leg| {
        let n = (leg[0].dist(leg[1]) / step).ceil().max(1.0) as usize;
        (0..=n).all(|k| {
            let q = leg[0].lerp(leg[1], k as f64 / n as f64);
            clearance.at(grid, q) >= need
                && b.distance(q).0 >= need - 1e-9
                && others.iter().all(|o| o.distance(q).0 >= need)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use std::f64::consts::FRAC_PI_4;

    #[test]
    fn distance_and_ray_of_a_turned_box() {
        let b = BoxObstacle {
            center: Point2::new(2.0, 1.0),
            yaw: FRAC_PI_4,
            size: [0.4, 0.2],
        };
        // Straight out along the box's long axis: 0.2 to the end face.
        let (d, near) = b.distance(Point2::new(
            2.0 + 0.5 * FRAC_PI_4.cos(),
            1.0 + 0.5 * FRAC_PI_4.sin(),
        ));
        assert!((d - 0.3).abs() < 1e-12, "{d}");
        assert!(
            (near.dist(Point2::new(
                2.0 + 0.2 * FRAC_PI_4.cos(),
                1.0 + 0.2 * FRAC_PI_4.sin()
            ))) < 1e-12
        );
        // The centre is 0.1 inside (the near sides are the long ones).
        assert!((b.distance(b.center).0 + 0.1).abs() < 1e-12);
        // A ray along the long axis from 1 m away hits the end face after 0.8 m.
        let from = Point2::new(2.0 - FRAC_PI_4.cos(), 1.0 - FRAC_PI_4.sin());
        let hit = b.ray(from, FRAC_PI_4).unwrap();
        assert!((hit - 0.8).abs() < 1e-12, "{hit}");
        assert_eq!(b.ray(from, FRAC_PI_4 + 1.0), None);
        assert_eq!(b.ray(b.center, 0.3), Some(0.0));
        // Corners are 0 away.
        for c in b.corners() {
            assert!(b.distance(c).0.abs() < 1e-12);
        }
    }

    /// A corridor `width` metres wide along x (walls one cell thick) and a tour down its middle.
    fn corridor(width: f64) -> (OccupancyGrid, Tour) {
        let res = 0.05;
        let cells = (width / res).round() as i64 + 2;
        let mut g = OccupancyGrid::new(400, cells as usize, res, Pose2::default(), Cell::Free);
        for cx in 0..400 {
            g.set(cx, 0, Cell::Occupied);
            g.set(cx, cells - 1, Cell::Occupied);
        }
        let y = 0.5 * cells as f64 * res;
        let waypoints = (0..=60)
            .map(|k| shared::tour::Waypoint {
                x: 1.0 + 0.3 * f64::from(k),
                y,
                theta: 0.0,
                kind: shared::tour::WaypointKind::Transit,
                segment: None,
            })
            .collect();
        let tour = Tour {
            version: shared::tour::TOUR_FORMAT_VERSION,
            map: "corridor".into(),
            mode: shared::tour::SegmentMode::Line,
            dock: Pose2::new(1.0, y, 0.0),
            offset_m: 0.61,
            spacing_m: 0.3,
            robot_radius_m: 0.3,
            segments: Vec::new(),
            connections: Vec::new(),
            waypoints,
            shelf_length_m: 0.0,
            connection_length_m: 18.0,
            total_length_m: 18.0,
        };
        (g, tour)
    }

    fn place_in(width: f64, count: usize, seed: u64) -> BoxPlacement {
        let (g, tour) = corridor(width);
        let params = BoxParams {
            count,
            ..BoxParams::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        place_boxes(
            &g,
            &Clearance::new(&g),
            &tour,
            tour.dock.position(),
            &params,
            &mut rng,
        )
        .unwrap()
    }

    #[test]
    fn boxes_go_only_where_the_robot_can_get_past() {
        // 1.6 m: a box in the middle leaves at most 0.68 m a side, the robot needs 0.8 m.
        let narrow = place_in(1.6, 3, 1);
        assert_eq!((narrow.boxes.len(), narrow.missing()), (0, 3));
        // 2.6 m: one side is always wide enough; 18 m of route, 2 m apart, 2 m from the dock.
        let wide = place_in(2.6, 3, 1);
        assert_eq!((wide.boxes.len(), wide.missing()), (3, 0));
        let many = place_in(2.6, 100, 2);
        assert!(
            many.boxes.len() >= 5 && many.boxes.len() <= 9,
            "{}",
            many.boxes.len()
        );
        for b in &many.boxes {
            assert!(b.center.x >= 3.0 - 1e-9 && b.size.iter().all(|s| (0.25..=0.4).contains(s)));
        }
        assert_ne!(place_in(2.6, 3, 1), place_in(2.6, 3, 5));
        let bad = BoxParams {
            size_range_m: (0.4, 0.2),
            ..BoxParams::default()
        };
        let (g, tour) = corridor(2.6);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert!(place_boxes(
            &g,
            &Clearance::new(&g),
            &tour,
            Point2::default(),
            &bad,
            &mut rng
        )
        .is_err());
    }

    #[test]
    fn spots_are_evenly_spaced_along_the_route() {
        let route = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.05),
        ];
        let spots = spots_along(&route, 0.25);
        assert_eq!(spots.len(), 9);
        for w in spots.windows(2) {
            let along = (w[1].0.x - w[0].0.x).abs() + (w[1].0.y - w[0].0.y).abs();
            assert!((along - 0.25).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(spots[5].1, Point2::new(0.0, 1.0));
    }
}
