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
//! 180° scan from −90°, its readings spread evenly over it (1° apart for 181). Other lines and
//! `#` comments are skipped; a malformed line of a known kind is an error naming the line.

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

/// Reads a whole log: every known message, ordered by timestamp (messages with equal stamps
/// keep their order in the file).
pub fn read_log<R: BufRead>(input: R) -> Result<Vec<LogEvent>, CarmenError> {
    let mut events = CarmenReader::new(input).collect::<Result<Vec<_>, _>>()?;
    events.sort_by(|a, b| a.t_s().total_cmp(&b.t_s()));
    Ok(events)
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
        "FLASER" => f.flaser()?,
        "ROBOTLASER1" => f.robotlaser()?,
        "ODOM" => f.odom()?,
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

    fn flaser(&mut self) -> Result<LogEvent, CarmenError> {
        let n = self.count("num_readings")?;
        let ranges = self.readings(n)?;
        let laser = self.pose("laser pose")?;
        let odom = self.pose("odometry pose")?;
        let (t_s, stamp_ns) = self.timestamp()?;
        let increment = if n > 1 { PI / (n - 1) as f64 } else { 0.0 };
        Ok(LogEvent::Scan(ScanRecord {
            t_s,
            scan: LaserScan {
                stamp_ns,
                angle_min_rad: if n > 1 { -PI / 2.0 } else { 0.0 },
                angle_increment_rad: increment,
                range_max_m: FLASER_RANGE_MAX_M,
                ranges,
            },
            odom,
            laser_in_base: mounting(odom, laser),
        }))
    }

    fn robotlaser(&mut self) -> Result<LogEvent, CarmenError> {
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

    fn odom(&mut self) -> Result<LogEvent, CarmenError> {
        let pose = self.pose("pose")?;
        let v = self.num("tv")?;
        let w = self.num("rv")?;
        self.num("accel")?;
        let (t_s, _) = self.timestamp()?;
        Ok(LogEvent::Odom(OdomRecord { t_s, pose, v, w }))
    }
}

/// The laser in the base frame from both poses in the odometry frame.
fn mounting(robot: Pose2, laser: Pose2) -> Pose2 {
    let m = robot.inverse().compose(laser);
    Pose2::new(m.x, m.y, wrap_angle(m.theta))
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
    fn flaser_and_order() {
        let readings = vec!["1.5"; 181].join(" ");
        let log = format!(
            "# comment\nPARAM robot_width 0.5\n\nFLASER 181 {readings} 1.1 2.0 0.0 1.0 2.0 0.0 5.5 host 5.6\n\
             ODOM 1 2 0 0 0 0 5.0 host 5.1\n"
        );
        let events = read_log(log.as_bytes()).unwrap();
        assert_eq!(events.len(), 2);
        assert!(matches!(events[0], LogEvent::Odom(_)), "sorted by time");
        let LogEvent::Scan(s) = &events[1] else {
            panic!()
        };
        assert!((s.scan.angle(0) + PI / 2.0).abs() < 1e-12);
        assert!((s.scan.angle_increment_rad - PI / 180.0).abs() < 1e-12);
        assert!((s.laser_in_base.x - 0.1).abs() < 1e-9);
        assert_eq!(s.scan.stamp_ns, 5_500_000_000);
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
            ("ODOM 1 2 0 0 0 0 -5.0 host 5.1", "not a time"),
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
