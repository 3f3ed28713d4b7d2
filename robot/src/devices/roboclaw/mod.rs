//! The RoboClaw motor controller in packet-serial mode: [`client::RoboClawClient`] for one
//! session, and [`RoboClaw`], the two-wheel drive that reconnects with backoff and keeps the
//! wheel odometry.
//!
//! Motor 1 drives the left wheel, motor 2 the right; positive counts and speeds are forwards
//! (the controller's own settings invert a motor or encoder if the wiring needs it).

pub mod client;

use super::backoff::Backoff;
use super::odometry::{Odometry, WheelGeometry};
use super::port::{PortError, SerialLink};
use super::{Battery, EncoderCounts, MotorError, WheelDrive, WheelSpeeds};
use client::{LinkTiming, RoboClawClient, RoboClawStats};
use shared::roboclaw::{Command, Reply};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How to reach and drive the controller; from the robot's configuration.
#[derive(Debug, Clone)]
pub struct MotorConfig {
    pub port: PathBuf,
    /// Packet-serial address, 0x80–0x87.
    pub address: u8,
    pub timing: LinkTiming,
    pub geometry: WheelGeometry,
    /// Wheel acceleration limit the controller ramps with.
    pub accel_mps2: f64,
    /// The controller stops the motors when no valid packet arrives within this time.
    pub serial_timeout: Duration,
}

impl MotorConfig {
    pub fn new(port: impl Into<PathBuf>, geometry: WheelGeometry) -> Self {
        Self {
            port: port.into(),
            address: 0x80,
            timing: LinkTiming {
                baud: 115_200,
                retries: 2,
                turnaround: Duration::from_millis(15),
            },
            geometry,
            accel_mps2: 1.0,
            serial_timeout: Duration::from_millis(500),
        }
    }
}

/// Counters over the driver's lifetime.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MotorHealth {
    pub reconnects: u64,
    pub failed_connects: u64,
    pub lost: u64,
    pub wire: RoboClawStats,
}

pub struct RoboClaw {
    config: MotorConfig,
    session: Option<RoboClawClient<SerialLink>>,
    backoff: Backoff,
    health: MotorHealth,
    version: Option<String>,
    odometry: Odometry,
    connects: u64,
}

impl RoboClaw {
    pub fn new(config: MotorConfig) -> Self {
        let odometry = Odometry::new(config.geometry);
        Self {
            config,
            session: None,
            backoff: Backoff::default(),
            health: MotorHealth::default(),
            version: None,
            odometry,
            connects: 0,
        }
    }

    /// Opens the port, reads the firmware version and sets the serial timeout, so the wheels
    /// stop by themselves if this process stops talking.
    pub fn connect(&mut self) -> Result<(), MotorError> {
        self.end_session();
        let link = SerialLink::open(&self.config.port, self.config.timing.baud)?;
        let mut session = RoboClawClient::new(link, self.config.address, self.config.timing);
        let tenths = (self.config.serial_timeout.as_millis() / 100).clamp(1, 255) as u8;
        let result = session.transact(Command::ReadVersion).and_then(|version| {
            session.transact(Command::SetSerialTimeout { tenths })?;
            Ok(version)
        });
        match result {
            Ok(Reply::Version(v)) => {
                self.version = Some(v);
                self.session = Some(session);
                self.backoff.succeeded();
                if self.connects > 0 {
                    self.health.reconnects += 1;
                }
                self.connects += 1;
                // The controller may have restarted with its counts at zero: no jump.
                self.odometry.rebase();
                Ok(())
            }
            Ok(_) => Err(MotorError::WrongReply(Command::ReadVersion.code())),
            Err(e) => {
                add_stats(&mut self.health.wire, session.stats);
                Err(e)
            }
        }
    }

    pub fn version(&self) -> Option<&str> {
        self.version.as_deref()
    }

    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    pub fn health(&self) -> MotorHealth {
        let mut h = self.health;
        if let Some(s) = &self.session {
            add_stats(&mut h.wire, s.stats);
        }
        h
    }

