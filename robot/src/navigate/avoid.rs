//! Reactive obstacle avoidance after Guzzi et al., "Human-friendly robot navigation in dynamic
//! environments", ICRA 2013 (the "HL", human-like, behaviour of the navground project): among the
//! headings in the field of view, take the one along which the robot, driving until the first
//! (inflated) obstacle, would come nearest to the target; drive along it at a speed that leaves a
//! fixed time to collision.
//!
//! Everything is in the robot frame (x forward, y left), so the current heading is 0. The scan is
//! consumed point by point: each point, inflated to a disc of radius `robot_radius + margin`,
//! shortens only the headings within `±asin(R/d)` of its bearing, and headings already known to
//! be shorter than the point's distance are skipped, so a step costs a fraction of
//! O(points × headings) while giving the same free distances.
//!
//! Naming: `tau_s` here is the time-to-collision constant (navground names it `eta`); `eta_s`
//! is the relaxation time of the turn toward the chosen heading.

use core::f64::consts::PI;
use shared::geometry::Point2;

/// Tuning of [`Hl`]. Non-finite or out-of-range values are replaced by the defaults in
/// [`Hl::new`], so a bad configuration cannot make the controller misbehave.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HlParams {
    /// Radius of the disc that covers the footprint.
    pub robot_radius_m: f64,
    /// Clearance kept on top of the radius: obstacles are inflated by `radius + margin`.
    pub safety_margin_m: f64,
    /// How far along each heading obstacles are looked for.
    pub horizon_m: f64,
    /// Candidate headings lie within ± this of the current heading (clamped to π).
    pub fov_half_rad: f64,
    /// Number of candidate headings spread evenly over the field of view (at least 2).
    pub headings: usize,
    /// Time to collision kept while driving: `v = min(v_max, free / tau)`.
    pub tau_s: f64,
    /// Relaxation time of the turn: `w = heading_error / eta`.
    pub eta_s: f64,
    /// Cruise speed of the tour.
    pub max_speed_mps: f64,
    pub max_angular_radps: f64,
    /// Limits both speeding up and braking, except for the emergency stop.
    pub max_accel_mps2: f64,
    pub max_angular_accel_radps2: f64,
    /// A raw scan point closer than this (from the robot centre) in front of the robot (x > 0,
    /// within the robot's width) stops it at once, bypassing the deceleration limit.
    pub stop_distance_m: f64,
    /// Preference for passing an obstacle on the shelf side, as the margin in cos(detour angle)
    /// by which the other side must be better to win; 0 disables it.
    pub shelf_bias: f64,
}

impl Default for HlParams {
    /// Reasons for the values: the robot disc and margin match the Scarab platform (paper III-B)
    /// with 10 cm to spare; 4 m covers a shelf aisle's length of interest at tour speed (8 s
    /// ahead). `tau = 1 s` makes `v_max / tau` equal the 0.5 m/s² deceleration limit, so the
    /// `free/tau` profile toward a static obstacle never asks for more braking than allowed.
    /// `eta = 0.5 s` turns a 45° error at the 1.5 rad/s limit. `shelf_bias = 0.1` lets the shelf
    /// side win unless the far side needs a clearly smaller detour (e.g. 30° on the shelf side
    /// still beats 17° on the far side).
    fn default() -> Self {
        Self {
            robot_radius_m: 0.30,
            safety_margin_m: 0.10,
            horizon_m: 4.0,
            fov_half_rad: 100f64.to_radians(),
            headings: 181,
            tau_s: 1.0,
            eta_s: 0.5,
            max_speed_mps: 0.5,
            max_angular_radps: 1.5,
            max_accel_mps2: 0.5,
            max_angular_accel_radps2: 3.0,
            stop_distance_m: 0.35,
            shelf_bias: 0.1,
        }
    }
}

impl HlParams {
    /// Replaces every value that would break the geometry (non-finite, negative, zero where a
    /// division or a disc needs it) by its default.
    fn sanitized(self) -> Self {
        let mut s = self.sanitized_values();
        // The default's reasoning at any speed: with `tau >= v_max / a_max` the `free/tau`
        // profile never asks for more braking than the deceleration limit allows (a tour
        // driven at 1 m/s with tau = 1 s overshot corners into the wall).
        if s.max_accel_mps2 > 0.0 {
            s.tau_s = s.tau_s.max(s.max_speed_mps / s.max_accel_mps2);
        }
        s
    }

