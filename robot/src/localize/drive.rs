//! A reproducible simulated drive to judge the localizer by: a differential-drive robot follows
//! a polyline (turning on the spot at each corner), its wheel odometry drifts, and its laser
//! sees the map by exact grid ray casting. Tests and the benchmark measure the filter against
//! the true poses it records; the full robot simulator is elsewhere.

use crate::laser::LaserScan;
use crate::localize::motion::standard_normals;
use crate::plan::clearance::Clearance;
use crate::plan::costs::{CostParams, TravelGraph};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::geometry::{wrap_angle, Point2, Pose2};
use shared::map::OccupancyGrid;
use shared::raycast::{cast, occupied};

/// The robot, its laser and its odometry errors.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveParams {
    pub speed_mps: f64,
    pub turn_rate_radps: f64,
    pub scan_hz: f64,
    /// A UTM-30LX: 1081 beams over 270°, 30 m, centred ahead.
    pub beams: usize,
    pub fov_rad: f64,
    pub range_max_m: f64,
    /// Gaussian range noise.
    pub range_sigma_m: f64,
    /// The laser in the base frame.
    pub laser_pose: Pose2,
    /// Odometry reads distances this fraction long and turns this fraction large (systematic
    /// wheel-radius and track-width errors).
    pub odom_scale_err: f64,
    pub odom_turn_scale_err: f64,
    /// Heading drift per metre driven (rad/m), from unequal wheel radii.
    pub odom_yaw_drift_per_m: f64,
    /// Random odometry error: σ of distance per √m, and of heading per √(m + rad).
    pub odom_trans_noise: f64,
    pub odom_rot_noise: f64,
}

impl Default for DriveParams {
    /// The store tour: 0.5 m/s, a scan every 25 ms, 2 cm range noise, odometry 1 % long and
    /// drifting 0.3°/m.
    fn default() -> Self {
        Self {
            speed_mps: 0.5,
            turn_rate_radps: 1.0,
            scan_hz: 40.0,
            beams: 1081,
            fov_rad: 1.5 * std::f64::consts::PI,
            range_max_m: 30.0,
            range_sigma_m: 0.02,
            laser_pose: Pose2::new(0.20, 0.0, 0.0),
            odom_scale_err: 0.01,
            odom_turn_scale_err: 0.01,
            odom_yaw_drift_per_m: 0.005,
            odom_trans_noise: 0.005,
            odom_rot_noise: 0.003,
        }
    }
}

/// One scan period of the drive.
#[derive(Debug, Clone)]
pub struct Frame {
    pub t_s: f64,
    pub truth: Pose2,
    /// Wheel odometry; it starts at the true pose, so the odometry frame is the map frame at
    /// the start.
    pub odom: Pose2,
    /// Commanded translational and rotational velocity.
    pub v: f64,
    pub w: f64,
    pub scan: LaserScan,
}

/// The truth as pieces: a turn on the spot or a straight run.
#[derive(Debug, Clone, Copy)]
enum Piece {
    Turn {
        at: Point2,
        from: f64,
        delta: f64,
    },
    Run {
        from: Point2,
        to: Point2,
        heading: f64,
    },
}

/// The frames of a drive along `path`, generated lazily (a scan is ~4 KB; a tour has
/// thousands).
pub struct Drive<'a> {
    grid: &'a OccupancyGrid,
    p: DriveParams,
    pieces: Vec<(Piece, f64)>,
    duration: f64,
    k: u64,
    prev_truth: Option<Pose2>,
    odom: Pose2,
    rng: ChaCha8Rng,
    noise: Vec<f64>,
}

