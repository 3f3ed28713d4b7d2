//! CARMEN log files: the plain-text robot logs (one message per line) that laser datasets and
//! our simulator share, so the localizer runs offline on either.
//!
//! Formats, as the CARMEN logger's header documents them (carmen.sourceforge.net,
//! logger_playback) and its writer lays them out (`num_remissions` follows the ranges):
//!
//! ```text
//! FLASER num_readings r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
//! ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
//!     remission_mode num_readings r1..rn num_remissions rem1..remm laser_pose_x laser_pose_y
//!     laser_pose_theta robot_pose_x robot_pose_y robot_pose_theta laser_tv laser_rv
//!     forward_safety_dist side_safty_dist turn_axis timestamp host logger_timestamp
//! ODOM x y theta tv rv accel timestamp host logger_timestamp
//! ```
//!
//! In FLASER and ROBOTLASER1 the first pose is the laser's and the second the robot's, both in
//! the odometry frame; the laser's mounting is the difference. FLASER has no angles: it is a
//! 180° scan from −90° ([`flaser_increment`] says how its beams are spaced). Other lines and
//! `#` comments are skipped; a malformed line of a known kind is an error naming the line.
//!
//! Where a log's odometry is depends on the log ([`OdometrySource`]): raw logs carry it in the
//! scan lines; GMapping-"corrected" logs put the corrected pose there and the raw odometry in
//! ODOM lines re-anchored at each scan's corrected pose ([`scans_with_odometry`]).

use crate::laser::LaserScan;
use shared::geometry::{wrap_angle, Pose2};
use std::f64::consts::PI;
use std::io::{BufRead, Write};

/// FLASER carries no maximum range: its lasers were SICK LMS scanners, whose longest reading is
/// 81.91 m (8191 cm codes "no return").
pub const FLASER_RANGE_MAX_M: f64 = 81.91;

/// A laser scan as logged, with where the robot was.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanRecord {
    /// 1-based line of the file it came from.
    pub line: usize,
    /// Seconds, the message's own timestamp (`ipc_timestamp` / `timestamp`).
    pub t_s: f64,
    /// `stamp_ns` is `t_s` in nanoseconds.
    pub scan: LaserScan,
    /// Odometry-frame pose of the robot base at the scan.
    pub odom: Pose2,
    /// The laser in the base frame.
    pub laser_in_base: Pose2,
}

/// An odometry message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomRecord {
    /// 1-based line of the file it came from.
    pub line: usize,
    pub t_s: f64,
    pub pose: Pose2,
    /// Translational (m/s) and rotational (rad/s) velocity.
    pub v: f64,
    pub w: f64,
}

/// One message of a log.
#[derive(Debug, Clone, PartialEq)]
pub enum LogEvent {
    Scan(ScanRecord),
    Odom(OdomRecord),
}

