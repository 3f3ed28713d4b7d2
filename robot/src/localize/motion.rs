//! The odometry motion model for a differential drive (Thrun et al., *Probabilistic Robotics*,
//! table 5.6, `sample_motion_model_odometry`): the odometry step between two updates is read as
//! rotate–translate–rotate, and each part is perturbed by a zero-mean Gaussian whose *variance*
//! grows with the squared motion, σ = √(α·motion²) summed over the parts that cause it.
//!
//! ROS1 amcl's "diff" model mixes this up: it takes √(α·δ²) for the rotations but α·δ for parts
//! of the translation (its "diff-corrected" model fixes only some terms), so its alphas are not
//! comparable across terms. Here every term is a variance, as in the book.

use rand::Rng;
use shared::geometry::{wrap_angle, Pose2};
use std::f64::consts::PI;

/// Below this translation (m) the direction of travel is noise: the step is a pure rotation
/// (ROS amcl uses the same 1 cm).
const MIN_TRANS_FOR_HEADING_M: f64 = 0.01;

/// One odometry step as rotate (rot1), translate (trans), rotate (rot2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryMotion {
    pub rot1: f64,
    pub trans: f64,
    pub rot2: f64,
}

impl OdometryMotion {
    /// The step from odometry pose `prev` to `cur`.
    pub fn between(prev: Pose2, cur: Pose2) -> Self {
        let (dx, dy) = (cur.x - prev.x, cur.y - prev.y);
        let trans = dx.hypot(dy);
        let rot1 = if trans < MIN_TRANS_FOR_HEADING_M {
            0.0
        } else {
            wrap_angle(dy.atan2(dx) - prev.theta)
        };
        let rot2 = wrap_angle(cur.theta - prev.theta - rot1);
        Self { rot1, trans, rot2 }
    }

    /// Standard deviations of the rot1, trans and rot2 noise for `alpha = [a1, a2, a3, a4]`.
    ///
    /// A rotation near ±π is driving backwards, not turning around: its noise counts the
    /// distance from the nearer of 0 and π (as ROS amcl does).
    pub fn std_devs(&self, alpha: &[f64; 4]) -> [f64; 3] {
        let turn = |r: f64| {
            let r = wrap_angle(r).abs();
            r.min(PI - r)
        };
        let (r1, r2, t) = (turn(self.rot1), turn(self.rot2), self.trans);
        let [a1, a2, a3, a4] = *alpha;
        [
            (a1 * r1 * r1 + a2 * t * t).max(0.0).sqrt(),
            (a3 * t * t + a4 * (r1 * r1 + r2 * r2)).max(0.0).sqrt(),
            (a1 * r2 * r2 + a2 * t * t).max(0.0).sqrt(),
        ]
    }

    /// `pose` moved by this step with the given perturbations of rot1, trans and rot2.
    pub fn apply(&self, pose: Pose2, noise: [f64; 3]) -> Pose2 {
        let rot1 = self.rot1 + noise[0];
        let trans = self.trans + noise[1];
        let rot2 = self.rot2 + noise[2];
        let (s, c) = sin_cos(pose.theta + rot1);
        Pose2::new(
            pose.x + trans * c,
            pose.y + trans * s,
            wrap_near(pose.theta + rot1 + rot2),
        )
    }

    /// One sample of the pose after this step from `pose`.
    pub fn sample<R: Rng>(&self, pose: Pose2, alpha: &[f64; 4], rng: &mut R) -> Pose2 {
        let sd = self.std_devs(alpha);
        let mut n = [0.0; 4];
        standard_normals(rng, &mut n);
        self.apply(pose, [sd[0] * n[0], sd[1] * n[1], sd[2] * n[2]])
    }
}

/// [`wrap_angle`] for angles within a few turns of the range, without its `fmod`.
#[inline]
pub(crate) fn wrap_near(a: f64) -> f64 {
    if a > -PI && a <= PI {
        a
    } else if a > PI && a <= 3.0 * PI {
        a - 2.0 * PI
    } else if a > -3.0 * PI && a <= -PI {
        a + 2.0 * PI
    } else {
        wrap_angle(a)
    }
}

