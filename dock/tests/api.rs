//! The JSON views over ingested results on loopback: a run's frames as ingestion stored them,
//! each frame's JPEG, and clear 400/404 answers for bad and unknown ids.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use dock::api::frames::FrameInfo;
use dock::api::views::RunInfo;
use dock::ingest::IngestConfig;
use dock::jobs::{ingest, Registry};
use robot::upload::Segment;
use shared::geometry::Pose2;
use shared::runlog::{
    encode_frame, encode_segment_header, CameraFrame, PoseEstimate, Ranges, Record, Scan,
    SegmentHeader, FORMAT_VERSION,
};

const MS: u64 = 1_000_000;

/// Poses every 100 ms over 0–1 s at x = t, scans every 50 ms, frames at 50, 150, …, 1050 ms
/// (the last past the final pose). Returns the path and the frames' JPEG bodies by seq.
fn write_segment_with_frames(dir: &Path, run: &str) -> (std::path::PathBuf, Vec<Vec<u8>>) {
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: 0,
        run_id: run.to_string(),
    })
    .unwrap();
    for k in 0..=10u64 {
        let r = Record::PoseEstimate(PoseEstimate {
            stamp_ns: k * 100 * MS,
            pose: Pose2 {
                x: k as f64 * 0.1,
                y: -0.5,
                theta: 0.25,
            },
            cov: [[0.0004, 0.0, 0.0], [0.0, 0.0004, 0.0], [0.0, 0.0, 0.001]],
            filter_updated: true,
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for k in 0..=22u64 {
        let r = Record::Scan(Scan {
            stamp_ns: k * 50 * MS,
            seq: k,
            angle_min: -1.0,
            angle_increment: 0.5,
            range_max: 10.0,
            ranges: Ranges::from_metres(&[1.0, 2.0]),
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    let mut jpegs = Vec::new();
    for k in 0..=10u64 {
        // A JPEG's start and end markers around distinct bytes: the view returns them as stored.
        let mut jpeg = vec![0xFF, 0xD8];
        jpeg.extend((0..50 + k as usize).map(|i| (i as u8) ^ (k as u8 * 17)));
        jpeg.extend([0xFF, 0xD9]);
        let r = Record::CameraFrame(CameraFrame {
            stamp_ns: k * 100 * MS + 50 * MS,
            seq: k,
            width: 16,
            height: 8,
            jpeg: jpeg.clone(),
        });
        encode_frame(&r, &mut bytes).unwrap();
        jpegs.push(jpeg);
    }
    let run_dir = dir.join(run);
    std::fs::create_dir_all(&run_dir).unwrap();
    let path = run_dir.join("seg-0000.rlog");
    std::fs::write(&path, bytes).unwrap();
    (path, jpegs)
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

/// Status, content type and body of a GET.
fn get(url: &str) -> (u16, String, Vec<u8>) {
    let mut resp = agent().get(url).call().unwrap();
    let ct = resp
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_string();
    let body = resp.body_mut().read_to_vec().unwrap();
    (resp.status().as_u16(), ct, body)
}

fn error_kind(body: &[u8]) -> String {
    let v: serde_json::Value = serde_json::from_slice(body).unwrap();
    v["error"].as_str().unwrap_or_default().to_string()
}

#[test]
fn a_runs_frames_and_images_match_what_was_ingested() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), registry(data.path()));
    let base = dock.url();
    let (path, jpegs) = write_segment_with_frames(logs.path(), "run-api");
    let seg = Segment::describe(&path).unwrap();
    uploader(&base, &token, 64 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    let end = Instant::now() + Duration::from_secs(15);
    while count(
        data.path(),
        "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest' AND state = 'done'",
    ) != 1
    {
        assert!(Instant::now() < end, "ingestion timed out");
        std::thread::sleep(Duration::from_millis(20));
    }

    let (status, _, body) = get(&format!("{base}/api/v1/runs"));
    assert_eq!(status, 200);
    let runs: Vec<RunInfo> = serde_json::from_slice(&body).unwrap();
    let run = runs.iter().find(|r| r.name == "run-api").unwrap();

    let (status, ct, body) = get(&format!("{base}/api/v1/runs/{}/frames", run.id));
    assert_eq!(status, 200);
    assert!(ct.starts_with("application/json"), "{ct}");
    let frames: Vec<FrameInfo> = serde_json::from_slice(&body).unwrap();
    assert_eq!(frames.len(), jpegs.len());

    // Against the rows ingestion wrote.
    let conn = dock::db::open(&dock::server::db_path(data.path())).unwrap();
    let mut st = conn
        .prepare("SELECT id, seq, stamp_ns, x, flag, scan_id FROM frames ORDER BY seq")
        .unwrap();
    type Row = (i64, i64, i64, Option<f64>, String, Option<i64>);
    let rows: Vec<Row> = st
        .query_map([], |r| {
            Ok((
                r.get(0)?,
                r.get(1)?,
                r.get(2)?,
                r.get(3)?,
                r.get(4)?,
                r.get(5)?,
            ))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows.len(), frames.len());
    for (f, row) in frames.iter().zip(&rows) {
        assert_eq!(
            (f.id, f.seq, f.stamp_ns, f.flag.as_str(), f.scan_id),
            (row.0, row.1, row.2, row.4.as_str(), row.5)
        );
        assert_eq!(f.pose.map(|p| p.x), row.3);
    }
    // Interpolated halfway between the estimates, with their covariance and the nearest scan.
    for f in &frames[..10] {
        let p = f.pose.unwrap();
        assert!((p.x - (f.seq as f64 * 0.1 + 0.05)).abs() < 1e-9, "{p:?}");
        assert!((p.y + 0.5).abs() < 1e-12 && (p.theta - 0.25).abs() < 1e-12);
        let cov = f.covariance.unwrap();
        assert!((cov[0][0] - 0.0004).abs() < 1e-12 && (cov[2][2] - 0.001).abs() < 1e-12);
        assert_eq!(f.pose_gap_ns, Some(100 * MS as i64));
        assert_eq!(f.flag, "ok");
        assert_eq!(f.scan_stamp_ns, Some(f.stamp_ns));
    }
    let last = &frames[10];
    assert_eq!(
        (last.flag.as_str(), last.pose, last.covariance),
        ("no_pose", None, None)
    );
    // No JPEG in the listing: it is a link.
    let raw: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let keys: Vec<&String> = raw[0].as_object().unwrap().keys().collect();
    assert!(!keys.iter().any(|k| k.contains("jpeg")), "{keys:?}");

    for f in &frames {
        let (status, ct, bytes) = get(&format!("{base}{}", f.image));
        assert_eq!((status, ct.as_str()), (200, "image/jpeg"));
        assert_eq!(bytes, jpegs[f.seq as usize], "frame {}", f.seq);
    }

    // Unknown ids are 404, malformed ones 400, both as JSON error bodies.
    let max_frame = frames.iter().map(|f| f.id).max().unwrap();
    for url in [
        format!("{base}/api/v1/runs/{}/frames", run.id + 100),
        format!("{base}/api/v1/frames/{}/image", max_frame + 1),
        format!("{base}/api/v1/runs/{}/segments", run.id + 100),
        format!("{base}/api/v1/jobs/987654"),
    ] {
        let (status, _, body) = get(&url);
        assert_eq!(
            (status, error_kind(&body).as_str()),
            (404, "not_found"),
            "{url}"
        );
    }
    for url in [
        format!("{base}/api/v1/runs/abc/frames"),
        format!("{base}/api/v1/runs/0/frames"),
        format!("{base}/api/v1/frames/-4/image"),
        format!("{base}/api/v1/frames/1.5/image"),
        format!("{base}/api/v1/runs/x/segments"),
        format!("{base}/api/v1/jobs/99999999999999999999"),
    ] {
        let (status, _, body) = get(&url);
        assert_eq!(
            (status, error_kind(&body).as_str()),
            (400, "bad_request"),
            "{url}"
        );
    }

    // A frame row whose image went missing is a 404 too, not a crash.
    let rel: String = conn
        .query_row("SELECT path FROM frames WHERE seq = 3", [], |r| r.get(0))
        .unwrap();
    std::fs::remove_file(data.path().join(rel)).unwrap();
    let (status, _, _) = get(&format!("{base}{}", frames[3].image));
    assert_eq!(status, 404);
    dock.stop();
}

#[test]
fn the_openapi_description_documents_the_frame_views() {
    let data = tempfile::tempdir().unwrap();
    let dock = TestDock::start(config(data.path()), Registry::new());
    let (status, _, body) = get(&format!("{}/api/v1/openapi.json", dock.url()));
    assert_eq!(status, 200);
    let doc: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let frames = &doc["paths"]["/api/v1/runs/{id}/frames"]["get"];
    assert!(frames["responses"]["200"].is_object(), "{frames}");
    assert!(frames["responses"]["400"].is_object() && frames["responses"]["404"].is_object());
    let image = &doc["paths"]["/api/v1/frames/{id}/image"]["get"];
    assert!(
        image["responses"]["200"]["content"]["image/jpeg"].is_object(),
        "{image}"
    );
    let schema = &doc["components"]["schemas"]["FrameInfo"]["properties"];
    for field in ["pose", "covariance", "flag", "stamp_ns", "scan_id", "image"] {
        assert!(
            schema[field].is_object(),
            "FrameInfo.{field} missing: {schema}"
        );
    }
}

#[test]
fn the_post_drive_upload_sends_a_run_and_keeps_it_when_the_dock_is_away() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let paths = vec![
        write_segment(logs.path(), "run-d", "seg-0000", 70_000, 1),
        write_segment(logs.path(), "run-d", "seg-0001", 30_000, 2),
    ];
    // No dock listening: both fail, both stay.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut away = robot::upload::UploaderConfig::new(&format!("http://127.0.0.1:{port}"), &token);
    away.retry.max_attempts = 2;
    away.retry.initial = Duration::from_millis(1);
    assert_eq!(robot::cmd::upload::send(away, &paths, false).unwrap(), 2);
    assert!(paths.iter().all(|p| p.exists()));
    // The next attempt, with the dock up, stores them and removes the local copies.
    let dock = TestDock::start(config(data.path()), Registry::new());
    let up = robot::upload::UploaderConfig::new(&dock.url(), &token);
    assert_eq!(robot::cmd::upload::send(up, &paths, false).unwrap(), 0);
    assert!(paths.iter().all(|p| !p.exists()));
    dock.stop();
    assert_eq!(
        count(
            data.path(),
            "SELECT COUNT(*) FROM segments s JOIN runs r ON r.id = s.run_id WHERE r.name = 'run-d'"
        ),
        2
    );
}
