//! Camera calibration shared by the robot (its run-log header), the simulated camera that renders
//! with it and the dock that projects detections back into the map with it.
//!
//! Conventions: the camera frame is x right, y down, z forward (the optical axis); the robot
//! base frame is x forward, y left, z up, origin on the floor between the wheels (REP-103).

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels, with the image's size. Lens distortion is assumed corrected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the centre, horizontal field of view `hfov_rad`.
    pub fn from_hfov(width: u32, height: u32, hfov_rad: f64) -> Self {
        let f = f64::from(width) / 2.0 / libm::tan(hfov_rad / 2.0);
        Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
        }
    }

    /// Pixel of a point in the camera frame, or `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        if p[2] <= 1e-9 {
            return None;
        }
        Some([
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ])
    }

    /// Direction (camera frame, z = 1) through pixel `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0]
    }
}

/// Where the camera sits on the robot: its optical centre in the base frame and the yaw of its
/// optical axis about the base z axis (−π/2 looks to the robot's right), with a pitch (positive
/// tilts the axis up) and a roll about the optical axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mount {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
    pub pitch: f64,
    pub roll: f64,
}

impl Mount {
    /// The paper's mounting (III-B): 0.46 m above the floor, looking to the robot's right,
    /// level (the paper gives no tilt). Tilted down 0.26 rad the frame reaches the bottom board
    /// and names more bottom-shelf products right, but sees less of each section and labelled
    /// more shelf wrong (docs/recognition-accuracy.md, "Session 13: tilting the camera down").
    pub const PAPER: Self = Self {
        x: 0.0,
        y: -0.15,
        z: 0.46,
        yaw: -core::f64::consts::FRAC_PI_2,
        pitch: 0.0,
        roll: 0.0,
    };

    /// Rotation taking camera-frame vectors to base-frame vectors (row-major 3×3).
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        // Camera axes at yaw = pitch = roll = 0 (looking along base +x): x_cam = −y_base,
        // y_cam = −z_base, z_cam = +x_base.
        let base = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        let (sr, cr) = (libm::sin(self.roll), libm::cos(self.roll));
        let roll = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]];
        // Pitch up about the base y axis is a rotation by −pitch about +y (x forward tilts to +z).
        let (sp, cp) = (libm::sin(-self.pitch), libm::cos(-self.pitch));
        let pitch = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
        let (sy, cy) = (libm::sin(self.yaw), libm::cos(self.yaw));
        let yaw = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
        mul(&yaw, &mul(&pitch, &mul(&base, &roll)))
    }

    /// A camera-frame point in the base frame.
    pub fn to_base(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotation();
        let v = apply(&r, p);
        [v[0] + self.x, v[1] + self.y, v[2] + self.z]
    }

    /// A base-frame point in the camera frame.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotation();
        let d = [p[0] - self.x, p[1] - self.y, p[2] - self.z];
        // The inverse of a rotation is its transpose.
        [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ]
    }
}

/// A camera's full calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    pub intrinsics: Intrinsics,
    pub mount: Mount,
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn apply(r: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    [
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn paper_mount_looks_right_with_image_down_toward_the_floor() {
        let m = Mount::PAPER;
        // The optical axis (camera +z) points to the robot's right (base −y).
        let axis = m.to_base([0.0, 0.0, 1.0]);
        assert!(close(axis, [m.x, m.y - 1.0, m.z]), "{axis:?}");
        // Image "down" (camera +y) is the floor (base −z); image "right" (camera +x) is the
        // robot's back (base −x) when looking right.
        assert!(close(m.to_base([0.0, 1.0, 0.0]), [m.x, m.y, m.z - 1.0]));
        assert!(close(m.to_base([1.0, 0.0, 0.0]), [m.x - 1.0, m.y, m.z]));
    }

    #[test]
    fn to_camera_inverts_to_base_with_pitch_and_roll() {
        let m = Mount {
            x: 0.1,
            y: -0.2,
            z: 0.5,
            yaw: -1.4,
            pitch: 0.2,
            roll: 0.05,
        };
        let p = [0.3, -0.7, 1.9];
        assert!(close(m.to_base(m.to_camera(p)), p));
        // Pitch up raises the optical axis.
        assert!(m.to_base([0.0, 0.0, 1.0])[2] > m.z);
    }

    #[test]
    fn projection_and_ray_agree() {
        let k = Intrinsics::from_hfov(640, 480, 1.0);
        let px = k.project([0.2, -0.1, 2.0]).unwrap();
        let r = k.ray(px[0], px[1]);
        assert!((r[0] * 2.0 - 0.2).abs() < 1e-9 && (r[1] * 2.0 + 0.1).abs() < 1e-9);
        assert!(k.project([0.0, 0.0, -1.0]).is_none());
    }
}
