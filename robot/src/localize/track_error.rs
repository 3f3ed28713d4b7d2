//! How far a trajectory is from a reference one, pose by pose (what `robot localize --truth`
//! and the laser-log benchmark print) and step by step (how bad a log's odometry is, which the
//! simulator's wheel slip is calibrated against).

use shared::geometry::{wrap_angle, Pose2};

/// Position error quantiles (m) and heading RMSE over the poses compared.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrackError {
    pub poses: usize,
    pub median_m: f64,
    pub rmse_m: f64,
    pub p95_m: f64,
    pub max_m: f64,
    pub heading_rmse_deg: f64,
}

impl TrackError {
    /// Compares `estimate[i]` with `reference[i]` for every `i` both have; `None` when neither
    /// has any.
    pub fn between(estimate: &[Pose2], reference: &[Pose2]) -> Option<Self> {
        let mut d: Vec<f64> = estimate
            .iter()
            .zip(reference)
            .map(|(e, r)| e.position().dist(r.position()))
            .collect();
        if d.is_empty() {
            return None;
        }
        let n = d.len() as f64;
        let rmse_m = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        let heading = estimate
            .iter()
            .zip(reference)
            .map(|(e, r)| wrap_angle(e.theta - r.theta).powi(2))
            .sum::<f64>();
        d.sort_by(f64::total_cmp);
        Some(Self {
            poses: d.len(),
            median_m: nearest_rank(&d, 0.5),
            rmse_m,
            p95_m: nearest_rank(&d, 0.95),
            max_m: d[d.len() - 1],
            heading_rmse_deg: (heading / n).sqrt().to_degrees(),
        })
    }

    /// One line: `median … p95 … max … RMSE … heading RMSE …`.
    pub fn summary(&self) -> String {
        format!(
            "median {:.3} m, p95 {:.3} m, max {:.3} m, RMSE {:.3} m, heading RMSE {:.2}° over {} poses",
            self.median_m, self.p95_m, self.max_m, self.rmse_m, self.heading_rmse_deg, self.poses
        )
    }
}

/// One step of a trajectory against the same step of the reference: how far and how much
/// the reference moved, and what the trajectory got wrong (in the frame of the step's start).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepError {
    /// The reference's distance (m) and turn (rad, absolute) over the step.
    pub distance_m: f64,
    pub turn_rad: f64,
    /// Measured minus true distance (m), and the distance between the two end points (m).
    pub along_m: f64,
    pub position_m: f64,
    /// Measured minus true turn (rad).
    pub heading_rad: f64,
}

impl StepError {
    /// The step from `a0` to `a1` (measured) against the step from `r0` to `r1` (reference).
    pub fn of(a0: Pose2, a1: Pose2, r0: Pose2, r1: Pose2) -> Self {
        let u = a0.inverse().compose(a1);
        let r = r0.inverse().compose(r1);
        let (du, dr) = (u.x.hypot(u.y), r.x.hypot(r.y));
        Self {
            distance_m: dr,
            turn_rad: wrap_angle(r.theta).abs(),
            along_m: du - dr,
            position_m: (u.x - r.x).hypot(u.y - r.y),
            heading_rad: wrap_angle(u.theta - r.theta),
        }
    }

    /// Every consecutive step of `measured` against `reference` (pose `i` against pose `i`).
    pub fn along(measured: &[Pose2], reference: &[Pose2]) -> Vec<Self> {
        measured
            .windows(2)
            .zip(reference.windows(2))
            .map(|(a, r)| Self::of(a[0], a[1], r[0], r[1]))
            .collect()
    }
}

/// The `q` quantile (0..=1, nearest rank) of `values`; NaN when empty.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.to_vec();
    v.sort_by(f64::total_cmp);
    nearest_rank(&v, q)
}

/// The `q` quantile of already sorted values; NaN when empty.
fn nearest_rank(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        n => sorted[((q * (n - 1) as f64).round() as usize).min(n - 1)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn quantiles_and_heading() {
        let reference: Vec<Pose2> = (0..101).map(|i| Pose2::new(i as f64, 0.0, 3.1)).collect();
        let estimate: Vec<Pose2> = (0..101)
            .map(|i| Pose2::new(i as f64, 0.01 * i as f64, -3.1))
            .collect();
        let e = TrackError::between(&estimate, &reference).unwrap();
        assert_eq!(e.poses, 101);
        assert!((e.median_m - 0.5).abs() < 1e-12);
        assert!((e.p95_m - 0.95).abs() < 1e-12);
        assert!((e.max_m - 1.0).abs() < 1e-12);
        // Headings 3.1 and −3.1 are 0.083 rad apart, not 6.2.
        assert!(
            (e.heading_rmse_deg - (2.0 * std::f64::consts::PI - 6.2).to_degrees()).abs() < 1e-9
        );
        assert!(TrackError::between(&[], &reference).is_none());
    }

    #[test]
    fn step_errors_in_the_frame_of_the_step() {
        // The reference drives 1 m along y; the measurement says 1.1 m and a 0.1 rad turn.
        let r = [
            Pose2::new(2.0, 0.0, FRAC_PI_2),
            Pose2::new(2.0, 1.0, FRAC_PI_2),
        ];
        let a = [Pose2::new(5.0, 5.0, 0.0), Pose2::new(6.1, 5.0, 0.1)];
        let e = StepError::along(&a, &r);
        assert_eq!(e.len(), 1);
        assert!((e[0].distance_m - 1.0).abs() < 1e-12);
        assert!(e[0].turn_rad.abs() < 1e-12);
        assert!((e[0].along_m - 0.1).abs() < 1e-12);
        assert!((e[0].position_m - 0.1).abs() < 1e-12);
        assert!((e[0].heading_rad - 0.1).abs() < 1e-12);
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
