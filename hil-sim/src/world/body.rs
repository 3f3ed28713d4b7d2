//! The robot's true motion: a differential-drive body driven by the motor fake's wheel speeds.
//!
//! The robot's odometry knows only the nominal wheel geometry; the body moves with the true one
//! (each wheel's radius a little off) and loses a little of each wheel's rim speed to slip, so
//! odometry drifts the way it does on a real floor: systematically (the radius mismatch curves a
//! "straight" drive) and randomly (slip).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot::devices::odometry::WheelGeometry;
use robot::localize::track_error::StepError;
use shared::geometry::{wrap_angle, Pose2};
use std::f64::consts::TAU;

/// The geometry the robot's configuration uses: 6 in (0.1524 m) wheels, 0.42 m between contact
/// points, 4096 counts per wheel revolution (a 1024-line quadrature encoder, ×4).
pub const NOMINAL: WheelGeometry = WheelGeometry {
    wheel_radius_m: 0.0762,
    wheel_base_m: 0.42,
    counts_per_rev: 4096.0,
};

/// Relative radius errors of the simulated wheels against [`NOMINAL`]: tyre wear and inflation
/// put real wheels a few tenths of a percent off, and never both the same way.
pub const LEFT_RADIUS_ERROR: f64 = 0.003;
pub const RIGHT_RADIUS_ERROR: f64 = -0.002;

/// The drive's true geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueWheels {
    pub counts_per_rev: f64,
    pub radius_left_m: f64,
    pub radius_right_m: f64,
    pub wheel_base_m: f64,
}

impl TrueWheels {
    /// `nominal` with each wheel's radius scaled by `1 + error`.
    pub fn from_nominal(nominal: &WheelGeometry, left_error: f64, right_error: f64) -> Self {
        Self {
            counts_per_rev: nominal.counts_per_rev,
            radius_left_m: nominal.wheel_radius_m * (1.0 + left_error),
            radius_right_m: nominal.wheel_radius_m * (1.0 + right_error),
            wheel_base_m: nominal.wheel_base_m,
        }
    }

    /// Rim speeds (m/s) for wheel speeds in encoder pulses per second.
    pub fn rim_speeds(&self, wheel_pps: [f64; 2]) -> [f64; 2] {
        let per_pulse = TAU / self.counts_per_rev;
        [
            wheel_pps[0] * per_pulse * self.radius_left_m,
            wheel_pps[1] * per_pulse * self.radius_right_m,
        ]
    }

    fn is_valid(&self) -> bool {
        [
            self.counts_per_rev,
            self.radius_left_m,
            self.radius_right_m,
            self.wheel_base_m,
        ]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
    }
}

impl Default for TrueWheels {
    fn default() -> Self {
        Self::from_nominal(&NOMINAL, LEFT_RADIUS_ERROR, RIGHT_RADIUS_ERROR)
    }
}

/// How much rim speed the wheels lose to the floor.
///
/// Slip `s` is the fraction lost: ground speed = rim speed × (1 − s). A floor-wide part wanders
/// slowly within `[base_min, base_max]` (mean-reverting random walk), each wheel adds a small
/// wandering part of its own (which is what makes the heading drift randomly), and load adds
/// more: per m/s² of the wheel's acceleration and per rad/s of turn rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipParams {
    pub base_min: f64,
    pub base_max: f64,
    /// Standard deviation of the floor-wide part around the middle of its range.
    pub base_sigma: f64,
    /// Standard deviation of each wheel's own part.
    pub wheel_sigma: f64,
    /// Correlation time of both random walks.
    pub time_constant_s: f64,
    pub per_accel_mps2: f64,
    pub per_turn_radps: f64,
    /// Standard deviation of a random walk (same correlation time) added to
    /// `per_turn_radps` for both wheels: how much of a turn the floor takes varies from turn
    /// to turn.
    pub turn_sigma: f64,
    /// Slip bursts (a wheel on a wet patch, a bump, a cable): so many per metre driven and
    /// per radian turned (Poisson), each giving one wheel, picked at random, extra slip drawn
    /// from an exponential of mean `burst_slip` for `burst_s` seconds. They make the heavy
    /// tail of real odometry's heading error.
    pub bursts_per_m: f64,
    pub bursts_per_rad: f64,
    pub burst_slip: f64,
    pub burst_s: f64,
    /// Upper bound on the total.
    pub max: f64,
}