    fn sanitized_values(self) -> Self {
        let d = Self::default();
        let positive = |v: f64, def: f64| if v.is_finite() && v > 0.0 { v } else { def };
        let non_negative = |v: f64, def: f64| if v.is_finite() && v >= 0.0 { v } else { def };
        Self {
            robot_radius_m: positive(self.robot_radius_m, d.robot_radius_m),
            safety_margin_m: non_negative(self.safety_margin_m, d.safety_margin_m),
            horizon_m: positive(self.horizon_m, d.horizon_m),
            fov_half_rad: positive(self.fov_half_rad, d.fov_half_rad).min(PI),
            headings: self.headings.max(2),
            tau_s: positive(self.tau_s, d.tau_s),
            eta_s: positive(self.eta_s, d.eta_s),
            max_speed_mps: non_negative(self.max_speed_mps, d.max_speed_mps),
            max_angular_radps: non_negative(self.max_angular_radps, d.max_angular_radps),
            max_accel_mps2: non_negative(self.max_accel_mps2, d.max_accel_mps2),
            max_angular_accel_radps2: non_negative(
                self.max_angular_accel_radps2,
                d.max_angular_accel_radps2,
            ),
            stop_distance_m: non_negative(self.stop_distance_m, d.stop_distance_m),
            shelf_bias: non_negative(self.shelf_bias, d.shelf_bias),
        }
    }
}

/// A differential-drive command.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Twist {
    pub v_mps: f64,
    pub w_radps: f64,
}

/// Which side the shelf being photographed is on, relative to the direction of travel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShelfSide {
    None,
    Left,
    Right,
}

/// One step's decision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AvoidOutput {
    /// The command after the acceleration limits.
    pub cmd: Twist,
    /// The chosen heading in the robot frame (the target bearing when nothing makes progress).
    pub heading_rad: f64,
    /// Free distance along the chosen heading, up to the horizon.
    pub free_m: f64,
    /// No heading brings the robot nearer the target, or the stop distance is violated.
    pub blocked: bool,
    /// The emergency stop fired: a raw scan point is within the stop distance in front.
    pub stop: bool,
}

/// The HL controller. Holds no state between steps other than its buffers, so the same inputs
/// always give the same output.
#[derive(Clone, Debug)]
pub struct Hl {
    params: HlParams,
    /// Candidate headings, ascending from `-fov_half` to `+fov_half`.
    angles: Vec<f64>,
    cos: Vec<f64>,
    sin: Vec<f64>,
    /// Free distance along each candidate heading, from the last step.
    free: Vec<f64>,
    /// Cost of each candidate heading, from the last step.
    costs: Vec<f64>,
    /// Per block of [`BLOCK`] headings, (largest free distance after the first sweep pass + R)²:
    /// a point farther than that cannot shorten any heading of the block.
    block_bound2: Vec<f64>,
    /// The current chunk's usable points, capacity [`CHUNK`].
    prepared: Vec<Prepared>,
    /// Candidate headings per radian.
    per_rad: f64,
    /// The CPU has AVX, so the sweep's inner loop runs 4 lanes wide.
    avx: bool,
}

/// Relative slack below which a cost counts as no progress (rounding of `D² + f² − 2Df·cos`).
const PROGRESS_EPS: f64 = 1e-9;
/// Scan points prepared at a time; bounds from earlier chunks stay valid for later ones, so any
/// scan size is handled without allocating. 2048 covers one scan of common 2-D lidars.
const CHUNK: usize = 2048;
/// Headings per block of the sweep's pruning bound: small enough to prune tightly, large enough
/// that the skipped arithmetic outweighs the test.
const BLOCK: usize = 4;
/// Widening of each point's heading range, above the error of [`approx_atan2`] twice over (bearing
/// and half-width).
const ANGLE_SLACK: f64 = 0.004;
/// Reachable points this close in distance to the target count as equally good.
const TIE_M: f64 = 0.005;
/// A best heading that brings the robot less than this nearer the target counts as blocked, so
/// the robot stops and says so rather than creeping ever slower toward an obstacle.
const MIN_PROGRESS_M: f64 = 0.01;
/// Targets nearer than this count as reached.
const REACHED_M: f64 = 1e-6;

