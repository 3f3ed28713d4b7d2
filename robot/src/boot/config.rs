//! `robot.toml`: everything the robot needs to run its store's tours unattended. Unknown keys
//! are refused (a misspelt key must not silently fall back to a default), and every bad value is
//! an error naming its key. Relative paths are relative to the file.

use super::schedule::{Hours, Schedule, ScheduleError, DAYS};
use crate::control::step::NOMINAL_WHEELS;
use crate::devices::odometry::WheelGeometry;
use jiff::SignedDuration;
use serde::Deserialize;
use shared::camera::CameraCalibration;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {key}: {message}")]
    Value {
        path: PathBuf,
        key: &'static str,
        message: String,
    },
    #[error("{path}: {source}")]
    Schedule {
        path: PathBuf,
        source: ScheduleError,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    store: String,
    robot: String,
    map: PathBuf,
    tour: Option<PathBuf>,
    #[serde(default)]
    plan_on_start: bool,
    log_dir: PathBuf,
    speed_mps: Option<f64>,
    max_duration_s: Option<f64>,
    seed: Option<u64>,
    realtime_priority: Option<u8>,
    schedule: RawSchedule,
    devices: RawDevices,
    calibration: Option<RawCalibration>,
    dock: RawDock,
    checks: RawChecks,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSchedule {
    time_zone: String,
    lead_minutes: u32,
    window_minutes: u32,
    hours: RawHours,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHours {
    mon: String,
    tue: String,
    wed: String,
    thu: String,
    fri: String,
    sat: String,
    sun: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDevices {
    lidar: PathBuf,
    motor: PathBuf,
    camera: Option<String>,
    camera_rate_hz: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    camera_file: Option<PathBuf>,
    wheel_radius_m: Option<f64>,
    wheel_base_m: Option<f64>,
    counts_per_rev: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDock {
    url: String,
    token_file: PathBuf,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawChecks {
    battery_min_v: f64,
    disk_min_mb: u64,
    lidar_scans: Option<u32>,
    camera_timeout_s: Option<f64>,
}

/// Where the tour comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum TourSource {
    File(PathBuf),
    /// Planned from the map when `robot run` starts, as `robot plan` plans it.
    PlanOnStart,
}

#[derive(Debug, Clone)]
pub struct Devices {
    pub lidar: PathBuf,
    pub motor: PathBuf,
    /// As `robot drive --camera` takes it.
    pub camera: Option<String>,
    pub camera_rate_hz: f64,
}

#[derive(Debug, Clone)]
pub struct DockConfig {
    pub url: String,
    pub token_file: PathBuf,
}

#[derive(Debug, Clone)]
pub struct Checks {
    pub battery_min_v: f64,
    pub disk_min_bytes: u64,
    pub lidar_scans: u32,
    pub camera_timeout: Duration,
}

/// A validated `robot.toml`.
#[derive(Debug, Clone)]
pub struct RobotConfig {
    pub path: PathBuf,
    pub store: String,
    pub robot: String,
    pub map: PathBuf,
    pub tour: TourSource,
    pub log_dir: PathBuf,
    pub speed_mps: f64,
    pub max_duration_s: Option<f64>,
    pub seed: u64,
    /// The control loop's SCHED_FIFO priority during a tour; 0 leaves it at normal priority.
    pub realtime_priority: u8,
    pub schedule: Schedule,
    pub devices: Devices,
    pub calibration: CameraCalibration,
    pub wheels: WheelGeometry,
    pub dock: DockConfig,
    pub checks: Checks,
}

/// The platform's top speed (see `robot drive --speed`).
const MAX_SPEED_MPS: f64 = 1.4;

/// SCHED_FIFO's highest priority on Linux; the kernel's own threads run at up to 50 and a
/// control loop is usually put below them (see `robot drive --realtime-priority`).
const MAX_RT_PRIORITY: u8 = 99;

impl RobotConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses `text` as if read from `path` (relative paths are resolved against its folder).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let abs = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                base.join(p)
            }
        };
        let value = |key: &'static str, message: String| ConfigError::Value {
            path: path.to_path_buf(),
            key,
            message,
        };
        for (key, v) in [("store", &raw.store), ("robot", &raw.robot)] {
            if !shared::upload::valid_name(v) {
                return Err(value(
                    key,
                    format!("{v:?} is not 1-64 of A-Z a-z 0-9 _ . - (not starting with '.')"),
                ));
            }
        }
        let tour = match (&raw.tour, raw.plan_on_start) {
            (Some(t), false) => TourSource::File(abs(t)),
            (None, true) => TourSource::PlanOnStart,
            (Some(_), true) => {
                return Err(value(
                    "plan_on_start",
                    "give either tour or plan_on_start = true, not both".into(),
                ))
            }
            (None, false) => {
                return Err(value(
                    "tour",
                    "missing: give the tour file, or plan_on_start = true".into(),
                ))
            }
        };
        let speed_mps = raw.speed_mps.unwrap_or(0.5);
        if !(speed_mps > 0.0 && speed_mps <= MAX_SPEED_MPS) {
            return Err(value(
                "speed_mps",
                format!("{speed_mps} is outside (0, {MAX_SPEED_MPS}]"),
            ));
        }
        if let Some(d) = raw.max_duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(value("max_duration_s", format!("{d} is not positive")));
            }
        }
        let realtime_priority = raw
            .realtime_priority
            .unwrap_or(crate::control::realtime::DEFAULT_PRIORITY);
        if realtime_priority > MAX_RT_PRIORITY {
            return Err(value(
                "realtime_priority",
                format!("{realtime_priority} is outside 0..={MAX_RT_PRIORITY} (0: off)"),
            ));
        }
        let s = &raw.schedule;
        // A day has 1440 minutes; a longer lead or window is a typo (hours for minutes).
        for (key, v) in [
            ("schedule.lead_minutes", s.lead_minutes),
            ("schedule.window_minutes", s.window_minutes),
        ] {
            if v > 1440 {
                return Err(value(key, format!("{v} is more than a day (1440)")));
            }
        }
        let h = &s.hours;
        let texts = [&h.mon, &h.tue, &h.wed, &h.thu, &h.fri, &h.sat, &h.sun];
        let mut week = [None; 7];
        for ((slot, day), text) in week.iter_mut().zip(DAYS).zip(texts) {
            *slot = Hours::parse(day, text).map_err(|source| ConfigError::Schedule {
                path: path.to_path_buf(),
                source,
            })?;
        }
        let schedule = Schedule::new(
            &s.time_zone,
            SignedDuration::from_mins(i64::from(s.lead_minutes)),
            SignedDuration::from_mins(i64::from(s.window_minutes)),
            week,
        )
        .map_err(|source| ConfigError::Schedule {
            path: path.to_path_buf(),
            source,
        })?;

        let d = &raw.devices;
        if let Some(cam) = &d.camera {
            cam.parse::<crate::camera::CameraDevice>()
                .map_err(|e| value("devices.camera", e.to_string()))?;
        }
        let camera_rate_hz = d.camera_rate_hz.unwrap_or(10.0);
        if !(camera_rate_hz.is_finite() && camera_rate_hz > 0.0 && camera_rate_hz <= 120.0) {
            return Err(value(
                "devices.camera_rate_hz",
                format!("{camera_rate_hz} is outside (0, 120]"),
            ));
        }
        let devices = Devices {
            lidar: abs(&d.lidar),
            motor: abs(&d.motor),
            camera: d.camera.clone(),
            camera_rate_hz,
        };

        let mut wheels = NOMINAL_WHEELS;
        let mut calibration = crate::runlog::header::default_camera();
        if let Some(c) = &raw.calibration {
            for (key, v, slot) in [
                (
                    "calibration.wheel_radius_m",
                    c.wheel_radius_m,
                    &mut wheels.wheel_radius_m,
                ),
                (
                    "calibration.wheel_base_m",
                    c.wheel_base_m,
                    &mut wheels.wheel_base_m,
                ),
                (
                    "calibration.counts_per_rev",
                    c.counts_per_rev,
                    &mut wheels.counts_per_rev,
                ),
            ] {
                if let Some(v) = v {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(value(key, format!("{v} is not positive")));
                    }
                    *slot = v;
                }
            }
            if let Some(f) = &c.camera_file {
                let f = abs(f);
                calibration = crate::runlog::header::read_camera(&f)
                    .map_err(|e| value("calibration.camera_file", e))?;
            }
        }

        let url = raw.dock.url.trim_end_matches('/').to_string();
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(value(
                "dock.url",
                format!("{url:?} is not an http:// or https:// URL"),
            ));
        }
        let dock = DockConfig {
            url,
            token_file: abs(&raw.dock.token_file),
        };

        let c = &raw.checks;
        if !(c.battery_min_v.is_finite() && c.battery_min_v >= 0.0) {
            return Err(value(
                "checks.battery_min_v",
                format!("{} is not a voltage", c.battery_min_v),
            ));
        }
        let lidar_scans = c.lidar_scans.unwrap_or(3);
        if lidar_scans == 0 {
            return Err(value("checks.lidar_scans", "must be at least 1".into()));
        }
        let camera_timeout_s = c.camera_timeout_s.unwrap_or(5.0);
        if !(camera_timeout_s.is_finite() && camera_timeout_s > 0.0 && camera_timeout_s <= 600.0) {
            return Err(value(
                "checks.camera_timeout_s",
                format!("{camera_timeout_s} is outside (0, 600]"),
            ));
        }
        let checks = Checks {
            battery_min_v: c.battery_min_v,
            disk_min_bytes: c.disk_min_mb.saturating_mul(1 << 20),
            lidar_scans,
            camera_timeout: Duration::from_secs_f64(camera_timeout_s),
        };

        Ok(Self {
            path: path.to_path_buf(),
            store: raw.store,
            robot: raw.robot,
            map: abs(&raw.map),
            tour,
            log_dir: abs(&raw.log_dir),
            speed_mps,
            max_duration_s: raw.max_duration_s,
            seed: raw.seed.unwrap_or(0),
            realtime_priority,
            schedule,
            devices,
            calibration,
            wheels,
            dock,
            checks,
        })
    }

    /// The robot's dock token, from its file. A file other users can read is refused: the
    /// token lets anyone upload as this robot.
    pub fn read_token(&self) -> Result<String, ConfigError> {
        let f = &self.dock.token_file;
        let err = |message: String| ConfigError::Value {
            path: self.path.clone(),
            key: "dock.token_file",
            message,
        };
        let meta = std::fs::metadata(f).map_err(|e| err(format!("{}: {e}", f.display())))?;
        let mode = meta.permissions().mode();
        if mode & 0o004 != 0 {
            return Err(err(format!(
                "{} is readable by every user (mode {:o}): chmod 600 it",
                f.display(),
                mode & 0o777
            )));
        }
        let token = std::fs::read_to_string(f)
            .map_err(|e| err(format!("{}: {e}", f.display())))?
            .trim()
            .to_string();
        if token.is_empty() || token.contains(char::is_whitespace) {
            return Err(err(format!("{} does not hold one token", f.display())));
        }
        Ok(token)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const GOOD: &str = r#"
store = "corner-shop"
robot = "robot-1"
map = "store.yaml"
tour = "tour.json"
log_dir = "/var/lib/shelf-robot"

[schedule]
time_zone = "Europe/Berlin"
lead_minutes = 90
window_minutes = 30
[schedule.hours]
mon = "08:00-20:00"
tue = "08:00-20:00"
wed = "08:00-20:00"
thu = "08:00-20:00"
fri = "08:00-20:00"
sat = "09:00-18:00"
sun = "closed"

[devices]
lidar = "/dev/ttyACM0"
motor = "/dev/ttyACM1"
camera = "v4l2:/dev/video0"

[dock]
url = "http://dock.local:8080/"
token_file = "token"

[checks]
battery_min_v = 23.5
disk_min_mb = 2048
"#;

    fn parse(text: &str) -> Result<RobotConfig, ConfigError> {
        RobotConfig::parse(text, Path::new("/etc/shelf-robot/robot.toml"))
    }

    #[test]
    fn a_good_config_resolves_paths_and_defaults() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.map, Path::new("/etc/shelf-robot/store.yaml"));
        assert_eq!(
            c.tour,
            TourSource::File("/etc/shelf-robot/tour.json".into())
        );
        assert_eq!(c.dock.url, "http://dock.local:8080");
        assert_eq!(c.dock.token_file, Path::new("/etc/shelf-robot/token"));
        assert_eq!(c.checks.disk_min_bytes, 2048 << 20);
        assert_eq!(c.wheels, NOMINAL_WHEELS);
        assert_eq!(c.speed_mps, 0.5);
        assert_eq!(c.realtime_priority, 40);
        let sun = "2026-12-20".parse().unwrap();
        assert_eq!(c.schedule.hours(sun), None);
    }

    /// Each edit of the good config and the key its error must name.
    #[test]
    fn errors_name_the_key() {
        let cases: &[(&str, &str, &str)] = &[
            (
                "lead_minutes = 90",
                "lead_minutes = \"soon\"",
                "lead_minutes",
            ),
            (
                "lead_minutes = 90",
                "lead_minutes = 3000",
                "schedule.lead_minutes",
            ),
            (
                "sun = \"closed\"",
                "sun = \"nine to five\"",
                "schedule.hours.sun",
            ),
            ("sun = \"closed\"\n", "", "sun"),
            ("Europe/Berlin", "Europe/Nowhere", "schedule.time_zone"),
            (
                "battery_min_v = 23.5",
                "battery_min_v = 23.5\nbatery = 1",
                "batery",
            ),
            ("v4l2:/dev/video0", "/dev/video0", "devices.camera"),
            ("http://dock.local:8080/", "dock.local", "dock.url"),
            ("robot = \"robot-1\"", "robot = \"../r\"", ": robot:"),
            ("log_dir = ", "speed_mps = 3.0\nlog_dir = ", "speed_mps"),
            (
                "log_dir = ",
                "realtime_priority = 120\nlog_dir = ",
                "realtime_priority",
            ),
            ("tour = \"tour.json\"", "", "tour"),
            (
                "tour = \"tour.json\"",
                "tour = \"t.json\"\nplan_on_start = true",
                "plan_on_start",
            ),
            (
                "[checks]",
                "[checks]\nlidar_scans = 0",
                "checks.lidar_scans",
            ),
            (
                "[devices]",
                "[calibration]\nwheel_base_m = -1\n[devices]",
                "calibration.wheel_base_m",
            ),
        ];
        for (from, to, key) in cases {
            assert!(GOOD.contains(from), "{from}");
            let text = GOOD.replacen(from, to, 1);
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(key), "{from} -> {to}: {e}");
        }
    }

    #[test]
    fn the_token_file_must_not_be_world_readable() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robot.toml");
        let c = RobotConfig::parse(GOOD, &path).unwrap();
        let token = dir.path().join("token");
        std::fs::write(&token, "dk1_abc\n").unwrap();
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = c.read_token().unwrap_err().to_string();
        assert!(
            e.contains("dock.token_file") && e.contains("chmod 600"),
            "{e}"
        );
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(c.read_token().unwrap(), "dk1_abc");
    }
}