impl LogEvent {
    pub fn t_s(&self) -> f64 {
        match self {
            LogEvent::Scan(s) => s.t_s,
            LogEvent::Odom(o) => o.t_s,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CarmenError {
    #[error("line {line}: {msg}")]
    Line { line: usize, msg: String },
    #[error("reading the log: {0}")]
    Io(#[from] std::io::Error),
}

fn line_err(line: usize, msg: impl Into<String>) -> CarmenError {
    CarmenError::Line {
        line,
        msg: msg.into(),
    }
}

/// Reads a whole log: every known message, in file order. File order is the physical order:
/// real logs' timestamps step backwards now and then (clock corrections between hosts), and
/// sorting by them would put an odometry message on the wrong side of a scan.
pub fn read_log<R: BufRead>(input: R) -> Result<Vec<LogEvent>, CarmenError> {
    CarmenReader::new(input).collect()
}

/// Reads a log file, plain or gzip-compressed (recognised by its magic bytes, whatever its
/// name).
pub fn read_log_file(path: &std::path::Path) -> Result<Vec<LogEvent>, CarmenError> {
    let mut file = std::io::BufReader::new(std::fs::File::open(path)?);
    let gzip = file.fill_buf()?.starts_with(&[0x1f, 0x8b]);
    if gzip {
        read_log(std::io::BufReader::new(
            flate2::bufread::MultiGzDecoder::new(file),
        ))
    } else {
        read_log(file)
    }
}

/// The angle between FLASER's beams, the first at −90°: 180°/n for an even count `n` (180 or
/// 360 beams, the last one step short of +90°), 180°/(n − 1) for an odd one (181 or 361, both
/// ends included). On the shared logs this builds the sharpest map from the corrected scans of
/// each (fewest distinct cells hit, against the other spacing and against the even spacing
/// centred on the axis: `flaser_spacing_that_builds_the_sharpest_map`).
pub fn flaser_increment(n: usize) -> f64 {
    match n {
        0 | 1 => 0.0,
        n if n % 2 == 1 => PI / (n - 1) as f64,
        n => PI / n as f64,
    }
}

/// The messages of a log in file order, one `Result` per known line.
pub struct CarmenReader<R> {
    input: R,
    line: usize,
    buf: Vec<u8>,
    failed: bool,
}

impl<R: BufRead> CarmenReader<R> {
    pub fn new(input: R) -> Self {
        Self {
            input,
            line: 0,
            buf: Vec::new(),
            failed: false,
        }
    }
}

impl<R: BufRead> Iterator for CarmenReader<R> {
    type Item = Result<LogEvent, CarmenError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.failed {
            self.buf.clear();
            match self.input.read_until(b'\n', &mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e.into()));
                }
            }
            self.line += 1;
            let parsed = match std::str::from_utf8(&self.buf) {
                Ok(text) => parse_line(text, self.line),
                Err(_) => Err(line_err(self.line, "not UTF-8 text")),
            };
            match parsed {
                Ok(Some(event)) => return Some(Ok(event)),
                Ok(None) => {}
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e));
                }
            }
        }
        None
    }
}

/// Parses one line (`line` is its 1-based number, for errors): `None` for comments, blank
/// lines and messages this reader does not use.
pub fn parse_line(text: &str, line: usize) -> Result<Option<LogEvent>, CarmenError> {
    let mut tokens = text.split_whitespace();
    let Some(name) = tokens.next() else {
        return Ok(None);
    };
    if name.starts_with('#') {
        return Ok(None);
    }
    let fields: Vec<&str> = tokens.collect();
    let mut f = Fields {
        fields: &fields,
        at: 0,
        line,
        kind: name,
    };
    let event = match name {
        "FLASER" => f.flaser(line)?,
        "ROBOTLASER1" => f.robotlaser(line)?,
        "ODOM" => f.odom(line)?,
        _ => return Ok(None),
    };
    if f.at != fields.len() {
        return Err(line_err(
            line,
            format!(
                "{name}: {} fields after the last one expected",
                fields.len() - f.at
            ),
        ));
    }
    Ok(Some(event))
}

/// A cursor over one line's fields that names what is missing or wrong.
struct Fields<'a> {
    fields: &'a [&'a str],
    at: usize,
    line: usize,
    kind: &'a str,
}

impl<'a> Fields<'a> {
    fn err(&self, msg: String) -> CarmenError {
        line_err(self.line, format!("{}: {msg}", self.kind))
    }