impl Hl {
    pub fn new(params: HlParams) -> Self {
        let params = params.sanitized();
        let n = params.headings;
        let step_rad = 2.0 * params.fov_half_rad / (n - 1) as f64;
        let angles: Vec<f64> = (0..n)
            .map(|i| -params.fov_half_rad + i as f64 * step_rad)
            .collect();
        let cos = angles.iter().map(|a| a.cos()).collect();
        let sin = angles.iter().map(|a| a.sin()).collect();
        Self {
            params,
            angles,
            cos,
            sin,
            free: vec![params.horizon_m; n],
            costs: vec![0.0; n],
            block_bound2: vec![0.0; n.div_ceil(BLOCK)],
            prepared: Vec::with_capacity(CHUNK),
            per_rad: 1.0 / step_rad,
            #[cfg(target_arch = "x86_64")]
            avx: std::arch::is_x86_feature_detected!("avx"),
            #[cfg(not(target_arch = "x86_64"))]
            avx: false,
        }
    }

    /// The parameters in use (after sanitising).
    pub fn params(&self) -> &HlParams {
        &self.params
    }

    /// The candidate headings (robot frame), ascending.
    pub fn headings(&self) -> &[f64] {
        &self.angles
    }

    /// Free distance along each of [`Hl::headings`] as computed by the last [`Hl::step`], for
    /// logging and display.
    pub fn free_distances(&self) -> &[f64] {
        &self.free
    }

    /// obstacles: scan points in the ROBOT frame (x forward, y left), metres, any count (typically
    /// ≤ 1081); non-finite points are ignored. target: the point to head for, robot frame.
    /// current: the robot's current twist (for acceleration limits). dt: seconds since the
    /// previous command (non-finite or negative counts as 0, which holds the current twist).
    /// side: which side to prefer when an obstacle forces a detour.
    ///
    /// The speed depends on the free distance, not on the target distance, so the robot does
    /// not slow down for a waypoint: the caller advances to the next one (or stops at the last).
    pub fn step(
        &mut self,
        obstacles: &[Point2],
        target: Point2,
        current: Twist,
        dt: f64,
        side: ShelfSide,
    ) -> AvoidOutput {
        let p = self.params;
        let target_ok = target.x.is_finite() && target.y.is_finite();
        let target_dist = if target_ok { target.norm() } else { 0.0 };
        let target_bearing = if target_ok {
            target.y.atan2(target.x)
        } else {
            0.0
        };
        let (s0, c0) = target_bearing.sin_cos();

        let sweep = self.sweep(obstacles, c0, s0);
        let (free_toward_target, nearest2, stop) =
            (sweep.free_toward_target, sweep.nearest2, sweep.stop);

        let (heading, free_m, blocked) = if target_dist < REACHED_M {
            (0.0, self.free_at_zero(), false)
        } else {
            self.choose(
                target_dist,
                target_bearing,
                c0,
                s0,
                free_toward_target,
                side,
            )
        };

        let (v_des, w_des) = if blocked || target_dist < REACHED_M {
            // Blocked: face the target and wait (a disc turning in place sweeps nothing new).
            let w = if target_dist < REACHED_M {
                0.0
            } else {
                heading / p.eta_s
            };
            (0.0, w.clamp(-p.max_angular_radps, p.max_angular_radps))
        } else {
            (
                p.max_speed_mps.min(free_m / p.tau_s) * heading.cos().max(0.0),
                (heading / p.eta_s).clamp(-p.max_angular_radps, p.max_angular_radps),
            )
        };

        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let cur_v = if current.v_mps.is_finite() {
            current.v_mps
        } else {
            0.0
        };
        let cur_w = if current.w_radps.is_finite() {
            current.w_radps
        } else {
            0.0
        };
        let dv = p.max_accel_mps2 * dt;
        let dw = p.max_angular_accel_radps2 * dt;
        let mut cmd = Twist {
            v_mps: v_des.clamp(cur_v - dv, cur_v + dv),
            w_radps: w_des.clamp(cur_w - dw, cur_w + dw),
        };
        if stop {
            // Braking at the acceleration limit would cover metres at tour speed; the obstacle is
            // centimetres away, so the stop bypasses the limit.
            cmd.v_mps = 0.0;
            // The footprint is a disc, so turning in place sweeps nothing new unless the scan
            // already touches it.
            if nearest2 < p.robot_radius_m * p.robot_radius_m {
                cmd.w_radps = 0.0;
            }
        }
        AvoidOutput {
            cmd,
            heading_rad: heading,
            free_m,
            blocked: blocked || stop || !target_ok,
            stop,
        }
    }

