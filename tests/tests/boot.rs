//! `robot run`'s day against a real dock in-process and hil-sim's fake devices on ptys: a
//! missed window and a failed self-check reach the dock's report list; a self-check passes on
//! the fake laser, motor controller and a simulated camera, and fails on a low battery.

use hil_sim::fakes::faults::Faults;
use hil_sim::fakes::roboclaw::{RoboClaw, RoboClawModel};
use hil_sim::fakes::runner::spawn;
use hil_sim::fakes::utm30lx::Utm30lx;
use hil_sim::world::scene::RectRoom;
use robot::boot::check::self_check;
use robot::boot::clock::{TestClock, WallClock};
use robot::boot::config::RobotConfig;
use robot::boot::day::{DayLoop, DayOutcome};
use shared::camera_link::{encode, FrameMsg, Message, CAMERA_LINK_VERSION};
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixListener;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A dock serving `data` on loopback until the sender is dropped or fired.
struct Dock {
    url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Dock {
    fn start(data: &Path) -> Dock {
        let config = dock::server::ServeConfig::new(data);
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                addr_tx.send(listener.local_addr().unwrap()).unwrap();
                dock::server::serve(listener, config, dock::jobs::Registry::new(), async {
                    let _ = stop_rx.await;
                })
                .await
                .unwrap();
            });
        });
        let addr = addr_rx.recv_timeout(Duration::from_secs(10)).unwrap();
        Dock {
            url: format!("http://{addr}"),
            stop: Some(stop),
            thread: Some(thread),
        }
    }
}

