//! The simulated camera (paper III-B: 0.46 m above the floor, looking to the robot's right):
//! `assets` prepares the stocked store and the product templates, `render` draws a frame from
//! the true pose, `server` streams frames to the robot over the camera link's Unix socket.

pub mod assets;
pub mod render;
pub mod server;

pub use assets::{AssetError, SceneAssets};
pub use render::{CameraParams, CameraSetupError, CameraView, SimCamera};
pub use server::{CameraServer, ServerConfig};

use shared::camera::{CameraCalibration, Intrinsics, Mount};

/// Horizontal field of view of the presets: a Flea3 (1/2" sensor) with a 4.5 mm lens is about
/// 65°; the paper does not give its lens.
pub const PRESET_HFOV_DEG: f64 = 65.0;

/// The paper's mounting with square pixels and [`PRESET_HFOV_DEG`] at any size (the Flea3's
/// full 1280×1024, or 640×480 for fast runs).
pub fn calibration(width: u32, height: u32) -> CameraCalibration {
    CameraCalibration {
        intrinsics: Intrinsics::from_hfov(width, height, PRESET_HFOV_DEG.to_radians()),
        mount: Mount::PAPER,
    }
}

/// `WIDTHxHEIGHT`, e.g. `640x480`.
pub fn parse_size(s: &str) -> Option<(u32, u32)> {
    let (w, h) = s.split_once(['x', 'X'])?;
    let (w, h) = (w.trim().parse().ok()?, h.trim().parse().ok()?);
    (w > 0 && h > 0).then_some((w, h))
}

impl CameraView {
    /// The world's state as the camera sees it: the robot's true pose and twist, its boxes,
    /// and the people (the crowd's positions, which the world itself keeps as laser circles).
    pub fn of_world(
        world: &crate::world::store::World,
        people: &[crate::world::people::Person],
    ) -> Self {
        let twist = world.body().twist();
        Self {
            pose: world.robot_pose(),
            speed_mps: twist.v_mps,
            yaw_rate_radps: twist.w_radps,
            boxes: world.boxes().to_vec(),
            people: people
                .iter()
                .map(|p| crate::world::lidar::Circle {
                    center: p.position,
                    radius: p.radius_m,
                })
                .collect(),
        }
    }
}
