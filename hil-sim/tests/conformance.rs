//! Conformance with code we did not write: hokuyolx (a community SCIP client) and basicmicro
//! (the vendor's RoboClaw client) drive our fakes over real pseudo-terminals, and what they
//! read must match the fakes' models. The Python side (hil-sim/conformance/*.py) only records;
//! the judging is here.
//!
//! Needs socat and a Python with hil-sim/conformance/requirements.txt, which `.ci/run` installs
//! (the venv at target/py-peers, or the interpreter named by PEER_PYTHON). Missing peers fail
//! the tests; SKIP_PEER_TESTS=1 skips them on purpose.

use hil_sim::fakes::faults::Faults;
use hil_sim::fakes::roboclaw::{RoboClaw as FakeClaw, RoboClawModel};
use hil_sim::fakes::runner::spawn;
use hil_sim::fakes::utm30lx::{self, Utm30lx as FakeLidar};
use hil_sim::world::scene::{RectRoom, Scene};
use serde_json::Value;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const PYTHON_VAR: &str = "PEER_PYTHON";
const SKIP_VAR: &str = "SKIP_PEER_TESTS";
/// Range noise allowance: the fake's σ is 10 mm below 10 m (UTM-30LX datasheet ±30 mm as 3σ).
const RANGE_TOL_M: f64 = 0.06;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn install_hint() -> String {
    format!(
        "install the third-party peers with `bash .ci/run`, or by hand:\n  \
         apt-get install -y socat\n  \
         python3 -m venv target/py-peers && target/py-peers/bin/pip install -r hil-sim/conformance/requirements.txt\n\
         ({PYTHON_VAR}=/path/to/python names another interpreter that has them; {SKIP_VAR}=1 skips these tests)"
    )
}

/// The peers' interpreter, or `None` when the run opted out; anything missing fails the test.
fn peer_python() -> Option<PathBuf> {
    if std::env::var(SKIP_VAR).is_ok_and(|v| v == "1") {
        eprintln!("conformance test skipped: {SKIP_VAR}=1");
        return None;
    }
    let python = std::env::var_os(PYTHON_VAR)
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/py-peers/bin/python"));
    assert!(
        python.exists(),
        "peer Python {} not found: {}",
        python.display(),
        install_hint()
    );
    Some(python)
}

/// Held while a peer runs: one Python peer at a time, so each gets the CPU a 40 Hz stream needs.
static ONE_PEER: Mutex<()> = Mutex::new(());

/// A child process killed (by its own PID) when the test is done with it.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// socat bridging one loopback TCP connection to the pty at `link`, as hokuyolx only speaks TCP.
/// `rawer` (cfmakeraw) rather than the older `raw`, which socat 1.8 deprecates.
fn tcp_bridge(link: &Path) -> (u16, Reaped) {
    // A port free now; socat binds it a moment later.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let child = Command::new("socat")
        .arg(format!("TCP-LISTEN:{port},bind=127.0.0.1,reuseaddr"))
        .arg(format!("FILE:{},rawer,echo=0", link.display()))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run socat ({e}): {}", install_hint()));
    (port, Reaped(child))
}

/// Runs a peer script to completion within `limit` and returns the JSON it printed.
fn run_peer(python: &Path, script: &str, arg: &str, limit: Duration) -> Value {
    let _turn = ONE_PEER
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let script = workspace().join("hil-sim/conformance").join(script);
    let child = Command::new(python)
        .arg(&script)
        .arg(arg)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    let mut child = Reaped(child);
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    };
    let stdout = drain(Box::new(child.0.stdout.take().unwrap()));
    let stderr = drain(Box::new(child.0.stderr.take().unwrap()));
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break Some(s);
        }
        if t0.elapsed() > limit {
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    drop(child);
    let (stdout, stderr) = (stdout.join().unwrap(), stderr.join().unwrap());
    match status {
        Some(s) if s.success() => {}
        Some(s) if stderr.contains("No module named") => {
            panic!(
                "{} failed ({s}):\n{stderr}\n{}",
                script.display(),
                install_hint()
            )
        }
        Some(s) => panic!("{} failed ({s}):\n{stderr}", script.display()),
        None => panic!("{} took over {limit:?}:\n{stderr}", script.display()),
    }
    serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!(
            "{} printed no JSON ({e}):\n{stdout}\n{stderr}",
            script.display()
        )
    })
}

fn ints(v: &Value) -> Vec<i64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect()
}

/// REP-103 bearing of a UTM-30LX step.
fn bearing(step: f64) -> f64 {
    (step - f64::from(utm30lx::AFRT)) * std::f64::consts::TAU / f64::from(utm30lx::ARES)
}

