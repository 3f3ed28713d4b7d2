//! A SCIP 2.0 session over a byte link: commands and their replies, information queries, clock
//! synchronisation and scan streams. Reconnecting is the caller's business ([`super::Utm30lx`]).

use super::clock::{ClockSample, SensorClock};
use crate::devices::port::Port;
use crate::devices::{Beam, LidarError, Scan};
use shared::scip2::{
    self, interpret_status, parse_info, parse_scan_data, split_reply, Accepted, Reply, ScanCommand,
    ScanRequest,
};
use std::time::{Duration, Instant};

/// urg_library's budget for the PP reply in the connect handshake (doc 1.10).
pub const PP_TIMEOUT: Duration = Duration::from_millis(140);
/// `(60e6 / SCAN µs) >> 6` at 2400 rpm: the longest reply time and the longest gap between
/// streamed scans (doc 1.10).
pub const SCIP_TIMEOUT: Duration = Duration::from_millis(390);
/// More unframed input than this is garbage: two full ME scans.
const RX_LIMIT: usize = 16 * 1024;

/// What went wrong on the wire, counted rather than fatal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScipStats {
    /// Replies or data lines dropped for a bad sum or a malformed shape.
    pub bad_replies: u64,
    /// Replies that answered nothing we were waiting for.
    pub stray_replies: u64,
    /// Bytes thrown away as unframeable garbage.
    pub garbage_bytes: u64,
}

/// VV, PP and II, as key/value text.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SensorInfo {
    pub version: Vec<(String, String)>,
    pub parameters: Vec<(String, String)>,
    pub state: Vec<(String, String)>,
}

impl SensorInfo {
    pub fn get(&self, key: &str) -> Option<&str> {
        self.version
            .iter()
            .chain(&self.parameters)
            .chain(&self.state)
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// The PP values that turn steps and raw values into beams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorParams {
    pub dmin_mm: u32,
    pub dmax_mm: u32,
    /// Steps per revolution.
    pub ares: u32,
    pub amin: u16,
    pub amax: u16,
    /// The step straight ahead.
    pub afrt: u16,
    /// Motor speed in rpm.
    pub scan_rpm: u32,
}

impl SensorParams {
    pub fn from_pp(pp: &[(String, String)]) -> Result<Self, LidarError> {
        let get = |key: &'static str| -> Result<u32, LidarError> {
            pp.iter()
                .find(|(k, _)| k == key)
                .and_then(|(_, v)| v.trim().parse().ok())
                .ok_or(LidarError::MissingInfo(key))
        };
        let step = |key: &'static str| -> Result<u16, LidarError> {
            u16::try_from(get(key)?).map_err(|_| LidarError::MissingInfo(key))
        };
        let p = Self {
            dmin_mm: get("DMIN")?,
            dmax_mm: get("DMAX")?,
            ares: get("ARES")?,
            amin: step("AMIN")?,
            amax: step("AMAX")?,
            afrt: step("AFRT")?,
            scan_rpm: get("SCAN")?,
        };
        if p.ares == 0 || p.amax < p.amin || p.scan_rpm == 0 {
            return Err(LidarError::MissingInfo("consistent PP values"));
        }
        Ok(p)
    }

    /// REP-103 angle of a step: counter-clockwise positive, 0 at AFRT.
    pub fn angle(&self, step: f64) -> f64 {
        (step - f64::from(self.afrt)) * std::f64::consts::TAU / f64::from(self.ares)
    }

    /// One scan period.
    pub fn scan_period(&self) -> Duration {
        Duration::from_micros(60_000_000 / u64::from(self.scan_rpm))
    }
}

/// A reply as owned lines (without the terminating empty line).
#[derive(Debug, Clone)]
struct OwnedReply {
    lines: Vec<Vec<u8>>,
}

impl OwnedReply {
    fn parse(&self) -> Result<Reply<'_>, scip2::ScipError> {
        let lines: Vec<&[u8]> = self.lines.iter().map(Vec::as_slice).collect();
        Reply::parse(&lines)
    }
}

/// One SCIP 2.0 session.
pub struct ScipClient<P: Port> {
    port: P,
    rx: Vec<u8>,
    pub stats: ScipStats,
    params: Option<SensorParams>,
    clock: Option<SensorClock>,
    stream: Option<ScanRequest>,
}

impl<P: Port> ScipClient<P> {
    pub fn new(port: P) -> Self {
        Self {
            port,
            rx: Vec::new(),
            stats: ScipStats::default(),
            params: None,
            clock: None,
            stream: None,
        }
    }

    pub fn params(&self) -> Option<SensorParams> {
        self.params
    }

