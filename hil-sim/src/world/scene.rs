//! Scenes the fake laser scans: anything that answers "how far to the first surface along this
//! ray". The simulated store plugs in here; [`RectRoom`] is the fixed scene for standalone use.

/// Ranges along rays from the sensor, in the sensor frame (REP-103: angle 0 straight ahead,
/// counter-clockwise positive).
pub trait Scene: Send {
    /// Metres to the first surface, or `None` when the ray hits nothing.
    fn range(&self, angle_rad: f64) -> Option<f64>;
}

/// An empty rectangular room with the sensor somewhere inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectRoom {
    pub width_m: f64,
    pub depth_m: f64,
    /// Sensor position, from the room's lower-left corner.
    pub x_m: f64,
    pub y_m: f64,
    /// Sensor heading, counter-clockwise from the room's x axis.
    pub heading_rad: f64,
}

impl Default for RectRoom {
    /// An 8 m × 5 m room, sensor 3 m from the left wall and 2 m from the bottom, facing +x.
    fn default() -> Self {
        Self {
            width_m: 8.0,
            depth_m: 5.0,
            x_m: 3.0,
            y_m: 2.0,
            heading_rad: 0.0,
        }
    }
}

impl Scene for RectRoom {
    fn range(&self, angle_rad: f64) -> Option<f64> {
        let (dy, dx) = (self.heading_rad + angle_rad).sin_cos();
        let mut best: Option<f64> = None;
        let mut consider = |t: f64| {
            if t.is_finite() && t > 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        if dx != 0.0 {
            consider((0.0 - self.x_m) / dx);
            consider((self.width_m - self.x_m) / dx);
        }
        if dy != 0.0 {
            consider((0.0 - self.y_m) / dy);
            consider((self.depth_m - self.y_m) / dy);
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn walls_at_the_expected_distances() {
        let room = RectRoom::default();
        assert!((room.range(0.0).unwrap() - 5.0).abs() < 1e-12);
        assert!((room.range(FRAC_PI_2).unwrap() - 3.0).abs() < 1e-12);
        assert!((room.range(-FRAC_PI_2).unwrap() - 2.0).abs() < 1e-12);
        // Towards the far corner (8, 5): the right wall at x=8 and the top at y=5 meet there.
        let a = (3.0f64).atan2(5.0);
        assert!((room.range(a).unwrap() - (25.0f64 + 9.0).sqrt()).abs() < 1e-9);
        let outside = RectRoom { x_m: 10.0, ..room };
        assert_eq!(outside.range(0.0), None);
    }
}