    /// Fills `free` from the scan, and measures what the stop and the target ray need.
    ///
    /// Two passes per chunk of [`CHUNK`] points, for speed with an exact result: the first
    /// bounds the free distance of the heading nearest each point's bearing from above, which
    /// bounds every block of headings; the second applies each point exactly to its whole range
    /// but skips blocks whose bound is already below the point's nearest possible contribution
    /// (`d − R`). A value left by the first pass is never the final one unless exact: the point
    /// that wrote it lowers the same heading to its exact distance in the second pass.
    fn sweep(&mut self, obstacles: &[Point2], c0: f64, s0: f64) -> Sweep {
        let p = self.params;
        let inflated = p.robot_radius_m + p.safety_margin_m;
        let inflated2 = inflated * inflated;
        let inv_inflated = 1.0 / inflated;
        let reach2 = (p.horizon_m + inflated) * (p.horizon_m + inflated);
        let stop2 = p.stop_distance_m * p.stop_distance_m;
        let n = self.free.len();

        self.free.fill(p.horizon_m);
        let mut out = Sweep {
            free_toward_target: p.horizon_m,
            nearest2: f64::INFINITY,
            stop: false,
        };
        for chunk in obstacles.chunks(CHUNK) {
            // Within capacity: never reallocates.
            self.prepared.clear();
            for q in chunk {
                let d2 = q.x * q.x + q.y * q.y;
                // Infinite coordinates give an infinite or NaN d2.
                if d2.is_nan() || d2 > reach2 {
                    continue;
                }
                out.nearest2 = out.nearest2.min(d2);
                if d2 < stop2 && q.x > 0.0 && q.y.abs() < p.robot_radius_m {
                    out.stop = true;
                }
                let inside = d2 <= inflated2;
                lower(&mut out.free_toward_target, *q, inside, inflated2, c0, s0);
                // The bearing and half-width only bound which headings to test, so a fast
                // approximation widened by its error bound is enough; the test itself is exact.
                let bearing = approx_atan2(q.y, q.x);
                let half = if inside {
                    PI / 2.0
                } else {
                    approx_atan2(inflated, (d2 - inflated2).sqrt())
                } + ANGLE_SLACK;
                let k = (bearing + p.fov_half_rad) * self.per_rad + 0.5;
                if k >= 0.0 && k < n as f64 {
                    let k = k as usize;
                    let (c, s) = (self.cos[k], self.sin[k]);
                    let along = q.x * c + q.y * s;
                    let across = q.y * c - q.x * s;
                    let disc = inflated2 - across * across;
                    if along > 0.0 && disc >= 0.0 {
                        // An upper bound of this point's exact distance along heading k
                        // (√disc ≥ disc / R as disc ≤ R²; the nanometre covers rounding), so no
                        // square root, and pass two still leaves the exact value.
                        let bound = if inside {
                            0.0
                        } else {
                            along - disc * inv_inflated + 1e-9
                        };
                        self.free[k] = self.free[k].min(bound);
                    }
                }
                self.prepared.push(Prepared {
                    q: *q,
                    d2,
                    inside,
                    lo: bearing - half,
                    hi: bearing + half,
                });
            }
            for (b, bound) in self.block_bound2.iter_mut().enumerate() {
                let top = self.free[b * BLOCK..((b + 1) * BLOCK).min(n)]
                    .iter()
                    .fold(0.0, |m: f64, f| m.max(*f));
                *bound = (top + inflated) * (top + inflated);
            }
            for i in 0..self.prepared.len() {
                let pt = self.prepared[i];
                self.shorten(&pt, pt.lo, pt.hi);
                if pt.lo < -PI {
                    self.shorten(&pt, pt.lo + 2.0 * PI, PI);
                }
                if pt.hi > PI {
                    self.shorten(&pt, -PI, pt.hi - 2.0 * PI);
                }
            }
        }
        out
    }

