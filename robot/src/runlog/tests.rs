//! The writer and reader against real files: rotation, salvage after `kill -9`, a full device,
//! slow storage.

use super::reader::RunReader;
use super::writer::{salvage_dir, RunLogWriter, StorageFaults, WriterConfig};
use super::{header, Problem};
use shared::runlog::{
    CameraFrame, EndReason, Header, LaserMount, Ranges, Record, ReplaySetup, Scan, WheelGeometry,
    FORMAT_VERSION,
};
use std::path::Path;
use std::time::{Duration, Instant};

fn test_header(run_id: &str) -> Header {
    Header {
        format_version: FORMAT_VERSION,
        robot_id: "r1".into(),
        run_id: run_id.into(),
        store_id: "s".into(),
        map_hash: "ab".into(),
        software_version: "test".into(),
        camera: header::default_camera(),
        laser: LaserMount {
            x: 0.2,
            y: 0.0,
            z: 0.3,
            yaw: 0.0,
        },
        wheels: WheelGeometry {
            radius_m: 0.0762,
            track_m: 0.42,
            ticks_per_rev: 4096.0,
        },
        start_wall_clock: "2026-01-01T00:00:00Z".into(),
        start_monotonic_ns: 0,
        replay: ReplaySetup {
            map_path: "m.yaml".into(),
            tour: serde_json::from_str(TOUR).unwrap(),
            seed: 1,
            controller_start_ns: 0,
            control_config: vec![],
        },
    }
}

const TOUR: &str = r#"{"version":1,"map":"m.yaml","mode":"line","dock":{"x":0,"y":0,"theta":0},
 "offset_m":0.61,"spacing_m":0.25,"robot_radius_m":0.25,"segments":[],"connections":[],
 "waypoints":[],"shelf_length_m":0,"connection_length_m":0,"total_length_m":0}"#;

fn scan(seq: u64) -> Record {
    Record::Scan(Scan {
        stamp_ns: seq * 25_000_000,
        seq,
        angle_min: -2.356,
        angle_increment: 0.00436,
        range_max: 30.0,
        ranges: Ranges::Millimetres(
            (0..1081u64)
                .map(|i| ((i * 7 + seq) % 30000) as u16)
                .collect(),
        ),
    })
}

fn frame(seq: u64, bytes: usize) -> CameraFrame {
    CameraFrame {
        stamp_ns: seq * 100_000_000,
        seq,
        width: 1280,
        height: 1024,
        jpeg: vec![seq as u8; bytes],
    }
}

fn read_all(dir: &Path) -> (Vec<Record>, Vec<Problem>) {
    let mut reader = RunReader::open(dir).unwrap();
    let records: Vec<Record> = reader.by_ref().collect();
    let (_, problems) = reader.finish();
    (records, problems)
}

fn end_of(records: &[Record]) -> &shared::runlog::End {
    match records.last() {
        Some(Record::End(e)) => e,
        other => panic!("last record {other:?}"),
    }
}

#[test]
fn rotates_segments_and_reads_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = WriterConfig {
        segment_max_bytes: 8 << 10,
        ..WriterConfig::default()
    };
    let mut w = RunLogWriter::create(dir.path(), test_header("rot"), cfg).unwrap();
    for seq in 1..=60 {
        assert!(w.record(scan(seq)));
    }
    let report = w.finish(EndReason::Finished).unwrap();
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| n.ends_with(".rlog")), "{names:?}");
    assert!(report.segments >= 3, "{report:?}");
    assert_eq!(names.len() as u32, report.segments);
    let (records, problems) = read_all(dir.path());
    assert!(problems.is_empty(), "{problems:?}");
    assert!(matches!(records[0], Record::Header(_)));
    let seqs: Vec<u64> = records
        .iter()
        .filter_map(|r| match r {
            Record::Scan(s) => Some(s.seq),
            _ => None,
        })
        .collect();
    assert_eq!(seqs, (1..=60).collect::<Vec<_>>());
    assert_eq!(end_of(&records).reason, EndReason::Finished);
    assert_eq!(report.records as usize, records.len());
    // A second run in the same directory is refused rather than mixed in.
    assert!(
        RunLogWriter::create(dir.path(), test_header("again"), WriterConfig::default()).is_err()
    );
}

/// Not a test on its own: the child process of [`salvages_a_segment_left_by_kill_9`], which
/// writes until it is killed.
#[test]
fn child_writer_helper() {
    let Ok(dir) = std::env::var("RUNLOG_CHILD_DIR") else {
        return;
    };
    let cfg = WriterConfig {
        sync_every: Duration::from_millis(5),
        ..WriterConfig::default()
    };
    let mut w = RunLogWriter::create(Path::new(&dir), test_header("killed"), cfg).unwrap();
    for seq in 1.. {
        w.record(scan(seq));
        std::thread::sleep(Duration::from_micros(200));
    }
}