impl<'a> Drive<'a> {
    /// A drive along `path` (map frame), starting at its first point facing the second.
    pub fn new(grid: &'a OccupancyGrid, path: &[Point2], p: DriveParams, seed: u64) -> Self {
        let mut pieces = Vec::new();
        let mut heading: Option<f64> = None;
        for w in path.windows(2) {
            let d = w[1] - w[0];
            if d.norm() < 1e-9 {
                continue;
            }
            let h = d.y.atan2(d.x);
            if let Some(prev) = heading {
                let delta = wrap_angle(h - prev);
                if delta.abs() > 1e-9 {
                    let t = delta.abs() / p.turn_rate_radps;
                    pieces.push((
                        Piece::Turn {
                            at: w[0],
                            from: prev,
                            delta,
                        },
                        t,
                    ));
                }
            }
            pieces.push((
                Piece::Run {
                    from: w[0],
                    to: w[1],
                    heading: h,
                },
                d.norm() / p.speed_mps,
            ));
            heading = Some(h);
        }
        let duration = pieces.iter().map(|(_, t)| t).sum();
        let start = pieces
            .first()
            .map_or(Pose2::default(), |&(pc, _)| pose_in(pc, 0.0));
        Self {
            grid,
            noise: vec![0.0; p.beams + 4],
            p,
            pieces,
            duration,
            k: 0,
            prev_truth: None,
            odom: start,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// How long the drive takes (s).
    pub fn duration_s(&self) -> f64 {
        self.duration
    }

    /// True pose and commanded velocities at time `t`.
    fn truth_at(&self, t: f64) -> (Pose2, f64, f64) {
        let mut left = t;
        for &(pc, dur) in &self.pieces {
            if left <= dur {
                let f = if dur > 0.0 { left / dur } else { 1.0 };
                let (v, w) = match pc {
                    Piece::Turn { delta, .. } => (0.0, self.p.turn_rate_radps * delta.signum()),
                    Piece::Run { .. } => (self.p.speed_mps, 0.0),
                };
                return (pose_in(pc, f), v, w);
            }
            left -= dur;
        }
        let end = self
            .pieces
            .last()
            .map_or(Pose2::default(), |&(pc, _)| pose_in(pc, 1.0));
        (end, 0.0, 0.0)
    }

    fn scan(&mut self, truth: Pose2, stamp_ns: u64) -> LaserScan {
        let p = &self.p;
        let laser = truth.compose(p.laser_pose);
        let inc = if p.beams > 1 {
            p.fov_rad / (p.beams - 1) as f64
        } else {
            0.0
        };
        let min = -0.5 * p.fov_rad;
        standard_normals(&mut self.rng, &mut self.noise[..p.beams]);
        let ranges = (0..p.beams)
            .map(|i| {
                let a = laser.theta + min + i as f64 * inc;
                match cast(self.grid, laser.position(), a, p.range_max_m, occupied) {
                    Some(d) => {
                        let r = d + p.range_sigma_m * self.noise[i];
                        if r > 0.0 && r < p.range_max_m {
                            r as f32
                        } else {
                            f32::NAN
                        }
                    }
                    None => f32::NAN,
                }
            })
            .collect();
        LaserScan {
            stamp_ns,
            angle_min_rad: min,
            angle_increment_rad: inc,
            range_max_m: p.range_max_m,
            ranges,
        }
    }

    /// Odometry: the true body-frame step with the systematic and random errors.
    fn advance_odometry(&mut self, from: Pose2, to: Pose2) {
        let step = from.inverse().compose(to);
        let dist = step.x.hypot(step.y);
        let mut z = [0.0; 2];
        standard_normals(&mut self.rng, &mut z);
        let p = &self.p;
        let k = 1.0 + p.odom_scale_err + p.odom_trans_noise * z[0] / dist.max(1e-9).sqrt();
        let k = if dist > 1e-9 { k } else { 1.0 };
        let dtheta = step.theta * (1.0 + p.odom_turn_scale_err)
            + p.odom_yaw_drift_per_m * dist
            + p.odom_rot_noise * (dist + step.theta.abs()).sqrt() * z[1];
        self.odom = self
            .odom
            .compose(Pose2::new(step.x * k, step.y * k, dtheta));
    }
}

/// The pose a fraction `f` through a piece.
fn pose_in(pc: Piece, f: f64) -> Pose2 {
    match pc {
        Piece::Turn { at, from, delta } => Pose2::new(at.x, at.y, wrap_angle(from + f * delta)),
        Piece::Run { from, to, heading } => {
            let q = from.lerp(to, f);
            Pose2::new(q.x, q.y, heading)
        }
    }
}

impl Iterator for Drive<'_> {
    type Item = Frame;

    fn next(&mut self) -> Option<Frame> {
        let t = self.k as f64 / self.p.scan_hz;
        if t > self.duration {
            return None;
        }
        self.k += 1;
        let (truth, v, w) = self.truth_at(t);
        if let Some(prev) = self.prev_truth {
            self.advance_odometry(prev, truth);
        }
        self.prev_truth = Some(truth);
        let scan = self.scan(truth, (t * 1e9).round() as u64);
        Some(Frame {
            t_s: t,
            truth,
            odom: self.odom,
            v,
            w,
            scan,
        })
    }
}

/// Waypoints given as image pixels `column,row[,…]` per line, rows counted down from the top
/// of the map image (as planners that work on the image write them), as map points at the
/// pixels' centres. Lines that do not start with two numbers are skipped.
pub fn pixel_waypoints(text: &str, grid: &OccupancyGrid) -> Vec<Point2> {
    text.lines()
        .filter_map(|l| {
            let mut it = l.split(',').map(|t| t.trim().parse::<f64>());
            match (it.next(), it.next()) {
                (Some(Ok(c)), Some(Ok(r))) => {
                    Some(grid.grid_to_world(Point2::new(c + 0.5, grid.height() as f64 - r - 0.5)))
                }
                _ => None,
            }
        })
        .collect()
}

/// A drivable polyline through `waypoints` in order (shortest paths for a 0.25 m disc between
/// neighbours); waypoints that cannot be reached are dropped.
pub fn connect(grid: &OccupancyGrid, waypoints: &[Point2]) -> Vec<Point2> {
    let clearance = Clearance::new(grid);
    let graph = TravelGraph::new(
        grid,
        &clearance,
        &CostParams {
            threads: 1,
            ..CostParams::default()
        },
    );
    let mut out: Vec<Point2> = Vec::new();
    for &w in waypoints {
        match out.last() {
            None => out.push(w),
            Some(&last) => {
                if let Some(path) = graph.path(last, w) {
                    out.extend(path.into_iter().skip(1));
                }
            }
        }
    }
    out
}

/// Position and heading RMSE and the worst position error of estimates against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Errors {
    pub rmse_m: f64,
    pub rmse_yaw_rad: f64,
    pub max_m: f64,
    pub samples: usize,
}

