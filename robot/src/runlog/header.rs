//! What goes in a run's header: identity, the map's hash, calibration, and what replay needs.

use super::RunLogError;
use crate::control::step::ControlConfig;
use sha2::{Digest, Sha256};
use shared::camera::{CameraCalibration, Intrinsics, Mount};
use shared::runlog::{Header, LaserMount, ReplaySetup, WheelGeometry, FORMAT_VERSION};
use shared::tour::Tour;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// The laser's height on the base: the control configuration is planar, so this is the
/// reference platform's value as we assume it (UTM-30LX on the deck, 0.30 m up).
pub const LASER_HEIGHT_M: f64 = 0.30;

/// The camera until a calibrated one is configured: the paper's mounting (III-B) and a
/// 1280×1024 sensor behind a 60° horizontal field of view (our assumption).
pub fn default_camera() -> CameraCalibration {
    CameraCalibration {
        intrinsics: Intrinsics::from_hfov(1280, 1024, 60f64.to_radians()),
        mount: Mount::PAPER,
    }
}

/// A camera calibration file (JSON, `shared::camera::CameraCalibration`); the error names the file.
pub fn read_camera(path: &Path) -> Result<CameraCalibration, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text)
        .map_err(|e| format!("{} is not a camera calibration: {e}", path.display()))
}

/// SHA-256 (hex) of the map's YAML bytes followed by its image's bytes.
pub fn map_hash(yaml: &Path, image: &Path) -> Result<String, RunLogError> {
    let mut h = Sha256::new();
    h.update(std::fs::read(yaml).map_err(RunLogError::io(yaml))?);
    h.update(std::fs::read(image).map_err(RunLogError::io(image))?);
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Who and where: everything in the header that is not derived from the configuration.
#[derive(Debug, Clone)]
pub struct RunIdentity {
    pub robot_id: String,
    pub run_id: String,
    pub store_id: String,
    pub map_path: String,
    pub map_hash: String,
    pub start_wall_clock: String,
    pub start_monotonic_ns: u64,
}

/// The header for a run of `config` on `tour` with `seed`, its controller created at
/// `controller_start_ns`.
pub fn build(
    id: RunIdentity,
    config: &ControlConfig,
    tour: &Tour,
    seed: u64,
    controller_start_ns: u64,
    camera: CameraCalibration,
) -> Result<Header, RunLogError> {
    let control_config = postcard::to_allocvec(config)
        .map_err(|e| RunLogError::Frame(shared::runlog::FrameError::Encode(e.to_string())))?;
    let l = config.laser_pose;
    Ok(Header {
        format_version: FORMAT_VERSION,
        robot_id: id.robot_id,
        run_id: id.run_id,
        store_id: id.store_id,
        map_hash: id.map_hash,
        software_version: concat!("robot ", env!("CARGO_PKG_VERSION")).into(),
        camera,
        laser: LaserMount {
            x: l.x,
            y: l.y,
            z: LASER_HEIGHT_M,
            yaw: l.theta,
        },
        wheels: WheelGeometry {
            radius_m: config.wheels.wheel_radius_m,
            track_m: config.wheels.wheel_base_m,
            ticks_per_rev: config.wheels.counts_per_rev,
        },
        start_wall_clock: id.start_wall_clock,
        start_monotonic_ns: id.start_monotonic_ns,
        replay: ReplaySetup {
            map_path: id.map_path,
            tour: tour.clone(),
            seed,
            controller_start_ns,
            control_config,
        },
    })
}

/// The control configuration a header carries.
pub fn control_config(header: &Header) -> Result<ControlConfig, postcard::Error> {
    postcard::from_bytes(&header.replay.control_config)
}

/// Now, as RFC 3339 UTC with seconds (`2026-12-14T16:22:47Z`).
pub fn wall_clock_now() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    rfc3339(secs)
}

/// A compact UTC stamp for run ids (`20261214T162247Z`).
pub fn compact_stamp(rfc: &str) -> String {
    rfc.chars().filter(|c| !matches!(c, '-' | ':')).collect()
}

/// Seconds since the Unix epoch as an RFC 3339 UTC date-time. Days to a civil date by the
/// 400-year-era method (H. Hinnant, "chrono-Compatible Low-Level Date Algorithms").
pub fn rfc3339(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_dates() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day in a century leap year) 12:34:56.
        assert_eq!(rfc3339(951_827_696), "2000-02-29T12:34:56Z");
        assert_eq!(rfc3339(1_796_000_000), "2026-11-30T00:53:20Z");
        assert_eq!(compact_stamp("2000-02-29T12:34:56Z"), "20000229T123456Z");
    }

    #[test]
    fn config_round_trips_exactly() {
        let mut c = ControlConfig::default();
        c.hl.max_speed_mps = 0.1 + 0.2;
        let tour = Tour {
            version: 1,
            map: "m.yaml".into(),
            mode: shared::tour::SegmentMode::Line,
            dock: Default::default(),
            offset_m: 0.61,
            spacing_m: 0.25,
            robot_radius_m: 0.25,
            segments: vec![],
            connections: vec![],
            waypoints: vec![],
            shelf_length_m: 0.0,
            connection_length_m: 0.0,
            total_length_m: 0.0,
        };
        let id = RunIdentity {
            robot_id: "r".into(),
            run_id: "x".into(),
            store_id: "s".into(),
            map_path: "m.yaml".into(),
            map_hash: "00".into(),
            start_wall_clock: wall_clock_now(),
            start_monotonic_ns: 5,
        };
        let h = build(id, &c, &tour, 3, 7, default_camera()).unwrap();
        let back = control_config(&h).unwrap();
        assert_eq!(format!("{back:?}"), format!("{c:?}"));
        assert_eq!(back.hl.max_speed_mps.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(h.wheels.track_m, c.wheels.wheel_base_m);
    }
}