    fn token(&mut self, what: &str) -> Result<&'a str, CarmenError> {
        let t =
            self.fields.get(self.at).copied().ok_or_else(|| {
                self.err(format!("line ends before {what} (field {})", self.at + 1))
            })?;
        self.at += 1;
        Ok(t)
    }

    /// A finite number.
    fn num(&mut self, what: &str) -> Result<f64, CarmenError> {
        let t = self.token(what)?;
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.err(format!("{what} `{t}` is not a finite number")))
    }

    /// A range reading: any number; NaN and infinities are kept (they read as no return).
    fn reading(&mut self, what: &str) -> Result<f32, CarmenError> {
        let t = self.token(what)?;
        t.parse::<f32>()
            .map_err(|_| self.err(format!("{what} `{t}` is not a number")))
    }

    /// A count of following fields, checked against what is left so a bad count cannot make
    /// the reader allocate more than the line holds.
    fn count(&mut self, what: &str) -> Result<usize, CarmenError> {
        let t = self.token(what)?;
        let n = t
            .parse::<usize>()
            .map_err(|_| self.err(format!("{what} `{t}` is not a count")))?;
        let left = self.fields.len() - self.at;
        if n > left {
            return Err(self.err(format!("{what} is {n} but only {left} fields follow")));
        }
        Ok(n)
    }

    fn pose(&mut self, what: &str) -> Result<Pose2, CarmenError> {
        let x = self.num(&format!("{what} x"))?;
        let y = self.num(&format!("{what} y"))?;
        let theta = self.num(&format!("{what} theta"))?;
        Ok(Pose2::new(x, y, theta))
    }

    /// A scan's timestamp, also in nanoseconds.
    fn timestamp(&mut self) -> Result<(f64, u64), CarmenError> {
        let t = self.num("timestamp")?;
        // u64 nanoseconds reach year 2554; anything outside is not a time.
        if !(0.0..1.8e10).contains(&t) {
            return Err(self.err(format!("timestamp {t} is not a time in seconds")));
        }
        self.token("host")?;
        self.num("logger timestamp")?;
        Ok((t, (t * 1e9).round() as u64))
    }

    fn readings(&mut self, n: usize) -> Result<Vec<f32>, CarmenError> {
        (0..n)
            .map(|i| self.reading(&format!("reading {}", i + 1)))
            .collect()
    }

    fn flaser(&mut self, line: usize) -> Result<LogEvent, CarmenError> {
        let n = self.count("num_readings")?;
        let ranges = self.readings(n)?;
        let laser = self.pose("laser pose")?;
        let odom = self.pose("odometry pose")?;
        let (t_s, stamp_ns) = self.timestamp()?;
        let increment = flaser_increment(n);
        Ok(LogEvent::Scan(ScanRecord {
            line,
            t_s,
            scan: LaserScan {
                stamp_ns,
                angle_min_rad: -PI / 2.0,
                angle_increment_rad: increment,
                range_max_m: FLASER_RANGE_MAX_M,
                ranges,
            },
            odom,
            laser_in_base: mounting(odom, laser),
        }))
    }

    fn robotlaser(&mut self, line: usize) -> Result<LogEvent, CarmenError> {
        self.num("laser_type")?;
        let start = self.num("start_angle")?;
        self.num("field_of_view")?;
        let resolution = self.num("angular_resolution")?;
        let max_range = self.num("maximum_range")?;
        self.num("accuracy")?;
        self.num("remission_mode")?;
        let n = self.count("num_readings")?;
        let ranges = self.readings(n)?;
        let m = self.count("num_remissions")?;
        for i in 0..m {
            self.reading(&format!("remission {}", i + 1))?;
        }
        let laser = self.pose("laser pose")?;
        let odom = self.pose("robot pose")?;
        for what in [
            "laser_tv",
            "laser_rv",
            "forward_safety_dist",
            "side_safety_dist",
            "turn_axis",
        ] {
            self.num(what)?;
        }
        let (t_s, stamp_ns) = self.timestamp()?;
        Ok(LogEvent::Scan(ScanRecord {
            line,
            t_s,
            scan: LaserScan {
                stamp_ns,
                angle_min_rad: start,
                angle_increment_rad: resolution,
                range_max_m: max_range,
                ranges,
            },
            odom,
            laser_in_base: mounting(odom, laser),
        }))
    }

    fn odom(&mut self, line: usize) -> Result<LogEvent, CarmenError> {
        let pose = self.pose("pose")?;
        let v = self.num("tv")?;
        let w = self.num("rv")?;
        self.num("accel")?;
        // Any number: corrected logs write garbage into their anchors' timestamps.
        let t_s = self.num("timestamp")?;
        self.token("host")?;
        self.num("logger timestamp")?;
        Ok(LogEvent::Odom(OdomRecord {
            line,
            t_s,
            pose,
            v,
            w,
        }))
    }
}

