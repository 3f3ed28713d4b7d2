//! The particle filter: motion update, likelihood-field weighting, KLD-sized low-variance
//! resampling and Augmented MCL recovery, on structure-of-arrays particle buffers allocated
//! once for `max_particles`, so an update allocates nothing.

use super::field::LikelihoodField;
use super::kld::{required_particles, BinCounter};
use super::motion::{sin_cos, standard_normals, wrap_near, OdometryMotion};
use super::scan_match::{Match, Matcher};
use super::{AmclError, AmclParams, BeamCombination, PoseEstimate, ScanMatchParams};
use crate::laser::LaserScan;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::geometry::{wrap_angle, Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::f64::consts::PI;

/// Recovery injects random particles only once the fast average of the fit has fallen this
/// share below the slow one. Scenery alone moves it by a few percent; a lost robot's fit drops
/// by more than half. Without the dead band a trickle of random particles keeps being tried,
/// and with a sharply peaked likelihood one that happens to fit a little better elsewhere (a
/// corner looks like a corner) takes over the whole set.
const MIN_INJECTION: f64 = 0.2;

/// Most particles a filter may be asked for: far beyond what one core can update at 40 Hz.
const MAX_PARTICLES_LIMIT: usize = 1_000_000;

/// Adaptive Monte Carlo localization on one map.
#[derive(Debug, Clone)]
pub struct Amcl {
    params: AmclParams,
    field: LikelihoodField,
    /// Free map cells (row-major indices) and the grid's geometry, for uniform particles.
    free_cells: Vec<u32>,
    grid_width: usize,
    grid_res: f64,
    grid_origin: Pose2,
    rng: ChaCha8Rng,
    /// The particles: `n` live entries of each buffer; weights normalised to sum 1.
    n: usize,
    xs: Vec<f64>,
    ys: Vec<f64>,
    ths: Vec<f64>,
    ws: Vec<f64>,
    /// Scratch of the same capacity: resampling target, per-particle scores, noise.
    next_xs: Vec<f64>,
    next_ys: Vec<f64>,
    next_ths: Vec<f64>,
    scores: Vec<f64>,
    normals: Vec<f64>,
    /// cos and sin of each particle's heading, filled by the sensor update for the estimate.
    cos: Vec<f64>,
    sin: Vec<f64>,
    /// All weights equal (after an initialisation or a resampling): their logarithm is known.
    uniform: bool,
    /// This scan's beam endpoints in the base frame, in field cells.
    beam_x: Vec<f32>,
    beam_y: Vec<f32>,
    /// Scratch for their table indices.
    beam_idx: Vec<u32>,
    /// Indices of the scan's beams that can be used, and scratch for those the map explains
    /// ([`AmclParams::unmapped_beam_m`]). Grown to the scan's size once.
    usable: Vec<u32>,
    /// Every valid return of the scan (the slip search's beams).
    valid: Vec<u32>,
    mapped: Vec<u32>,
    /// The field's value at [`AmclParams::unmapped_beam_m`].
    mapped_level: u16,
    bins: BinCounter,
    /// Odometry at the last filter update; `None` until the first after an initialisation.
    last_odom: Option<Pose2>,
    updates_since_resample: u32,
    w_slow: f64,
    w_fast: f64,
    quality: f64,
    estimate: PoseEstimate,
    /// Scale applied to odometry translation ([`AmclParams::odom_scale_gain`]); kept across
    /// re-initialisations, as it belongs to the wheels and the floor.
    odom_scale: f64,
    /// Scratch of the scan matcher ([`AmclParams::scan_match`]).
    matcher: Matcher,
}

impl Amcl {
    /// A filter on `map`. Until told where it is ([`Self::init_pose`]), it knows nothing, so it
    /// starts as after [`Self::init_global`].
    pub fn new(map: &OccupancyGrid, params: AmclParams, seed: u64) -> Result<Self, AmclError> {
        check(&params)?;
        let field = LikelihoodField::new(map, &params)?;
        let mapped_level = field.level(&params, params.unmapped_beam_m);
        let free_cells: Vec<u32> = map
            .cells()
            .iter()
            .enumerate()
            .filter(|(_, c)| **c == Cell::Free)
            .map(|(i, _)| u32::try_from(i).map_err(|_| AmclError::MapTooLarge(map.cells().len())))
            .collect::<Result<_, _>>()?;
        if free_cells.is_empty() {
            return Err(AmclError::NoFreeSpace);
        }
        let cap = params.max_particles;
        let beams = params.laser_max_beams;
        let mut amcl = Self {
            field,
            free_cells,
            grid_width: map.width(),
            grid_res: map.resolution(),
            grid_origin: map.origin(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            n: 0,
            xs: vec![0.0; cap],
            ys: vec![0.0; cap],
            ths: vec![0.0; cap],
            ws: vec![0.0; cap],
            next_xs: vec![0.0; cap],
            next_ys: vec![0.0; cap],
            next_ths: vec![0.0; cap],
            scores: vec![0.0; cap],
            normals: vec![0.0; 3 * cap + 1],
            cos: vec![0.0; cap],
            sin: vec![0.0; cap],
            uniform: true,
            beam_x: Vec::with_capacity(beams),
            beam_y: Vec::with_capacity(beams),
            beam_idx: vec![0; beams],
            usable: Vec::new(),
            valid: Vec::new(),
            mapped: Vec::new(),
            mapped_level,
            bins: BinCounter::new(cap),
            last_odom: None,
            updates_since_resample: 0,
            w_slow: 0.0,
            w_fast: 0.0,
            quality: 0.0,
            estimate: PoseEstimate {
                pose: Pose2::default(),
                cov: [[0.0; 3]; 3],
                particles: 0,
            },
            odom_scale: 1.0,
            matcher: Matcher::default(),
            params,
        };
        amcl.init_global();
        Ok(amcl)
    }

    /// Restarts from a Gaussian belief: `max_particles` drawn around `mean` with covariance `cov`
    /// (x, y, yaw). A covariance that is not positive definite falls back to its diagonal.
    pub fn init_pose(&mut self, mean: Pose2, cov: [[f64; 3]; 3]) {
        let l = cholesky(&cov);
        let n = self.params.max_particles;
        let mut z = [0.0; 4];
        for i in 0..n {
            standard_normals(&mut self.rng, &mut z);
            let d = [
                l[0][0] * z[0],
                l[1][0] * z[0] + l[1][1] * z[1],
                l[2][0] * z[0] + l[2][1] * z[1] + l[2][2] * z[2],
            ];
            self.xs[i] = mean.x + d[0];
            self.ys[i] = mean.y + d[1];
            self.ths[i] = wrap_angle(mean.theta + d[2]);
        }
        self.restart(n);
    }

    /// Global localization: `max_particles` spread uniformly over the map's free cells, any
    /// heading.
    pub fn init_global(&mut self) {
        let n = self.params.max_particles;
        for i in 0..n {
            let p = self.random_pose();
            (self.xs[i], self.ys[i], self.ths[i]) = (p.x, p.y, p.theta);
        }
        self.restart(n);
    }

    /// Feed one scan with the odometry-frame pose of the base at the scan's time. Applies the
    /// motion model, the gating, the sensor update, resampling and recovery. Returns true when
    /// the filter actually updated (gating passed). The first scan after an initialisation
    /// always updates (with no motion).
    pub fn update(&mut self, odom: Pose2, scan: &LaserScan) -> bool {
        // Unmapped returns (people, boxes) are judged from where odometry puts the robot,
        // once the filter knows roughly where it is; the matcher and the sensor update both
        // use only the rest.
        let cov = &self.estimate.cov;
        let converged = cov[0][0] + cov[1][1] < CALIBRATE_MAX_VAR_M2;
        let judging = converged && self.params.unmapped_beam_m > 0.0;
        // The estimate odometry alone would give, and the odometry step, for calibration.
        let (predicted, step, beams) = match self.last_odom {
            None => (None, Pose2::default(), self.prepare_beams(scan, None)),
            Some(last) => {
                let step = last.inverse().compose(odom);
                let moved = step.x.hypot(step.y) >= self.params.update_min_d
                    || step.theta.abs() >= self.params.update_min_a;
                if !moved {
                    return false;
                }
                let mut m = OdometryMotion::between(last, odom);
                m.trans *= self.odom_scale;
                let predicted = self.estimate.pose.compose(self.scaled(step));
                let beams = self.prepare_beams(scan, Some(predicted).filter(|_| judging));
                // The particles spread by the noise of the step they take, except after a
                // slip: its turn is the matcher's finding, not odometry's, and moves them all
                // alike (spread by a tenth of 25°, they took seconds to gather again).
                let mut sd = m.std_devs(&self.params.alpha);
                if let Some(found) = self.match_scan(scan, predicted, step) {
                    let target = if found.slipped {
                        found.pose
                    } else {
                        self.fuse(&m, predicted, found.pose)
                    };
                    m = OdometryMotion::between(self.estimate.pose, target);
                    if !found.slipped {
                        sd = m.std_devs(&self.params.alpha);
                    }
                }
                self.apply_motion(&m, sd);
                (Some(predicted), step, beams)
            }
        };
        self.last_odom = Some(odom);
        if beams > 0 {
            self.weigh(beams);
        } else {
            self.cache_headings();
        }
        self.estimate = self.weighted_estimate();
        if let (Some(predicted), true) = (predicted, beams > 0) {
            self.calibrate(predicted, step);
        }
        if beams > 0 {
            self.updates_since_resample += 1;
            if self.updates_since_resample >= self.params.resample_interval {
                self.updates_since_resample = 0;
                self.resample();
            }
        }
        true
    }

    /// The estimate at the last update.
    pub fn estimate(&self) -> PoseEstimate {
        self.estimate
    }

    /// The last estimate carried forward by the odometry from the last update to `odom`.
    pub fn predict(&self, odom: Pose2) -> Pose2 {
        match self.last_odom {
            Some(last) => self
                .estimate
                .pose
                .compose(self.scaled(last.inverse().compose(odom))),
            None => self.estimate.pose,
        }
    }

    /// Where the scan fits the map best near `predicted` (the estimate moved by the odometry
    /// `step`), when matching is on and the filter knows roughly where it is (a spread-out
    /// belief has no single prediction to search around). The slip search is for a filter
    /// that is tracking: while it still converges, a wide turn finds its other hypotheses.
    fn match_scan(&mut self, scan: &LaserScan, predicted: Pose2, step: Pose2) -> Option<Match> {
        let p = &self.params;
        let cov = &self.estimate.cov;
        let spread = cov[0][0] + cov[1][1];
        if p.scan_match.beams == 0 || spread > MATCH_MAX_VAR_M2 {
            return None;
        }
        let matching = ScanMatchParams {
            slip_window_yaw_rad: if spread < CALIBRATE_MAX_VAR_M2 {
                p.scan_match.slip_window_yaw_rad
            } else {
                0.0
            },
            ..p.scan_match
        };
        let beams = self.matcher.prepare(
            scan,
            &self.usable,
            &self.valid,
            p.laser_pose,
            self.field.inv_res(),
            p.scan_match.beams,
        );
        if beams == 0 {
            return None;
        }
        self.matcher
            .best(&self.field, &matching, predicted, step, p.beam_exponent)
    }

    /// The odometry's prediction after step `m` and the matched pose, fused per axis of the
    /// prediction's frame by inverse variance (see [`ScanMatchParams::sigma_xy_m`]).
    fn fuse(&self, m: &OdometryMotion, predicted: Pose2, matched: Pose2) -> Pose2 {
        let p = &self.params;
        let [s_rot1, s_trans, s_rot2] = m.std_devs(&p.alpha);
        let var_xy = s_trans * s_trans + (m.trans * s_rot1).powi(2);
        let var_yaw = s_rot1 * s_rot1 + s_rot2 * s_rot2;
        let gain = |var: f64, sigma: f64| var / (var + sigma * sigma);
        let k_xy = gain(var_xy, p.scan_match.sigma_xy_m);
        let k_yaw = gain(var_yaw, p.scan_match.sigma_yaw_rad);
        let c = predicted.inverse().compose(matched);
        predicted.compose(Pose2::new(c.x * k_xy, c.y * k_xy, c.theta * k_yaw))
    }

    /// Where `scan` fits the map best near `pose`: the scan matcher's search with its window
    /// for a robot that has not moved, whether or not matching is on. A diagnostic: how far
    /// a reference trajectory lies from where its scans fit a map. `None` when the best fit
    /// lies outside the window.
    pub fn best_fit_near(&mut self, pose: Pose2, scan: &LaserScan) -> Option<Pose2> {
        let p = &self.params;
        let matching = ScanMatchParams {
            beams: ScanMatchParams::default().beams,
            slip_window_yaw_rad: 0.0,
            ..p.scan_match
        };
        // Every valid return: nothing is judged unmapped.
        self.prepare_beams(scan, None);
        let p = &self.params;
        let beams = self.matcher.prepare(
            scan,
            &self.usable,
            &self.valid,
            p.laser_pose,
            self.field.inv_res(),
            matching.beams,
        );
        if beams == 0 {
            return Some(pose);
        }
        self.matcher
            .best(
                &self.field,
                &matching,
                pose,
                Pose2::default(),
                p.beam_exponent,
            )
            .map(|found| found.pose)
    }

    /// The scale the filter applies to odometry translation.
    pub fn odom_scale(&self) -> f64 {
        self.odom_scale
    }

    /// An odometry step with its translation scaled.
    fn scaled(&self, step: Pose2) -> Pose2 {
        Pose2::new(
            step.x * self.odom_scale,
            step.y * self.odom_scale,
            step.theta,
        )
    }

    /// Moves the odometry scale by the along-track part of the correction the sensor update
    /// made to the odometry-only prediction, per metre of the step. Only a converged filter on
    /// a nearly straight step says something about the scale: a fresh or lost filter's jumps,
    /// and a turn's, do not.
    fn calibrate(&mut self, predicted: Pose2, step: Pose2) {
        let gain = self.params.odom_scale_gain;
        let trans = step.x.hypot(step.y);
        let cov = &self.estimate.cov;
        let converged = cov[0][0] + cov[1][1] < CALIBRATE_MAX_VAR_M2;
        if gain <= 0.0 || !converged || trans < 1e-3 || step.theta.abs() > CALIBRATE_MAX_TURN {
            return;
        }
        let along = predicted.inverse().compose(self.estimate.pose).x;
        if along.abs() > CALIBRATE_MAX_JUMP_M {
            return;
        }
        let limit = self.params.odom_scale_limit;
        self.odom_scale = (self.odom_scale + gain * along / trans).clamp(1.0 - limit, 1.0 + limit);
    }

    /// The particles with their normalised weights.
    pub fn particles(&self) -> impl Iterator<Item = (Pose2, f64)> + '_ {
        (0..self.n).map(|i| (Pose2::new(self.xs[i], self.ys[i], self.ths[i]), self.ws[i]))
    }

    /// How well the last scan fitted the map where the filter believes the robot is: the
    /// per-beam likelihood (a density in 1/m), averaged over beams and over the particles
    /// weighted by the updated weights `w_i`. For [`BeamCombination::LogProduct`] it is the
    /// geometric mean over beams, `exp(Σ_i w_i · mean_j ln p_ij)`; for
    /// [`BeamCombination::SumOfCubes`] the root mean cube, `(Σ_i w_i · mean_j p_ij³)^(1/3)`.
    /// A scan that fits the map perfectly scores near z_hit / (σ_hit·√(2π)); one that fits
    /// nowhere near z_rand / laser_max_range. 0 before the first update with a usable scan.
    ///
    /// Recovery tracks this figure. It weighs particles after the update (Augmented MCL
    /// averages the likelihood over the particles before it), so the badly fitting random
    /// particles injected by recovery cannot drag it down and feed more injection.
    pub fn last_quality(&self) -> f64 {
        self.quality
    }

    fn restart(&mut self, n: usize) {
        self.n = n;
        let w = 1.0 / n as f64;
        self.ws[..n].iter_mut().for_each(|x| *x = w);
        self.last_odom = None;
        self.updates_since_resample = 0;
        self.w_slow = 0.0;
        self.w_fast = 0.0;
        self.quality = 0.0;
        self.uniform = true;
        self.cache_headings();
        self.estimate = self.weighted_estimate();
    }

    fn cache_headings(&mut self) {
        for i in 0..self.n {
            (self.sin[i], self.cos[i]) = sin_cos(self.ths[i]);
        }
    }

    /// A pose uniformly over the free cells, any heading.
    fn random_pose(&mut self) -> Pose2 {
        let k = self.rng.random_range(0..self.free_cells.len());
        let cell = self.free_cells[k] as usize;
        let (cx, cy) = (cell % self.grid_width, cell / self.grid_width);
        let local = Point2::new(
            (cx as f64 + self.rng.random::<f64>()) * self.grid_res,
            (cy as f64 + self.rng.random::<f64>()) * self.grid_res,
        );
        let p = self.grid_origin.transform_point(local);
        Pose2::new(
            p.x,
            p.y,
            wrap_angle(PI * (2.0 * self.rng.random::<f64>() - 1.0)),
        )
    }

    fn apply_motion(&mut self, m: &OdometryMotion, sd: [f64; 3]) {
        let n = self.n;
        standard_normals(&mut self.rng, &mut self.normals[..3 * n]);
        for i in 0..n {
            let z = &self.normals[3 * i..3 * i + 3];
            let p = m.apply(
                Pose2::new(self.xs[i], self.ys[i], self.ths[i]),
                [sd[0] * z[0], sd[1] * z[1], sd[2] * z[2]],
            );
            (self.xs[i], self.ys[i], self.ths[i]) = (p.x, p.y, p.theta);
        }
    }

    /// Picks up to `laser_max_beams` valid returns, evenly spread, and puts their endpoints in
    /// the base frame (field cells). Returns how many. Seen from `judge_from`, returns the map
    /// does not explain are left out first (unless they are most of the scan).
    fn prepare_beams(&mut self, scan: &LaserScan, judge_from: Option<Pose2>) -> usize {
        let max_range = scan.range_max_m.min(self.params.laser_max_range);
        let valid = |r: f32| r.is_finite() && r > 0.0 && f64::from(r) < max_range;
        let laser = self.params.laser_pose;
        let s = self.field.inv_res();
        let endpoint = |i: usize| {
            let r = f64::from(scan.ranges[i]);
            let (sa, ca) = scan.angle(i).sin_cos();
            let e = laser.transform_point(Point2::new(r * ca, r * sa));
            ((e.x * s) as f32, (e.y * s) as f32)
        };
        self.usable.clear();
        self.usable.extend(
            (0..scan.ranges.len())
                .filter(|&i| valid(scan.ranges[i]))
                .map(|i| i as u32),
        );
        self.valid.clear();
        self.valid.extend_from_slice(&self.usable);
        // Only a judged scan places every beam; otherwise only the chosen ones are.
        if let Some(at) = judge_from {
            let (sn, cs) = at.theta.sin_cos();
            let placed = self.field.place(at.x, at.y, cs, sn);
            let (field, level) = (&self.field, self.mapped_level);
            let total = self.usable.len();
            self.mapped.clear();
            self.mapped.extend(self.usable.iter().copied().filter(|&i| {
                let (x, y) = endpoint(i as usize);
                field.value(placed, x, y) >= level
            }));
            let unmapped = total - self.mapped.len();
            if unmapped as f64 <= self.params.unmapped_max_fraction * total as f64 {
                std::mem::swap(&mut self.usable, &mut self.mapped);
            }
        }
        let usable = self.usable.len();
        self.beam_x.clear();
        self.beam_y.clear();
        let want = self.params.laser_max_beams.min(usable);
        for k in 0..want {
            let j = if want == 1 {
                0
            } else {
                k * (usable - 1) / (want - 1)
            };
            let (x, y) = endpoint(self.usable[j] as usize);
            self.beam_x.push(x);
            self.beam_y.push(y);
        }
        self.beam_x.len()
    }

    /// The sensor update: scores every particle, reweights, updates the quality figure and the
    /// recovery averages.
    fn weigh(&mut self, beams: usize) {
        let n = self.n;
        for i in 0..n {
            let (s, c) = sin_cos(self.ths[i]);
            (self.sin[i], self.cos[i]) = (s, c);
            let placed = self.field.place(self.xs[i], self.ys[i], c, s);
            let q = self
                .field
                .score(placed, &self.beam_x, &self.beam_y, &mut self.beam_idx);
            self.scores[i] = self.field.decode(q, beams);
        }
        match self.params.beam_combination {
            BeamCombination::LogProduct => {
                let k = self.params.beam_exponent;
                let mut best = f64::NEG_INFINITY;
                for i in 0..n {
                    // Equal prior weights shift every log-weight alike: leave them out.
                    let lw = if self.uniform {
                        k * self.scores[i]
                    } else {
                        self.ws[i].ln() + k * self.scores[i]
                    };
                    self.ws[i] = lw;
                    best = best.max(lw);
                }
                for w in &mut self.ws[..n] {
                    *w = (*w - best).exp();
                }
            }
            BeamCombination::SumOfCubes => {
                for i in 0..n {
                    self.ws[i] *= self.scores[i];
                }
            }
        }
        self.uniform = false;
        let total: f64 = self.ws[..n].iter().sum();
        if total > 0.0 && total.is_finite() {
            self.ws[..n].iter_mut().for_each(|w| *w /= total);
        } else {
            let w = 1.0 / n as f64;
            self.ws[..n].iter_mut().for_each(|x| *x = w);
        }
        let mean: f64 = (0..n).map(|i| self.ws[i] * self.scores[i]).sum::<f64>() / beams as f64;
        self.quality = match self.params.beam_combination {
            BeamCombination::LogProduct => mean.exp(),
            BeamCombination::SumOfCubes => mean.max(0.0).cbrt(),
        };
        let (slow, fast) = (
            self.params.recovery_alpha_slow,
            self.params.recovery_alpha_fast,
        );
        if self.w_slow == 0.0 {
            self.w_slow = self.quality;
            self.w_fast = self.quality;
        } else {
            self.w_slow += slow * (self.quality - self.w_slow);
            self.w_fast += fast * (self.quality - self.w_fast);
        }
    }

    /// Low-variance resampling to the KLD-sampling count, with Augmented MCL's share of
    /// uniformly drawn particles.
    fn resample(&mut self) {
        let n = self.n;
        let p = &self.params;
        // KLD: the bins a full-size low-variance draw would occupy; an actual draw of fewer
        // particles occupies at most as many, so the count is never too low.
        self.bins.clear();
        let mut last = usize::MAX;
        systematic(&self.ws[..n], p.max_particles, self.rng.random(), |i| {
            // Draws come in index order: a particle drawn again adds no bin.
            if i != last {
                self.bins.insert(self.xs[i], self.ys[i], self.ths[i]);
                last = i;
            }
        });
        let needed = required_particles(self.bins.count(), p.kld_err, p.kld_z).ceil();
        let total = (needed as usize).clamp(p.min_particles, p.max_particles);
        let inject = if p.recovery_alpha_slow > 0.0 && p.recovery_alpha_fast > 0.0 {
            (1.0 - self.w_fast / self.w_slow).max(0.0)
        } else {
            0.0
        };
        let inject = if inject >= MIN_INJECTION { inject } else { 0.0 };
        let random =
            ((inject * total as f64 + self.rng.random::<f64>()).floor() as usize).min(total);
        let kept = total - random;
        let mut k = 0;
        let (xs, ys, ths) = (&self.xs, &self.ys, &self.ths);
        let (nx, ny, nt) = (&mut self.next_xs, &mut self.next_ys, &mut self.next_ths);
        systematic(&self.ws[..n], kept, self.rng.random(), |i| {
            (nx[k], ny[k], nt[k]) = (xs[i], ys[i], ths[i]);
            k += 1;
        });
        for j in kept..total {
            let q = self.random_pose();
            (self.next_xs[j], self.next_ys[j], self.next_ths[j]) = (q.x, q.y, q.theta);
        }
        std::mem::swap(&mut self.xs, &mut self.next_xs);
        std::mem::swap(&mut self.ys, &mut self.next_ys);
        std::mem::swap(&mut self.ths, &mut self.next_ths);
        self.n = total;
        let w = 1.0 / total as f64;
        self.ws[..total].iter_mut().for_each(|x| *x = w);
        self.uniform = true;
    }

    /// Weighted mean (circular for yaw) and covariance of the particles, whose heading cos/sin
    /// must be cached.
    fn weighted_estimate(&self) -> PoseEstimate {
        let n = self.n;
        let (mut mx, mut my, mut mc, mut ms) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let w = self.ws[i];
            mx += w * self.xs[i];
            my += w * self.ys[i];
            mc += w * self.cos[i];
            ms += w * self.sin[i];
        }
        let yaw = ms.atan2(mc);
        let mut cov = [[0.0; 3]; 3];
        for i in 0..n {
            let w = self.ws[i];
            let d = [
                self.xs[i] - mx,
                self.ys[i] - my,
                wrap_near(self.ths[i] - yaw),
            ];
            for (r, row) in cov.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v += w * d[r] * d[c];
                }
            }
        }
        PoseEstimate {
            pose: Pose2::new(mx, my, yaw),
            cov,
            particles: n,
        }
    }
}