impl Default for SlipParams {
    /// 0.5–1 % on a shop floor, +0.4 % per m/s² and +0.3 % per rad/s; assumed figures for hard
    /// rubber on vinyl, not measured.
    fn default() -> Self {
        Self {
            base_min: 0.005,
            base_max: 0.010,
            base_sigma: 0.0015,
            wheel_sigma: 0.0003,
            time_constant_s: 2.0,
            per_accel_mps2: 0.004,
            per_turn_radps: 0.003,
            turn_sigma: 0.0,
            bursts_per_m: 0.0,
            bursts_per_rad: 0.0,
            burst_slip: 0.0,
            burst_s: 0.0,
            max: 0.05,
        }
    }
}

/// Which floor the simulated wheels drive on (`hil-sim run --slip`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SlipModel {
    /// [`SlipParams::default`]: 0.5–1 % slip, no bursts.
    Gentle,
    /// [`SlipParams::measured`]: as bad as the real logs' odometry.
    #[default]
    Measured,
}

impl SlipModel {
    pub fn params(self) -> SlipParams {
        match self {
            Self::Gentle => SlipParams::default(),
            Self::Measured => SlipParams::measured(),
        }
    }
}

impl SlipParams {
    /// Calibrated against the odometry of the five shared CARMEN logs (per scan step of about
    /// 1 m or 30°, against GMapping's corrected poses: `cargo bench -p robot --bench
    /// laser_logs` prints them): the heading error's quantiles of driving and of turning
    /// steps, pooled over the logs, reproduced within the tolerance
    /// `hil-sim/tests/slip_vs_real_logs.rs` states. Those robots' wheels are worse than a
    /// store robot's on vinyl may be; they are the real figures there are.
    pub fn measured() -> Self {
        Self {
            base_min: 0.0,
            base_max: 0.05,
            base_sigma: 0.02,
            wheel_sigma: 0.003,
            turn_sigma: 0.13,
            per_turn_radps: 0.03,
            bursts_per_m: 0.2,
            bursts_per_rad: 0.4,
            burst_slip: 0.2,
            burst_s: 0.4,
            max: 0.9,
            ..Self::default()
        }
    }
}

impl SlipParams {
    fn is_valid(&self) -> bool {
        let all = [
            self.base_min,
            self.base_max,
            self.base_sigma,
            self.wheel_sigma,
            self.time_constant_s,
            self.per_accel_mps2,
            self.per_turn_radps,
            self.turn_sigma,
            self.bursts_per_m,
            self.bursts_per_rad,
            self.burst_slip,
            self.burst_s,
            self.max,
        ];
        all.iter().all(|v| v.is_finite() && *v >= 0.0)
            && self.base_min <= self.base_max
            && self.base_max <= self.max
            && self.max < 1.0
            && self.time_constant_s > 0.0
    }
}

/// Ground-truth velocity in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    pub v_mps: f64,
    pub w_radps: f64,
}

/// A body or step that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    #[error("bad step: dt {dt} s and wheel speeds {pps:?} pulses/s must be finite, dt ≥ 0")]
    BadStep { dt: f64, pps: [f64; 2] },
    #[error("wheel geometry must be finite and positive: {0:?}")]
    BadWheels(TrueWheels),
    #[error("slip parameters out of range (non-negative, base_min ≤ base_max ≤ max < 1): {0:?}")]
    BadSlip(SlipParams),
}

/// One step's motion: constant speed and turn rate for `dt` (the wheels' speeds are held over
/// the step), so the path is an arc and can be followed part way when something blocks it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepArc {
    pub start: Pose2,
    pub twist: Twist,
    pub dt: f64,
}

impl StepArc {
    /// The pose after `fraction` (0..=1) of the step, integrated exactly along the arc.
    pub fn pose_at(&self, fraction: f64) -> Pose2 {
        let t = self.dt * fraction;
        let (v, w) = (self.twist.v_mps, self.twist.w_radps);
        let th = self.start.theta;
        let dth = w * t;
        let (dx, dy) = if dth.abs() < 1e-9 {
            // Straight to within 1e-9 rad: the midpoint heading is exact to second order.
            let (s, c) = (th + 0.5 * dth).sin_cos();
            (v * t * c, v * t * s)
        } else {
            let r = v / w;
            let (s0, c0) = th.sin_cos();
            let (s1, c1) = (th + dth).sin_cos();
            (r * (s1 - s0), -r * (c1 - c0))
        };
        Pose2::new(self.start.x + dx, self.start.y + dy, wrap_angle(th + dth))
    }
}

