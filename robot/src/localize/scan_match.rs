//! Scan-to-map matching in front of the particle filter: where odometry says the robot went is
//! corrected by where the scan fits the map best, before the motion model spreads the
//! particles. Real wheels slip: one step's heading is 3–15° off now and then (the shared
//! CARMEN logs, measured per scan step), several times the motion model's spread, and a filter
//! whose particles all sit beside the truth cannot find it again from a weak scan likelihood.
//!
//! The search is correlative (Olson, "Real-time correlative scan matching", ICRA 2009): every
//! pose of a grid over a window around the prediction is scored on the likelihood field, then
//! the best is refined by hill climbing with halving steps (GMapping's scan matcher refines
//! the same way). The score is the scan's log-likelihood at the filter's beam exponent plus
//! a Gaussian prior on the correction whose σ is half the window, so where the scan cannot
//! tell poses apart (along a bare corridor) the prediction stays.
//!
//! A wheel that slips in a burst turns the robot 10–30° in a fraction of a second (the
//! simulator's measured slip reproduces the real logs' tail), beyond the window. When the
//! first search's best lies on the window's edge, a slip search scans ±35° of heading over
//! the same positions, scoring every valid return: the beams the sensor update leaves out as
//! unmapped are judged from the slipped prediction, and after a slip they are the ones that
//! show it. Its best replaces the odometry step when it fits clearly better.
//!
//! No crate offers matching on our likelihood field; it is short, and it reuses the field's
//! vectorised scorer.

use super::field::LikelihoodField;
use super::motion::wrap_near;
use crate::laser::LaserScan;
use shared::geometry::{wrap_angle, Point2, Pose2};

/// The matcher's knobs (part of [`super::AmclParams`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScanMatchParams {
    /// Beams scored per pose, evenly subsampled from the valid returns; 0 turns matching off.
    pub beams: usize,
    /// Half-width of the position window (m): this much at rest, plus this much per metre of
    /// the odometry step.
    pub window_xy_m: f64,
    pub window_xy_per_m: f64,
    /// Half-width of the heading window (rad): this much at rest, plus this fraction of the
    /// step's turn, plus this much per metre of the step.
    pub window_yaw_rad: f64,
    pub window_yaw_per_rad: f64,
    pub window_yaw_per_m: f64,
    /// Grid steps of the first, exhaustive stage (m, rad).
    pub step_xy_m: f64,
    pub step_yaw_rad: f64,
    /// The match's own standard deviations (m, rad). The matched pose and the odometry's
    /// prediction are fused, each weighted by the inverse of its variance (the prediction's
    /// from the motion model of the step): over a short step good odometry outweighs the
    /// match, over a long or slipping one the match wins.
    pub sigma_xy_m: f64,
    pub sigma_yaw_rad: f64,
    /// When the best match lies on the window's edge, a wheel may have slipped more than the
    /// window allows: a second search over this heading half-width (rad) and the same
    /// positions, at twice the steps, without the prior, on every valid return. A slip turns
    /// the robot; over one step it barely moves it aside, and a wider position window found
    /// look-alike places (rack bays in the simulated warehouses) instead. 0 turns it off.
    pub slip_window_yaw_rad: f64,
    /// ... whose best replaces the odometry step (taken whole, not fused) when it fits every
    /// valid return better than the first search's best by at least this much log-likelihood
    /// per beam (unscaled nats). The simulated slips of 10–20° gained 0.06–0.15 in the
    /// simulated shop and warehouses.
    pub slip_min_gain: f64,
}

impl ScanMatchParams {
    /// No matching: what run logs recorded before the matcher existed replay with.
    pub fn off() -> Self {
        Self {
            beams: 0,
            ..Self::default()
        }
    }

    pub(crate) fn check(&self) -> Result<(), &'static str> {
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if ![
            self.window_xy_m,
            self.window_xy_per_m,
            self.window_yaw_rad,
            self.window_yaw_per_rad,
            self.window_yaw_per_m,
        ]
        .into_iter()
        .all(non_negative)
        {
            return Err("windows must be non-negative numbers");
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.step_xy_m) && positive(self.step_yaw_rad)) {
            return Err("steps must be positive numbers");
        }
        if !(positive(self.sigma_xy_m) && positive(self.sigma_yaw_rad)) {
            return Err("the match's standard deviations must be positive numbers");
        }
        if !(non_negative(self.slip_window_yaw_rad) && positive(self.slip_min_gain)) {
            return Err("the slip search's window must be non-negative and its gain positive");
        }
        if self.window_xy_m < self.step_xy_m || self.window_yaw_rad < self.step_yaw_rad {
            return Err("the windows at rest must be at least one step wide");
        }
        Ok(())
    }
}