/// The laser in the base frame from both poses in the odometry frame.
fn mounting(robot: Pose2, laser: Pose2) -> Pose2 {
    let m = robot.inverse().compose(laser);
    Pose2::new(m.x, m.y, wrap_angle(m.theta))
}

/// Where a log's odometry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OdometrySource {
    /// The robot pose of each scan line (FLASER's `odom_x odom_y odom_theta`, ROBOTLASER1's
    /// robot pose): raw logs, and the logs our simulator and robot write.
    Flaser,
    /// Rebuilt from ODOM increments, as GMapping-"corrected" logs keep it: right after each scan
    /// an ODOM (the anchor) holds the scan's corrected pose, then ODOMs hold the raw
    /// odometry re-anchored at that pose; the increment from scan k to k + 1 is
    /// `corrected_k⁻¹ ∘ (the last ODOM before scan k + 1)`.
    OdomIncrements,
}

/// A scan with the odometry a localizer works from and the pose its line logged.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedScan {
    /// The scan, its `odom` the chosen source's odometry.
    pub record: ScanRecord,
    /// The robot pose in the scan's line: in a corrected log, the reference trajectory.
    pub logged: Pose2,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdometryError {
    #[error("the log has no laser scan")]
    NoScans,
    #[error(
        "line {line}: this is a corrected log (the ODOM right after the scan at line {scan_line} \
         holds its pose), so its scan lines carry the reference, not odometry: use \
         --odometry odom-increments"
    )]
    CorrectedLog { line: usize, scan_line: usize },
    #[error(
        "line {scan_line}: no ODOM holding this scan's pose follows it, so the log \
         has no odometry increments (a raw log: use --odometry flaser)"
    )]
    NoAnchor { scan_line: usize },
    #[error(
        "lines {from}-{to}: no ODOM but the anchor between the scans, so the odometry from one \
         to the next is unknown"
    )]
    NoIncrement { from: usize, to: usize },
}

/// Poses written to 1e-6 compare equal at this tolerance.
const SAME_POSE_EPS: f64 = 1e-5;

fn same_pose(a: Pose2, b: Pose2) -> bool {
    (a.x - b.x).abs() < SAME_POSE_EPS
        && (a.y - b.y).abs() < SAME_POSE_EPS
        && wrap_angle(a.theta - b.theta).abs() < SAME_POSE_EPS
}

/// The index of the anchor of the scan at `scan_at`, the mark of a corrected log: the first
/// message after the scan, an ODOM holding the scan's pose with a timestamp that is not a time
/// after it (0 in most lines; negative or denormal garbage in some of the shared logs). A raw
/// log's next ODOM may hold the same pose (the robot standing still) but comes later.
fn anchor_of(events: &[LogEvent], scan_at: usize, scan: &ScanRecord) -> Option<usize> {
    match events.get(scan_at + 1) {
        Some(LogEvent::Odom(o))
            if same_pose(o.pose, scan.odom)
                && (o.t_s <= 0.0 || o.t_s < scan.t_s - ANCHOR_TIME_GAP_S) =>
        {
            Some(scan_at + 1)
        }
        _ => None,
    }
}

/// An anchor's timestamp lies at least this far before its scan's (or is not positive); real
/// logs' clocks step back by fractions of a second at most.
const ANCHOR_TIME_GAP_S: f64 = 0.5;

