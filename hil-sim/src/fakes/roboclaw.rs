//! A fake RoboClaw 2-channel controller in packet-serial mode (docs/roboclaw.md): CRC-checked
//! packets, the product's commands, a motor model with acceleration limits, encoders integrated
//! from wheel speed, a battery, and the serial timeout that stops the motors.

use super::runner::{FakeDevice, Injector};
use shared::roboclaw::{decode_request, Command, Reply, RequestError};
use std::time::{Duration, Instant};

/// A partial packet older than this is abandoned, as the controller's parser resets on a gap.
const PACKET_GAP: Duration = Duration::from_millis(20);

/// The model's fixed characteristics.
#[derive(Debug, Clone)]
pub struct RoboClawModel {
    pub address: u8,
    pub version: String,
    /// Speed at full duty, pulses per second.
    pub max_pps: f64,
    /// Acceleration used by commands without one, and for stopping, pulses per second².
    pub default_accel: f64,
    pub battery_volts: f64,
    /// Voltage sag per unit of average |duty| (0..1).
    pub battery_sag_volts: f64,
}

impl Default for RoboClawModel {
    fn default() -> Self {
        Self {
            address: 0x80,
            version: "USB Roboclaw 2x15a v4.1.34\n".into(),
            max_pps: 10_000.0,
            default_accel: 20_000.0,
            battery_volts: 12.6,
            battery_sag_volts: 0.6,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Motor {
    target_pps: f64,
    accel: f64,
    pps: f64,
    /// Counts, fractional; reported modulo 2^32.
    position: f64,
    /// Encoder status bits since the last read: underflow (bit 0), overflow (bit 2).
    wrap_flags: u8,
}

impl Motor {
    fn step(&mut self, dt: f64) {
        let dv = self.target_pps - self.pps;
        let max = self.accel * dt;
        let old = self.pps;
        self.pps += dv.clamp(-max, max);
        let before = self.position.floor() as i64;
        // Trapezoid: exact for constant acceleration.
        self.position += 0.5 * (old + self.pps) * dt;
        let after = self.position.floor() as i64;
        if before.div_euclid(1 << 32) != after.div_euclid(1 << 32) {
            self.wrap_flags |= if after > before { 0b100 } else { 0b001 };
        }
    }

    fn count(&self) -> u32 {
        (self.position.floor() as i64).rem_euclid(1 << 32) as u32
    }

    fn status(&self) -> u8 {
        self.wrap_flags | if self.pps < 0.0 { 0b010 } else { 0 }
    }
}

pub struct RoboClaw {
    model: RoboClawModel,
    motors: [Motor; 2],
    /// Zero disables the timeout, as on a controller fresh from the factory.
    serial_timeout: Duration,
    last_valid: Instant,
    last_step: Instant,
    input: Vec<u8>,
    last_input: Instant,
    /// Packets with a good CRC (or reads) handled, and ones dropped for a bad CRC.
    pub packets: u64,
    pub bad_crc: u64,
    /// Times the serial timeout stopped the motors.
    pub timeouts: u64,
    timed_out: bool,
}

impl RoboClaw {
    pub fn new(model: RoboClawModel, now: Instant) -> Self {
        let accel = model.default_accel;
        Self {
            model,
            motors: [Motor {
                accel,
                ..Motor::default()
            }; 2],
            serial_timeout: Duration::ZERO,
            last_valid: now,
            last_step: now,
            input: Vec::new(),
            last_input: now,
            packets: 0,
            bad_crc: 0,
            timeouts: 0,
            timed_out: false,
        }
    }

    /// Wheel speeds now, pulses per second.
    pub fn speeds(&self) -> [f64; 2] {
        [self.motors[0].pps, self.motors[1].pps]
    }

    pub fn encoders(&self) -> [u32; 2] {
        [self.motors[0].count(), self.motors[1].count()]
    }

    pub fn serial_timeout(&self) -> Duration {
        self.serial_timeout
    }

    /// Puts the encoders at given counts (tests start them near the 32-bit wrap).
    pub fn set_encoders(&mut self, counts: [u32; 2]) {
        for (m, c) in self.motors.iter_mut().zip(counts) {
            m.position = f64::from(c);
        }
    }

    fn battery_tenths(&self) -> u16 {
        let load = self
            .motors
            .iter()
            .map(|m| (m.pps / self.model.max_pps).abs().min(1.0))
            .sum::<f64>()
            / 2.0;
        ((self.model.battery_volts - self.model.battery_sag_volts * load) * 10.0)
            .round()
            .clamp(0.0, f64::from(u16::MAX)) as u16
    }

    fn step(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.last_step).as_secs_f64();
        self.last_step = now;
        if !self.serial_timeout.is_zero()
            && now.saturating_duration_since(self.last_valid) > self.serial_timeout
            && !self.timed_out
        {
            self.timed_out = true;
            self.timeouts += 1;
            for m in &mut self.motors {
                m.target_pps = 0.0;
                m.accel = self.model.default_accel;
            }
        }
        for m in &mut self.motors {
            m.step(dt);
        }
    }

    fn handle(&mut self, command: Command) -> Reply {
        let set = |m: &mut Motor, pps: i32, accel: f64| {
            m.target_pps = f64::from(pps);
            m.accel = accel;
        };
        let accel = self.model.default_accel;
        match command {
            Command::SetSerialTimeout { tenths } => {
                self.serial_timeout = Duration::from_millis(100 * u64::from(tenths));
                Reply::Ack
            }
            Command::ReadEncoderM1 | Command::ReadEncoderM2 => {
                let m = &mut self.motors[usize::from(command == Command::ReadEncoderM2)];
                let status = m.status();
                m.wrap_flags = 0;
                Reply::Encoder {
                    count: m.count(),
                    status,
                }
            }
            Command::ReadSpeedM1 | Command::ReadSpeedM2 => {
                let m = &self.motors[usize::from(command == Command::ReadSpeedM2)];
                Reply::Speed {
                    pps: m.pps.round() as i32,
                    direction: u8::from(m.pps < 0.0),
                }
            }
            Command::ResetEncoders => {
                for m in &mut self.motors {
                    m.position = 0.0;
                    m.wrap_flags = 0;
                }
                Reply::Ack
            }
            Command::ReadVersion => Reply::Version(self.model.version.clone()),
            Command::ReadMainBattery => Reply::Battery(self.battery_tenths()),
            Command::DutyM1M2 { m1, m2 } => {
                let max = self.model.max_pps;
                for (m, d) in self.motors.iter_mut().zip([m1, m2]) {
                    m.target_pps = f64::from(d) / 32767.0 * max;
                    m.accel = accel;
                }
                Reply::Ack
            }
            Command::SpeedM1(v) => {
                set(&mut self.motors[0], v, accel);
                Reply::Ack
            }
            Command::SpeedM2(v) => {
                set(&mut self.motors[1], v, accel);
                Reply::Ack
            }
            Command::SpeedM1M2 { m1, m2 } => {
                set(&mut self.motors[0], m1, accel);
                set(&mut self.motors[1], m2, accel);
                Reply::Ack
            }
            Command::SpeedAccelM1M2 { accel: a, m1, m2 } => {
                // Zero acceleration would never arrive; the controller treats it as instant.
                let a = if a == 0 { f64::INFINITY } else { f64::from(a) };
                set(&mut self.motors[0], m1, a);
                set(&mut self.motors[1], m2, a);
                Reply::Ack
            }
            Command::ReadEncoders => Reply::Encoders {
                m1: self.motors[0].count(),
                m2: self.motors[1].count(),
            },
            Command::ReadStatus => Reply::Status(0),
        }
    }
}

impl FakeDevice for RoboClaw {
    fn receive(&mut self, data: &[u8], now: Instant, inj: &mut Injector, out: &mut Vec<u8>) {
        self.step(now);
        if now.saturating_duration_since(self.last_input) > PACKET_GAP {
            self.input.clear();
        }
        self.last_input = now;
        self.input.extend_from_slice(data);
        loop {
            match decode_request(&self.input) {
                Ok(req) => {
                    self.input.drain(..req.len);
                    if req.address != self.model.address {
                        continue;
                    }
                    self.packets += 1;
                    self.last_valid = now;
                    self.timed_out = false;
                    let reply = self.handle(req.command);
                    let start = out.len();
                    reply.encode(req.address, req.command.code(), out);
                    if inj.bad_checksum() {
                        if let Some(last) = out.get_mut(start..).and_then(|r| r.last_mut()) {
                            *last ^= 0x5A;
                        }
                    }
                }
                Err(RequestError::Incomplete) => break,
                Err(RequestError::BadCrc { len }) => {
                    // No reply at all: the host times out and retries.
                    self.bad_crc += 1;
                    self.input.drain(..len);
                }
                Err(RequestError::NotAnAddress | RequestError::UnknownCommand(_)) => {
                    self.input.remove(0);
                }
            }
        }
    }

    fn tick(&mut self, now: Instant, _inj: &mut Injector, _out: &mut Vec<u8>) {
        self.step(now);
    }

    fn replugged(&mut self, _now: Instant) {
        self.input.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fakes::faults::Faults;
    use shared::roboclaw::decode_reply;

    fn send(dev: &mut RoboClaw, cmd: Command, now: Instant) -> Option<Reply> {
        let mut inj = Injector::new(Faults::default(), 3);
        let mut packet = Vec::new();
        cmd.encode(0x80, &mut packet);
        let mut out = Vec::new();
        dev.receive(&packet, now, &mut inj, &mut out);
        decode_reply(0x80, &cmd, &out).ok().map(|(r, _)| r)
    }

    #[test]
    fn accelerates_integrates_and_wraps() {
        let t0 = Instant::now();
        let mut d = RoboClaw::new(RoboClawModel::default(), t0);
        d.set_encoders([u32::MAX - 99, 50]);
        let cmd = Command::SpeedAccelM1M2 {
            accel: 1000,
            m1: 1000,
            m2: -1000,
        };
        assert_eq!(send(&mut d, cmd, t0), Some(Reply::Ack));
        // Half a second at 1000 pps² reaches 500 pps, travelling 125 counts.
        let t1 = t0 + Duration::from_millis(500);
        d.tick(
            t1,
            &mut Injector::new(Faults::default(), 1),
            &mut Vec::new(),
        );
        let [s1, s2] = d.speeds();
        assert!((s1 - 500.0).abs() < 1e-6 && (s2 + 500.0).abs() < 1e-6);
        let Some(Reply::Encoders { m1, m2 }) = send(&mut d, Command::ReadEncoders, t1) else {
            panic!("no encoders");
        };
        assert_eq!(m1, 25, "wrapped past 2^32");
        assert_eq!(m2, (50i64 - 125).rem_euclid(1 << 32) as u32);
        let Some(Reply::Encoder { status, .. }) = send(&mut d, Command::ReadEncoderM1, t1) else {
            panic!("no encoder");
        };
        assert_eq!(status & 0b101, 0b100, "overflow past 2^32 reported");
        let Some(Reply::Encoder { status, .. }) = send(&mut d, Command::ReadEncoderM2, t1) else {
            panic!("no encoder");
        };
        assert_eq!(status & 0b010, 0b010, "backwards");
        let Some(Reply::Speed { pps, direction }) = send(&mut d, Command::ReadSpeedM2, t1) else {
            panic!("no speed");
        };
        assert_eq!((pps, direction), (-500, 1));
        let Some(Reply::Battery(b)) = send(&mut d, Command::ReadMainBattery, t1) else {
            panic!("no battery");
        };
        // 12.6 V less 0.6 V × 5 % load.
        assert_eq!(b, 126);
    }

    #[test]
    fn serial_timeout_stops_the_motors() {
        let t0 = Instant::now();
        let mut d = RoboClaw::new(RoboClawModel::default(), t0);
        send(&mut d, Command::SetSerialTimeout { tenths: 2 }, t0);
        send(&mut d, Command::SpeedM1M2 { m1: 2000, m2: 2000 }, t0);
        let mut inj = Injector::new(Faults::default(), 1);
        d.tick(t0 + Duration::from_millis(150), &mut inj, &mut Vec::new());
        assert!(d.speeds()[0] > 1000.0);
        d.tick(t0 + Duration::from_millis(250), &mut inj, &mut Vec::new());
        d.tick(t0 + Duration::from_millis(600), &mut inj, &mut Vec::new());
        assert_eq!(d.speeds(), [0.0, 0.0]);
        assert_eq!(d.timeouts, 1);
    }

    #[test]
    fn bad_crc_gets_no_reply_and_garbage_is_skipped() {
        let t0 = Instant::now();
        let mut d = RoboClaw::new(RoboClawModel::default(), t0);
        let mut packet = vec![0x00, 0x13, 0x80, 200];
        Command::SpeedM1(5).encode(0x80, &mut packet);
        let n = packet.len();
        packet[n - 1] ^= 1;
        Command::ReadVersion.encode(0x80, &mut packet);
        let mut out = Vec::new();
        let mut inj = Injector::new(Faults::default(), 1);
        d.receive(&packet, t0, &mut inj, &mut out);
        assert_eq!(d.bad_crc, 1);
        let (reply, _) = decode_reply(0x80, &Command::ReadVersion, &out).unwrap();
        assert_eq!(reply, Reply::Version("USB Roboclaw 2x15a v4.1.34\n".into()));
        assert_eq!(d.speeds(), [0.0, 0.0]);
    }
}
