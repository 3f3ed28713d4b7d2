//! Planar geometry in the map frame (REP-103: x forward/east, y left/north, angles CCW).

use core::ops::{Add, Mul, Sub};
use serde::{Deserialize, Serialize};

/// A point in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

impl Point2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z-component of the 3-D cross product; > 0 when `o` is counter-clockwise of `self`.
    pub fn cross(self, o: Self) -> f64 {
        self.x * o.y - self.y * o.x
    }
    pub fn norm(self) -> f64 {
        libm::hypot(self.x, self.y)
    }
    pub fn dist(self, o: Self) -> f64 {
        (self - o).norm()
    }
    /// Unit vector (or zero for the zero vector).
    pub fn normalized(self) -> Self {
        let n = self.norm();
        if n > 0.0 {
            Self::new(self.x / n, self.y / n)
        } else {
            self
        }
    }
    /// Rotated by +90° (counter-clockwise).
    pub fn perp(self) -> Self {
        Self::new(-self.y, self.x)
    }
    pub fn lerp(self, o: Self, t: f64) -> Self {
        self + (o - self) * t
    }
}

impl Add for Point2 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y)
    }
}
impl Sub for Point2 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
}
impl Mul<f64> for Point2 {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k)
    }
}

/// A pose in SE(2): position in metres, heading in radians (CCW from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }
    pub fn position(self) -> Point2 {
        Point2::new(self.x, self.y)
    }
    /// `self ⊕ other`: `other` expressed in `self`'s frame, mapped to the parent frame.
    pub fn compose(self, other: Self) -> Self {
        let (s, c) = libm::sincos(self.theta);
        Self::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.theta + other.theta),
        )
    }
    /// The inverse transform, so that `p.compose(p.inverse())` is the identity.
    pub fn inverse(self) -> Self {
        let (s, c) = libm::sincos(self.theta);
        Self::new(
            -c * self.x - s * self.y,
            s * self.x - c * self.y,
            wrap_angle(-self.theta),
        )
    }
    /// Maps a point from this pose's frame to the parent frame.
    pub fn transform_point(self, p: Point2) -> Point2 {
        let (s, c) = libm::sincos(self.theta);
        Point2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use core::f64::consts::PI;
    let mut r = libm::fmod(a + PI, 2.0 * PI);
    if r < 0.0 {
        r += 2.0 * PI;
    }
    let w = r - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wrap_angle_range() {
        for k in -20..20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!((libm::sin(w) - libm::sin(a)).abs() < 1e-9);
            assert!((libm::cos(w) - libm::cos(a)).abs() < 1e-9);
        }
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn compose_inverse_is_identity() {
        let p = Pose2::new(1.5, -2.0, 0.8);
        let q = p.compose(p.inverse());
        assert!(q.x.abs() < 1e-12 && q.y.abs() < 1e-12 && q.theta.abs() < 1e-12);
        let r = Pose2::new(0.3, 0.4, -1.2);
        let back = p.inverse().compose(p.compose(r));
        assert!((back.x - r.x).abs() < 1e-12 && (back.theta - r.theta).abs() < 1e-12);
    }
}