/// Low-variance (systematic) resampling, Thrun table 4.4: `m` draws at the points
/// `(u + j) / m` of the weights' cumulative sum, `u` in [0, 1); calls `pick` with each drawn
/// index in order. Weights must sum to 1.
fn systematic(ws: &[f64], m: usize, u: f64, mut pick: impl FnMut(usize)) {
    if m == 0 || ws.is_empty() {
        return;
    }
    let step = 1.0 / m as f64;
    let mut target = u * step;
    let mut cum = ws[0];
    let mut i = 0;
    for _ in 0..m {
        while target > cum && i + 1 < ws.len() {
            i += 1;
            cum += ws[i];
        }
        pick(i);
        target += step;
    }
}

/// Lower Cholesky factor of a 3×3 covariance; the square roots of the (clamped) diagonal when it
/// is not positive definite.
fn cholesky(c: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    let mut ok = true;
    for i in 0..3 {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                let d = c[i][i] - s;
                if !(d > 0.0 && d.is_finite()) {
                    ok = false;
                }
                l[i][j] = d.max(0.0).sqrt();
            } else {
                l[i][j] = if l[j][j] > 0.0 {
                    (c[i][j] - s) / l[j][j]
                } else {
                    0.0
                };
            }
        }
    }
    if ok && l.iter().flatten().all(|v| v.is_finite()) {
        return l;
    }
    let mut d = [[0.0; 3]; 3];
    for i in 0..3 {
        let v = c[i][i];
        d[i][i] = if v.is_finite() {
            v.max(0.0).sqrt()
        } else {
            0.0
        };
    }
    d
}

