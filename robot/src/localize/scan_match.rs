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
        }
    }
}

/// Scratch for one scan's beams (base frame, field cells) and the field's indices.
#[derive(Debug, Clone, Default)]
pub(crate) struct Matcher {
    bx: Vec<f32>,
    by: Vec<f32>,
    idx: Vec<u32>,
}

/// The window around one prediction.
struct Window {
    centre: Pose2,
    xy: f64,
    yaw: f64,
}

impl Matcher {
    /// Takes up to `beams` of the returns `usable` (indices into `scan`), evenly spread, as
    /// endpoints in the base frame. Returns how many.
    pub(crate) fn prepare(
        &mut self,
        scan: &LaserScan,
        usable: &[u32],
        laser: Pose2,
        inv_res: f64,
        beams: usize,
    ) -> usize {
        self.bx.clear();
        self.by.clear();
        let want = beams.min(usable.len());
        for k in 0..want {
            let j = if want == 1 {
                0
            } else {
                k * (usable.len() - 1) / (want - 1)
            };
            let i = usable[j] as usize;
            let r = f64::from(scan.ranges[i]);
            let (s, c) = scan.angle(i).sin_cos();
            let e = laser.transform_point(Point2::new(r * c, r * s));
            self.bx.push((e.x * inv_res) as f32);
            self.by.push((e.y * inv_res) as f32);
        }
        self.idx.resize(want, 0);
        want
    }

    /// The scan's log-likelihood at `pose`, scaled by `k`.
    fn likelihood(&mut self, field: &LikelihoodField, pose: Pose2, k: f64) -> f64 {
        let (s, c) = pose.theta.sin_cos();
        let placed = field.place(pose.x, pose.y, c, s);
        let q = field.score(placed, &self.bx, &self.by, &mut self.idx);
        k * field.decode(q, self.bx.len())
    }

    /// Likelihood plus the prior on the correction from the window's centre.
    fn score(&mut self, field: &LikelihoodField, w: &Window, pose: Pose2, k: f64) -> f64 {
        let (dx, dy) = (pose.x - w.centre.x, pose.y - w.centre.y);
        let dth = wrap_near(pose.theta - w.centre.theta);
        // σ is half the window.
        let (sxy, syaw) = (0.5 * w.xy, 0.5 * w.yaw);
        let prior = -0.5 * ((dx * dx + dy * dy) / (sxy * sxy) + dth * dth / (syaw * syaw));
        self.likelihood(field, pose, k) + prior
    }

    /// The pose near `predicted` where the prepared scan fits best, given the odometry `step`
    /// that led there and the likelihood exponent `k`; `None` when the search climbs out of
    /// the window: the scan fits somewhere the odometry cannot have put the robot (a person or
    /// a box beside it, a look-alike place), and such a match is not evidence.
    pub(crate) fn best(
        &mut self,
        field: &LikelihoodField,
        p: &ScanMatchParams,
        predicted: Pose2,
        step: Pose2,
        k: f64,
    ) -> Option<Pose2> {
        let trans = step.x.hypot(step.y);
        let w = Window {
            centre: predicted,
            xy: p.window_xy_m + p.window_xy_per_m * trans,
            yaw: p.window_yaw_rad
                + p.window_yaw_per_rad * wrap_angle(step.theta).abs()
                + p.window_yaw_per_m * trans,
        };
        let nxy = (w.xy / p.step_xy_m).floor() as i64;
        let nyaw = (w.yaw / p.step_yaw_rad).floor() as i64;
        let (mut best, mut best_score) = (predicted, f64::NEG_INFINITY);
        for iy in -nyaw..=nyaw {
            let th = predicted.theta + iy as f64 * p.step_yaw_rad;
            for ix in -nxy..=nxy {
                for jy in -nxy..=nxy {
                    let pose = Pose2::new(
                        predicted.x + ix as f64 * p.step_xy_m,
                        predicted.y + jy as f64 * p.step_xy_m,
                        th,
                    );
                    let s = self.score(field, &w, pose, k);
                    if s > best_score {
                        (best, best_score) = (pose, s);
                    }
                }
            }
        }
        // Hill climbing from the grid's best, halving the steps down to an eighth.
        let (mut sxy, mut syaw) = (0.5 * p.step_xy_m, 0.5 * p.step_yaw_rad);
        for _ in 0..3 {
            // Each move gains score and the prior bounds it; the cap only bounds the time.
            for _ in 0..32 {
                let mut moved = false;
                for (dx, dy, dth) in [
                    (sxy, 0.0, 0.0),
                    (-sxy, 0.0, 0.0),
                    (0.0, sxy, 0.0),
                    (0.0, -sxy, 0.0),
                    (0.0, 0.0, syaw),
                    (0.0, 0.0, -syaw),
                ] {
                    let pose = Pose2::new(best.x + dx, best.y + dy, best.theta + dth);
                    let s = self.score(field, &w, pose, k);
                    if s > best_score {
                        (best, best_score, moved) = (pose, s, true);
                    }
                }
                if !moved {
                    break;
                }
            }
            sxy *= 0.5;
            syaw *= 0.5;
        }
        let inside = (best.x - predicted.x).abs() <= w.xy
            && (best.y - predicted.y).abs() <= w.xy
            && wrap_near(best.theta - predicted.theta).abs() <= w.yaw;
        inside.then(|| Pose2::new(best.x, best.y, wrap_angle(best.theta)))
    }
}