impl Errors {
    pub fn of(pairs: impl IntoIterator<Item = (Pose2, Pose2)>) -> Self {
        let (mut sp, mut sa, mut max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
        for (est, truth) in pairs {
            let d = est.position().dist(truth.position());
            let a = wrap_angle(est.theta - truth.theta);
            sp += d * d;
            sa += a * a;
            max = max.max(d);
            n += 1;
        }
        let k = 1.0 / n.max(1) as f64;
        Self {
            rmse_m: (sp * k).sqrt(),
            rmse_yaw_rad: (sa * k).sqrt(),
            max_m: max,
            samples: n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::map::Cell;

    #[test]
    fn drives_the_path_and_odometry_drifts() {
        let mut g = OccupancyGrid::new(200, 200, 0.05, Pose2::default(), Cell::Free);
        for i in 0..200 {
            for (x, y) in [(i, 0), (i, 199), (0, i), (199, i)] {
                g.set(x, y, Cell::Occupied);
            }
        }
        let path = [
            Point2::new(2.0, 2.0),
            Point2::new(8.0, 2.0),
            Point2::new(8.0, 8.0),
        ];
        let frames: Vec<Frame> = Drive::new(&g, &path, DriveParams::default(), 1).collect();
        let d = Drive::new(&g, &path, DriveParams::default(), 1).duration_s();
        assert!((d - (12.0 / 0.5 + std::f64::consts::FRAC_PI_2)).abs() < 1e-9);
        assert_eq!(frames.len(), (d * 40.0).floor() as usize + 1);
        let last = frames.last().unwrap();
        assert!(last.truth.position().dist(Point2::new(8.0, 8.0)) < 0.02);
        assert!((last.truth.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        // 12 m at 1 % long and 0.3°/m: odometry ends well away from the truth.
        assert!(last.odom.position().dist(last.truth.position()) > 0.1);
        // The laser, 0.2 m ahead of the base at (2, 2) facing +x, sees the wall at x = 9.95.
        let first = &frames[0].scan;
        let ahead = first.ranges[540];
        assert!((f64::from(ahead) - (9.95 - 2.2)).abs() < 0.1, "{ahead}");
        assert_eq!(first.ranges.len(), 1081);
    }
}