    pub fn reset_encoders(&mut self) -> Result<(), MotorError> {
        self.transact(Command::ResetEncoders)?;
        self.odometry.rebase();
        Ok(())
    }

    /// Error/status flags (command 90).
    pub fn status_flags(&mut self) -> Result<u32, MotorError> {
        match self.transact(Command::ReadStatus)? {
            Reply::Status(s) => Ok(s),
            _ => Err(MotorError::WrongReply(90)),
        }
    }

    /// One request on the current session, connecting first if due. A lost device ends the
    /// session; the next call reconnects after the backoff delay without blocking.
    fn transact(&mut self, command: Command) -> Result<Reply, MotorError> {
        if self.session.is_none() {
            let wait = self.backoff.wait(Instant::now());
            if !wait.is_zero() {
                return Err(MotorError::Disconnected(wait));
            }
            if let Err(e) = self.connect() {
                self.health.failed_connects += 1;
                self.backoff.failed(Instant::now());
                return Err(e);
            }
        }
        let Some(session) = self.session.as_mut() else {
            return Err(MotorError::Disconnected(self.backoff.wait(Instant::now())));
        };
        let result = session.transact(command);
        if let Err(MotorError::Port(PortError::Lost(_))) = &result {
            self.health.lost += 1;
            self.end_session();
            self.backoff.failed(Instant::now());
        }
        result
    }

    fn end_session(&mut self) {
        if let Some(s) = self.session.take() {
            add_stats(&mut self.health.wire, s.stats);
        }
    }

    fn pps(&self, mps: f64) -> Result<i32, MotorError> {
        let pps = self.config.geometry.pulses_per_second(mps).round();
        if pps.is_finite() && pps.abs() < f64::from(i32::MAX) {
            Ok(pps as i32)
        } else {
            Err(MotorError::SpeedOutOfRange(mps))
        }
    }
}

fn add_stats(total: &mut RoboClawStats, s: RoboClawStats) {
    total.transactions += s.transactions;
    total.bad_replies += s.bad_replies;
    total.timeouts += s.timeouts;
    total.skipped_bytes += s.skipped_bytes;
}

impl WheelDrive for RoboClaw {
    fn set_wheel_speeds(&mut self, speeds: WheelSpeeds) -> Result<(), MotorError> {
        let m1 = self.pps(speeds.left_mps)?;
        let m2 = self.pps(speeds.right_mps)?;
        let accel = self.pps(self.config.accel_mps2)?.unsigned_abs();
        self.transact(Command::SpeedAccelM1M2 { accel, m1, m2 })
            .map(|_| ())
    }

    /// Also advances the odometry.
    fn read_encoders(&mut self) -> Result<EncoderCounts, MotorError> {
        match self.transact(Command::ReadEncoders)? {
            Reply::Encoders { m1, m2 } => {
                let counts = EncoderCounts {
                    left: m1,
                    right: m2,
                };
                self.odometry.update(counts);
                Ok(counts)
            }
            _ => Err(MotorError::WrongReply(78)),
        }
    }

    fn read_wheel_speeds(&mut self) -> Result<WheelSpeeds, MotorError> {
        let mut speed = |command: Command| match self.transact(command)? {
            Reply::Speed { pps, .. } => Ok(self.config.geometry.metres_per_second(f64::from(pps))),
            _ => Err(MotorError::WrongReply(command.code())),
        };
        Ok(WheelSpeeds {
            left_mps: speed(Command::ReadSpeedM1)?,
            right_mps: speed(Command::ReadSpeedM2)?,
        })
    }
}

impl Battery for RoboClaw {
    fn battery_volts(&mut self) -> Result<f64, MotorError> {
        match self.transact(Command::ReadMainBattery)? {
            Reply::Battery(tenths) => Ok(f64::from(tenths) / 10.0),
            _ => Err(MotorError::WrongReply(24)),
        }
    }
}

impl Drop for RoboClaw {
    fn drop(&mut self) {
        // Best effort: the serial timeout stops the wheels anyway if this fails.
        if self.session.is_some() {
            let _ = self.stop();
        }
    }
}
