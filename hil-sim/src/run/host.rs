//! The in-process transport's host side: the robot's half of each wire protocol, spoken byte for
//! byte to the same fake devices the pseudo-terminals carry, through the same shared codecs, but
//! on simulated time and without ptys, so a run is deterministic and as fast as the CPU allows.

use crate::fakes::roboclaw::RoboClaw;
use crate::fakes::runner::{FakeDevice, Injector};
use crate::fakes::utm30lx::{self, Utm30lx};
use robot::devices::odometry::WheelGeometry;
use robot::devices::{EncoderCounts, WheelSpeeds};
use robot::laser::LaserScan;
use shared::roboclaw::{decode_reply, Command, Reply};
use shared::scip2::{
    interpret_status, parse_scan_data, split_reply, Accepted, Reply as ScipReply, ScanCommand,
    ScanRequest,
};
use std::time::Instant;

/// UTM-30LX geometry (its PP reply): steps 0–1080 of 1440 per turn, step 540 straight ahead,
/// 23 mm – 30 m.
const AMAX: u16 = 1080;
const AFRT: f64 = 540.0;
const ARES: f64 = utm30lx::ARES as f64;
const DMIN_MM: u32 = 23;
const DMAX_MM: u32 = 30_000;

#[derive(Debug, thiserror::Error)]
pub enum HostError {
    #[error("the fake laser refused the stream request")]
    StreamRefused,
    #[error("the fake motor controller gave no valid reply to command {0}")]
    Motor(u8),
}

/// Streams MD scans from the fake laser and decodes them.
pub struct LidarHost {
    buffer: Vec<u8>,
    out: Vec<u8>,
    request: ScanRequest,
    /// Scans that failed to decode (there should be none without fault injection).
    pub bad: u64,
}

impl LidarHost {
    /// Sends the MD request the robot's driver sends and checks the acknowledgement.
    pub fn start(dev: &mut Utm30lx, now: Instant, inj: &mut Injector) -> Result<Self, HostError> {
        let request = ScanRequest {
            command: ScanCommand::Md,
            start: 0,
            end: AMAX,
            cluster: 1,
            interval: 0,
            count: 0,
        };
        let mut out = Vec::new();
        let line = request.format() + "\n";
        dev.receive(line.as_bytes(), now, inj, &mut out);
        let accepted = split_reply(&out)
            .and_then(|(lines, _)| ScipReply::parse(&lines).ok().map(|r| r.status))
            .map(|status| interpret_status(*b"MD", status));
        if !matches!(accepted, Some(Ok(Accepted::Done | Accepted::ScanData))) {
            return Err(HostError::StreamRefused);
        }
        Ok(Self {
            buffer: Vec::new(),
            out: Vec::new(),
            request,
            bad: 0,
        })
    }

    /// Lets the fake run to `now`; when a scan completed, decodes it into `scan` (stamped with
    /// the sensor's clock, which the fake runs on simulated milliseconds) and returns true.
    pub fn poll(
        &mut self,
        dev: &mut Utm30lx,
        now: Instant,
        inj: &mut Injector,
        scan: &mut LaserScan,
    ) -> bool {
        self.out.clear();
        dev.tick(now, inj, &mut self.out);
        self.buffer.extend_from_slice(&self.out);
        let mut got = false;
        while let Some((lines, used)) = split_reply(&self.buffer) {
            let decoded = ScipReply::parse(&lines).ok().and_then(|reply| {
                match interpret_status(*b"MD", reply.status) {
                    Ok(Accepted::ScanData) => {
                        parse_scan_data(&reply.data, self.request.command.encoding()).ok()
                    }
                    _ => None,
                }
            });
            match decoded {
                Some(data) => {
                    let middle_us = self
                        .request
                        .middle_offset_us(utm30lx::ARES, utm30lx::SCAN_RPM);
                    fill(scan, data.timestamp, middle_us, &data.ranges);
                    got = true;
                }
                None => self.bad += 1,
            }
            self.buffer.drain(..used);
        }
        got
    }
}

/// `scan` from one reply, stamped when the mirror passed the middle of its steps, as the robot's
/// driver stamps it.
fn fill(scan: &mut LaserScan, sensor_ms: u32, middle_us: u64, ranges_mm: &[u32]) {
    scan.stamp_ns = u64::from(sensor_ms) * 1_000_000 + middle_us * 1_000;
    scan.angle_min_rad = -AFRT * std::f64::consts::TAU / ARES;
    scan.angle_increment_rad = std::f64::consts::TAU / ARES;
    scan.range_max_m = f64::from(DMAX_MM) * 1e-3;
    scan.ranges.clear();
    scan.ranges.extend(ranges_mm.iter().map(|&mm| {
        if (DMIN_MM..DMAX_MM).contains(&mm) {
            mm as f32 * 1e-3
        } else {
            f32::NAN
        }
    }));
}

/// Drives the fake motor controller with packet-serial requests.
pub struct MotorHost {
    address: u8,
    geometry: WheelGeometry,
    accel_pps2: u32,
    request: Vec<u8>,
    reply: Vec<u8>,
}

impl MotorHost {
    pub fn new(address: u8, geometry: WheelGeometry, accel_mps2: f64) -> Self {
        Self {
            address,
            accel_pps2: geometry.pulses_per_second(accel_mps2).round() as u32,
            geometry,
            request: Vec::with_capacity(16),
            reply: Vec::with_capacity(64),
        }
    }

    fn transact(
        &mut self,
        dev: &mut RoboClaw,
        command: Command,
        now: Instant,
        inj: &mut Injector,
    ) -> Result<Reply, HostError> {
        self.request.clear();
        command.encode(self.address, &mut self.request);
        self.reply.clear();
        dev.receive(&self.request, now, inj, &mut self.reply);
        decode_reply(self.address, &command, &self.reply)
            .map(|(r, _)| r)
            .map_err(|_| HostError::Motor(command.code()))
    }

    pub fn read_encoders(
        &mut self,
        dev: &mut RoboClaw,
        now: Instant,
        inj: &mut Injector,
    ) -> Result<EncoderCounts, HostError> {
        match self.transact(dev, Command::ReadEncoders, now, inj)? {
            Reply::Encoders { m1, m2 } => Ok(EncoderCounts {
                left: m1,
                right: m2,
            }),
            _ => Err(HostError::Motor(Command::ReadEncoders.code())),
        }
    }

    pub fn set_speeds(
        &mut self,
        dev: &mut RoboClaw,
        speeds: WheelSpeeds,
        now: Instant,
        inj: &mut Injector,
    ) -> Result<(), HostError> {
        let pps = |mps: f64| self.geometry.pulses_per_second(mps).round() as i32;
        let command = Command::SpeedAccelM1M2 {
            accel: self.accel_pps2,
            m1: pps(speeds.left_mps),
            m2: pps(speeds.right_mps),
        };
        self.transact(dev, command, now, inj).map(|_| ())
    }
}
