//! How far a trajectory is from a reference one, pose by pose: what `robot localize --truth`
//! and the laser-log benchmark print.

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
        let q = |p: f64| d[((p * (d.len() - 1) as f64).round() as usize).min(d.len() - 1)];
        Some(Self {
            poses: d.len(),
            median_m: q(0.5),
            rmse_m,
            p95_m: q(0.95),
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
