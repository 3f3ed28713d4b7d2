//! The robot's UTM-30LX driver against the fake sensor over a real pseudo-terminal.

use hil_sim::fakes::faults::{Faults, Window};
use hil_sim::fakes::runner::{spawn, FakeHandle};
use hil_sim::fakes::utm30lx::Utm30lx as FakeLidar;
use hil_sim::world::scene::RectRoom;
use robot::devices::port::SerialLink;
use robot::devices::scip2::client::ScipClient;
use robot::devices::scip2::{LidarConfig, Utm30lx};
use robot::devices::{Lidar, LidarError};
use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn start(dir: &Path, faults: Faults, timer_ms: Option<u32>) -> (Arc<Mutex<FakeLidar>>, FakeHandle) {
    let now = Instant::now();
    let mut fake = FakeLidar::new(Box::new(RectRoom::default()), now);
    if let Some(ms) = timer_ms {
        fake = fake.with_timer(ms, now);
    }
    let fake = Arc::new(Mutex::new(fake));
    let handle = spawn(Arc::clone(&fake), &dir.join("lidar"), faults, 11).unwrap();
    (fake, handle)
}

/// The beam nearest to `angle`.
fn range_at(scan: &robot::devices::Scan, angle: f64) -> f64 {
    let b = scan
        .beams
        .iter()
        .min_by(|a, b| {
            (a.angle_rad - angle)
                .abs()
                .total_cmp(&(b.angle_rad - angle).abs())
        })
        .unwrap();
    assert!(b.valid);
    b.range_m
}

#[test]
fn streams_scans_that_match_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let (_fake, _handle) = start(dir.path(), Faults::default(), None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let first = lidar.next_scan().unwrap();
    let info = lidar.info().unwrap();
    assert_eq!(info.get("PROD"), Some("SOKUIKI Sensor TOP-URG UTM-30LX"));
    assert_eq!(info.get("STAT"), Some("Sensor works well."));
    assert_eq!(first.beams.len(), 1081);
    // REP-103: first beam at −135°, last at +135°, 0 straight ahead.
    assert!((first.beams[0].angle_rad + 0.75 * std::f64::consts::PI).abs() < 1e-9);
    assert!(first.beams[540].angle_rad.abs() < 1e-12);
    let mut scans = vec![first];
    for _ in 0..20 {
        scans.push(lidar.next_scan().unwrap());
    }
    let last = scans.last().unwrap();
    // Default room: 5 m ahead, 3 m to the left (CCW), 2 m to the right.
    assert!((range_at(last, 0.0) - 5.0).abs() < 0.06);
    assert!((range_at(last, FRAC_PI_2) - 3.0).abs() < 0.06);
    assert!((range_at(last, -FRAC_PI_2) - 2.0).abs() < 0.06);
    // 40 Hz: consecutive sensor stamps 25 ms apart, host times follow them.
    for w in scans.windows(2) {
        let d = w[1].sensor_ms.wrapping_sub(w[0].sensor_ms) & 0xFF_FFFF;
        assert!((20..=30).contains(&d), "sensor gap {d} ms");
    }
    let span = scans[20].host_time - scans[0].host_time;
    assert!(
        span >= Duration::from_millis(480) && span <= Duration::from_millis(520),
        "{span:?}"
    );
    assert!(scans[20].host_time <= Instant::now());
    let h = lidar.health();
    assert_eq!((h.stalls, h.reconnects, h.wire.bad_replies), (0, 0, 0));
    lidar.shutdown().unwrap();
}

#[test]
fn single_scan_and_clock_across_the_wrap() {
    let dir = tempfile::tempdir().unwrap();
    // 300 ms before the 24-bit timer wraps.
    let (_fake, _handle) = start(dir.path(), Faults::default(), Some((1 << 24) - 300));
    let link = SerialLink::open(&dir.path().join("lidar"), 115_200).unwrap();
    let mut client = ScipClient::new(link);
    let params = client.handshake().unwrap();
    assert_eq!(
        (params.dmin_mm, params.dmax_mm, params.afrt),
        (23, 60_000, 540)
    );
    assert_eq!(params.scan_period(), Duration::from_millis(25));
    client.sync_clock(3).unwrap();
    let gd = client.single_scan(0, 1080, 3).unwrap();
    assert_eq!(gd.beams.len(), 361);
    client.start_stream(0, 1080, true).unwrap();
    let mut prev = client.next_scan(Duration::from_millis(390)).unwrap();
    assert!(prev.beams[540].intensity.is_some_and(|i| i > 1000));
    let mut wrapped = false;
    for _ in 0..20 {
        let s = client.next_scan(Duration::from_millis(390)).unwrap();
        wrapped |= s.sensor_ms < prev.sensor_ms;
        let dt = s.host_time - prev.host_time;
        assert!(
            dt >= Duration::from_millis(20) && dt <= Duration::from_millis(30),
            "{dt:?}"
        );
        prev = s;
    }
    assert!(wrapped, "the sensor clock should have wrapped");
    client.stop().unwrap();
}