/// Checks full-scan ranges (mm, steps 0..=1080) against the scene; returns the errors in metres.
fn scan_errors(ranges: &[i64], scene: &RectRoom) -> Vec<f64> {
    assert_eq!(ranges.len(), 1081);
    ranges
        .iter()
        .enumerate()
        .map(|(step, &mm)| {
            let want = scene.range(bearing(step as f64)).unwrap();
            let err = mm as f64 / 1000.0 - want;
            assert!(
                err.abs() < RANGE_TOL_M,
                "step {step}: {mm} mm, scene {want} m"
            );
            err
        })
        .collect()
}

#[test]
fn hokuyolx_reads_the_fake_utm30lx() {
    let Some(python) = peer_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("lidar");
    let scene = RectRoom::default();
    let fake = Arc::new(Mutex::new(FakeLidar::new(Box::new(scene), Instant::now())));
    let _fake = spawn(Arc::clone(&fake), &link, Faults::default(), 3).unwrap();
    let (port, _socat) = tcp_bridge(&link);
    let out = run_peer(
        &python,
        "hokuyolx_peer.py",
        &port.to_string(),
        Duration::from_secs(15),
    );

    // hokuyolx took its geometry from our PP.
    let a = &out["attributes"];
    for (key, want) in [
        ("dmin", 23),
        ("dmax", 60_000),
        ("ares", 1440),
        ("amin", 0),
        ("amax", 1080),
        ("aforw", 540),
        ("scan_freq", 40),
    ] {
        assert_eq!(a[key], want, "{key}");
    }
    assert_eq!(a["model"], "UTM-30LX(Hokuyo Automatic Co.,Ltd.)");
    assert_eq!(out["version"]["PROD"], "SOKUIKI Sensor TOP-URG UTM-30LX");
    assert_eq!(out["version"]["PROT"], "SCIP 2.0");
    assert_eq!(out["parameters"]["AFRT"], 540);
    assert_eq!(out["state"]["STAT"], "Sensor works well.");
    assert_eq!(out["state"]["LASR"], "ON");
    // Six hex digits; hokuyolx turns an all-digit value into a (decimal) number.
    let time = match &out["state"]["TIME"] {
        Value::String(s) => s.clone(),
        v => format!("{:06}", v.as_u64().unwrap()),
    };
    assert_eq!(time.len(), 6, "TIME {time}");
    assert!(u32::from_str_radix(&time, 16).is_ok(), "TIME {time}");
    assert_eq!(out["activate_again"][0], 2, "BM with the laser on");

    // Every range of every scan, against the room's geometry.
    let mut errors = scan_errors(&ints(&out["gd"]["ranges"]), &scene);
    errors.extend(scan_errors(&ints(&out["ge"]["ranges"]), &scene));
    for i in ints(&out["ge"]["intensities"]) {
        // Walls 2–6 m away; the trace has 1700–2400 at 3.3 m.
        assert!((1000..3000).contains(&i), "intensity {i}");
    }
    // Clusters of three: the smallest of the three steps' ranges.
    let clustered = ints(&out["gd_cluster"]["ranges"]);
    assert_eq!(clustered.len(), 241);
    for (k, &mm) in clustered.iter().enumerate() {
        let first = 180 + 3 * k;
        let want = (first..first + 3)
            .map(|s| scene.range(bearing(s as f64)).unwrap())
            .fold(f64::INFINITY, f64::min);
        assert!(
            (mm as f64 / 1000.0 - want).abs() < RANGE_TOL_M,
            "cluster {k}"
        );
    }
    // hokuyolx's own angles must point where our ranges were measured.
    let pairs = out["gd_filtered"].as_array().unwrap();
    assert_eq!(pairs.len(), 1081);
    for p in pairs {
        let (angle, mm) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        let want = scene.range(angle).unwrap();
        assert!((mm / 1000.0 - want).abs() < RANGE_TOL_M, "{angle} rad");
    }

    // Streams: remaining counts N−1 … 0 and one rotation (25 ms) per scan, or two with skips=1.
    let stream = |key: &str, scans: usize, period_ms: i64| {
        let recs = out[key].as_array().unwrap();
        assert_eq!(recs.len(), scans, "{key}");
        let stamps: Vec<i64> = recs
            .iter()
            .map(|r| r["timestamp"].as_i64().unwrap())
            .collect();
        for w in stamps.windows(2) {
            assert!(
                (w[1] - w[0] - period_ms).abs() <= 1,
                "{key} stamps {stamps:?}"
            );
        }
        recs.to_vec()
    };
    let mut stream_errors = Vec::new();
    for (key, scans, period) in [
        ("md_counted", 5, 25),
        ("md_skipping", 3, 50),
        ("me_counted", 2, 25),
    ] {
        let recs = stream(key, scans, period);
        let pending: Vec<i64> = recs
            .iter()
            .map(|r| r["pending"].as_i64().unwrap())
            .collect();
        let want: Vec<i64> = (0..scans as i64).rev().collect();
        assert_eq!(pending, want, "{key}");
        for r in &recs {
            stream_errors.extend(scan_errors(&ints(&r["ranges"]), &scene));
        }
    }
    for r in stream("md_endless", 10, 25) {
        assert_eq!(r["pending"], 0, "endless streams keep 00");
        stream_errors.extend(scan_errors(&ints(&r["ranges"]), &scene));
    }
    assert!(
        out["me_counted"][0]["intensities"]
            .as_array()
            .unwrap()
            .len()
            == 1081
    );
    errors.extend(stream_errors);
    // UTM-30LX-like noise: unbiased, σ about 10 mm (an exact or a wildly noisy fake fails).
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let sigma = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 0.002, "bias {mean}");
    assert!((0.007..0.013).contains(&sigma), "σ {sigma}");
    // hokuyolx's framing garbles two scans that reach it together (a loaded host) and loses a
    // QT reply that arrives with a scan; the peer restarts such a stream (and only then).
    let restarts = &out["restarts"];
    let (streams, qts) = (
        restarts["stream"].as_u64().unwrap(),
        restarts["qt"].as_u64().unwrap(),
    );
    eprintln!(
        "hokuyolx: {} ranges, bias {:.2} mm, σ {:.2} mm, stream restarts {streams}, QT resends {qts}",
        errors.len(),
        mean * 1000.0,
        sigma * 1000.0,
    );

    // %ST is UST-only: a UTM-30LX answers 0E, and hokuyolx's default time sync needs it.
    assert_eq!(out["laser_state_status"], "0E");
    assert_eq!(out["time_sync_status"], "0E");
    // TM0/TM1/TM2: the sensor clock runs at host speed.
    let tsync = &out["tsync"];
    assert_eq!(tsync["enter"], "00");
    assert_eq!(tsync["exit"], "00");
    assert_eq!(tsync["exit_again"], "03");
    let sensor = ints(&tsync["sensor_ms"]);
    // Each TM1 was answered between two host times: the sensor's elapsed time between the
    // first and the last answer lies within the host's bounds on it.
    let host = |k: usize, edge: usize| tsync["host_ms"][k][edge].as_f64().unwrap();
    let ds = (sensor[4] - sensor[0]) as f64;
    let (shortest, longest) = (host(4, 0) - host(0, 1), host(4, 1) - host(0, 0));
    assert!(
        ds > 60.0 && ds >= shortest - 1.0 && ds <= longest + 1.0,
        "sensor {ds} ms, host {shortest:.1}..{longest:.1} ms"
    );
    assert_eq!(out["tagged_qt_status"], "00", "echo with a ;string");
    // RS zeroes the timer.
    assert!(out["timer_after_reset"].as_i64().unwrap() < 1000);
    assert_eq!(out["bad_end_status"], "04");
    assert_eq!(out["end_before_start_status"], "05");
    // After RB the laser is off: GD is refused until BM.
    assert_eq!(out["gd_after_reboot_status"], "10");
    let f = fake.lock().unwrap();
    assert!(f.scans_sent >= 20 && !f.streaming());
}