/// The log's scans with their odometry taken from `source`, in file order.
pub fn scans_with_odometry(
    events: &[LogEvent],
    source: OdometrySource,
) -> Result<Vec<LoggedScan>, OdometryError> {
    let scans: Vec<(usize, &ScanRecord)> = events
        .iter()
        .enumerate()
        .filter_map(|(i, e)| match e {
            LogEvent::Scan(s) => Some((i, s)),
            LogEvent::Odom(_) => None,
        })
        .collect();
    let Some(&(first_at, first)) = scans.first() else {
        return Err(OdometryError::NoScans);
    };
    match source {
        OdometrySource::Flaser => {
            if let Some(LogEvent::Odom(a)) = anchor_of(events, first_at, first).map(|i| &events[i])
            {
                return Err(OdometryError::CorrectedLog {
                    line: a.line,
                    scan_line: first.line,
                });
            }
            Ok(scans
                .iter()
                .map(|(_, s)| LoggedScan {
                    record: (*s).clone(),
                    logged: s.odom,
                })
                .collect())
        }
        OdometrySource::OdomIncrements => {
            let mut out = Vec::with_capacity(scans.len());
            let mut odom = first.odom;
            let mut anchor = None;
            for (k, &(i, s)) in scans.iter().enumerate() {
                if k > 0 {
                    let (prev_at, prev) = scans[k - 1];
                    let raw = (prev_at + 1..i)
                        .rev()
                        .filter(|&j| Some(j) != anchor)
                        .find_map(|j| match &events[j] {
                            LogEvent::Odom(o) => Some(o.pose),
                            LogEvent::Scan(_) => None,
                        })
                        .ok_or(OdometryError::NoIncrement {
                            from: prev.line,
                            to: s.line,
                        })?;
                    odom = odom.compose(prev.odom.inverse().compose(raw));
                    odom.theta = wrap_angle(odom.theta);
                }
                anchor = anchor_of(events, i, s);
                if k + 1 < scans.len() && anchor.is_none() {
                    return Err(OdometryError::NoAnchor { scan_line: s.line });
                }
                let mut record = s.clone();
                record.odom = odom;
                out.push(LoggedScan {
                    record,
                    logged: s.odom,
                });
            }
            Ok(out)
        }
    }
}

/// CARMEN's enum value for Hokuyo lasers (`HOKUYO_URG`), the family of our UTM-30LX.
const LASER_TYPE_HOKUYO: u32 = 2;
/// The UTM-30LX's specified range accuracy (±30 mm), for the `accuracy` field.
const LASER_ACCURACY_M: f64 = 0.03;

/// Writes ROBOTLASER1 and ODOM lines. Angles are written exactly (1081 beams multiply a rounded
/// increment), ranges to the millimetre (the laser's
/// resolution), poses and times to 1e-6; invalid returns (NaN) are written as the scan's
/// maximum range, CARMEN's "no return".
pub struct CarmenWriter<W: Write> {
    out: W,
    host: String,
    line: String,
}

impl<W: Write> CarmenWriter<W> {
    /// A writer whose lines name `robot` as their host.
    pub fn new(out: W) -> Self {
        Self {
            out,
            host: "robot".into(),
            line: String::new(),
        }
    }

    /// The CARMEN header comment for the two messages written.
    pub fn write_header(&mut self) -> std::io::Result<()> {
        self.out.write_all(
            b"# CARMEN Logfile\n\
              # file format is one message per line\n\
              # message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n\
              # ODOM x y theta tv rv accel\n\
              # ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy remission_mode num_readings [range_readings] num_remissions [remission values] laser_pose_x laser_pose_y laser_pose_theta robot_pose_x robot_pose_y robot_pose_theta laser_tv laser_rv forward_safety_dist side_safty_dist turn_axis\n",
        )
    }