/// `(sin x, cos x)` to about 1e-14 for the angles a filter sees (|x| up to a few turns),
/// several times faster than libm's: reduction by π/2 in two parts (fdlibm's `pio2_1`,
/// `pio2_1t`) and Taylor polynomials on [−π/4, π/4], whose first dropped terms are below
/// 2e-14 there.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    const PIO2_HI: f64 = 1.570_796_326_734_125_6;
    const PIO2_LO: f64 = 6.077_100_506_506_192e-11;
    // Round to nearest by adding 1.5·2⁵²: `f64::round` is a libm call on baseline x86-64.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let k = (x * std::f64::consts::FRAC_2_PI + SHIFTER) - SHIFTER;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let r2 = r * r;
    let s = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0
                        + r2 * (1.0 / 362_880.0
                            + r2 * (-1.0 / 39_916_800.0 + r2 * (1.0 / 6_227_020_800.0)))))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0
                            + r2 * (1.0 / 479_001_600.0 - r2 * (1.0 / 87_178_291_200.0)))))));
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Fills `out` with independent standard normal samples.
///
/// Marsaglia & Tsang's ziggurat ("The Ziggurat Method for Generating Random Variables", J.
/// Stat. Software 5(8), 2000; 128 layers, r = 3.442619855899, layer area 9.91256303526217e-3):
/// one 64-bit draw and a table look-up for ~98.8 % of samples, no logarithm or square root,
/// exact in distribution. The layer index and the signed abscissa come from separate bits of
/// the draw.
pub fn standard_normals<R: Rng>(rng: &mut R, out: &mut [f64]) {
    let z = ziggurat();
    for o in out {
        *o = z.sample(rng);
    }
}

const ZIG_LAYERS: usize = 128;
const ZIG_R: f64 = 3.442_619_855_899;
const ZIG_AREA: f64 = 9.912_563_035_262_17e-3;
/// 2³¹: the scale of the signed 32-bit abscissa.
const ZIG_SCALE: f64 = 2_147_483_648.0;

/// The layer tables: `k` are the acceptance bounds on |j|, `w` map j to x, `f` the density
/// at each layer's edge.
struct Ziggurat {
    k: [u32; ZIG_LAYERS],
    w: [f64; ZIG_LAYERS],
    f: [f64; ZIG_LAYERS],
}

fn ziggurat() -> &'static Ziggurat {
    static TABLES: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut z = Ziggurat {
            k: [0; ZIG_LAYERS],
            w: [0.0; ZIG_LAYERS],
            f: [0.0; ZIG_LAYERS],
        };
        let density = |x: f64| (-0.5 * x * x).exp();
        let (mut d, mut t) = (ZIG_R, ZIG_R);
        let q = ZIG_AREA / density(d);
        z.k[0] = ((d / q) * ZIG_SCALE) as u32;
        z.k[1] = 0;
        z.w[0] = q / ZIG_SCALE;
        z.w[ZIG_LAYERS - 1] = d / ZIG_SCALE;
        z.f[0] = 1.0;
        z.f[ZIG_LAYERS - 1] = density(d);
        for i in (1..ZIG_LAYERS - 1).rev() {
            d = (-2.0 * (ZIG_AREA / d + density(d)).ln()).sqrt();
            z.k[i + 1] = ((d / t) * ZIG_SCALE) as u32;
            t = d;
            z.f[i] = density(d);
            z.w[i] = d / ZIG_SCALE;
        }
        z
    })
}

impl Ziggurat {
    #[inline]
    fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        loop {
            let bits = rng.next_u64();
            let i = (bits & (ZIG_LAYERS as u64 - 1)) as usize;
            let j = (bits >> 32) as u32 as i32;
            let x = f64::from(j) * self.w[i];
            if j.unsigned_abs() < self.k[i] {
                return x;
            }
            if i == 0 {
                // The tail beyond r, by Marsaglia's exponential rejection.
                loop {
                    let u1 = 1.0 - rng.random::<f64>();
                    let u2 = 1.0 - rng.random::<f64>();
                    let xt = -u1.ln() / ZIG_R;
                    let y = -u2.ln();
                    if y + y >= xt * xt {
                        return if j > 0 { ZIG_R + xt } else { -(ZIG_R + xt) };
                    }
                }
            }
            let u = rng.random::<f64>();
            if self.f[i] + u * (self.f[i - 1] - self.f[i]) < (-0.5 * x * x).exp() {
                return x;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn sample_std(v: &[f64]) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    }

    #[test]
    fn normals_are_standard() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut v = vec![0.0; 200_001];
        standard_normals(&mut rng, &mut v);
        let m = v.iter().sum::<f64>() / v.len() as f64;
        assert!(m.abs() < 0.01, "{m}");
        assert!((sample_std(&v) - 1.0).abs() < 0.01);
        let share = |t: f64| v.iter().filter(|x| x.abs() > t).count() as f64 / v.len() as f64;
        // Two-sided tail probabilities of the standard normal.
        assert!((share(1.0) - 0.3173).abs() < 0.005, "{}", share(1.0));
        assert!((share(2.0) - 0.0455).abs() < 0.002, "{}", share(2.0));
        // Beyond the ziggurat's base layer (r ≈ 3.44): 5.8e-4, ~116 of 200 001.
        let deep = share(3.442_619_855_899) * v.len() as f64;
        assert!((80.0..160.0).contains(&deep), "{deep}");
        let skew = v.iter().map(|x| x * x * x).sum::<f64>() / v.len() as f64;
        let kurt = v.iter().map(|x| x * x * x * x).sum::<f64>() / v.len() as f64;
        assert!(
            skew.abs() < 0.03 && (kurt - 3.0).abs() < 0.06,
            "{skew} {kurt}"
        );
    }