#[test]
fn salvages_a_segment_left_by_kill_9() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "runlog::tests::child_writer_helper",
            "--nocapture",
        ])
        .env("RUNLOG_CHILD_DIR", dir.path())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let tmp = dir.path().join("000000.rlog.tmp");
    let deadline = Instant::now() + Duration::from_secs(15);
    while std::fs::metadata(&tmp).map_or(0, |m| m.len()) < 200_000 {
        assert!(Instant::now() < deadline, "the child wrote nothing");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = std::fs::read(&tmp).unwrap();

    // An unfinished segment reads up to its damage, and check says it is unfinished.
    let (_, problems) = read_all(dir.path());
    assert!(problems
        .iter()
        .any(|p| matches!(p, Problem::Unfinished { .. })));
    assert!(problems.contains(&Problem::NoEnd));

    let salvaged = salvage_dir(dir.path()).unwrap();
    assert_eq!(salvaged.len(), 1);
    let done = dir.path().join("000000.rlog");
    assert_eq!(salvaged[0].path.as_deref(), Some(done.as_path()));
    assert!(!tmp.exists());
    let after = std::fs::read(&done).unwrap();
    assert_eq!(
        after.len() as u64 + salvaged[0].cut_bytes,
        before.len() as u64
    );
    assert_eq!(after[..], before[..after.len()]);
    let (records, problems) = read_all(dir.path());
    // Closed and clean, only the End record is missing.
    assert_eq!(problems, vec![Problem::NoEnd]);
    assert_eq!(records.len(), salvaged[0].records);
    let scans = records
        .iter()
        .filter(|r| matches!(r, Record::Scan(_)))
        .count();
    assert!(scans > 20, "{scans} scans");

    // Half a frame appended (power lost mid-write): salvage cuts exactly that off.
    let garbage = &after[after.len() - 100..after.len() - 40];
    std::fs::write(&tmp, [&after[..], garbage].concat()).unwrap();
    std::fs::remove_file(&done).unwrap();
    let s = salvage_dir(dir.path()).unwrap();
    assert_eq!(s[0].cut_bytes, 60);
    assert_eq!(std::fs::read(&done).unwrap(), after);
}

#[test]
fn storage_full_ends_the_run_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = WriterConfig {
        // Small segments, so the device may fill at a rotation as well as mid-segment.
        segment_max_bytes: 6000,
        reserve_bytes: 4096,
        faults: StorageFaults {
            byte_budget: Some(4096 + 40_000),
            bytes_per_s: None,
        },
        ..WriterConfig::default()
    };
    let mut w = RunLogWriter::create(dir.path(), test_header("full"), cfg).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seq = 0;
    while w.halted().is_none() {
        assert!(Instant::now() < deadline, "never filled");
        seq += 1;
        w.record(scan(seq));
        std::thread::sleep(Duration::from_micros(300));
    }
    assert_eq!(w.halted(), Some(EndReason::StorageFull));
    assert!(
        !w.record(scan(seq + 1)),
        "records after the end are refused"
    );
    let report = w.finish(EndReason::Stopped).unwrap();
    assert_eq!(report.end, Some(EndReason::StorageFull));
    let (records, problems) = read_all(dir.path());
    assert!(problems.is_empty(), "{problems:?}");
    let end = end_of(&records);
    assert_eq!(end.reason, EndReason::StorageFull);
    let bytes: u64 = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(bytes <= 4096 + 40_000, "{bytes} bytes on a 44 kB device");
    assert!(bytes > 30_000, "{bytes}");
}

#[test]
fn slow_storage_drops_frames_first_then_ends_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = WriterConfig {
        queue_records: 64,
        frame_bytes_in_flight: 400_000,
        overflow_grace: Duration::from_millis(200),
        faults: StorageFaults {
            byte_budget: None,
            bytes_per_s: Some(2_000_000),
        },
        ..WriterConfig::default()
    };
    let mut w = RunLogWriter::create(dir.path(), test_header("slow"), cfg).unwrap();
    // Phase 1: 40 Hz scans (~50 kB/s) fit, 100 kB frames at 40 Hz (4 MB/s) do not.
    let mut lost_scans = 0;
    for seq in 1..=40u64 {
        if !w.record(scan(seq)) {
            lost_scans += 1;
        }
        w.frame(frame(seq, 100_000));
        std::thread::sleep(Duration::from_millis(25));
    }
    assert_eq!(
        lost_scans, 0,
        "non-frame records were dropped before frames"
    );
    let dropped = w.frames_dropped();
    assert!(dropped > 5, "{dropped} frames dropped");
    assert!(w.halted().is_none());
    // Phase 2: records alone faster than storage: the run ends with the queue's reason.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seq = 1000;
    while w.halted().is_none() {
        assert!(Instant::now() < deadline, "never overflowed");
        seq += 1;
        w.record(scan(seq));
    }
    assert_eq!(w.halted(), Some(EndReason::QueueOverflow));
    w.finish(EndReason::Stopped).unwrap();
    let (records, problems) = read_all(dir.path());
    assert!(problems.is_empty(), "{problems:?}");
    let end = end_of(&records);
    assert_eq!(end.reason, EndReason::QueueOverflow);
    assert!(end.frames_dropped >= dropped);
    assert!(end.records_dropped > 0);
    let scans: Vec<u64> = records
        .iter()
        .filter_map(|r| match r {
            Record::Scan(s) if s.seq <= 40 => Some(s.seq),
            _ => None,
        })
        .collect();
    assert_eq!(scans, (1..=40).collect::<Vec<_>>());
    let frames = records
        .iter()
        .filter(|r| matches!(r, Record::CameraFrame(_)))
        .count() as u64;
    assert_eq!(frames + dropped, 40);
}
