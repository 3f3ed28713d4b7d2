//! Ingestion end to end: a run-log segment uploaded to the dock becomes frame rows synced to
//! poses, kept scans and recognition jobs — exactly once, also across a re-run and a kill -9.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use dock::ingest::IngestConfig;
use dock::jobs::{ingest, Registry};
use robot::upload::Segment;
use shared::geometry::Pose2;
use shared::runlog::{
    encode_frame, encode_segment_header, CameraFrame, PoseEstimate, Ranges, Record, Scan,
    SegmentHeader, FORMAT_VERSION,
};

const MS: u64 = 1_000_000;

/// Poses every 100 ms over 0–2 s except a gap from 1.0 to 1.6 s, wide covariance from 1.8 s;
/// scans every 25 ms to 2.1 s; frames every 100 ms at +50 ms. Returns the path and (ok, gap, cov, none).
fn write_run_segment(dir: &Path, run: &str) -> (std::path::PathBuf, [usize; 4]) {
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: 0,
        run_id: run.to_string(),
    })
    .unwrap();
    for k in 0..=20u64 {
        let t = k * 100 * MS;
        if t > 1000 * MS && t < 1600 * MS {
            continue;
        }
        let var = if t >= 1800 * MS { 0.5 } else { 0.0004 };
        let r = Record::PoseEstimate(PoseEstimate {
            stamp_ns: t,
            pose: Pose2 {
                x: k as f64 * 0.1,
                y: 1.0,
                theta: 0.0,
            },
            cov: [[var, 0.0, 0.0], [0.0, var, 0.0], [0.0, 0.0, 0.001]],
            filter_updated: true,
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for k in 0..=84u64 {
        let r = Record::Scan(Scan {
            stamp_ns: k * 25 * MS,
            seq: k,
            angle_min: -1.0,
            angle_increment: 0.5,
            range_max: 10.0,
            ranges: Ranges::from_metres(&[1.0, 2.0, k as f32 * 0.01]),
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for k in 0..=20u64 {
        let r = Record::CameraFrame(CameraFrame {
            stamp_ns: k * 100 * MS + 50 * MS,
            seq: k,
            width: 8,
            height: 4,
            jpeg: vec![k as u8; 100 + k as usize],
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    let run_dir = dir.join(run);
    std::fs::create_dir_all(&run_dir).unwrap();
    let path = run_dir.join("seg-0000.rlog");
    std::fs::write(&path, bytes).unwrap();
    // Frames at 50..950 ms (10) and 1650 ms (1) are fine; 1050..1550 ms (6) span the gap;
    // 1750 and 1850, 1950 ms interpolate a wide covariance (3); 2050 ms is past the last pose.
    (path, [11, 6, 3, 1])
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + Duration::from_secs(15);
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn registry(data: &Path) -> Registry {
    let data = data.to_path_buf();
    Registry::new().register(
        ingest::INGEST,
        ingest::handler(move |input| {
            dock::ingest::ingest_segment(input, &data, &IngestConfig::default())
        }),
    )
}

fn check_once(data: &Path, expected: [usize; 4]) {
    let n = |sql: &str| count(data, sql) as usize;
    assert_eq!(
        n("SELECT COUNT(*) FROM frames"),
        expected.iter().sum::<usize>()
    );
    assert_eq!(
        n("SELECT COUNT(*) FROM frames WHERE flag = 'ok'"),
        expected[0]
    );
    assert_eq!(
        n("SELECT COUNT(*) FROM frames WHERE flag = 'pose_gap'"),
        expected[1]
    );
    assert_eq!(
        n("SELECT COUNT(*) FROM frames WHERE flag = 'covariance'"),
        expected[2]
    );
    assert_eq!(
        n("SELECT COUNT(*) FROM frames WHERE flag = 'no_pose'"),
        expected[3]
    );
    assert_eq!(
        n("SELECT COUNT(*) FROM jobs WHERE kind = 'recognize'"),
        expected[0]
    );
    // Every frame keeps a scan within half the scan period.
    assert_eq!(n("SELECT COUNT(*) FROM frames f JOIN scans s ON s.id = f.scan_id WHERE abs(f.stamp_ns - s.stamp_ns) <= 12500000"), expected.iter().sum::<usize>());
    assert_eq!(
        n("SELECT COUNT(*) FROM scans"),
        n("SELECT COUNT(DISTINCT scan_id) FROM frames")
    );
}

#[test]
fn an_uploaded_segment_is_ingested_once_even_when_re_run() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), registry(data.path()));
    let (path, expected) = write_run_segment(logs.path(), "run-i");
    let seg = Segment::describe(&path).unwrap();
    uploader(&dock.url(), &token, 64 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    let done = "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest' AND state = 'done'";
    wait_until("ingestion", || count(data.path(), done) == 1);
    check_once(data.path(), expected);
    // The frame at 550 ms: x interpolated halfway between 0.5 and 0.6.
    let conn = dock::db::open(&dock::server::db_path(data.path())).unwrap();
    let (x, rel): (f64, String) = conn
        .query_row("SELECT x, path FROM frames WHERE seq = 5", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    assert!((x - 0.55).abs() < 1e-9, "{x}");
    assert_eq!(
        std::fs::read(data.path().join(rel)).unwrap(),
        vec![5u8; 105]
    );
    // As if the dock had crashed after completing and the job were claimed again.
    conn.execute(
        "UPDATE jobs SET state = 'pending', run_after_ms = 0 WHERE kind = 'ingest'",
        [],
    )
    .unwrap();
    wait_until("the re-run", || {
        count(data.path(), done) == 1
            && count(
                data.path(),
                "SELECT attempts FROM jobs WHERE kind = 'ingest'",
            ) == 2
    });
    dock.stop();
    check_once(data.path(), expected);
}

#[test]
fn a_dock_killed_around_ingestion_ingests_everything_once_after_restart() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let mut segs = Vec::new();
    for r in 0..4 {
        let (path, expected) = write_run_segment(logs.path(), &format!("run-{r}"));
        segs.push((Segment::describe(&path).unwrap(), expected));
    }
    let first = DockProcess::spawn(data.path(), &["--workers", "1", "--lease", "0.5"]);
    let mut up = uploader(&first.url(), &token, 1 << 20);
    for (s, _) in &segs {
        up.upload(s, &mut |_| {}).unwrap();
    }
    // Killed while its worker ingests the segments it has just received.
    first.kill9();
    let _second = DockProcess::spawn(data.path(), &["--workers", "2", "--lease", "0.5"]);
    wait_until("all ingested", || {
        count(
            data.path(),
            "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest' AND state = 'done'",
        ) == 4
    });
    let per_run = segs[0].1;
    let total: [usize; 4] = per_run.map(|v| v * 4);
    check_once(data.path(), total);
}

/// One segment of a run: pose estimates (x = t in seconds) at `poses_ms`, scans every 25 ms over
/// `scan_ms`, frames at `frames_ms`.
fn write_segment(
    dir: &Path,
    run: &str,
    index: u32,
    poses_ms: &[u64],
    scan_ms: std::ops::Range<u64>,
    frames_ms: &[u64],
) -> std::path::PathBuf {
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: index,
        run_id: run.to_string(),
    })
    .unwrap();
    for &t in poses_ms {
        let r = Record::PoseEstimate(PoseEstimate {
            stamp_ns: t * MS,
            pose: Pose2 {
                x: t as f64 / 1000.0,
                y: 1.0,
                theta: 0.0,
            },
            cov: [[0.0004, 0.0, 0.0], [0.0, 0.0004, 0.0], [0.0, 0.0, 0.001]],
            filter_updated: true,
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for t in scan_ms.step_by(25) {
        let r = Record::Scan(Scan {
            stamp_ns: t * MS,
            seq: t,
            angle_min: -1.0,
            angle_increment: 0.5,
            range_max: 10.0,
            ranges: Ranges::from_metres(&[1.0, 2.0]),
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for &t in frames_ms {
        let r = Record::CameraFrame(CameraFrame {
            stamp_ns: t * MS,
            seq: t,
            width: 8,
            height: 4,
            jpeg: vec![7; 50],
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    let run_dir = dir.join(run);
    std::fs::create_dir_all(&run_dir).unwrap();
    let path = run_dir.join(format!("seg-{index:04}.rlog"));
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn frames_between_two_segments_are_synced_across_the_boundary_in_either_order() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), registry(data.path()));
    let mut up = uploader(&dock.url(), &token, 64 << 10);
    let done = "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest' AND state = 'done'";
    let flag_of = |run: &str, seq: u64| -> (String, Option<f64>) {
        let conn = dock::db::open(&dock::server::db_path(data.path())).unwrap();
        conn.query_row(
            "SELECT f.flag, f.x FROM frames f JOIN segments s ON s.id = f.segment_id
             JOIN runs r ON r.id = s.run_id WHERE r.name = ?1 AND f.seq = ?2",
            (run, seq as i64),
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap()
    };
    // Segment 0 ends with the estimate at 1000 ms and a frame at 1020 ms; segment 1 starts with
    // a frame at 1030 ms and the estimate at 1040 ms. Segment 0 begins with a frame at 0 ms, before
    // the run's first estimate, which stays without a pose.
    let seg0_poses: Vec<u64> = (1..=10).map(|k| k * 100).collect();
    let seg1_poses: Vec<u64> = (0..=9).map(|k| 1040 + k * 100).collect();
    let mut expected_jobs = 0;
    for (run, second_first) in [("run-a", false), ("run-b", true)] {
        let s0 = write_segment(logs.path(), run, 0, &seg0_poses, 0..1030, &[0, 500, 1020]);
        let s1 = write_segment(logs.path(), run, 1, &seg1_poses, 1030..2000, &[1030, 1500]);
        let order = if second_first { [s1, s0] } else { [s0, s1] };
        let before = count(data.path(), done);
        up.upload(&Segment::describe(&order[0]).unwrap(), &mut |_| {})
            .unwrap();
        wait_until("the first segment", || {
            count(data.path(), done) == before + 1
        });
        // Alone, the boundary frame of the segment that came first has no pose.
        let boundary = if second_first { 1030 } else { 1020 };
        assert_eq!(flag_of(run, boundary).0, "no_pose");
        up.upload(&Segment::describe(&order[1]).unwrap(), &mut |_| {})
            .unwrap();
        wait_until("the second segment", || {
            count(data.path(), done) == before + 2
        });
        for (seq, x) in [(1020, 1.020), (1030, 1.030), (500, 0.5), (1500, 1.5)] {
            let (flag, got) = flag_of(run, seq);
            assert_eq!(flag, "ok", "{run} frame {seq}");
            let got = got.unwrap();
            assert!((got - x).abs() < 1e-9, "{run} frame {seq}: x {got}");
        }
        assert_eq!(flag_of(run, 0), ("no_pose".to_string(), None));
        expected_jobs += 4;
        assert_eq!(
            count(
                data.path(),
                "SELECT COUNT(*) FROM jobs WHERE kind = 'recognize'"
            ),
            expected_jobs
        );
    }
    dock.stop();
}
