//! The robot's camera: one trait for every source of JPEG frames, the Linux V4L2 driver for a
//! real USB camera delivering MJPEG, the simulator's camera over its Unix socket, and the
//! capture thread that hands frames to whoever records them.
//!
//! A device is named by a string: `v4l2:/dev/video0` or `sim:/run/hil/camera.sock`.

pub mod capture;
pub mod sim;
pub mod v4l2;

use std::path::PathBuf;

/// One camera frame as the robot records it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Exposure time on the robot's CLOCK_MONOTONIC (the control loop's clock).
    pub stamp_ns: u64,
    /// The device's frame counter: gaps are frames the device or the link dropped.
    pub seq: u64,
    pub width: u32,
    pub height: u32,
    pub jpeg: Vec<u8>,
}

/// A source of frames. `next_frame` blocks for at most the device's timeout, so a capture
/// thread can notice a stop request.
pub trait Camera: Send {
    fn next_frame(&mut self) -> Result<Frame, CameraError>;
}

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("camera device {0:?}: expected v4l2:PATH or sim:PATH")]
    BadDevice(String),
    #[error("V4L2 camera: {0}")]
    V4l2(#[from] v4l2::V4l2Error),
    #[error("simulated camera: {0}")]
    Sim(#[from] sim::SimError),
}

impl CameraError {
    /// The device is gone for now (unplugged, simulator restarting): wait before retrying.
    pub fn is_disconnect(&self) -> bool {
        match self {
            Self::BadDevice(_) => false,
            Self::V4l2(e) => e.is_disconnect(),
            Self::Sim(e) => e.is_disconnect(),
        }
    }

    /// No frame within one read: normal below the read timeout's rate, a fault only when it
    /// goes on (the capture thread decides).
    pub fn is_timeout(&self) -> bool {
        matches!(
            self,
            Self::V4l2(v4l2::V4l2Error::Timeout { .. }) | Self::Sim(sim::SimError::Timeout { .. })
        )
    }
}

/// Which camera the configuration names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraDevice {
    V4l2(PathBuf),
    Sim(PathBuf),
}

impl std::str::FromStr for CameraDevice {
    type Err = CameraError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || CameraError::BadDevice(s.to_string());
        let (kind, path) = s.split_once(':').ok_or_else(bad)?;
        if path.is_empty() {
            return Err(bad());
        }
        match kind {
            "v4l2" => Ok(Self::V4l2(PathBuf::from(path))),
            "sim" => Ok(Self::Sim(PathBuf::from(path))),
            _ => Err(bad()),
        }
    }
}

/// What to ask of a real camera; the simulator decides its own size and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRequest {
    pub width: u32,
    pub height: u32,
    pub rate_hz: f64,
}

impl Default for CameraRequest {
    /// The Flea3's full 1280×1024 at 10 Hz (the run log's budgeted rate).
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            rate_hz: 10.0,
        }
    }
}

impl CameraDevice {
    /// Opens the device. A simulated camera connects lazily, so the robot can start before the
    /// simulator; a V4L2 camera must be there.
    pub fn open(&self, request: CameraRequest) -> Result<Box<dyn Camera>, CameraError> {
        Ok(match self {
            Self::V4l2(path) => Box::new(v4l2::V4l2Camera::open(&v4l2::V4l2Config {
                path: path.clone(),
                width: request.width,
                height: request.height,
                rate_hz: request.rate_hz,
                buffers: v4l2::DEFAULT_BUFFERS,
            })?),
            Self::Sim(path) => Box::new(sim::SimCamera::new(path.clone())),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_strings_parse_and_bad_ones_are_named() {
        assert_eq!(
            "v4l2:/dev/video0".parse::<CameraDevice>().unwrap(),
            CameraDevice::V4l2("/dev/video0".into())
        );
        assert_eq!(
            "sim:/tmp/a:b.sock".parse::<CameraDevice>().unwrap(),
            CameraDevice::Sim("/tmp/a:b.sock".into())
        );
        for bad in ["/dev/video0", "usb:/dev/video0", "sim:", ""] {
            let e = bad.parse::<CameraDevice>().unwrap_err();
            assert!(e.to_string().contains("expected v4l2:PATH"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_missing_v4l2_device_is_a_clear_error() {
        let e = CameraDevice::V4l2("/nonexistent/video9".into())
            .open(CameraRequest::default())
            .err()
            .unwrap();
        assert!(e.to_string().contains("/nonexistent/video9"), "{e}");
    }
}
