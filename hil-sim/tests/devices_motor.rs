//! The robot's RoboClaw driver against the fake controller over a real pseudo-terminal.

use hil_sim::fakes::faults::{Faults, Window};
use hil_sim::fakes::roboclaw::{RoboClaw as FakeClaw, RoboClawModel};
use hil_sim::fakes::runner::{spawn, FakeHandle};
use robot::devices::odometry::WheelGeometry;
use robot::devices::roboclaw::{MotorConfig, RoboClaw};
use robot::devices::{Battery, MotorError, WheelDrive, WheelSpeeds};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const GEOM: WheelGeometry = WheelGeometry {
    wheel_radius_m: 0.1,
    wheel_base_m: 0.5,
    counts_per_rev: 2000.0,
};

fn start(dir: &Path, faults: Faults) -> (Arc<Mutex<FakeClaw>>, FakeHandle) {
    let fake = Arc::new(Mutex::new(FakeClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let handle = spawn(Arc::clone(&fake), &dir.join("motor"), faults, 5).unwrap();
    (fake, handle)
}

fn config(dir: &Path) -> MotorConfig {
    let mut c = MotorConfig::new(dir.join("motor"), GEOM);
    c.accel_mps2 = 2.0;
    c
}

#[test]
fn drives_reads_back_and_integrates_odometry() {
    let dir = tempfile::tempdir().unwrap();
    let (fake, _handle) = start(dir.path(), Faults::default());
    let mut m = RoboClaw::new(config(dir.path()));
    m.connect().unwrap();
    assert_eq!(m.version(), Some("USB Roboclaw 2x15a v4.1.34\n"));
    // Connect set the controller's serial timeout.
    assert_eq!(
        fake.lock().unwrap().serial_timeout(),
        Duration::from_millis(500)
    );
    let volts = m.battery_volts().unwrap();
    assert!((volts - 12.6).abs() < 0.05, "{volts}");
    m.reset_encoders().unwrap();
    m.read_encoders().unwrap();
    // 40 Hz command/odometry exchange for one second, driving straight at 0.3 m/s.
    let t0 = Instant::now();
    let mut k = 0u32;
    while t0.elapsed() < Duration::from_secs(1) {
        m.set_wheel_speeds(WheelSpeeds {
            left_mps: 0.3,
            right_mps: 0.3,
        })
        .unwrap();
        m.read_encoders().unwrap();
        k += 1;
        std::thread::sleep(
            (t0 + Duration::from_millis(25) * k).saturating_duration_since(Instant::now()),
        );
    }
    let s = m.read_wheel_speeds().unwrap();
    assert!(
        (s.left_mps - 0.3).abs() < 0.01 && (s.right_mps - 0.3).abs() < 0.01,
        "{s:?}"
    );
    m.read_encoders().unwrap();
    let pose = m.odometry().pose();
    // About 1 s at 0.3 m/s less the 0.15 s ramp at 2 m/s² (0.0225 m lost).
    assert!(pose.x > 0.24 && pose.x < 0.32, "{pose:?}");
    assert!(pose.y.abs() < 1e-3 && pose.theta.abs() < 1e-3);
    m.stop().unwrap();
    let h = m.health();
    assert_eq!(
        (h.wire.bad_replies, h.wire.timeouts, h.reconnects),
        (0, 0, 0)
    );
}

#[test]
fn the_controller_stops_when_the_robot_stops_talking() {
    let dir = tempfile::tempdir().unwrap();
    let (fake, _handle) = start(dir.path(), Faults::default());
    let mut c = config(dir.path());
    c.serial_timeout = Duration::from_millis(200);
    let mut m = RoboClaw::new(c);
    m.connect().unwrap();
    m.set_wheel_speeds(WheelSpeeds {
        left_mps: 0.5,
        right_mps: -0.5,
    })
    .unwrap();
    std::thread::sleep(Duration::from_millis(150));
    assert!(fake.lock().unwrap().speeds()[0] > 100.0);
    // Silence: no packets for longer than the timeout, plus time to decelerate.
    std::thread::sleep(Duration::from_millis(500));
    let f = fake.lock().unwrap();
    assert_eq!(f.speeds(), [0.0, 0.0]);
    assert_eq!(f.timeouts, 1);
    drop(f);
}

#[test]
fn bad_crcs_and_lost_bytes_are_retried() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        bad_checksum_rate: 0.2,
        drop_rate: 0.01,
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults);
    let mut m = RoboClaw::new(config(dir.path()));
    let mut ok = 0;
    let mut failed = 0;
    for _ in 0..100 {
        match m.read_encoders() {
            Ok(_) => ok += 1,
            Err(MotorError::NoReply { .. }) => failed += 1,
            Err(e) => panic!("{e}"),
        }
    }
    let h = m.health();
    assert!(ok >= 97, "ok {ok}, failed {failed}, {h:?}");
    assert!(h.wire.bad_replies + h.wire.timeouts > 0, "{h:?}");
    // Encoders did not move, so odometry must not have either (no wrong values).
    assert_eq!(m.odometry().pose().x, 0.0);
}

#[test]
fn vanishing_controller_is_reopened_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        vanish: Some(Window {
            period: Duration::from_millis(800),
            length: Duration::from_millis(200),
        }),
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults);
    let mut m = RoboClaw::new(config(dir.path()));
    let t0 = Instant::now();
    let (mut ok_after, mut errors) = (0, 0);
    let mut slowest = Duration::ZERO;
    while t0.elapsed() < Duration::from_millis(1800) {
        let t = Instant::now();
        match m.battery_volts() {
            Ok(_) if errors > 0 => ok_after += 1,
            Ok(_) => {}
            Err(_) => errors += 1,
        }
        slowest = slowest.max(t.elapsed());
        std::thread::sleep(Duration::from_millis(25));
    }
    assert!(errors > 0);
    assert!(ok_after > 5, "{ok_after}");
    assert!(m.health().reconnects >= 1);
    // A lost device costs a call at most the retry timeouts, never the backoff delay.
    assert!(slowest < Duration::from_millis(200), "{slowest:?}");
}
