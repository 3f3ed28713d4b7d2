//! A minute of the robot's drivers against both fakes with every fault type injected at once:
//! the 40 Hz scan stream and the 40 Hz command/odometry exchange must keep going, recovering by
//! themselves, and never deliver a wrong value. Slow, so ignored by default:
//! `cargo test -p hil-sim --release -- --ignored soak --nocapture` prints the figures.

use hil_sim::fakes::faults::{Faults, Window};
use hil_sim::fakes::roboclaw::{RoboClaw as FakeClaw, RoboClawModel};
use hil_sim::fakes::runner::spawn;
use hil_sim::fakes::utm30lx::Utm30lx as FakeLidar;
use hil_sim::world::scene::RectRoom;
use robot::devices::odometry::WheelGeometry;
use robot::devices::port::PortError;
use robot::devices::roboclaw::{MotorConfig, RoboClaw};
use robot::devices::scip2::{LidarConfig, Utm30lx};
use robot::devices::{Lidar, LidarError, MotorError, Scan, WheelDrive, WheelSpeeds};
use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_2;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const RUN: Duration = Duration::from_secs(60);
const PERIOD: Duration = Duration::from_millis(25);
const SPEED_MPS: f64 = 0.3;

fn window(period_ms: u64, length_ms: u64) -> Option<Window> {
    Some(Window {
        period: Duration::from_millis(period_ms),
        length: Duration::from_millis(length_ms),
    })
}

/// Longest interval between successive instants (and from the start to the first, and from
/// the last to the end).
fn worst_gap(start: Instant, times: &[Instant], end: Instant) -> Duration {
    let mut prev = start;
    let mut worst = Duration::ZERO;
    for &t in times.iter().chain([&end]) {
        worst = worst.max(t.saturating_duration_since(prev));
        prev = t;
    }
    worst
}

fn lidar_kind(e: &LidarError) -> &'static str {
    match e {
        LidarError::Port(PortError::Open { .. }) => "open failed",
        LidarError::Port(PortError::Lost(_)) => "device lost",
        LidarError::Status(_) => "status",
        LidarError::Decode(_) => "decode",
        LidarError::NoReply { .. } => "no reply",
        LidarError::MissingInfo(_) => "missing info",
        LidarError::Stalled(_) => "stalled",
        LidarError::Disconnected(_) => "disconnected",
    }
}

fn motor_kind(e: &MotorError) -> &'static str {
    match e {
        MotorError::Port(PortError::Open { .. }) => "open failed",
        MotorError::Port(PortError::Lost(_)) => "device lost",
        MotorError::NoReply { .. } => "no reply",
        MotorError::WrongReply(_) => "wrong reply",
        MotorError::Disconnected(_) => "disconnected",
        MotorError::SpeedOutOfRange(_) => "speed out of range",
    }
}

/// A delivered scan must show the room: 5 m ahead, 3 m left, 2 m right.
fn assert_room(scan: &Scan) {
    assert_eq!(scan.beams.len(), 1081);
    for (step, want) in [(540, 5.0), (900, 3.0), (180, 2.0)] {
        let b = &scan.beams[step];
        let angle = (step as f64 - 540.0) * FRAC_PI_2 / 360.0;
        assert!((b.angle_rad - angle).abs() < 1e-9);
        assert!(
            b.valid && (b.range_m - want).abs() < 0.06,
            "step {step}: {b:?}"
        );
    }
}

