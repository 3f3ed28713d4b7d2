//! A laser scan as the control core consumes it: plain numbers on one clock, so the same step
//! runs on a live scan, a simulated one and one read back from a log.

use shared::geometry::Point2;

/// Ranges at evenly spaced bearings in the laser frame (REP-103: x forward, counter-clockwise).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LaserScan {
    /// When the sensor took the scan, on the control loop's clock (nanoseconds).
    pub stamp_ns: u64,
    pub angle_min_rad: f64,
    pub angle_increment_rad: f64,
    /// Returns at or beyond this are "nothing seen".
    pub range_max_m: f64,
    /// Metres; NaN where the sensor gave no usable return (error codes, no echo).
    pub ranges: Vec<f32>,
}

impl LaserScan {
    pub fn angle(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_increment_rad
    }

    /// Whether beam `i` is a real return: finite, positive and short of the maximum range.
    pub fn is_valid(&self, i: usize) -> bool {
        self.ranges
            .get(i)
            .is_some_and(|&r| r.is_finite() && r > 0.0 && f64::from(r) < self.range_max_m)
    }

    /// The valid returns as points in the laser frame, appended to `out` (cleared first), so a
    /// caller that keeps `out` allocates nothing per scan.
    pub fn points_into(&self, out: &mut Vec<Point2>) {
        out.clear();
        for i in 0..self.ranges.len() {
            if self.is_valid(i) {
                let r = f64::from(self.ranges[i]);
                let (s, c) = self.angle(i).sin_cos();
                out.push(Point2::new(r * c, r * s));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_returns_are_not_points() {
        let scan = LaserScan {
            stamp_ns: 0,
            angle_min_rad: -std::f64::consts::FRAC_PI_2,
            angle_increment_rad: std::f64::consts::FRAC_PI_2,
            range_max_m: 30.0,
            ranges: vec![1.0, f32::NAN, 2.0, 30.0, 0.0],
        };
        let mut pts = Vec::new();
        scan.points_into(&mut pts);
        assert_eq!(pts.len(), 2);
        assert!((pts[0].y + 1.0).abs() < 1e-9 && pts[0].x.abs() < 1e-9);
        assert!((pts[1].y - 2.0).abs() < 1e-9 && pts[1].x.abs() < 1e-9);
    }
}