    #[test]
    fn fast_sin_cos_matches_libm() {
        let mut worst = 0.0f64;
        for k in -200_000..=200_000 {
            let x = f64::from(k) * 1e-4 + 1e-7;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 1e-13, "{worst}");
    }

    #[test]
    fn decomposition_round_trips() {
        let a = Pose2::new(1.0, 2.0, 0.3);
        for b in [
            Pose2::new(1.5, 2.4, 1.0),
            Pose2::new(0.2, 1.0, -2.8),
            Pose2::new(1.0, 2.0, 3.0),
        ] {
            let m = OdometryMotion::between(a, b);
            let back = m.apply(a, [0.0; 3]);
            assert!((back.x - b.x).abs() < 1e-12 && (back.y - b.y).abs() < 1e-12);
            assert!(wrap_angle(back.theta - b.theta).abs() < 1e-12);
        }
        // Pure rotation: no heading from a zero translation.
        let m = OdometryMotion::between(a, Pose2::new(1.0, 2.0, 0.8));
        assert_eq!(m.rot1, 0.0);
        assert!((m.rot2 - 0.5).abs() < 1e-12);
    }

    /// The sampled rot1, trans and rot2 have the analytic standard deviations. With α = 0.1 a
    /// variance read as a standard deviation (ROS1's mix-up) would be off by a factor √10.
    #[test]
    fn sample_statistics_match_the_analytic_std_devs() {
        let alpha = [0.1, 0.05, 0.02, 0.03];
        let start = Pose2::new(0.0, 0.0, 0.0);
        let end = Pose2::new(0.8, 0.6, 1.2);
        let m = OdometryMotion::between(start, end);
        let want = m.std_devs(&alpha);
        let (r1, t, r2) = (m.rot1, m.trans, m.rot2);
        assert!((want[0] - (0.1 * r1 * r1 + 0.05 * t * t).sqrt()).abs() < 1e-12);
        assert!((want[1] - (0.02 * t * t + 0.03 * (r1 * r1 + r2 * r2)).sqrt()).abs() < 1e-12);
        assert!((want[2] - (0.1 * r2 * r2 + 0.05 * t * t).sqrt()).abs() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 100_000;
        let (mut e1, mut et, mut e2) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            let p = m.sample(start, &alpha, &mut rng);
            // Recover the noisy parts from the sampled end pose (start at the origin, yaw 0).
            let rot1 = p.y.atan2(p.x);
            e1.push(wrap_angle(rot1 - r1));
            et.push(p.x.hypot(p.y) - t);
            e2.push(wrap_angle(p.theta - rot1 - r2));
        }
        for (got, want, what) in [
            (sample_std(&e1), want[0], "rot1"),
            (sample_std(&et), want[1], "trans"),
            (sample_std(&e2), want[2], "rot2"),
        ] {
            assert!((got / want - 1.0).abs() < 0.02, "{what}: {got} vs {want}");
        }
    }

    #[test]
    fn backwards_driving_is_not_a_half_turn() {
        let m = OdometryMotion::between(Pose2::new(0.0, 0.0, 0.0), Pose2::new(-0.5, 0.0, 0.0));
        assert!((m.rot1.abs() - PI).abs() < 1e-12);
        let sd = m.std_devs(&[1.0, 0.0, 0.0, 0.0]);
        assert!(sd[0] < 1e-9 && sd[2] < 1e-9, "{sd:?}");
    }
}