#[test]
#[ignore = "a 60 s soak: cargo test -p hil-sim --release -- --ignored soak"]
fn soak_drivers_hold_40hz_through_every_fault() {
    let dir = tempfile::tempdir().unwrap();
    // Byte faults per byte: about 3 % of the 3.3 kB scans lose a byte and 3 % get one flipped.
    // Stall and vanishing windows are spaced so that each outage is recovered from on its own.
    let lidar_faults = Faults {
        latency: Duration::from_millis(3),
        drop_rate: 1e-5,
        corrupt_rate: 1e-5,
        bad_checksum_rate: 0.02,
        wrong_echo_rate: 0.01,
        stall: window(13_000, 600),
        vanish: window(18_000, 500),
    };
    let motor_faults = Faults {
        latency: Duration::from_millis(2),
        drop_rate: 2e-3,
        corrupt_rate: 2e-3,
        bad_checksum_rate: 0.02,
        wrong_echo_rate: 0.0,
        stall: window(11_000, 300),
        vanish: window(19_000, 400),
    };
    let fake_lidar = Arc::new(Mutex::new(FakeLidar::new(
        Box::new(RectRoom::default()),
        Instant::now(),
    )));
    let fake_claw = Arc::new(Mutex::new(FakeClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let lidar_link = dir.path().join("lidar");
    let motor_link = dir.path().join("motor");
    let _l = spawn(Arc::clone(&fake_lidar), &lidar_link, lidar_faults, 21).unwrap();
    let _m = spawn(Arc::clone(&fake_claw), &motor_link, motor_faults, 22).unwrap();
    let start = Instant::now();
    let end = start + RUN;

    let lidar = std::thread::spawn(move || {
        let mut lidar = Utm30lx::new(LidarConfig::new(lidar_link));
        let mut times = Vec::new();
        let mut errors: BTreeMap<&str, u64> = BTreeMap::new();
        while Instant::now() < end {
            match lidar.next_scan() {
                Ok(scan) => {
                    assert_room(&scan);
                    times.push(Instant::now());
                }
                Err(e) => *errors.entry(lidar_kind(&e)).or_default() += 1,
            }
        }
        let health = lidar.health();
        let _ = lidar.shutdown();
        (times, errors, health)
    });

    let motor = std::thread::spawn(move || {
        let geometry = WheelGeometry {
            wheel_radius_m: 0.1,
            wheel_base_m: 0.5,
            counts_per_rev: 2000.0,
        };
        let mut m = RoboClaw::new(MotorConfig::new(motor_link, geometry));
        let mut times = Vec::new();
        let mut errors: BTreeMap<&str, u64> = BTreeMap::new();
        let mut cycles = 0u32;
        let go = WheelSpeeds {
            left_mps: SPEED_MPS,
            right_mps: SPEED_MPS,
        };
        while Instant::now() < end {
            let sent = m.set_wheel_speeds(go);
            match sent.and_then(|()| m.read_encoders()) {
                Ok(_) => times.push(Instant::now()),
                Err(e) => *errors.entry(motor_kind(&e)).or_default() += 1,
            }
            cycles += 1;
            std::thread::sleep((start + PERIOD * cycles).saturating_duration_since(Instant::now()));
        }
        let pose = m.odometry().pose();
        let health = m.health();
        let _ = m.stop();
        (times, errors, health, pose, cycles)
    });

    let (scan_times, lidar_errors, lh) = lidar.join().unwrap();
    let (motor_times, motor_errors, mh, pose, cycles) = motor.join().unwrap();
    let finished = Instant::now();
    let lidar_gap = worst_gap(start, &scan_times, finished);
    let motor_gap = worst_gap(start, &motor_times, finished);
    let sent = fake_lidar.lock().unwrap().scans_sent;
    let (packets, bad_crc, stops) = {
        let f = fake_claw.lock().unwrap();
        (f.packets, f.bad_crc, f.timeouts)
    };
    println!(
        "soak lidar: {} scans in {RUN:?} ({} sent by the fake), worst gap {lidar_gap:?}; \
         stalls {}, reconnects {}, failed connects {}; dropped for bad sum/shape {}, \
         wrong or stray echoes {}, garbage bytes {}; errors {lidar_errors:?}",
        scan_times.len(),
        sent,
        lh.stalls,
        lh.reconnects,
        lh.failed_connects,
        lh.wire.bad_replies,
        lh.wire.stray_replies,
        lh.wire.garbage_bytes,
    );
    println!(
        "soak motor: {} of {cycles} exchanges ok, worst gap {motor_gap:?}; reconnects {}, \
         lost {}, failed connects {}; transactions {}, bad CRC replies {}, timeouts {}, \
         skipped bytes {}; fake: {packets} packets, {bad_crc} bad-CRC requests, \
         {stops} serial-timeout stops; errors {motor_errors:?}; odometry {pose:?}",
        motor_times.len(),
        mh.reconnects,
        mh.lost,
        mh.failed_connects,
        mh.wire.transactions,
        mh.wire.bad_replies,
        mh.wire.timeouts,
        mh.wire.skipped_bytes,
    );

    // Outages cost about a second each; of the scans sent, only the damaged ones are lost.
    let expected = (RUN.as_secs_f64() / PERIOD.as_secs_f64()) as usize;
    assert!(scan_times.len() * 100 >= expected * 70, "too few scans");
    assert!(
        scan_times.len() as u64 * 100 >= sent * 85,
        "too many scans lost"
    );
    assert!(
        lidar_gap < Duration::from_secs(3),
        "lidar gap {lidar_gap:?}"
    );
    // Every fault type was met and recovered from.
    assert!(lh.stalls >= 3 && lh.reconnects >= 5, "{lh:?}");
    assert!(
        lh.wire.bad_replies > 0 && lh.wire.stray_replies > 0,
        "{lh:?}"
    );
    assert!(
        motor_times.len() * 100 >= cycles as usize * 85,
        "too few exchanges"
    );
    assert!(
        motor_gap < Duration::from_secs(2),
        "motor gap {motor_gap:?}"
    );
    assert!(mh.reconnects >= 2 && mh.wire.bad_replies > 0 && mh.wire.timeouts > 0);
    // Straight ahead at 0.3 m/s for a minute, less what outages hid from the odometry; a wrong
    // count taken for a real one would show as a jump or a turn.
    let full = SPEED_MPS * RUN.as_secs_f64();
    assert!(pose.x > 0.85 * full && pose.x < full + 0.05, "{pose:?}");
    assert!(pose.y.abs() < 0.05 && pose.theta.abs() < 0.01, "{pose:?}");
}