impl Drop for Dock {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A robot.toml in `dir` for these devices, with a private token file.
fn config(
    dir: &Path,
    lidar: &Path,
    motor: &Path,
    camera: Option<&str>,
    url: &str,
    token: &str,
    battery_min: f64,
) -> RobotConfig {
    let token_file = dir.join("token");
    std::fs::write(&token_file, token).unwrap();
    std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    let camera = camera
        .map(|c| format!("camera = \"{c}\""))
        .unwrap_or_default();
    let text = format!(
        r#"
store = "s1"
robot = "r1"
map = "store.yaml"
tour = "tour.json"
log_dir = "{log}"
[schedule]
time_zone = "Europe/Berlin"
lead_minutes = 60
window_minutes = 20
[schedule.hours]
mon = "08:00-20:00"
tue = "08:00-20:00"
wed = "08:00-20:00"
thu = "08:00-20:00"
fri = "08:00-20:00"
sat = "closed"
sun = "closed"
[devices]
lidar = "{lidar}"
motor = "{motor}"
{camera}
[dock]
url = "{url}"
token_file = "token"
[checks]
battery_min_v = {battery_min}
disk_min_mb = 1
camera_timeout_s = 5.0
"#,
        log = dir.join("log").display(),
        lidar = lidar.display(),
        motor = motor.display(),
    );
    RobotConfig::parse(&text, &dir.join("robot.toml")).unwrap()
}

/// A dock on `dir/dock` that knows robot r1; returns it and r1's token.
fn dock_with_robot(dir: &Path) -> (Dock, String) {
    let data = dir.join("dock");
    std::fs::create_dir_all(&data).unwrap();
    let token = {
        let conn = dock::db::open(&dock::server::db_path(&data)).unwrap();
        dock::auth::add_robot(&conn, "r1").unwrap()
    };
    (Dock::start(&data), token)
}

#[test]
fn a_missed_window_and_a_failed_self_check_are_listed_by_the_dock() {
    let dir = tempfile::tempdir().unwrap();
    let (dock, token) = dock_with_robot(dir.path());
    let missing = dir.path().join("no-such-device");
    let cfg = config(
        dir.path(),
        &missing,
        &missing,
        None,
        &dock.url,
        &token,
        11.0,
    );
    // Monday 2026-12-14 10:00 in Berlin: today's window (06:00-06:20 UTC) is over.
    let clock = TestClock::new("2026-12-14T09:00:00Z".parse().unwrap());
    let stop = AtomicBool::new(false);
    let day = DayLoop {
        cfg: &cfg,
        clock: &clock,
        stop: &stop,
        tour: dir.path().join("tour.json"),
    };
    assert!(matches!(day.run_day().unwrap(), DayOutcome::Missed(_)));
    assert!(matches!(
        day.run_day().unwrap(),
        DayOutcome::CheckFailed(..)
    ));

    let reports = list_reports(&dock.url);
    let kinds: Vec<&str> = reports
        .iter()
        .map(|r| r["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["missed_window", "self_check_failed"], "{reports:?}");
    for r in &reports {
        assert_eq!(r["robot"], "r1");
        assert_eq!(r["store"], "s1");
    }
    assert!(reports[0]["at"]
        .as_str()
        .unwrap()
        .starts_with("2026-12-14T09:00"));
    let detail = reports[1]["detail"].as_str().unwrap();
    assert!(
        detail.contains("FAIL lidar") && detail.contains("no-such-device"),
        "{detail}"
    );
    assert!(reports[1]["at"]
        .as_str()
        .unwrap()
        .starts_with("2026-12-15T06:00"));
    // The robot's own record says both reached the dock.
    let events = std::fs::read_to_string(dir.path().join("log/boot/events.jsonl")).unwrap();
    assert_eq!(
        events
            .lines()
            .filter(|l| l.contains("\"reported\":true"))
            .count(),
        2
    );

    // A wrong token is refused.
    let r = robot::boot::report::Report::new(
        "r1",
        "s1",
        robot::boot::report::ReportKind::RunDone,
        String::new(),
        clock.now(),
    );
    let e = robot::boot::report::send(&dock.url, "dk1_wrong", &r).unwrap_err();
    assert!(e.to_string().contains("401"), "{e}");
}

fn list_reports(url: &str) -> Vec<serde_json::Value> {
    let body = ureq::Agent::new_with_defaults()
        .get(format!("{url}/api/v1/reports"))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    serde_json::from_str(&body).unwrap()
}

#[test]
fn reports_the_dock_refused_wait_in_the_outbox_and_arrive_once_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (dock, token) = dock_with_robot(dir.path());
    let missing = dir.path().join("no-such-device");
    // A token the dock does not know: every report is refused with 401 and kept.
    let cfg = config(
        dir.path(),
        &missing,
        &missing,
        None,
        &dock.url,
        "dk1_not-this-one",
        11.0,
    );
    let clock = TestClock::new("2026-12-14T09:00:00Z".parse().unwrap());
    let stop = AtomicBool::new(false);
    let day = DayLoop {
        cfg: &cfg,
        clock: &clock,
        stop: &stop,
        tour: dir.path().join("tour.json"),
    };
    assert!(matches!(day.run_day().unwrap(), DayOutcome::Missed(_)));
    assert!(list_reports(&dock.url).is_empty());
    let outbox = robot::boot::report::Outbox::new(&cfg.log_dir);
    let waiting = outbox.pending().unwrap();
    assert_eq!(waiting.len(), 1);
    let kept: robot::boot::report::Report =
        serde_json::from_slice(&std::fs::read(&waiting[0]).unwrap()).unwrap();
    // The right token in place: the next day's first act is to deliver what waits.
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, &token).unwrap();
    std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    assert!(matches!(
        day.run_day().unwrap(),
        DayOutcome::CheckFailed(..)
    ));
    let reports = list_reports(&dock.url);
    let kinds: Vec<&str> = reports
        .iter()
        .map(|r| r["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["missed_window", "self_check_failed"]);
    assert_eq!(reports[0]["report_id"], kept.id.as_str());
    assert!(outbox.pending().unwrap().is_empty());
    // An answer lost on the way makes the robot send again: the dock keeps one copy.
    robot::boot::report::send(&dock.url, &token, &kept).unwrap();
    assert_eq!(list_reports(&dock.url).len(), 2);
    let events = std::fs::read_to_string(dir.path().join("log/boot/events.jsonl")).unwrap();
    let events: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let outcomes: Vec<(&str, bool, bool)> = events
        .iter()
        .map(|e| {
            (
                e["kind"].as_str().unwrap(),
                e["reported"].as_bool().unwrap(),
                e["resent"].as_bool().unwrap_or(false),
            )
        })
        .collect();
    assert_eq!(
        outcomes,
        [
            ("missed_window", false, false),
            ("missed_window", true, true),
            ("self_check_failed", true, false)
        ]
    );
    assert!(
        events[0]["error"].as_str().unwrap().contains("401"),
        "{}",
        events[0]
    );
}

/// Serves a few-byte "JPEG" every 50 ms on `path` until `stop`.
fn sim_camera(path: &Path, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let listener = UnixListener::bind(path).unwrap();
    listener.set_nonblocking(true).unwrap();
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Ok((mut s, _)) = listener.accept() else {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            };
            let mut out = Vec::new();
            let hello = Message::Hello {
                version: CAMERA_LINK_VERSION,
                width: 64,
                height: 48,
                rate_millihz: 20_000,
            };
            encode(&hello, &mut out).unwrap();
            for seq in 0.. {
                let frame = Message::Frame(FrameMsg {
                    seq,
                    stamp_ns: seq * 50_000_000,
                    width: 64,
                    height: 48,
                    jpeg: vec![0xFF, 0xD8, 1, 2, 3, 0xFF, 0xD9],
                });
                encode(&frame, &mut out).unwrap();
                if s.write_all(&out).is_err() || stop.load(Ordering::Relaxed) {
                    break;
                }
                out.clear();
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    })
}

#[test]
fn the_self_check_passes_on_hil_sim_devices_and_fails_on_a_low_battery() {
    let dir = tempfile::tempdir().unwrap();
    let lidar = Arc::new(Mutex::new(Utm30lx::new(
        Box::new(RectRoom::default()),
        Instant::now(),
    )));
    let motor = Arc::new(Mutex::new(RoboClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let (lidar_link, motor_link) = (dir.path().join("lidar"), dir.path().join("motor"));
    let lidar_fake = spawn(Arc::clone(&lidar), &lidar_link, Faults::default(), 1).unwrap();
    let motor_fake = spawn(Arc::clone(&motor), &motor_link, Faults::default(), 1).unwrap();
    let cam_path = dir.path().join("camera.sock");
    let cam_stop = Arc::new(AtomicBool::new(false));
    let cam = sim_camera(&cam_path, Arc::clone(&cam_stop));
    let camera = format!("sim:{}", cam_path.display());

    // The fake's battery reads 12.6 V (less its sag under load).
    let cfg = config(
        dir.path(),
        &lidar_link,
        &motor_link,
        Some(&camera),
        "http://127.0.0.1:9",
        "t",
        11.0,
    );
    let report = self_check(&cfg);
    assert!(report.passed(), "{}", report.describe());
    let names: Vec<&str> = report.items.iter().map(|i| i.name).collect();
    assert_eq!(names, ["lidar", "motor", "battery", "camera", "disk"]);
    // Connecting set the controller's serial timeout, as the check claims.
    assert_eq!(
        motor.lock().unwrap().serial_timeout(),
        Duration::from_millis(500)
    );
    assert!(
        report.items[3].detail.contains("64x48"),
        "{}",
        report.describe()
    );

    let low = config(
        dir.path(),
        &lidar_link,
        &motor_link,
        None,
        "http://127.0.0.1:9",
        "t",
        13.0,
    );
    let report = self_check(&low);
    let failed: Vec<&str> = report
        .items
        .iter()
        .filter(|i| !i.ok)
        .map(|i| i.name)
        .collect();
    assert_eq!(failed, ["battery"], "{}", report.describe());
    assert!(report.describe().contains("below the minimum 13.0 V"));

    cam_stop.store(true, Ordering::Relaxed);
    cam.join().unwrap();
    lidar_fake.stop().unwrap();
    motor_fake.stop().unwrap();
}

/// A tour's run log the dock did not get (it was down) stays under `LOG_DIR/runlog/`, beside
/// the next tour's folder, and goes to the dock at the next boot.
#[test]
fn a_run_log_the_dock_missed_is_uploaded_at_the_next_boot() {
    let dir = tempfile::tempdir().unwrap();
    let (dock, token) = dock_with_robot(dir.path());
    let missing = dir.path().join("no-such-device");
    let cfg = config(
        dir.path(),
        &missing,
        &missing,
        None,
        &dock.url,
        &token,
        11.0,
    );
    // An earlier tour's finished log, as `robot drive` leaves it when the upload fails.
    let old = cfg.log_dir.join("runlog").join("20261211T063000Z");
    let control = robot::control::step::ControlConfig::default();
    let tour: shared::tour::Tour = serde_json::from_str(
        r#"{"version":1,"map":"m.yaml","mode":"line","dock":{"x":0,"y":0,"theta":0},
            "offset_m":0.61,"spacing_m":0.25,"robot_radius_m":0.25,"segments":[],
            "connections":[],"waypoints":[],"shelf_length_m":0,"connection_length_m":0,
            "total_length_m":0}"#,
    )
    .unwrap();
    let header = robot::runlog::header::build(
        robot::runlog::header::RunIdentity {
            robot_id: "r1".into(),
            run_id: "r1-20261211T063000Z".into(),
            store_id: "s1".into(),
            map_hash: "00".into(),
            map_path: "store.yaml".into(),
            start_wall_clock: "2026-12-11T06:30:00Z".into(),
            start_monotonic_ns: 0,
        },
        &control,
        &tour,
        1,
        0,
        robot::runlog::header::default_camera(),
    )
    .unwrap();
    let writer = robot::runlog::writer::RunLogWriter::create(
        &old,
        header,
        robot::runlog::writer::WriterConfig::default(),
    )
    .unwrap();
    writer.finish(shared::runlog::EndReason::Finished).unwrap();
    assert_eq!(
        robot::upload::find_segments(std::slice::from_ref(&old))
            .unwrap()
            .len(),
        1
    );

    let clock = TestClock::new("2026-12-14T09:00:00Z".parse().unwrap());
    let stop = AtomicBool::new(false);
    let day = DayLoop {
        cfg: &cfg,
        clock: &clock,
        stop: &stop,
        tour: dir.path().join("tour.json"),
    };
    assert!(matches!(day.run_day().unwrap(), DayOutcome::Missed(_)));
    let conn = dock::db::open(&dock::server::db_path(&dir.path().join("dock"))).unwrap();
    let (runs, segments): (i64, i64) = conn
        .query_row(
            "SELECT (SELECT COUNT(*) FROM runs WHERE name = 'r1-20261211T063000Z'),
                    (SELECT COUNT(*) FROM segments)",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!((runs, segments), (1, 1));
    // Deleted on the robot only after the dock's receipt.
    assert!(robot::upload::find_segments(&[old]).unwrap().is_empty());
}