/// A 32-bit value as basicmicro returns it (unsigned), read as the signed count it is.
fn signed(v: &Value) -> i64 {
    i64::from(v.as_u64().unwrap() as u32 as i32)
}

#[test]
fn basicmicro_drives_the_fake_roboclaw() {
    let Some(python) = peer_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("motor");
    let model = RoboClawModel::default();
    let fake = Arc::new(Mutex::new(FakeClaw::new(model.clone(), Instant::now())));
    fake.lock().unwrap().set_encoders([123_456, 7]);
    let _fake = spawn(Arc::clone(&fake), &link, Faults::default(), 3).unwrap();
    let out = run_peer(
        &python,
        "basicmicro_peer.py",
        link.to_str().unwrap(),
        Duration::from_secs(15),
    );

    assert_eq!(out["open"], true);
    assert_eq!(out["version"][0], true);
    assert_eq!(out["version"][1], model.version.as_str());
    assert_eq!(out["battery"][0], 1);
    let tenths = out["battery"][1].as_f64().unwrap();
    assert!(
        (tenths / 10.0 - model.battery_volts).abs() < 0.05,
        "{tenths}"
    );
    assert_eq!(out["error"], serde_json::json!([1, 0]));
    assert_eq!(out["reset"], true);
    assert_eq!(out["after_reset"], serde_json::json!([1, 0, 0]));

    // Read-back speeds: M2 backwards arrives as 2^32 − 500 with direction 1.
    assert_eq!(out["speed_m1m2"], true);
    let s = &out["speeds_m1m2"];
    assert_eq!(
        (s[0][0].as_i64(), signed(&s[0][1]), s[0][2].as_i64()),
        (Some(1), 1000, Some(0))
    );
    assert_eq!(s[1][1].as_u64(), Some((1u64 << 32) - 500));
    assert_eq!((signed(&s[1][1]), s[1][2].as_i64()), (-500, Some(1)));

    // Encoders advance by speed × time between reads. Each sample is [before, after, ok, m1,
    // m2]: the controller read its counts somewhere between the host's before and after.
    let check_rates = |key: &str, want: [f64; 2]| {
        let samples = out[key].as_array().unwrap();
        assert!(samples.len() >= 4);
        for w in samples.windows(2) {
            let t = |s: &Value, k: usize| s[k].as_f64().unwrap();
            let (shortest, longest) = (t(&w[1], 0) - t(&w[0], 1), t(&w[1], 1) - t(&w[0], 0));
            for (m, &v) in want.iter().enumerate() {
                let d = (signed(&w[1][m + 3]) - signed(&w[0][m + 3])) as f64;
                let (lo, hi) = if v < 0.0 {
                    (v * longest, v * shortest)
                } else {
                    (v * shortest, v * longest)
                };
                // Counts are whole: one either side.
                assert!(
                    d >= lo - 1.0 && d <= hi + 1.0,
                    "{key} motor {}: {d} counts, expected {lo:.1}..{hi:.1} at {v} pps",
                    m + 1
                );
            }
        }
    };
    check_rates("encoders_m1m2", [1000.0, -500.0]);
    // Since the reset: M1 forwards, M2 backwards, so its count is "negative" (2^32 − n).
    let enc2 = out["encoders_m1m2"][0][4].as_u64().unwrap();
    assert!(enc2 > 1 << 31, "M2 count {enc2}");
    assert!(signed(&out["encoders_m1m2"][0][3]) > 0);
    // ReadEncM2's status: backwards (bit 1), having underflowed past zero (bit 0).
    assert_eq!(out["enc_m2"][0], 1);
    assert_eq!(out["enc_m2"][2].as_u64().unwrap() & 0b011, 0b011);
    assert_eq!(out["enc_m1"][2].as_u64().unwrap() & 0b010, 0);

    assert_eq!(out["speed_single"], serde_json::json!([true, true]));
    let s = &out["speeds_single"];
    assert_eq!((signed(&s[0][1]), signed(&s[1][1])), (2000, 0));
    check_rates("encoders_single", [2000.0, 0.0]);

    // SpeedAccelM1M2 at 2000 pulses/s²: M1 2000 → −1000, M2 0 → 1000, both still ramping.
    let cmd = &out["speed_accel"];
    assert_eq!(cmd[2], true);
    let (sent, acked) = (cmd[0].as_f64().unwrap(), cmd[1].as_f64().unwrap());
    let ramp = out["ramp"].as_array().unwrap();
    assert_eq!(ramp.len(), 8);
    for pair in ramp {
        for (m, read) in pair.as_array().unwrap().iter().enumerate() {
            // Ramp time at the read: between (before − acked) and (after − sent).
            let t_lo = read[0].as_f64().unwrap() - acked;
            let t_hi = read[1].as_f64().unwrap() - sent;
            let v = signed(&read[3]) as f64;
            let (a, b) = if m == 0 {
                let v = |t: f64| (2000.0 - 2000.0 * t).max(-1000.0);
                (v(t_hi), v(t_lo))
            } else {
                ((2000.0 * t_lo).min(1000.0), (2000.0 * t_hi).min(1000.0))
            };
            assert!(
                v >= a - 1.0 && v <= b + 1.0,
                "M{} {v} pps, expected {a:.0}..{b:.0}",
                m + 1
            );
        }
    }

    // Duty: half and quarter of full scale, the second backwards.
    assert_eq!(out["duty"], true);
    let s = &out["speeds_duty"];
    let full = model.max_pps;
    assert!((signed(&s[0][1]) as f64 - full * 16384.0 / 32767.0).abs() < 2.0);
    assert!((signed(&s[1][1]) as f64 + full * 8192.0 / 32767.0).abs() < 2.0);

    // SetTimeout(1 s): still moving after 0.25 s of silence, stopped after 1.6 s of it. The
    // script then sets 0 (off), so the fake cannot time out again before it is looked at.
    assert_eq!(out["set_timeout"], true);
    let (before, after) = (&out["speeds_before_silence"], &out["speeds_after_silence"]);
    assert_eq!((signed(&before[0][1]), signed(&before[1][1])), (1500, 1500));
    assert_eq!((signed(&after[0][1]), signed(&after[1][1])), (0, 0));
    let f = fake.lock().unwrap();
    assert_eq!(f.serial_timeout(), Duration::ZERO);
    assert_eq!(f.timeouts, 1);
    assert_eq!(f.bad_crc, 0, "every basicmicro packet had a good CRC");
    assert_eq!(f.speeds(), [0.0, 0.0]);
}