    /// The connect handshake urg_library uses: QT (stopping any stream left running), then PP
    /// within its time budget. Returns the PP values.
    pub fn handshake(&mut self) -> Result<SensorParams, LidarError> {
        // A stream may still be running: its scans are skipped until the QT reply shows up.
        if let Err(e) = self.command_ok("QT", SCIP_TIMEOUT * 2) {
            match e {
                LidarError::NoReply { .. } => self.command_ok("QT", SCIP_TIMEOUT * 2)?,
                other => return Err(other),
            };
        }
        self.stream = None;
        let pp = self.info("PP", PP_TIMEOUT)?;
        let params = SensorParams::from_pp(&pp)?;
        self.params = Some(params);
        Ok(params)
    }

    /// VV, PP and II.
    pub fn sensor_info(&mut self) -> Result<SensorInfo, LidarError> {
        Ok(SensorInfo {
            version: self.info("VV", SCIP_TIMEOUT)?,
            parameters: self.info("PP", SCIP_TIMEOUT)?,
            state: self.info("II", SCIP_TIMEOUT)?,
        })
    }

    fn info(&mut self, cmd: &str, timeout: Duration) -> Result<Vec<(String, String)>, LidarError> {
        let reply = self.command_ok(cmd, timeout)?;
        let parsed = reply.parse()?;
        Ok(parse_info(&parsed.data)?)
    }

    /// Estimates the sensor clock from `rounds` TM1 round trips in time-adjust mode.
    pub fn sync_clock(&mut self, rounds: usize) -> Result<(), LidarError> {
        self.command_ok("TM0", SCIP_TIMEOUT)?;
        let mut samples = Vec::with_capacity(rounds);
        let result = (|| -> Result<(), LidarError> {
            for _ in 0..rounds {
                let sent = Instant::now();
                let reply = self.command_ok("TM1", SCIP_TIMEOUT)?;
                let received = Instant::now();
                let parsed = reply.parse()?;
                let line = parsed.data.first().ok_or(scip2::ScipError::Truncated)?;
                let stamp = scip2::check_line(line)?;
                if stamp.len() != 4 {
                    return Err(scip2::ScipError::Malformed("TM1 time").into());
                }
                samples.push(ClockSample {
                    sent,
                    received,
                    sensor_ms: scip2::decode_value(stamp)?,
                });
            }
            Ok(())
        })();
        // Leave adjust mode whatever happened, or the sensor refuses everything else.
        let left = self.command_ok("TM2", SCIP_TIMEOUT);
        result?;
        left?;
        self.clock = SensorClock::from_samples(&samples);
        Ok(())
    }

    /// One scan with GD (the laser is switched on first; BM accepts "already on").
    pub fn single_scan(&mut self, start: u16, end: u16, cluster: u8) -> Result<Scan, LidarError> {
        self.command_ok("BM", SCIP_TIMEOUT)?;
        let req = ScanRequest {
            command: ScanCommand::Gd,
            start,
            end,
            cluster,
            interval: 0,
            count: 0,
        };
        let reply = self.command_ok(&req.format(), SCIP_TIMEOUT)?;
        let now = Instant::now();
        self.scan_from(&req, &reply, now)
    }

    /// Starts an endless MD (or ME, with intensities) stream over the given steps.
    pub fn start_stream(
        &mut self,
        start: u16,
        end: u16,
        intensities: bool,
    ) -> Result<(), LidarError> {
        let req = ScanRequest {
            command: if intensities {
                ScanCommand::Me
            } else {
                ScanCommand::Md
            },
            start,
            end,
            cluster: 1,
            interval: 0,
            count: 0,
        };
        self.command_ok(&req.format(), SCIP_TIMEOUT)?;
        self.stream = Some(req);
        Ok(())
    }

    /// The next streamed scan. Damaged scans are dropped and counted; no scan within
    /// `timeout` is a stalled stream.
    pub fn next_scan(&mut self, timeout: Duration) -> Result<Scan, LidarError> {
        let req = self
            .stream
            .clone()
            .ok_or(LidarError::MissingInfo("a running stream"))?;
        let deadline = Instant::now() + timeout;
        let prefix = req.format();
        let prefix = &prefix.as_bytes()[..prefix.len() - 2];
        loop {
            let reply = match self.read_reply(deadline) {
                Ok(r) => r,
                Err(LidarError::NoReply { .. }) => return Err(LidarError::Stalled(timeout)),
                Err(e) => return Err(e),
            };
            let now = Instant::now();
            let Ok(parsed) = reply.parse() else {
                self.stats.bad_replies += 1;
                continue;
            };
            if !parsed.echo.starts_with(prefix) || parsed.echo.len() != prefix.len() + 2 {
                self.stats.stray_replies += 1;
                continue;
            }
            match interpret_status([prefix[0], prefix[1]], parsed.status) {
                Ok(Accepted::ScanData) => {}
                // The acknowledgement of a restarted stream, or recovery notices.
                Ok(_) => continue,
                Err(e) => return Err(e.into()),
            }
            match self.scan_from(&req, &reply, now) {
                Ok(scan) => return Ok(scan),
                Err(LidarError::Decode(_)) => self.stats.bad_replies += 1,
                Err(e) => return Err(e),
            }
        }
    }