/// Calibration listens to updates whose position variance (x + y) is below this, ...
const CALIBRATE_MAX_VAR_M2: f64 = 0.05 * 0.05;
/// ... over a step that turned less than this (rad), ...
const CALIBRATE_MAX_TURN: f64 = 0.05;
/// ... and whose along-track correction is less than this (m): a bigger one is a jump.
const CALIBRATE_MAX_JUMP_M: f64 = 0.05;

/// The scan matcher runs while the belief's position variance (x + y) is below this: 0.5 m
/// standard deviation on each axis, twice the spread of a start set by hand
/// ([`crate::cmd::localize::INIT_STD_XY_M`]).
const MATCH_MAX_VAR_M2: f64 = 0.5;

fn check(p: &AmclParams) -> Result<(), AmclError> {
    let bad = |name: &'static str, msg: &str| {
        Err(AmclError::BadParameter {
            name,
            msg: msg.to_string(),
        })
    };
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let non_negative = |v: f64| v.is_finite() && v >= 0.0;
    if p.min_particles == 0 {
        return bad("min_particles", "must be at least 1");
    }
    if p.max_particles < p.min_particles || p.max_particles > MAX_PARTICLES_LIMIT {
        return bad(
            "max_particles",
            &format!("must be between min_particles and {MAX_PARTICLES_LIMIT}"),
        );
    }
    if !(positive(p.beam_exponent) && p.beam_exponent <= 1.0) {
        return bad("beam_exponent", "must be in (0, 1]");
    }
    if !positive(p.kld_err) {
        return bad("kld_err", "must be a positive number");
    }
    if !p.kld_z.is_finite() {
        return bad("kld_z", "must be a number");
    }
    if !p.alpha.iter().all(|&a| non_negative(a)) {
        return bad("alpha", "must be non-negative numbers");
    }
    if p.laser_max_beams == 0 {
        return bad("laser_max_beams", "must be at least 1");
    }
    if !positive(p.z_hit) || !positive(p.z_rand) {
        return bad("z_hit/z_rand", "must be positive numbers");
    }
    for (name, v) in [
        ("sigma_hit", p.sigma_hit),
        ("laser_max_range", p.laser_max_range),
        ("likelihood_max_dist", p.likelihood_max_dist),
    ] {
        if !positive(v) {
            return bad(name, "must be a positive number");
        }
    }
    if !non_negative(p.update_min_d) || !non_negative(p.update_min_a) {
        return bad("update_min_d/update_min_a", "must be non-negative numbers");
    }
    if p.resample_interval == 0 {
        return bad("resample_interval", "must be at least 1");
    }
    for (name, v) in [
        ("recovery_alpha_slow", p.recovery_alpha_slow),
        ("recovery_alpha_fast", p.recovery_alpha_fast),
    ] {
        if !(non_negative(v) && v <= 1.0) {
            return bad(name, "must be in [0, 1]");
        }
    }
    if !(non_negative(p.odom_scale_gain) && p.odom_scale_gain <= 1.0) {
        return bad("odom_scale_gain", "must be in [0, 1]");
    }
    if !(non_negative(p.odom_scale_limit) && p.odom_scale_limit < 0.5) {
        return bad("odom_scale_limit", "must be in [0, 0.5)");
    }
    if !(non_negative(p.unmapped_beam_m) && p.unmapped_beam_m <= p.likelihood_max_dist) {
        return bad("unmapped_beam_m", "must be in [0, likelihood_max_dist]");
    }
    if !(non_negative(p.unmapped_max_fraction) && p.unmapped_max_fraction <= 1.0) {
        return bad("unmapped_max_fraction", "must be in [0, 1]");
    }
    p.scan_match.check().or_else(|msg| bad("scan_match", msg))?;
    let lp = p.laser_pose;
    if !(lp.x.is_finite() && lp.y.is_finite() && lp.theta.is_finite()) {
        return bad("laser_pose", "must be finite");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn systematic_draws_in_proportion() {
        let ws = [0.5, 0.0, 0.25, 0.25];
        let mut counts = [0; 4];
        systematic(&ws, 8, 0.3, |i| counts[i] += 1);
        assert_eq!(counts, [4, 0, 2, 2]);
        let mut order = Vec::new();
        systematic(&ws, 3, 0.99, |i| order.push(i));
        assert_eq!(order, vec![0, 2, 3]);
    }

    #[test]
    fn cholesky_factors_and_falls_back() {
        let c = [[4.0, 2.0, 0.0], [2.0, 5.0, 1.0], [0.0, 1.0, 2.0]];
        let l = cholesky(&c);
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| l[i][k] * l[j][k]).sum();
                assert!((v - c[i][j]).abs() < 1e-12);
            }
        }
        let bad = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 4.0]];
        let l = cholesky(&bad);
        assert_eq!(l, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
    }

    /// A 6 × 4 m room (0.05 m cells) and, from (3, 2) facing +x, a scan of 50 beams over
    /// ±0.3 rad that all reach the east wall, but for the first `short` of them, which stop
    /// 0.5 m before it (on a box the map does not have).
    fn room_and_scan(short: usize) -> (OccupancyGrid, LaserScan) {
        let mut g = OccupancyGrid::new(120, 80, 0.05, Pose2::default(), Cell::Free);
        for y in 0..80 {
            g.set(119, y, Cell::Occupied);
        }
        let laser_x = 3.0 + AmclParams::default().laser_pose.x;
        let (n, a0) = (50, -0.3);
        let inc = 0.6 / (n - 1) as f64;
        let ranges = (0..n)
            .map(|i| {
                let to_wall = (5.975 - laser_x) / (a0 + i as f64 * inc).cos();
                (if i < short { to_wall - 0.5 } else { to_wall }) as f32
            })
            .collect();
        let scan = LaserScan {
            stamp_ns: 0,
            angle_min_rad: a0,
            angle_increment_rad: inc,
            range_max_m: 30.0,
            ranges,
        };
        (g, scan)
    }

    #[test]
    fn beams_the_map_does_not_explain_are_left_out_unless_they_are_most() {
        let at = Pose2::new(3.0, 2.0, 0.0);
        let (g, scan) = room_and_scan(10);
        let mut amcl = Amcl::new(&g, AmclParams::default(), 0).unwrap();
        assert_eq!(amcl.prepare_beams(&scan, None), 50);
        assert_eq!(amcl.prepare_beams(&scan, Some(at)), 40);
        // Every beam kept ends on the wall: its x (base frame, cells) is the wall's.
        let wall = (5.975 - 3.0) / 0.05;
        assert!(amcl
            .beam_x
            .iter()
            .all(|&x| (f64::from(x) - wall).abs() < 1.0));
        // Seen from a pose 0.3 m off, most beams disagree: the pose, not the scene, is wrong,
        // and every beam counts.
        assert_eq!(
            amcl.prepare_beams(&scan, Some(Pose2::new(2.7, 2.0, 0.0))),
            50
        );
        let (g, scan) = room_and_scan(30);
        let mut amcl = Amcl::new(&g, AmclParams::default(), 0).unwrap();
        assert_eq!(amcl.prepare_beams(&scan, Some(at)), 50);
        // In the filter: the first update after an initialisation has no prediction to judge
        // from; the next one (the base moved 6 cm) leaves the box out, unless told not to.
        let (g, scan) = room_and_scan(10);
        for (unmapped_beam_m, second) in [(0.15, 40), (0.0, 50)] {
            let p = AmclParams {
                unmapped_beam_m,
                ..AmclParams::default()
            };
            let mut amcl = Amcl::new(&g, p, 0).unwrap();
            amcl.init_pose(at, [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]);
            assert!(amcl.update(Pose2::default(), &scan));
            assert_eq!(amcl.beam_x.len(), 50);
            assert!(amcl.update(Pose2::new(0.06, 0.0, 0.0), &scan));
            assert_eq!(
                amcl.beam_x.len(),
                second,
                "unmapped_beam_m {unmapped_beam_m}"
            );
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        let map = OccupancyGrid::new(20, 20, 0.05, Pose2::default(), Cell::Free);
        for p in [
            AmclParams {
                min_particles: 0,
                ..AmclParams::default()
            },
            AmclParams {
                max_particles: 10,
                ..AmclParams::default()
            },
            AmclParams {
                sigma_hit: f64::NAN,
                ..AmclParams::default()
            },
            AmclParams {
                alpha: [0.1, -0.1, 0.0, 0.0],
                ..AmclParams::default()
            },
        ] {
            assert!(matches!(
                Amcl::new(&map, p, 0),
                Err(AmclError::BadParameter { .. })
            ));
        }
        let walls = OccupancyGrid::new(20, 20, 0.05, Pose2::default(), Cell::Occupied);
        assert_eq!(
            Amcl::new(&walls, AmclParams::default(), 0).err(),
            Some(AmclError::NoFreeSpace)
        );
    }
}