impl Default for ScanMatchParams {
    /// Windows from the odometry errors of the five shared CARMEN logs (per scan step,
    /// `cargo test -p robot --test laser_logs -- --nocapture` prints them): position errors
    /// reach 0.2–0.45 m on 1 m steps, heading errors 15–30° on the worst log, mostly in turns.
    fn default() -> Self {
        Self {
            beams: 180,
            window_xy_m: 0.10,
            window_xy_per_m: 0.25,
            window_yaw_rad: 4f64.to_radians(),
            window_yaw_per_rad: 0.25,
            window_yaw_per_m: 6f64.to_radians(),
            step_xy_m: 0.05,
            step_yaw_rad: 1f64.to_radians(),
            sigma_xy_m: 0.02,
            sigma_yaw_rad: 0.5f64.to_radians(),
            slip_window_yaw_rad: 35f64.to_radians(),
            slip_min_gain: 0.05,
        }
    }
}

/// One set of a scan's beams: endpoints in the base frame (field cells).
#[derive(Debug, Clone, Default)]
struct Beams {
    x: Vec<f32>,
    y: Vec<f32>,
}

impl Beams {
    /// Up to `want` of the returns `from` (indices into `scan`), evenly spread.
    fn fill(&mut self, scan: &LaserScan, from: &[u32], laser: Pose2, inv_res: f64, want: usize) {
        self.x.clear();
        self.y.clear();
        let want = want.min(from.len());
        for k in 0..want {
            let j = if want == 1 {
                0
            } else {
                k * (from.len() - 1) / (want - 1)
            };
            let i = from[j] as usize;
            let r = f64::from(scan.ranges[i]);
            let (s, c) = scan.angle(i).sin_cos();
            let e = laser.transform_point(Point2::new(r * c, r * s));
            self.x.push((e.x * inv_res) as f32);
            self.y.push((e.y * inv_res) as f32);
        }
    }

    fn len(&self) -> usize {
        self.x.len()
    }
}

/// Scratch for one scan: the beams the sensor update keeps (what the map explains, seen from
/// the prediction), every valid beam, and the field's indices.
#[derive(Debug, Clone, Default)]
pub(crate) struct Matcher {
    kept: Beams,
    all: Beams,
    idx: Vec<u32>,
}

/// Which of the scan's beams a score counts.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Set {
    Kept,
    All,
}

/// The window around one prediction.
struct Window {
    centre: Pose2,
    xy: f64,
    yaw: f64,
    /// Whether a Gaussian prior on the correction (σ half the window) is part of the score.
    prior: bool,
    /// The beams scored.
    beams: Set,
}

impl Window {
    fn contains(&self, pose: Pose2) -> bool {
        (pose.x - self.centre.x).abs() <= self.xy
            && (pose.y - self.centre.y).abs() <= self.xy
            && wrap_near(pose.theta - self.centre.theta).abs() <= self.yaw
    }
}

/// A match: where the scan fits, and whether it took the slip search to find it (the
/// odometry step is then wrong beyond what fusing can mend).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Match {
    pub pose: Pose2,
    pub slipped: bool,
}

impl Matcher {
    /// Takes up to `beams` of the returns `usable` and of all `valid` ones (indices into
    /// `scan`), evenly spread, as endpoints in the base frame. Returns how many usable.
    pub(crate) fn prepare(
        &mut self,
        scan: &LaserScan,
        usable: &[u32],
        valid: &[u32],
        laser: Pose2,
        inv_res: f64,
        beams: usize,
    ) -> usize {
        self.kept.fill(scan, usable, laser, inv_res, beams);
        self.all.fill(scan, valid, laser, inv_res, beams);
        self.idx.resize(beams.min(valid.len().max(usable.len())), 0);
        self.kept.len()
    }

    /// The log-likelihood of the beams `set` at `pose`, scaled by `k`.
    fn likelihood(&mut self, field: &LikelihoodField, pose: Pose2, k: f64, set: Set) -> f64 {
        let b = match set {
            Set::Kept => &self.kept,
            Set::All => &self.all,
        };
        let (s, c) = pose.theta.sin_cos();
        let placed = field.place(pose.x, pose.y, c, s);
        let q = field.score(placed, &b.x, &b.y, &mut self.idx[..b.len()]);
        k * field.decode(q, b.len())
    }