    /// Stops a stream and switches the laser off.
    pub fn stop(&mut self) -> Result<(), LidarError> {
        self.stream = None;
        self.command_ok("QT", SCIP_TIMEOUT * 2).map(|_| ())
    }

    fn scan_from(
        &mut self,
        req: &ScanRequest,
        reply: &OwnedReply,
        now: Instant,
    ) -> Result<Scan, LidarError> {
        let params = self
            .params
            .ok_or(LidarError::MissingInfo("PP before scanning"))?;
        let parsed = reply.parse()?;
        let data = parse_scan_data(&parsed.data, req.command.encoding())?;
        if data.ranges.len() != req.steps() {
            return Err(scip2::ScipError::Malformed("scan length").into());
        }
        let clock = self
            .clock
            .get_or_insert_with(|| SensorClock::assume(now, data.timestamp));
        // The scan stands for the instant the mirror passed the middle of its steps; the
        // timestamp marks the start of the rotation.
        let middle = Duration::from_micros(req.middle_offset_us(params.ares, params.scan_rpm));
        let host_time = clock
            .to_host(data.timestamp, now)
            .checked_add(middle)
            .map_or(now, |t| t.min(now));
        let cluster = f64::from(req.cluster.max(1));
        let beams = data
            .ranges
            .iter()
            .enumerate()
            .map(|(k, &mm)| {
                // The middle of the cluster's steps.
                let step = f64::from(req.start) + k as f64 * cluster + 0.5 * (cluster - 1.0);
                Beam {
                    angle_rad: params.angle(step),
                    range_m: f64::from(mm) / 1000.0,
                    valid: mm > params.dmin_mm && mm < params.dmax_mm,
                    intensity: data.intensities.as_ref().and_then(|i| i.get(k).copied()),
                }
            })
            .collect();
        Ok(Scan {
            host_time,
            sensor_ms: data.timestamp,
            beams,
        })
    }

    /// Sends `cmd` and returns its reply once its status means success.
    fn command_ok(&mut self, cmd: &str, timeout: Duration) -> Result<OwnedReply, LidarError> {
        let mut line = Vec::with_capacity(cmd.len() + 1);
        line.extend_from_slice(cmd.as_bytes());
        line.push(b'\n');
        self.port.write_all(&line)?;
        let deadline = Instant::now() + timeout;
        let name = [line[0], *line.get(1).unwrap_or(&b' ')];
        loop {
            let reply = self.read_reply(deadline).map_err(|e| match e {
                LidarError::NoReply { .. } => LidarError::NoReply {
                    command: cmd.to_owned(),
                    timeout,
                },
                other => other,
            })?;
            let status = match reply.parse() {
                Ok(p) if p.echo == cmd.as_bytes() => p.status,
                Ok(_) => {
                    // A streamed scan or a late reply to an earlier command.
                    self.stats.stray_replies += 1;
                    continue;
                }
                Err(_) => {
                    self.stats.bad_replies += 1;
                    continue;
                }
            };
            return match interpret_status(name, status) {
                Ok(_) => Ok(reply),
                Err(e) => Err(e.into()),
            };
        }
    }

    /// The next whole reply, or `NoReply` at the deadline.
    fn read_reply(&mut self, deadline: Instant) -> Result<OwnedReply, LidarError> {
        let mut buf = [0u8; 4096];
        loop {
            if let Some((lines, used)) = split_reply(&self.rx) {
                let reply = OwnedReply {
                    lines: lines.iter().map(|l| l.to_vec()).collect(),
                };
                self.rx.drain(..used);
                if reply.lines.len() >= 2 {
                    return Ok(reply);
                }
                // A lone line cannot be a reply: a fragment after dropped bytes.
                self.stats.bad_replies += 1;
                continue;
            }
            if self.rx.len() > RX_LIMIT {
                self.stats.garbage_bytes += self.rx.len() as u64;
                self.rx.clear();
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(LidarError::NoReply {
                    command: String::new(),
                    timeout: Duration::ZERO,
                });
            }
            let n = self.port.read_some(&mut buf, deadline - now)?;
            self.rx.extend_from_slice(&buf[..n]);
        }
    }
}
