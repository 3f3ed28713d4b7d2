//! One day's hardware-in-the-loop run: `hil-sim run`'s pty transport with the simulated camera,
//! the real robot binary uploading its run log to the demo's dock when it is back.

use super::dock::Dock;
use super::progress::Bar;
use super::store::Store;
use super::{DemoConfig, ROBOT_NAME, STORE_NAME};
use crate::run::{Report, RobotUpload, RunConfig, Transport};
use anyhow::{Context, Result};
use serde::Deserialize;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A day's run as the dock and the run log know it.
#[derive(Debug, Clone)]
pub struct DayRun {
    pub day: usize,
    /// The run id in the log header.
    pub run_id: String,
    /// The run's id in the dock's API.
    pub dock_id: i64,
    pub segments: u64,
    pub frames: u64,
    pub report: Report,
}

/// A run as `GET /api/v1/runs` lists it (the fields the demo reads).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct ListedRun {
    pub id: i64,
    pub robot: String,
    pub name: String,
    pub segments: i64,
}

/// Drives day `day`'s tour and checks that the dock stored every segment of it.
pub fn drive(cfg: &DemoConfig, store: &Store, dock: &Dock, day: usize) -> Result<DayRun> {
    let run = RunConfig {
        slip: Default::default(),
        map: store.map.clone(),
        tour: Some(store.tour_path.clone()),
        seed: cfg.seed.wrapping_add(day as u64 - 1),
        people: cfg.people,
        boxes: cfg.boxes,
        transport: Transport::Pty,
        out: cfg.hil_dir(day),
        carmen: None,
        max_duration_s: None,
        speed_mps: cfg.speed_mps,
        robot_bin: cfg.robot_bin.clone(),
        control: None,
        camera: Some(cfg.camera_for(&cfg.stock_path(day))),
    };
    let upload = RobotUpload {
        dock_url: dock.url(),
        token: dock.token.clone(),
        robot_id: ROBOT_NAME.into(),
        store_id: STORE_NAME.into(),
    };
    let api = dock.api();
    let before: Vec<ListedRun> = api.get("/api/v1/runs")?;
    let expected_s = store.tour.total_length_m / cfg.speed_mps;
    let report = with_clock_bar(&format!("drive day {day}"), expected_s, || {
        crate::run::run_uploading(&run, Some(&upload))
    })?;
    println!(
        "{} in {:.1} s, {} camera frames",
        if report.finished {
            "tour finished"
        } else {
            "tour NOT finished"
        },
        report.duration_s,
        report.camera_frames
    );
    let segments = logged_segments(&cfg.hil_dir(day).join("robot").join("summary.json"))?;
    let left = count_segments(&cfg.hil_dir(day).join("log"))?;
    let after: Vec<ListedRun> = api.get("/api/v1/runs")?;
    let listed = new_run(&before, &after).with_context(|| {
        format!(
            "the dock got no new run from {ROBOT_NAME}: the upload failed ({left} segments left \
             in {}; see the robot's output above)",
            cfg.hil_dir(day).join("log").display()
        )
    })?;
    anyhow::ensure!(
        left == 0 && listed.segments as u64 == segments,
        "the dock stored {} of the run's {segments} segments, {left} are left on the robot \
         (see its output above)",
        listed.segments
    );
    println!(
        "uploaded: run {}, {segments} segments, dock run {}",
        listed.name, listed.id
    );
    Ok(DayRun {
        day,
        run_id: listed.name.clone(),
        dock_id: listed.id,
        segments,
        frames: report.camera_frames,
        report,
    })
}

/// The demo robot's run that `after` lists and `before` did not.
pub fn new_run<'a>(before: &[ListedRun], after: &'a [ListedRun]) -> Option<&'a ListedRun> {
    after
        .iter()
        .filter(|r| r.robot == ROBOT_NAME && before.iter().all(|b| b.id != r.id))
        .max_by_key(|r| r.id)
}

/// Segments the robot wrote, from `robot drive`'s `summary.json`.
pub fn logged_segments(summary: &Path) -> Result<u64> {
    let text = std::fs::read_to_string(summary)
        .with_context(|| format!("cannot read {}", summary.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", summary.display()))?;
    v.get("log_segments")
        .and_then(serde_json::Value::as_u64)
        .with_context(|| format!("{}: no log_segments", summary.display()))
}

/// Segment files still in the run log folder `log` (none once all are uploaded).
pub fn count_segments(log: &Path) -> Result<u64> {
    if !log.exists() {
        return Ok(0);
    }
    let paths = robot::upload::find_segments(&[log.to_path_buf()])
        .with_context(|| format!("cannot list the segments of {}", log.display()))?;
    Ok(paths.len() as u64)
}

/// Runs `f` with a bar that follows the wall clock against the expected seconds.
fn with_clock_bar<T>(name: &str, expected_s: f64, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let done = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&done);
    let name = name.to_string();
    let len = expected_s.ceil().max(1.0) as u64;
    let ticker = std::thread::spawn(move || {
        let mut bar = Bar::new(&name, len, "s");
        let started = Instant::now();
        while !flag.load(Ordering::Relaxed) {
            let t = started.elapsed().as_secs();
            let msg = if t > len { "returning, uploading" } else { "" };
            bar.set(t, len.max(t), msg);
            std::thread::sleep(Duration::from_millis(250));
        }
        bar.finish("done");
    });
    let result = f();
    done.store(true, Ordering::Relaxed);
    let _ = ticker.join();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listed(id: i64, robot: &str, name: &str) -> ListedRun {
        ListedRun {
            id,
            robot: robot.into(),
            name: name.into(),
            segments: 3,
        }
    }

    #[test]
    fn the_new_run_is_the_demo_robots_run_not_listed_before() {
        let before = vec![listed(1, ROBOT_NAME, "day1")];
        let after = vec![
            listed(1, ROBOT_NAME, "day1"),
            listed(2, "other", "x"),
            listed(3, ROBOT_NAME, "day2"),
        ];
        assert_eq!(new_run(&before, &after).map(|r| r.id), Some(3));
        assert!(new_run(&after, &after).is_none());
        assert!(new_run(&[], &[listed(2, "other", "x")]).is_none());
    }

    #[test]
    fn segments_come_from_the_robots_summary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("summary.json");
        std::fs::write(&p, r#"{"finished":true,"log_segments":4}"#).unwrap();
        assert_eq!(logged_segments(&p).unwrap(), 4);
        std::fs::write(&p, r#"{"finished":true}"#).unwrap();
        assert!(logged_segments(&p).is_err());
        assert_eq!(count_segments(&dir.path().join("no-log")).unwrap(), 0);
    }

    #[test]
    fn the_runs_list_parses_with_extra_fields() {
        let v: Vec<ListedRun> = serde_json::from_str(
            r#"[{"id":7,"robot":"demo-robot","name":"r1","created_ms":5,"segments":2,
                "store":"demo-store","status":"processing","jobs":{}}]"#,
        )
        .unwrap();
        assert_eq!(
            v,
            vec![ListedRun {
                segments: 2,
                ..listed(7, ROBOT_NAME, "r1")
            }]
        );
    }
}