/// The simulated robot's base.
#[derive(Debug, Clone)]
pub struct Body {
    wheels: TrueWheels,
    slip_params: SlipParams,
    rng: ChaCha8Rng,
    pose: Pose2,
    twist: Twist,
    distance_m: f64,
    /// Random parts of the slip: floor-wide, and per wheel.
    floor_slip: f64,
    wheel_slip: [f64; 2],
    /// Total slip of each wheel in the last step.
    slip: [f64; 2],
    last_rim: [f64; 2],
    /// The turn walk and bursts draw from their own stream, so a body without them moves as
    /// it did before they existed.
    extra_rng: ChaCha8Rng,
    turn_slip: f64,
    /// The burst under way: which wheel, how much, for how much longer (s).
    burst: Option<(usize, f64, f64)>,
}

impl Body {
    pub fn new(
        start: Pose2,
        wheels: TrueWheels,
        slip: SlipParams,
        seed: u64,
    ) -> Result<Self, BodyError> {
        if !wheels.is_valid() {
            return Err(BodyError::BadWheels(wheels));
        }
        if !slip.is_valid() {
            return Err(BodyError::BadSlip(slip));
        }
        let mid = 0.5 * (slip.base_min + slip.base_max);
        Ok(Self {
            wheels,
            slip_params: slip,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pose: start,
            twist: Twist::default(),
            distance_m: 0.0,
            floor_slip: mid,
            wheel_slip: [0.0; 2],
            slip: [mid; 2],
            last_rim: [0.0; 2],
            extra_rng: {
                let mut r = ChaCha8Rng::seed_from_u64(seed);
                r.set_stream(1);
                r
            },
            turn_slip: 0.0,
            burst: None,
        })
    }

    /// Advances `dt` seconds with the wheels at `wheel_pps` (left, right), nothing in the way.
    pub fn step(&mut self, dt: f64, wheel_pps: [f64; 2]) -> Result<(), BodyError> {
        let arc = self.plan(dt, wheel_pps)?;
        self.follow(&arc, 1.0);
        Ok(())
    }

    /// The arc the body would drive in the next `dt` seconds; draws this step's slip, so call it
    /// once per step and then [`Body::follow`] it as far as the world allows.
    pub fn plan(&mut self, dt: f64, wheel_pps: [f64; 2]) -> Result<StepArc, BodyError> {
        if !(dt.is_finite() && dt >= 0.0 && wheel_pps.iter().all(|p| p.is_finite())) {
            return Err(BodyError::BadStep { dt, pps: wheel_pps });
        }
        let rim = self.wheels.rim_speeds(wheel_pps);
        let b = self.wheels.wheel_base_m;
        let turn = ((rim[1] - rim[0]) / b).abs();
        self.wander(dt);
        let p = self.slip_params;
        let burst = self.burst_slip(dt, 0.5 * (rim[0] + rim[1]).abs(), turn);
        let mut ground = [0.0; 2];
        for k in 0..2 {
            let accel = if dt > 0.0 {
                ((rim[k] - self.last_rim[k]) / dt).abs()
            } else {
                0.0
            };
            let s = self.floor_slip
                + self.wheel_slip[k]
                + p.per_accel_mps2 * accel
                + (p.per_turn_radps + self.turn_slip) * turn
                + burst[k];
            self.slip[k] = s.clamp(0.0, p.max);
            ground[k] = rim[k] * (1.0 - self.slip[k]);
        }
        self.last_rim = rim;
        Ok(StepArc {
            start: self.pose,
            twist: Twist {
                v_mps: 0.5 * (ground[0] + ground[1]),
                w_radps: (ground[1] - ground[0]) / b,
            },
            dt,
        })
    }