    /// Lowers the free distance of the candidate headings between `lo` and `hi` (radians) for
    /// the scan point `pt`.
    fn shorten(&mut self, pt: &Prepared, lo: f64, hi: f64) {
        let p = &self.params;
        let inflated = p.robot_radius_m + p.safety_margin_m;
        let inflated2 = inflated * inflated;
        let last = (self.angles.len() - 1) as f64;
        let a = (lo + p.fov_half_rad) * self.per_rad;
        let b = (hi + p.fov_half_rad) * self.per_rad;
        if b < 0.0 || a > last {
            return;
        }
        // ceil(a) and floor(b) + 1 by truncation (both non-negative here), which is cheaper
        // than the library calls on the baseline x86-64 target.
        let first = if a <= 0.0 {
            0
        } else {
            let t = a as usize;
            t + usize::from((t as f64) < a)
        };
        let end = b.min(last) as usize + 1;
        if first >= end {
            return;
        }
        let (q, d2) = (pt.q, pt.d2);
        if pt.inside {
            let free = &mut self.free[first..end];
            let cos = &self.cos[first..end];
            let sin = &self.sin[first..end];
            for ((f, c), s) in free.iter_mut().zip(cos).zip(sin) {
                lower(f, q, true, inflated2, *c, *s);
            }
            return;
        }
        // Runs of consecutive blocks the point may still improve (bound > d ⟺ bound² > d²).
        let keep = |i: usize, bounds: &[f64]| bounds[i / BLOCK] > d2;
        let mut i = first;
        while i < end {
            if !keep(i, &self.block_bound2) {
                i = ((i / BLOCK + 1) * BLOCK).min(end);
                continue;
            }
            let mut j = ((i / BLOCK + 1) * BLOCK).min(end);
            while j < end && keep(j, &self.block_bound2) {
                j = ((j / BLOCK + 1) * BLOCK).min(end);
            }
            let (free, cos, sin) = (&mut self.free[i..j], &self.cos[i..j], &self.sin[i..j]);
            #[cfg(target_arch = "x86_64")]
            if self.avx {
                // SAFETY: `avx` is only set when the CPU reports AVX (see `new`).
                unsafe { lower_run_avx(free, cos, sin, q, inflated2) };
                i = j;
                continue;
            }
            lower_run(free, cos, sin, q, inflated2);
            i = j;
        }
    }

    /// Free distance along the candidate nearest straight ahead (only reported).
    fn free_at_zero(&self) -> f64 {
        let i =
            ((self.params.fov_half_rad * self.per_rad).round() as usize).min(self.free.len() - 1);
        self.free[i]
    }