    /// One scan, the base's odometry pose at it, where the laser sits on the base, and the
    /// time in seconds.
    pub fn write_scan(
        &mut self,
        scan: &LaserScan,
        odom: Pose2,
        laser_pose_in_base: Pose2,
        t_s: f64,
    ) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let n = scan.ranges.len();
        let laser = odom.compose(laser_pose_in_base);
        let fov = scan.angle_increment_rad * n.saturating_sub(1) as f64;
        let no_return = if scan.range_max_m.is_finite() {
            scan.range_max_m
        } else {
            0.0
        };
        let l = &mut self.line;
        l.clear();
        // Writing into a String cannot fail.
        let _ = write!(
            l,
            "ROBOTLASER1 {LASER_TYPE_HOKUYO} {} {} {} {:.3} {LASER_ACCURACY_M} 0 {n}",
            scan.angle_min_rad, fov, scan.angle_increment_rad, scan.range_max_m
        );
        for &r in &scan.ranges {
            let r = if r.is_finite() {
                f64::from(r)
            } else {
                no_return
            };
            let _ = write!(l, " {r:.3}");
        }
        let _ = writeln!(
            l,
            " 0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} 0 0 0 0 0 {t_s:.6} {} {t_s:.6}",
            laser.x, laser.y, laser.theta, odom.x, odom.y, odom.theta, self.host
        );
        self.out.write_all(l.as_bytes())
    }

    /// One odometry message: pose, translational and rotational velocity, time in seconds.
    pub fn write_odom(&mut self, odom: Pose2, v: f64, w: f64, t_s: f64) -> std::io::Result<()> {
        writeln!(
            self.out,
            "ODOM {:.6} {:.6} {:.6} {v:.6} {w:.6} 0 {t_s:.6} {} {t_s:.6}",
            odom.x, odom.y, odom.theta, self.host
        )
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn scan() -> LaserScan {
        LaserScan {
            stamp_ns: 12_250_000_000,
            angle_min_rad: -0.75 * PI,
            angle_increment_rad: 1.5 * PI / 1080.0,
            range_max_m: 30.0,
            ranges: (0..1081)
                .map(|i| match i % 97 {
                    0 => f32::NAN,
                    _ => 0.5 + (i as f32 * 0.0137) % 25.0,
                })
                .collect(),
        }
    }

    #[test]
    fn round_trip() {
        let mut w = CarmenWriter::new(Vec::new());
        w.write_header().unwrap();
        let odom = Pose2::new(3.25, -1.5, 2.9);
        let mount = Pose2::new(0.2, 0.0, 0.0);
        w.write_odom(Pose2::new(3.2, -1.5, 2.89), 0.5, -0.1, 12.2)
            .unwrap();
        w.write_scan(&scan(), odom, mount, 12.25).unwrap();
        let text = w.into_inner();
        let events = read_log(text.as_slice()).unwrap();
        assert_eq!(events.len(), 2);
        let LogEvent::Odom(o) = &events[0] else {
            panic!("{:?}", events[0])
        };
        assert!((o.v - 0.5).abs() < 1e-9 && (o.w + 0.1).abs() < 1e-9 && o.t_s == 12.2);
        let LogEvent::Scan(s) = &events[1] else {
            panic!("{:?}", events[1])
        };
        let want = scan();
        assert_eq!(s.scan.stamp_ns, want.stamp_ns);
        assert_eq!(s.scan.ranges.len(), 1081);
        assert!((s.scan.angle_min_rad - want.angle_min_rad).abs() < 1e-6);
        assert!((s.scan.angle_increment_rad - want.angle_increment_rad).abs() < 1e-6);
        assert!((s.scan.angle(1080) - 0.75 * PI).abs() < 1e-5);
        for i in 0..1081 {
            assert_eq!(s.scan.is_valid(i), want.is_valid(i), "beam {i}");
            if want.is_valid(i) {
                assert!((s.scan.ranges[i] - want.ranges[i]).abs() <= 0.000_51);
            }
        }
        assert!((s.odom.x - odom.x).abs() < 1e-6 && (s.odom.theta - odom.theta).abs() < 1e-6);
        assert!((s.laser_in_base.x - 0.2).abs() < 1e-5 && s.laser_in_base.y.abs() < 1e-5);
    }

    #[test]
    fn flaser_geometry_and_file_order() {
        let readings = vec!["1.5"; 180].join(" ");
        let log = format!(
            "# comment\nPARAM robot_width 0.5\n\nFLASER 180 {readings} 1.1 2.0 0.0 1.0 2.0 0.0 5.5 host 5.6\n\
             ODOM 1 2 0 0 0 0 5.0 host 5.1\n"
        );
        let events = read_log(log.as_bytes()).unwrap();
        assert_eq!(events.len(), 2);
        let LogEvent::Scan(s) = &events[0] else {
            panic!("file order, not time order: {:?}", events[0])
        };
        assert_eq!(s.line, 4);
        assert!((s.scan.angle(0) + PI / 2.0).abs() < 1e-12);
        assert!((s.scan.angle(179) - (PI / 2.0 - PI / 180.0)).abs() < 1e-12);
        assert!((s.laser_in_base.x - 0.1).abs() < 1e-9);
        assert_eq!(s.scan.stamp_ns, 5_500_000_000);
        assert!(matches!(
            events[1],
            LogEvent::Odom(OdomRecord { line: 5, .. })
        ));
        for n in [180, 360] {
            assert!((flaser_increment(n) * n as f64 - PI).abs() < 1e-12);
        }
        for n in [181, 361] {
            assert!((flaser_increment(n) * (n - 1) as f64 - PI).abs() < 1e-12);
        }
    }

    fn flaser(pose: (f64, f64, f64), t: f64) -> String {
        let r = ["2.0"; 4].join(" ");
        let (x, y, th) = pose;
        format!("FLASER 4 {r} {x} {y} {th} {x} {y} {th} {t} h {t}\n")
    }

    fn odom(pose: (f64, f64, f64), t: f64) -> String {
        let (x, y, th) = pose;
        format!("ODOM {x} {y} {th} 0 0 0 {t} h {t}\n")
    }

    /// Two scans of a corrected log: the second's logged pose is the corrected one, the
    /// rebuilt odometry follows the ODOM increment instead.
    fn corrected_log() -> String {
        let c0 = (1.0, 1.0, FRAC_PI_2);
        let c1 = (1.1, 2.0, FRAC_PI_2);
        [
            odom((0.0, 0.0, 0.0), 0.5),
            flaser(c0, 1.0),
            odom(c0, 0.0),
            "NEFF 30\n".into(),
            odom((1.0, 1.5, FRAC_PI_2), 1.5),
            // 1.2 m ahead of c0 and turned 0.1 rad: the raw odometry's own reading.
            odom((1.0, 2.2, FRAC_PI_2 + 0.1), 2.0),
            flaser(c1, 2.0),
            odom(c1, 0.0),
            odom((1.1, 2.1, FRAC_PI_2), 1.9),
            flaser((1.1, 2.0, FRAC_PI_2), 1.95),
        ]
        .concat()
    }

    #[test]
    fn corrected_logs_rebuild_odometry_from_increments() {
        let events = read_log(corrected_log().as_bytes()).unwrap();
        let scans = scans_with_odometry(&events, OdometrySource::OdomIncrements).unwrap();
        assert_eq!(scans.len(), 3);
        assert_eq!(scans[0].record.odom, Pose2::new(1.0, 1.0, FRAC_PI_2));
        let o = scans[1].record.odom;
        assert!(
            (o.x - 1.0).abs() < 1e-9 && (o.y - 2.2).abs() < 1e-9,
            "{o:?}"
        );
        assert!((o.theta - FRAC_PI_2 - 0.1).abs() < 1e-9);
        assert_eq!(scans[1].logged, Pose2::new(1.1, 2.0, FRAC_PI_2));
        // The third step is relative to the second's corrected pose, applied to the rebuilt
        // odometry (the timestamp stepping back does not reorder anything).
        let step = Pose2::new(1.1, 2.0, FRAC_PI_2)
            .inverse()
            .compose(Pose2::new(1.1, 2.1, FRAC_PI_2));
        let want = o.compose(step);
        let got = scans[2].record.odom;
        assert!((got.x - want.x).abs() < 1e-9 && (got.y - want.y).abs() < 1e-9);
        let err = scans_with_odometry(&events, OdometrySource::Flaser).unwrap_err();
        assert_eq!(
            err,
            OdometryError::CorrectedLog {
                line: 3,
                scan_line: 2
            }
        );
        assert!(
            err.to_string().contains("--odometry odom-increments"),
            "{err}"
        );
    }

    #[test]
    fn a_missing_odometry_source_is_an_error_naming_the_lines() {
        // Standing still at first: the ODOM after the first scan holds its pose, but later.
        let raw = [
            flaser((0.0, 0.0, 0.0), 1.0),
            odom((0.0, 0.0, 0.0), 1.5),
            flaser((0.5, 0.0, 0.0), 2.0),
        ]
        .concat();
        let events = read_log(raw.as_bytes()).unwrap();
        let scans = scans_with_odometry(&events, OdometrySource::Flaser).unwrap();
        assert_eq!(scans[1].record.odom, Pose2::new(0.5, 0.0, 0.0));
        let err = scans_with_odometry(&events, OdometrySource::OdomIncrements).unwrap_err();
        assert_eq!(err, OdometryError::NoAnchor { scan_line: 1 });
        assert!(err.to_string().contains("--odometry flaser"), "{err}");
        let gap = corrected_log().replace("ODOM 1.1 2.1 1.5707963267948966 0 0 0 1.9 h 1.9\n", "");
        let events = read_log(gap.as_bytes()).unwrap();
        let err = scans_with_odometry(&events, OdometrySource::OdomIncrements).unwrap_err();
        assert_eq!(err, OdometryError::NoIncrement { from: 7, to: 9 });
        assert_eq!(
            scans_with_odometry(&[], OdometrySource::Flaser).unwrap_err(),
            OdometryError::NoScans
        );
    }

    #[test]
    fn gzip_logs_read_like_plain_ones() {
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let (plain, gz) = (dir.path().join("a.log"), dir.path().join("a.log.gz"));
        std::fs::write(&plain, corrected_log()).unwrap();
        let mut enc = flate2::write::GzEncoder::new(
            std::fs::File::create(&gz).unwrap(),
            flate2::Compression::default(),
        );
        enc.write_all(corrected_log().as_bytes()).unwrap();
        enc.finish().unwrap();
        assert_eq!(read_log_file(&plain).unwrap(), read_log_file(&gz).unwrap());
        assert_eq!(read_log_file(&gz).unwrap().len(), 9);
    }

    #[test]
    fn malformed_lines_name_the_line_and_the_problem() {
        let good = "ODOM 1 2 0 0 0 0 5.0 host 5.1";
        let cases = [
            (
                "ODOM 1 2 0 0 0 0 5.0 host",
                "line ends before logger timestamp",
            ),
            (
                "ODOM 1 2 x 0 0 0 5.0 host 5.1",
                "pose theta `x` is not a finite number",
            ),
            ("ODOM 1 2 0 0 0 0 5.0 host 5.1 9", "1 fields after"),
            ("FLASER 1 1 0 0 0 0 0 0 -5.0 host 5.1", "not a time"),
            ("FLASER 3 1 2", "num_readings is 3 but only 2 fields follow"),
            ("FLASER -1 1 2", "num_readings `-1` is not a count"),
            (
                "FLASER 2 1 zz 0 0 0 0 0 0 1 h 1",
                "reading 2 `zz` is not a number",
            ),
            (
                "ROBOTLASER1 0 -1.5 3 0.01 30 0 0 2 1 1 50 0 0 0 0 0 0 0 0 0 0 0 1 h 1",
                "num_remissions is 50 but only 14 fields follow",
            ),
            ("ODOM 1 2 inf 0 0 0 5.0 host 5.1", "not a finite number"),
        ];
        for (bad, what) in cases {
            let log = format!("# header\n{good}\n{bad}\n{good}\n");
            let err = read_log(log.as_bytes()).unwrap_err().to_string();
            assert!(err.starts_with("line 3: "), "{bad}: {err}");
            assert!(err.contains(what), "{bad}: {err}");
        }
        let err = read_log(&b"ODOM 1 2 0 0 0 0 5.0 h\xff 5.1\n"[..]).unwrap_err();
        assert!(err.to_string().contains("line 1: not UTF-8"), "{err}");
    }

    #[test]
    fn unknown_messages_and_blank_lines_are_skipped() {
        let log = "SYNC tag\nTRUEPOS 1 2 3 4 5 6 1 h 1\n   \nRAWLASER1 whatever\n";
        assert!(read_log(log.as_bytes()).unwrap().is_empty());
    }
}