    /// Moves `fraction` (0..=1) of the way along `arc`; less than all of it when the body ran
    /// into something part way.
    /// Turns on the spot by the arc's rotation only: the footprint, a disc about the base,
    /// pressed against something can still turn (the wheels scrub, the robot stays put).
    pub fn turn_only(&mut self, arc: &StepArc) {
        let dth = arc.twist.w_radps * arc.dt;
        self.pose = Pose2::new(arc.start.x, arc.start.y, wrap_angle(arc.start.theta + dth));
        self.twist = Twist {
            v_mps: 0.0,
            w_radps: arc.twist.w_radps,
        };
    }

    pub fn follow(&mut self, arc: &StepArc, fraction: f64) {
        let f = fraction.clamp(0.0, 1.0);
        self.pose = arc.pose_at(f);
        self.distance_m += arc.twist.v_mps.abs() * arc.dt * f;
        self.twist = Twist {
            v_mps: arc.twist.v_mps * f,
            w_radps: arc.twist.w_radps * f,
        };
    }

    /// This step's burst slip per wheel: a burst under way goes on, else one starts with the
    /// probability the distance and turn of the step give.
    fn burst_slip(&mut self, dt: f64, speed: f64, turn: f64) -> [f64; 2] {
        let p = self.slip_params;
        let mut out = [0.0; 2];
        if let Some((wheel, amount, left)) = self.burst {
            out[wheel] = amount;
            self.burst = (left > dt).then_some((wheel, amount, left - dt));
            return out;
        }
        let rate = p.bursts_per_m * speed + p.bursts_per_rad * turn;
        if rate <= 0.0 || p.burst_s <= 0.0 {
            return out;
        }
        if self.extra_rng.random::<f64>() < 1.0 - (-rate * dt).exp() {
            let wheel = usize::from(self.extra_rng.random::<bool>());
            let u: f64 = self.extra_rng.random::<f64>().max(f64::MIN_POSITIVE);
            let amount = -p.burst_slip * u.ln();
            out[wheel] = amount;
            self.burst = (p.burst_s > dt).then_some((wheel, amount, p.burst_s - dt));
        }
        out
    }

    /// Mean-reverting random walks (Ornstein–Uhlenbeck, exact discretisation) for the random
    /// parts of the slip.
    fn wander(&mut self, dt: f64) {
        let p = self.slip_params;
        let decay = (-dt / p.time_constant_s).exp();
        let spread = (1.0 - decay * decay).sqrt();
        let mid = 0.5 * (p.base_min + p.base_max);
        let z = gaussian(&mut self.rng);
        self.floor_slip = (mid + (self.floor_slip - mid) * decay + p.base_sigma * spread * z)
            .clamp(p.base_min, p.base_max);
        for k in 0..2 {
            let z = gaussian(&mut self.rng);
            self.wheel_slip[k] = self.wheel_slip[k] * decay + p.wheel_sigma * spread * z;
        }
        if p.turn_sigma > 0.0 {
            let z = gaussian(&mut self.extra_rng);
            self.turn_slip = self.turn_slip * decay + p.turn_sigma * spread * z;
        }
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Velocity over the last step, as driven (zero when blocked).
    pub fn twist(&self) -> Twist {
        self.twist
    }

    /// Distance the centre has travelled over the ground, forwards or backwards.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Each wheel's slip in the last step (fraction of rim speed lost).
    pub fn slip(&self) -> [f64; 2] {
        self.slip
    }

    pub fn wheels(&self) -> &TrueWheels {
        &self.wheels
    }
}

/// Speeds and period of [`odometry_errors`]' replay: the tour's cruise speed and turn rate,
/// and the control loop's period.
const REPLAY_SPEED_MPS: f64 = 0.5;
const REPLAY_TURN_RADPS: f64 = 1.0;
const REPLAY_DT_S: f64 = 0.025;

/// What this body's odometry gets wrong over the given steps (each a pose increment in the
/// frame of its start, e.g. a real log's reference steps): every step is driven turn, run,
/// turn at the tour's speeds, odometry (the nominal geometry, which is the step as commanded)
/// is compared with where the body went.
pub fn odometry_errors(
    steps: &[Pose2],
    slip: SlipParams,
    seed: u64,
) -> Result<Vec<StepError>, BodyError> {
    let mut body = Body::new(Pose2::default(), TrueWheels::default(), slip, seed)?;
    let b = NOMINAL.wheel_base_m;
    let mut out = Vec::with_capacity(steps.len());
    for step in steps {
        let d = step.x.hypot(step.y);
        let rot1 = if d > 0.05 { step.y.atan2(step.x) } else { 0.0 };
        let rot2 = wrap_angle(step.theta - rot1);
        let start = body.pose();
        for (amount, per_s, turning) in [
            (rot1, REPLAY_TURN_RADPS, true),
            (d, REPLAY_SPEED_MPS, false),
            (rot2, REPLAY_TURN_RADPS, true),
        ] {
            let mut left = amount.abs() / per_s;
            let sign = amount.signum();
            while left > 1e-12 {
                let dt = left.min(REPLAY_DT_S);
                left -= dt;
                let rim = if turning {
                    let v = sign * per_s * 0.5 * b;
                    [-v, v]
                } else {
                    [sign * per_s; 2]
                };
                body.step(dt, rim.map(|v| NOMINAL.pulses_per_second(v)))?;
            }
        }
        let end = body.pose();
        out.push(StepError::of(start, start.compose(*step), start, end));
    }
    Ok(out)
}

/// A standard normal draw (Box–Muller).
fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pps(mps: f64) -> f64 {
        NOMINAL.pulses_per_second(mps)
    }