#[test]
fn bad_sums_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        bad_checksum_rate: 0.3,
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults, None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let mut scans = 0;
    let t0 = Instant::now();
    while scans < 20 && t0.elapsed() < Duration::from_secs(5) {
        if let Ok(scan) = lidar.next_scan() {
            // Every delivered scan is intact.
            assert!((range_at(&scan, 0.0) - 5.0).abs() < 0.06);
            scans += 1;
        }
    }
    assert_eq!(scans, 20);
    assert!(lidar.health().wire.bad_replies > 0);
}

#[test]
fn stalled_stream_is_detected_and_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        stall: Some(Window {
            period: Duration::from_millis(1500),
            length: Duration::from_millis(600),
        }),
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults, None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let t0 = Instant::now();
    let mut stalled = false;
    let mut after = 0;
    while t0.elapsed() < Duration::from_secs(3) && after < 10 {
        match lidar.next_scan() {
            Ok(_) if stalled => after += 1,
            Ok(_) => {}
            Err(LidarError::Stalled(_)) => stalled = true,
            Err(_) => {}
        }
    }
    assert!(stalled, "stall not detected");
    assert_eq!(after, 10, "no scans after the stall");
    assert!(lidar.health().stalls >= 1 && lidar.health().reconnects >= 1);
}

#[test]
fn vanishing_device_is_reopened() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        vanish: Some(Window {
            period: Duration::from_millis(1200),
            length: Duration::from_millis(300),
        }),
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults, None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let t0 = Instant::now();
    let mut errors = 0;
    let mut after = 0;
    while t0.elapsed() < Duration::from_secs(3) && after < 10 {
        match lidar.next_scan() {
            Ok(_) if errors > 0 => after += 1,
            Ok(_) => {}
            Err(_) => errors += 1,
        }
    }
    assert!(errors > 0, "the vanishing was not noticed");
    assert_eq!(after, 10);
    assert!(lidar.health().reconnects >= 1);
}

#[test]
fn damaged_bytes_never_yield_wrong_scans() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        drop_rate: 2e-5,
        corrupt_rate: 2e-5,
        latency: Duration::from_millis(5),
        ..Faults::default()
    };
    let (_fake, _handle) = start(dir.path(), faults, None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let t0 = Instant::now();
    let mut scans = 0;
    while t0.elapsed() < Duration::from_secs(2) {
        if let Ok(scan) = lidar.next_scan() {
            assert_eq!(scan.beams.len(), 1081);
            for (angle, want) in [(0.0, 5.0), (FRAC_PI_2, 3.0), (-FRAC_PI_2, 2.0)] {
                assert!((range_at(&scan, angle) - want).abs() < 0.06);
            }
            scans += 1;
        }
    }
    assert!(scans > 40, "only {scans} scans in 2 s");
}

#[test]
fn wrong_echoes_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    // Every reply can come back with a wrong echo, connect replies included: a connect that
    // loses one is retried.
    let faults = Faults {
        wrong_echo_rate: 0.05,
        ..Faults::default()
    };
    let (fake, _handle) = start(dir.path(), faults, None);
    let mut lidar = Utm30lx::new(LidarConfig::new(dir.path().join("lidar")));
    let t0 = Instant::now();
    let mut scans = 0;
    let mut last_stamp: Option<u32> = None;
    let mut skipped = 0;
    while scans < 80 && t0.elapsed() < Duration::from_secs(8) {
        if let Ok(scan) = lidar.next_scan() {
            for (angle, want) in [(0.0, 5.0), (FRAC_PI_2, 3.0), (-FRAC_PI_2, 2.0)] {
                assert!((range_at(&scan, angle) - want).abs() < 0.06);
            }
            // A dropped scan shows as a 50 ms step in the sensor's stamps.
            if let Some(prev) = last_stamp {
                let d = scan.sensor_ms.wrapping_sub(prev) & 0xFF_FFFF;
                if d > 30 && d < 100 {
                    skipped += 1;
                }
            }
            last_stamp = Some(scan.sensor_ms);
            scans += 1;
        }
    }
    assert_eq!(scans, 80);
    let h = lidar.health();
    assert!(h.wire.stray_replies > 0, "{h:?}");
    // Intact bytes: nothing was dropped for a bad sum or shape.
    assert_eq!(h.wire.bad_replies, 0, "{h:?}");
    assert!(skipped > 0, "no scan was dropped");
    assert!(fake.lock().unwrap().scans_sent > 80);
}