    /// Likelihood plus, if the window has one, the prior on the correction from its centre.
    fn score(&mut self, field: &LikelihoodField, w: &Window, pose: Pose2, k: f64) -> f64 {
        let likelihood = self.likelihood(field, pose, k, w.beams);
        if !w.prior {
            return likelihood;
        }
        let (dx, dy) = (pose.x - w.centre.x, pose.y - w.centre.y);
        let dth = wrap_near(pose.theta - w.centre.theta);
        let (sxy, syaw) = (0.5 * w.xy, 0.5 * w.yaw);
        likelihood - 0.5 * ((dx * dx + dy * dy) / (sxy * sxy) + dth * dth / (syaw * syaw))
    }

    /// The best-scoring pose of `w`: every pose of a grid at steps `(sxy, syaw)`, then hill
    /// climbing from the grid's best with halving steps down to an eighth.
    fn search(
        &mut self,
        field: &LikelihoodField,
        w: &Window,
        (sxy, syaw): (f64, f64),
        k: f64,
    ) -> (Pose2, f64) {
        let c = w.centre;
        let nxy = (w.xy / sxy).floor() as i64;
        let nyaw = (w.yaw / syaw).floor() as i64;
        let (mut best, mut best_score) = (c, f64::NEG_INFINITY);
        for iy in -nyaw..=nyaw {
            let th = c.theta + iy as f64 * syaw;
            for ix in -nxy..=nxy {
                for jy in -nxy..=nxy {
                    let pose = Pose2::new(c.x + ix as f64 * sxy, c.y + jy as f64 * sxy, th);
                    let s = self.score(field, w, pose, k);
                    if s > best_score {
                        (best, best_score) = (pose, s);
                    }
                }
            }
        }
        let (mut dxy, mut dyaw) = (0.5 * sxy, 0.5 * syaw);
        for _ in 0..3 {
            // Each move gains score; the cap only bounds the time.
            for _ in 0..32 {
                let mut moved = false;
                for (dx, dy, dth) in [
                    (dxy, 0.0, 0.0),
                    (-dxy, 0.0, 0.0),
                    (0.0, dxy, 0.0),
                    (0.0, -dxy, 0.0),
                    (0.0, 0.0, dyaw),
                    (0.0, 0.0, -dyaw),
                ] {
                    let pose = Pose2::new(best.x + dx, best.y + dy, best.theta + dth);
                    let s = self.score(field, w, pose, k);
                    if s > best_score {
                        (best, best_score, moved) = (pose, s, true);
                    }
                }
                if !moved {
                    break;
                }
            }
            dxy *= 0.5;
            dyaw *= 0.5;
        }
        (best, best_score)
    }

    /// Where the prepared scan fits best near `predicted` (the estimate moved by the odometry
    /// `step`), at likelihood exponent `k`. When the best lies on the window's edge the slip
    /// search looks wider; `None` when neither finds a fit inside its window: the scan fits
    /// somewhere the odometry cannot have put the robot (a person or a box beside it, a
    /// look-alike place), and such a match is not evidence.
    pub(crate) fn best(
        &mut self,
        field: &LikelihoodField,
        p: &ScanMatchParams,
        predicted: Pose2,
        step: Pose2,
        k: f64,
    ) -> Option<Match> {
        let trans = step.x.hypot(step.y);
        let w = Window {
            centre: predicted,
            xy: p.window_xy_m + p.window_xy_per_m * trans,
            yaw: p.window_yaw_rad
                + p.window_yaw_per_rad * wrap_angle(step.theta).abs()
                + p.window_yaw_per_m * trans,
            prior: true,
            beams: Set::Kept,
        };
        let (best, _) = self.search(field, &w, (p.step_xy_m, p.step_yaw_rad), k);
        let found = |pose: Pose2, slipped| Match {
            pose: Pose2::new(pose.x, pose.y, wrap_angle(pose.theta)),
            slipped,
        };
        let inner = Window {
            xy: w.xy - p.step_xy_m,
            yaw: w.yaw - p.step_yaw_rad,
            ..w
        };
        let wide = Window {
            yaw: p.slip_window_yaw_rad,
            prior: false,
            beams: Set::All,
            ..w
        };
        if inner.contains(best) || wide.yaw <= w.yaw {
            return w.contains(best).then(|| found(best, false));
        }
        let (slip, slip_score) =
            self.search(field, &wide, (2.0 * p.step_xy_m, 2.0 * p.step_yaw_rad), k);
        let gain = (slip_score - self.likelihood(field, best, k, Set::All))
            / (k * self.all.len().max(1) as f64);
        if gain >= p.slip_min_gain && wide.contains(slip) {
            Some(found(slip, true))
        } else {
            w.contains(best).then(|| found(best, false))
        }
    }
}