    #[test]
    fn arc_matches_many_small_steps() {
        let arc = StepArc {
            start: Pose2::new(1.0, -2.0, 0.7),
            twist: Twist {
                v_mps: 0.8,
                w_radps: -0.9,
            },
            dt: 2.0,
        };
        let end = arc.pose_at(1.0);
        let mut p = arc.start;
        let n = 100_000;
        for _ in 0..n {
            let small = StepArc {
                start: p,
                dt: arc.dt / f64::from(n),
                ..arc
            };
            p = small.pose_at(1.0);
        }
        assert!(
            (p.x - end.x).abs() < 1e-9 && (p.y - end.y).abs() < 1e-9,
            "{p:?} {end:?}"
        );
        // Radius v/w: the chord of a turn of 1.8 rad.
        let chord = 2.0 * (0.8 / 0.9) * (0.9f64).sin();
        assert!((end.position().dist(arc.start.position()) - chord).abs() < 1e-12);
        assert!((arc.pose_at(0.5).theta - (0.7 - 0.9)).abs() < 1e-12);
    }

    #[test]
    fn slip_stays_in_bounds_and_grows_with_load() {
        let mut body = Body::new(
            Pose2::default(),
            TrueWheels::default(),
            SlipParams::default(),
            1,
        )
        .unwrap();
        let mut cruise = Vec::new();
        for k in 0..2000 {
            // Ramp up over the first second, as the motor controller does.
            let v = 0.5 * (f64::from(k) / 100.0).min(1.0);
            body.step(0.01, [pps(v); 2]).unwrap();
            if k > 100 {
                cruise.extend(body.slip());
            }
        }
        let p = SlipParams::default();
        assert!(cruise
            .iter()
            .all(|s| *s >= p.base_min - 0.002 && *s <= p.base_max + 0.002));
        let spread = cruise.iter().cloned().fold(f64::NAN, f64::max)
            - cruise.iter().cloned().fold(f64::NAN, f64::min);
        assert!(spread > 0.001, "the slip wanders: spread {spread}");
        // Spinning hard adds turn slip.
        body.step(0.01, [-pps(0.5), pps(0.5)]).unwrap();
        body.step(0.01, [-pps(0.5), pps(0.5)]).unwrap();
        let mean = 0.5 * (body.slip()[0] + body.slip()[1]);
        assert!(mean > p.base_min + p.per_turn_radps * 2.0, "{mean}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut body = Body::new(
            Pose2::default(),
            TrueWheels::default(),
            SlipParams::default(),
            1,
        )
        .unwrap();
        assert!(body.step(f64::NAN, [0.0; 2]).is_err());
        assert!(body.step(-0.1, [0.0; 2]).is_err());
        assert!(body.step(0.1, [f64::INFINITY, 0.0]).is_err());
        let bad = TrueWheels {
            wheel_base_m: 0.0,
            ..TrueWheels::default()
        };
        assert!(Body::new(Pose2::default(), bad, SlipParams::default(), 1).is_err());
        let bad = SlipParams {
            max: 1.5,
            ..SlipParams::default()
        };
        assert!(Body::new(Pose2::default(), TrueWheels::default(), bad, 1).is_err());
        assert_eq!(body.pose(), Pose2::default());
    }
}
