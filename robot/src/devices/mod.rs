//! The robot's devices behind one trait per capability, so the control loop does not know whether
//! it talks to hardware, a pseudo-terminal fake, or an in-process simulation.
//!
//! Real implementations: [`scip2::Utm30lx`] (Hokuyo laser) and [`roboclaw::RoboClaw`] (motor
//! controller), both over a serial [`port`] that they reopen with backoff when it disappears.

pub mod backoff;
pub mod odometry;
pub mod port;
pub mod roboclaw;
pub mod scip2;

use std::time::Instant;

/// One laser beam in the sensor frame (REP-103: x forward, angles counter-clockwise positive,
/// 0 straight ahead).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beam {
    pub angle_rad: f64,
    pub range_m: f64,
    /// False when the sensor reported an error code (≤ DMIN) or no return (≥ DMAX); `range_m`
    /// then holds the raw code in metres and must not be used as a distance.
    pub valid: bool,
    /// Present when the scan was taken with intensities (ME).
    pub intensity: Option<u32>,
}

/// One revolution's worth of beams.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Host time at which the sensor took the scan (from its clock and the estimated offset).
    pub host_time: Instant,
    /// The sensor's own 24-bit millisecond timestamp.
    pub sensor_ms: u32,
    pub beams: Vec<Beam>,
}

impl Scan {
    pub fn valid_beams(&self) -> impl Iterator<Item = &Beam> {
        self.beams.iter().filter(|b| b.valid)
    }
}

/// A source of laser scans.
pub trait Lidar {
    /// Blocks until the next scan; the implementation recovers from transient faults itself and
    /// returns an error only when it could not deliver a scan within its timeout.
    fn next_scan(&mut self) -> Result<Scan, LidarError>;
}

#[derive(Debug, thiserror::Error)]
pub enum LidarError {
    #[error(transparent)]
    Port(#[from] port::PortError),
    #[error("sensor answered with status {0}")]
    Status(#[from] shared::scip2::StatusError),
    #[error("undecodable reply: {0}")]
    Decode(#[from] shared::scip2::ScipError),
    #[error("no reply to {command} within {timeout:?}")]
    NoReply {
        command: String,
        timeout: std::time::Duration,
    },
    #[error("sensor information lacks {0}")]
    MissingInfo(&'static str),
    #[error("no scan within {0:?} (stalled stream)")]
    Stalled(std::time::Duration),
    #[error("device not connected (next attempt in {0:?})")]
    Disconnected(std::time::Duration),
}

/// Wheel speeds in metres per second at the tyre, left and right.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSpeeds {
    pub left_mps: f64,
    pub right_mps: f64,
}

/// Raw encoder counts as the controller reports them (32-bit, wrapping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncoderCounts {
    pub left: u32,
    pub right: u32,
}

/// Two driven wheels.
pub trait WheelDrive {
    fn set_wheel_speeds(&mut self, speeds: WheelSpeeds) -> Result<(), MotorError>;
    fn read_encoders(&mut self) -> Result<EncoderCounts, MotorError>;
    fn read_wheel_speeds(&mut self) -> Result<WheelSpeeds, MotorError>;
    /// Stops both wheels now.
    fn stop(&mut self) -> Result<(), MotorError> {
        self.set_wheel_speeds(WheelSpeeds::default())
    }
}

/// The main battery.
pub trait Battery {
    fn battery_volts(&mut self) -> Result<f64, MotorError>;
}

#[derive(Debug, thiserror::Error)]
pub enum MotorError {
    #[error(transparent)]
    Port(#[from] port::PortError),
    #[error("no valid reply to command {command} after {attempts} attempts")]
    NoReply { command: u8, attempts: u32 },
    #[error("reply of the wrong kind to command {0}")]
    WrongReply(u8),
    #[error("device not connected (next attempt in {0:?})")]
    Disconnected(std::time::Duration),
    #[error("speed {0} m/s is beyond what the controller can be told")]
    SpeedOutOfRange(f64),
}
