//! `robot drive --camera`: a bad device string or a missing V4L2 device is refused up front with
//! a clear message; a simulated camera is connected lazily (the simulator may start later).

use std::process::Command;

fn drive(camera: &str) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_robot"))
        .arg("drive")
        .arg(dir.path().join("missing.yaml"))
        .args([
            "--tour",
            "t.json",
            "--lidar",
            "/nonexistent/l",
            "--motor",
            "/nonexistent/m",
        ])
        .arg("--out")
        .arg(dir.path().join("out"))
        .args(["--camera", camera])
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn camera_devices_are_checked_before_driving() {
    let (ok, err) = drive("usb:/dev/video0");
    assert!(
        !ok && err.contains("expected v4l2:PATH or sim:PATH"),
        "{err}"
    );
    let (ok, err) = drive("v4l2:/nonexistent/video7");
    assert!(!ok && err.contains("/nonexistent/video7"), "{err}");
    // No simulator yet: not an error at start; the run stops at the missing map instead.
    let (ok, err) = drive("sim:/nonexistent/camera.sock");
    assert!(
        !ok && err.contains("missing.yaml") && !err.contains("camera"),
        "{err}"
    );
}
