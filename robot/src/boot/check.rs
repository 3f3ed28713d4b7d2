//! The self-check before a tour: every device the tour needs answers as it must, the battery
//! will last and the run log has room. Each check runs even when an earlier one failed, so one
//! report names everything to fix.

use super::config::RobotConfig;
use crate::camera::{CameraDevice, CameraRequest};
use crate::devices::roboclaw::{MotorConfig, RoboClaw};
use crate::devices::scip2::{LidarConfig, Utm30lx};
use crate::devices::{Battery, Lidar, WheelDrive};
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// Pause between camera attempts while its device comes up.
const CAMERA_RETRY: Duration = Duration::from_millis(100);

/// One check's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckItem {
    pub name: &'static str,
    pub ok: bool,
    pub detail: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    pub items: Vec<CheckItem>,
}

impl CheckReport {
    pub fn passed(&self) -> bool {
        self.items.iter().all(|i| i.ok)
    }

    /// One line per check, failures marked.
    pub fn describe(&self) -> String {
        self.items
            .iter()
            .map(|i| {
                format!(
                    "{} {}: {}",
                    if i.ok { "ok  " } else { "FAIL" },
                    i.name,
                    i.detail
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn item(name: &'static str, result: Result<String, String>) -> CheckItem {
    match result {
        Ok(detail) => CheckItem {
            name,
            ok: true,
            detail,
        },
        Err(detail) => CheckItem {
            name,
            ok: false,
            detail,
        },
    }
}

/// Runs every check of `cfg`; the camera only when one is configured.
pub fn self_check(cfg: &RobotConfig) -> CheckReport {
    let mut items = vec![item(
        "lidar",
        check_lidar(&cfg.devices.lidar, cfg.checks.lidar_scans),
    )];
    let (motor, battery) = check_motor(cfg);
    items.push(item("motor", motor));
    items.push(item("battery", battery));
    if let Some(camera) = &cfg.devices.camera {
        items.push(item(
            "camera",
            check_camera(
                camera,
                cfg.devices.camera_rate_hz,
                cfg.checks.camera_timeout,
            ),
        ));
    }
    items.push(item(
        "disk",
        check_disk(&cfg.log_dir, cfg.checks.disk_min_bytes),
    ));
    CheckReport { items }
}

/// Connects and reads `scans` scans, each with some valid beam; the stream is stopped after.
pub fn check_lidar(port: &Path, scans: u32) -> Result<String, String> {
    let mut lidar = Utm30lx::new(LidarConfig::new(port));
    lidar
        .connect()
        .map_err(|e| format!("{}: {e}", port.display()))?;
    let t0 = Instant::now();
    let mut result = Ok(());
    for n in 1..=scans {
        match lidar.next_scan() {
            Ok(s) if s.valid_beams().next().is_some() => {}
            Ok(_) => {
                result = Err(format!("{}: scan {n} has no valid beam", port.display()));
                break;
            }
            Err(e) => {
                result = Err(format!("{}: scan {n}: {e}", port.display()));
                break;
            }
        }
    }
    let stopped = lidar.shutdown();
    result?;
    stopped.map_err(|e| format!("{}: stopping the stream: {e}", port.display()))?;
    Ok(format!(
        "{}: {scans} scans in {:.2} s",
        port.display(),
        t0.elapsed().as_secs_f64()
    ))
}

/// Connecting sets the controller's serial timeout (and fails unless it is acknowledged); then
/// the main battery voltage, and the wheels commanded to stop.
fn check_motor(cfg: &RobotConfig) -> (Result<String, String>, Result<String, String>) {
    let port = &cfg.devices.motor;
    let mut m = RoboClaw::new(MotorConfig::new(port, cfg.wheels));
    let timeout = MotorConfig::new(port, cfg.wheels).serial_timeout;
    if let Err(e) = m.connect() {
        let msg = format!("{}: {e}", port.display());
        return (
            Err(msg),
            Err("not read: the motor controller did not answer".into()),
        );
    }
    let motor = match m.stop() {
        Ok(()) => Ok(format!(
            "{}: {}, serial timeout {:.1} s set",
            port.display(),
            m.version().unwrap_or("?").trim_end(),
            timeout.as_secs_f64()
        )),
        Err(e) => Err(format!("{}: stop command: {e}", port.display())),
    };
    let min = cfg.checks.battery_min_v;
    let battery = match m.battery_volts() {
        Ok(v) if v >= min => Ok(format!("{v:.1} V (minimum {min:.1} V)")),
        Ok(v) => Err(format!("{v:.1} V is below the minimum {min:.1} V")),
        Err(e) => Err(format!("cannot read the main battery voltage: {e}")),
    };
    (motor, battery)
}

/// Waits up to `timeout` for one frame (a camera may take a moment to come up).
pub fn check_camera(device: &str, rate_hz: f64, timeout: Duration) -> Result<String, String> {
    let dev: CameraDevice = device.parse().map_err(|e| format!("{e}"))?;
    let mut cam = dev
        .open(CameraRequest {
            rate_hz,
            ..CameraRequest::default()
        })
        .map_err(|e| format!("{device}: {e}"))?;
    let t0 = Instant::now();
    loop {
        match cam.next_frame() {
            Ok(f) => {
                return Ok(format!(
                    "{device}: {}x{} frame of {} bytes",
                    f.width,
                    f.height,
                    f.jpeg.len()
                ))
            }
            Err(e) if t0.elapsed() >= timeout => {
                return Err(format!(
                    "{device}: no frame in {:.1} s: {e}",
                    timeout.as_secs_f64()
                ))
            }
            Err(_) => std::thread::sleep(CAMERA_RETRY),
        }
    }
}

/// Free space for unprivileged users on the run log's file system.
pub fn check_disk(dir: &Path, min_bytes: u64) -> Result<String, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let st = nix::sys::statvfs::statvfs(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let free = st.blocks_available().saturating_mul(st.fragment_size());
    let mb = |b: u64| b / (1 << 20);
    if free >= min_bytes {
        Ok(format!(
            "{}: {} MB free (minimum {} MB)",
            dir.display(),
            mb(free),
            mb(min_bytes)
        ))
    } else {
        Err(format!(
            "{}: {} MB free, below the minimum {} MB",
            dir.display(),
            mb(free),
            mb(min_bytes)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_space_is_compared_with_the_minimum() {
        let dir = tempfile::tempdir().unwrap();
        let ok = check_disk(dir.path(), 1).unwrap();
        assert!(ok.contains("MB free"), "{ok}");
        let e = check_disk(dir.path(), u64::MAX).unwrap_err();
        assert!(e.contains("below the minimum"), "{e}");
    }

    #[test]
    fn missing_devices_fail_with_their_paths() {
        let e = check_lidar(Path::new("/nonexistent/ttyACM7"), 3).unwrap_err();
        assert!(e.contains("/nonexistent/ttyACM7"), "{e}");
        let e =
            check_camera("v4l2:/nonexistent/video7", 10.0, Duration::from_millis(10)).unwrap_err();
        assert!(e.contains("/nonexistent/video7"), "{e}");
        let e = check_camera(
            "sim:/nonexistent/cam.sock",
            10.0,
            Duration::from_millis(300),
        )
        .unwrap_err();
        assert!(e.contains("no frame"), "{e}");
    }
}