    /// The HL choice: minimise the distance² from the reachable point to the target. Returns
    /// (heading, free distance along it, blocked).
    fn choose(
        &mut self,
        target_dist: f64,
        target_bearing: f64,
        c0: f64,
        s0: f64,
        free_toward_target: f64,
        side: ShelfSide,
    ) -> (f64, f64, bool) {
        let p = &self.params;
        // Beyond a kilometre only the bearing matters; the cap keeps D² finite.
        let d = target_dist.min(1e3);
        let reach = d.min(p.horizon_m);
        let cost = |f: f64, cos_err: f64| {
            let f = f.min(d);
            d * d + f * f - 2.0 * d * f * cos_err
        };
        // The bias only applies when something sits between the robot and the target, so it
        // cannot bend the path in free space.
        let deflected = free_toward_target < reach * (1.0 - PROGRESS_EPS);
        let sign = match side {
            ShelfSide::None => 0.0,
            ShelfSide::Left => 1.0,
            ShelfSide::Right => -1.0,
        };
        let penalty = if deflected {
            p.shelf_bias * 2.0 * d * reach
        } else {
            0.0
        };

        // The exact target bearing is a candidate too, so an unobstructed target is tracked
        // exactly rather than to the nearest grid heading.
        let target_cost = if target_bearing.abs() <= p.fov_half_rad {
            cost(free_toward_target, 1.0)
        } else {
            f64::INFINITY
        };
        let mut best_cost = target_cost;
        for i in 0..self.angles.len() {
            let cos_err = c0 * self.cos[i] + s0 * self.sin[i];
            let mut c = cost(self.free[i], cos_err);
            if sign * (self.angles[i] - target_bearing) < 0.0 {
                c += penalty;
            }
            self.costs[i] = c;
            best_cost = best_cost.min(c);
        }
        // Reachable points within TIE_M of the best (in distance to the target) are equally good;
        // of those take the heading nearest the target bearing. Without this, the millimetre
        // scallops of the inflated scan decide, and near a wall (where every heading reaches
        // about the same point) the robot would swing around while creeping.
        let limit = best_cost + TIE_M * (2.0 * best_cost.max(0.0).sqrt() + TIE_M);
        let mut pick = (target_bearing, free_toward_target, f64::NEG_INFINITY);
        if target_cost <= limit {
            pick.2 = 1.0;
        }
        for i in 0..self.angles.len() {
            if self.costs[i] <= limit {
                // Clamped so a grid heading on the target bearing cannot beat it by rounding.
                let cos_err = (c0 * self.cos[i] + s0 * self.sin[i]).min(1.0);
                if cos_err > pick.2 {
                    pick = (self.angles[i], self.free[i], cos_err);
                }
            }
        }
        // Progress is judged on the geometric cost alone: the bias may reorder headings but
        // must not invent progress.
        let progress = d - cost(pick.1, pick.2).max(0.0).sqrt();
        if progress >= MIN_PROGRESS_M.min(0.5 * d) {
            (pick.0, pick.1, false)
        } else {
            (target_bearing, free_toward_target, true)
        }
    }
}

/// Lowers `free` to the distance the robot centre can travel along the unit direction (c, s)
/// before entering the disc of radius √inflated2 around `q`, if that is shorter. Inside the disc
/// (`inside`), directions that move away from `q` stay free and the others are blocked at once.
/// The square root is only taken when the distance is known to be shorter, which is rare once
/// the nearest points have been seen; that keeps the per-heading test to a few multiplications.
#[inline(always)]
fn lower(free: &mut f64, q: Point2, inside: bool, inflated2: f64, c: f64, s: f64) {
    let along = q.x * c + q.y * s;
    if along <= 0.0 {
        return;
    }
    if inside {
        *free = 0.0;
        return;
    }
    let across = q.y * c - q.x * s;
    let disc = inflated2 - across * across;
    if disc < 0.0 {
        return;
    }
    // along − √disc < free  ⟺  gap < √disc.
    let gap = along - *free;
    if gap < 0.0 || gap * gap < disc {
        *free = along - disc.sqrt();
    }
}

/// [`lower`] over a run of headings for a point outside its inflated disc, written without
/// branches so it vectorises: the square root costs less than the mispredicted tests it replaces.
#[inline(always)]
fn lower_run(free: &mut [f64], cos: &[f64], sin: &[f64], q: Point2, inflated2: f64) {
    for ((f, c), s) in free.iter_mut().zip(cos).zip(sin) {
        let along = q.x * c + q.y * s;
        let across = q.y * c - q.x * s;
        let disc = inflated2 - across * across;
        let cand = along - disc.max(0.0).sqrt();
        let hit = along > 0.0 && disc >= 0.0 && cand < *f;
        *f = if hit { cand } else { *f };
    }
}

/// A usable scan point with what both sweep passes need.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    q: Point2,
    d2: f64,
    /// Inside its own inflated disc.
    inside: bool,
    /// Heading range it may shorten (radians, possibly beyond ±π).
    lo: f64,
    hi: f64,
}

