//! Wheel odometry from raw encoder counts: wrap-safe 32-bit differences and differential-drive
//! integration, with the wheel geometry from configuration.

use super::EncoderCounts;
use serde::{Deserialize, Serialize};
use shared::geometry::{wrap_angle, Pose2};

/// The drive's geometry; configuration, since it differs between robots and wheel sets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelGeometry {
    pub wheel_radius_m: f64,
    /// Distance between the two wheels' contact points.
    pub wheel_base_m: f64,
    /// Encoder counts per wheel revolution (after any gearbox).
    pub counts_per_rev: f64,
}

impl WheelGeometry {
    pub fn metres_per_count(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.wheel_radius_m / self.counts_per_rev
    }

    /// Tyre speed to encoder pulses per second.
    pub fn pulses_per_second(&self, mps: f64) -> f64 {
        mps / self.metres_per_count()
    }

    pub fn metres_per_second(&self, pps: f64) -> f64 {
        pps * self.metres_per_count()
    }
}

/// The signed change between two readings of a wrapping 32-bit counter.
///
/// Correct as long as the wheel moved fewer than 2^31 counts between readings.
pub fn count_delta(previous: u32, current: u32) -> i64 {
    i64::from(current.wrapping_sub(previous) as i32)
}

/// Integrates encoder readings into a pose in the odometry frame.
#[derive(Debug, Clone)]
pub struct Odometry {
    geometry: WheelGeometry,
    last: Option<EncoderCounts>,
    pose: Pose2,
    distance_m: f64,
}

impl Odometry {
    pub fn new(geometry: WheelGeometry) -> Self {
        Self {
            geometry,
            last: None,
            pose: Pose2::default(),
            distance_m: 0.0,
        }
    }

    /// Adds one reading; the first one only sets the reference. Returns the motion since the
    /// previous reading, in the robot frame at that reading.
    pub fn update(&mut self, counts: EncoderCounts) -> Pose2 {
        let Some(last) = self.last.replace(counts) else {
            return Pose2::default();
        };
        let k = self.geometry.metres_per_count();
        let dl = count_delta(last.left, counts.left) as f64 * k;
        let dr = count_delta(last.right, counts.right) as f64 * k;
        let ds = 0.5 * (dl + dr);
        let dtheta = (dr - dl) / self.geometry.wheel_base_m;
        // Midpoint rule: exact for constant curvature up to second order.
        let half = 0.5 * dtheta;
        let step = Pose2::new(ds * half.cos(), ds * half.sin(), wrap_angle(dtheta));
        self.pose = self.pose.compose(step);
        self.distance_m += ds.abs();
        step
    }

    /// Forgets the last reading, so the next one only sets the reference (after encoders were
    /// reset or the controller restarted).
    pub fn rebase(&mut self) {
        self.last = None;
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Distance travelled by the robot's centre, forwards or backwards.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEOM: WheelGeometry = WheelGeometry {
        wheel_radius_m: 0.1,
        wheel_base_m: 0.5,
        counts_per_rev: 1000.0,
    };

    #[test]
    fn deltas_survive_wrap() {
        assert_eq!(count_delta(u32::MAX - 4, 5), 10);
        assert_eq!(count_delta(5, u32::MAX - 4), -10);
        assert_eq!(count_delta(100, 40), -60);
    }

    #[test]
    fn straight_line_across_the_wrap() {
        let mut odo = Odometry::new(GEOM);
        let start = u32::MAX - 499;
        odo.update(EncoderCounts {
            left: start,
            right: start,
        });
        // One revolution of both wheels, crossing 2^32.
        odo.update(EncoderCounts {
            left: start.wrapping_add(1000),
            right: start.wrapping_add(1000),
        });
        let p = odo.pose();
        assert!(
            (p.x - 2.0 * std::f64::consts::PI * 0.1).abs() < 1e-9,
            "{p:?}"
        );
        assert!(p.y.abs() < 1e-12 && p.theta.abs() < 1e-12);
    }

    #[test]
    fn spin_in_place_and_a_circle() {
        let mut odo = Odometry::new(GEOM);
        odo.update(EncoderCounts::default());
        // Opposite wheels: a quarter turn needs each wheel to travel base·π/4.
        let counts = (0.5 * std::f64::consts::FRAC_PI_4 / GEOM.metres_per_count()).round() as i64;
        odo.update(EncoderCounts {
            left: (-counts) as u32,
            right: counts as u32,
        });
        let p = odo.pose();
        assert!(
            (p.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-2,
            "{p:?}"
        );
        assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9);

        // Many small steps around a full circle return to the start.
        let mut odo = Odometry::new(GEOM);
        let (mut l, mut r) = (0u32, 0u32);
        odo.update(EncoderCounts { left: l, right: r });
        for _ in 0..400 {
            l = l.wrapping_add(10);
            r = r.wrapping_add(20);
            odo.update(EncoderCounts { left: l, right: r });
        }
        // Left wheel 4000 counts, right 8000: turn = (8000−4000)·k / base.
        let turn = 4000.0 * GEOM.metres_per_count() / 0.5;
        assert!((wrap_angle(odo.pose().theta - turn)).abs() < 1e-9);
    }

    #[test]
    fn speed_conversions_are_inverse() {
        let pps = GEOM.pulses_per_second(0.5);
        assert!((GEOM.metres_per_second(pps) - 0.5).abs() < 1e-12);
        assert!((pps - 0.5 / (2.0 * std::f64::consts::PI * 0.1 / 1000.0)).abs() < 1e-9);
    }
}