/// [`lower_run`] compiled for 4-lane AVX instead of 2-lane SSE2: the same operations in the same
/// order (no fused multiply-add), so both give bit-identical results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn lower_run_avx(free: &mut [f64], cos: &[f64], sin: &[f64], q: Point2, inflated2: f64) {
    lower_run(free, cos, sin, q, inflated2);
}

/// What the scan sweep measures besides the free distances.
struct Sweep {
    free_toward_target: f64,
    /// Squared distance of the nearest usable scan point.
    nearest2: f64,
    /// A raw point is within the stop distance in the front band.
    stop: bool,
}

/// atan2 to within 0.0015 rad (< [`ANGLE_SLACK`]), with the polynomial of Rajan et al., "Efficient
/// approximations for the arctangent function", IEEE Signal Processing Magazine 2006 (eq. 7),
/// on the octant-reduced ratio.
fn approx_atan2(y: f64, x: f64) -> f64 {
    use core::f64::consts::{FRAC_PI_2, FRAC_PI_4};
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    let (z, steep) = if ay <= ax {
        (ay / ax, false)
    } else {
        (ax / ay, true)
    };
    let mut a = FRAC_PI_4 * z - z * (z - 1.0) * (0.2447 + 0.0663 * z);
    if steep {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hl() -> Hl {
        Hl::new(HlParams::default())
    }

    #[test]
    fn tau_keeps_the_speed_profile_within_the_braking_limit_at_any_speed() {
        // The default: 0.5 m/s over 0.5 m/s² is the default 1 s.
        assert_eq!(hl().params().tau_s, 1.0);
        let fast = Hl::new(HlParams {
            max_speed_mps: 1.0,
            ..HlParams::default()
        });
        assert_eq!(fast.params().tau_s, 2.0);
        let slow = Hl::new(HlParams {
            max_speed_mps: 0.2,
            ..HlParams::default()
        });
        assert_eq!(slow.params().tau_s, 1.0, "a longer tau is kept");
    }

    /// Brute force: smallest positive root of |t·u − q| = R along every heading.
    fn naive_free(h: &Hl, pts: &[Point2]) -> Vec<f64> {
        let r = h.params.robot_radius_m + h.params.safety_margin_m;
        h.angles
            .iter()
            .map(|a| {
                let (s, c) = a.sin_cos();
                let mut best = h.params.horizon_m;
                for q in pts {
                    let inside = q.norm() <= r;
                    let b = q.x * c + q.y * s;
                    let disc = b * b - (q.x * q.x + q.y * q.y - r * r);
                    let t = if inside {
                        if b > 0.0 {
                            0.0
                        } else {
                            f64::INFINITY
                        }
                    } else if disc >= 0.0 && b > 0.0 {
                        b - disc.sqrt()
                    } else {
                        f64::INFINITY
                    };
                    best = best.min(t);
                }
                best
            })
            .collect()
    }

    #[test]
    fn polar_free_distance_matches_brute_force() {
        let mut h = hl();
        // A deterministic spread of points, some inside the inflated disc, some behind, some
        // beyond the horizon, some across the ±π seam.
        let pts: Vec<Point2> = (0..400)
            .map(|k| {
                let a = -PI + (k as f64 * 2.399_963) % (2.0 * PI);
                let d = 0.2 + (k as f64 * 0.618_034) % 5.0;
                Point2::new(d * a.cos(), d * a.sin())
            })
            .collect();
        let naive = naive_free(&h, &pts);
        let t = Point2::new(3.0, 0.0);
        let out = h.step(&pts, t, Twist::default(), 0.025, ShelfSide::None);
        let blocked_somewhere = h.free.iter().filter(|f| **f < 4.0).count();
        assert!(blocked_somewhere > 50, "{blocked_somewhere}");
        for (i, (a, b)) in h.free.iter().zip(&naive).enumerate() {
            assert!((a - b).abs() < 1e-9, "heading {i}: {a} vs {b}");
        }
        // The 2-lane fallback gives bit-identical results to the AVX loop (when there is one).
        let mut narrow = hl();
        narrow.avx = false;
        let out_narrow = narrow.step(&pts, t, Twist::default(), 0.025, ShelfSide::None);
        assert_eq!(narrow.free, h.free);
        assert_eq!(out_narrow, out);
    }

    #[test]
    fn scans_larger_than_a_chunk_give_the_same_free_distances() {
        let mut h = hl();
        // Far points fill the first chunks; the near ones, which decide, come in the last.
        let pts: Vec<Point2> = (0..3 * CHUNK + 40)
            .map(|k| {
                let a = -PI + (k as f64 * 0.754_877) % (2.0 * PI);
                let d = if k < 3 * CHUNK {
                    3.0 + (k as f64 * 0.381_966) % 1.4
                } else {
                    0.5 + (k as f64 * 0.381_966) % 0.5
                };
                Point2::new(d * a.cos(), d * a.sin())
            })
            .collect();
        let naive = naive_free(&h, &pts);
        h.step(
            &pts,
            Point2::new(0.0, 3.0),
            Twist::default(),
            0.025,
            ShelfSide::None,
        );
        assert!(h.free.iter().filter(|f| **f < 1.0).count() > 20);
        for (a, b) in h.free.iter().zip(&naive) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn approx_atan2_stays_within_the_slack() {
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            let a = -PI + k as f64 * (2.0 * PI / 20_000.0);
            let r = 0.1 + (k % 7) as f64;
            let (y, x) = (r * a.sin(), r * a.cos());
            let err = (approx_atan2(y, x) - y.atan2(x)).abs();
            // ±π are the same direction.
            worst = worst.max(err.min((err - 2.0 * PI).abs()));
        }
        assert!(worst < ANGLE_SLACK / 2.0, "{worst}");
        assert!(worst > 1e-5, "an approximation, so not exact: {worst}");
        assert_eq!(approx_atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn wide_fov_wraps_across_the_seam() {
        let mut h = Hl::new(HlParams {
            fov_half_rad: PI,
            headings: 361,
            ..HlParams::default()
        });
        let pts = [Point2::new(-1.0, 0.05), Point2::new(-1.2, -0.05)];
        let naive = naive_free(&h, &pts);
        h.step(
            &pts,
            Point2::new(2.0, 0.0),
            Twist::default(),
            0.025,
            ShelfSide::None,
        );
        assert!(h.free[0] < 1.0 && h.free[360] < 1.0);
        for (a, b) in h.free.iter().zip(&naive) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn unobstructed_target_is_tracked_exactly() {
        let mut h = hl();
        let t = Point2::new(4.0, 1.3);
        let out = h.step(&[], t, Twist::default(), 0.025, ShelfSide::Right);
        assert_eq!(out.heading_rad, t.y.atan2(t.x));
        assert!(!out.blocked && !out.stop);
    }

    #[test]
    fn bad_inputs_do_not_move_the_robot() {
        let mut h = Hl::new(HlParams {
            horizon_m: f64::NAN,
            tau_s: -1.0,
            headings: 0,
            ..HlParams::default()
        });
        assert_eq!(h.params().horizon_m, 4.0);
        assert_eq!(h.params().headings, 2);
        let pts = [Point2::new(f64::NAN, 1.0), Point2::new(1.0, f64::INFINITY)];
        let out = h.step(
            &pts,
            Point2::new(f64::NAN, 0.0),
            Twist::default(),
            0.025,
            ShelfSide::None,
        );
        assert_eq!(out.cmd, Twist::default());
        assert!(out.blocked);
        let out = h.step(
            &pts,
            Point2::new(2.0, 0.0),
            Twist::default(),
            f64::NAN,
            ShelfSide::None,
        );
        assert_eq!(out.cmd, Twist::default());
        assert!(!out.blocked);
    }

    #[test]
    fn obstacle_inside_the_disc_leaves_only_headings_away_from_it() {
        let mut h = hl();
        // 0.3 m ahead-left: inside the 0.4 m inflated disc.
        let q = Point2::new(0.25, 0.17);
        h.step(
            &[q],
            Point2::new(3.0, 0.0),
            Twist::default(),
            0.0,
            ShelfSide::None,
        );
        for (a, f) in h.angles.iter().zip(&h.free) {
            let toward = q.x * a.cos() + q.y * a.sin() > 0.0;
            assert_eq!(*f == 0.0, toward, "heading {a}");
        }
    }
}
