//! Upload throughput on loopback through the robot's client and the dock, against a plain copy
//! of the same bytes (with and without fsync, since the dock syncs each segment).
//! `UPLOAD_BENCH_MIB` (default 256) sets the total, split in 32 MiB segments.
//! Then the ingestion rate: a segment of `INGEST_BENCH_FRAMES` (default 500) 200 KB camera
//! frames at 10 Hz with 40 Hz scans and poses, parsed, synced and written in frames per second.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use dock::jobs::Registry;
use dock::server::{self, ServeConfig};
use robot::upload::{Segment, Uploader, UploaderConfig};

const SEGMENT_MIB: usize = 32;

fn write_segments(dir: &Path, total_mib: usize) -> Vec<std::path::PathBuf> {
    let run = dir.join("bench-run");
    std::fs::create_dir_all(&run).expect("run dir");
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    (0..total_mib.div_ceil(SEGMENT_MIB))
        .map(|i| {
            let bytes: Vec<u8> = (0..SEGMENT_MIB << 20)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    (x >> 32) as u8
                })
                .collect();
            let p = run.join(format!("seg-{i:04}.rlog"));
            std::fs::write(&p, bytes).expect("segment");
            p
        })
        .collect()
}

/// A run-log segment of `frames` camera frames at 10 Hz, 40 Hz scans, 20 Hz poses.
fn run_segment(path: &Path, frames: u64) {
    use shared::runlog::*;
    const MS: u64 = 1_000_000;
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: 0,
        run_id: "bench-ingest".into(),
    })
    .expect("header");
    let end = frames * 100 * MS;
    let mut t = 0;
    let mut k = 0u64;
    let ranges: Vec<f32> = (0..1081).map(|i| 1.0 + i as f32 * 0.001).collect();
    while t <= end + 100 * MS {
        let mut recs = vec![Record::Scan(Scan {
            stamp_ns: t,
            seq: k,
            angle_min: -2.35,
            angle_increment: 0.004363,
            range_max: 30.0,
            ranges: Ranges::from_metres(&ranges),
        })];
        if k.is_multiple_of(2) {
            recs.push(Record::PoseEstimate(PoseEstimate {
                stamp_ns: t,
                pose: shared::geometry::Pose2 {
                    x: t as f64 * 1e-9 * 0.3,
                    y: 1.0,
                    theta: 0.0,
                },
                cov: [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]],
                filter_updated: true,
            }));
        }
        if k % 4 == 1 && k / 4 < frames {
            recs.push(Record::CameraFrame(CameraFrame {
                stamp_ns: t,
                seq: k / 4,
                width: 1280,
                height: 1024,
                jpeg: vec![(k % 251) as u8; 200_000],
            }));
        }
        for r in &recs {
            encode_frame(r, &mut bytes).expect("frame");
        }
        t += 25 * MS;
        k += 1;
    }
    std::fs::write(path, bytes).expect("segment");
}

fn ingest_rate(work: &Path) -> (u64, Duration) {
    let frames: u64 = std::env::var("INGEST_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(500);
    let data = work.join("ingest");
    std::fs::create_dir_all(&data).expect("dir");
    let path = data.join("segment.rlog");
    run_segment(&path, frames);
    let mut conn = dock::db::open(&server::db_path(&data)).expect("db");
    // A segment row for the frames to reference.
    conn.execute_batch(
        "INSERT INTO robots (id, name, token_sha256, created_ms) VALUES (1, 'b', x'00', 0);
         INSERT INTO runs (id, robot_id, name, created_ms) VALUES (1, 1, 'bench-ingest', 0);
         INSERT INTO uploads (id, robot_id, run_id, segment_name, client_name, size, sha256, created_ms)
             VALUES (1, 1, 1, 's', 's', 0, '', 0);
         INSERT INTO segments (id, upload_id, run_id, name, path, size, sha256, stored_ms)
             VALUES (1, 1, 1, 's', 'segment.rlog', 0, '', 0);",
    )
    .expect("rows");
    let input = dock::jobs::ingest::IngestInput {
        segment_id: 1,
        robot: "b".into(),
        run: "bench-ingest".into(),
        path,
        attempt: 1,
    };
    let t = Instant::now();
    let write = dock::ingest::ingest_segment(&input, &data, &dock::ingest::IngestConfig::default())
        .expect("ingest");
    let tx = conn.transaction().expect("tx");
    write(&tx).expect("rows");
    tx.commit().expect("commit");
    let took = t.elapsed();
    let stored: i64 = conn
        .query_row("SELECT COUNT(*) FROM frames WHERE flag = 'ok'", [], |r| {
            r.get(0)
        })
        .expect("count");
    assert_eq!(u64::try_from(stored).ok(), Some(frames));
    (frames, took)
}

fn main() {
    let total_mib: usize = std::env::var("UPLOAD_BENCH_MIB")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    let work = tempfile::tempdir().expect("tempdir");
    let logs = work.path().join("logs");
    let data = work.path().join("dock");
    let copies = work.path().join("copies");
    std::fs::create_dir_all(&copies).expect("copies dir");
    let paths = write_segments(&logs, total_mib);
    let bytes: u64 = paths
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .sum();
    let segments: Vec<Segment> = paths
        .iter()
        .map(|p| Segment::describe(p).expect("describe"))
        .collect();

    // Plain copies of the same files.
    let t = Instant::now();
    for p in &paths {
        std::fs::copy(p, copies.join(p.file_name().expect("name"))).expect("copy");
    }
    let copy = t.elapsed();
    let t = Instant::now();
    for p in &paths {
        let dst = copies.join(format!(
            "synced-{}",
            p.file_name().expect("name").to_string_lossy()
        ));
        std::fs::copy(p, &dst).expect("copy");
        std::fs::File::open(&dst)
            .and_then(|f| f.sync_all())
            .expect("sync");
    }
    let copy_sync = t.elapsed();

    std::fs::create_dir_all(&data).expect("data dir");
    let token = {
        let conn = dock::db::open(&server::db_path(&data)).expect("db");
        dock::auth::add_robot(&conn, "bench").expect("robot")
    };
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = ServeConfig::new(&data);
    let server = std::thread::spawn(move || {
        let rt = tokio::runtime::Runtime::new().expect("runtime");
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                .await
                .expect("bind");
            addr_tx
                .send(listener.local_addr().expect("addr"))
                .expect("send");
            server::serve(listener, config, Registry::new(), async {
                let _ = stop_rx.await;
            })
            .await
            .expect("serve");
        });
    });
    let addr = addr_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("server start");
    let mut uploader = Uploader::new(UploaderConfig::new(&format!("http://{addr}"), &token));
    let t = Instant::now();
    for s in &segments {
        let r = uploader.upload(s, &mut |_| {}).expect("upload");
        assert!(r.stored_durably && r.sha256 == s.sha256);
    }
    let upload = t.elapsed();
    let _ = stop.send(());
    let _ = server.join();

    let mib = bytes as f64 / f64::from(1 << 20);
    let rate = |d: Duration| mib / d.as_secs_f64();
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "upload bench: {mib:.0} MiB in {} segments of {SEGMENT_MIB} MiB, 1 MiB chunks",
        segments.len()
    );
    let _ = writeln!(
        out,
        "  plain copy          {:8.3} s  {:8.1} MiB/s",
        copy.as_secs_f64(),
        rate(copy)
    );
    let _ = writeln!(
        out,
        "  copy + fsync        {:8.3} s  {:8.1} MiB/s",
        copy_sync.as_secs_f64(),
        rate(copy_sync)
    );
    let _ = writeln!(
        out,
        "  upload (loopback)   {:8.3} s  {:8.1} MiB/s",
        upload.as_secs_f64(),
        rate(upload)
    );
    let _ = writeln!(
        out,
        "  ratio upload/copy = {:.2}, upload/(copy+fsync) = {:.2}",
        upload.as_secs_f64() / copy.as_secs_f64(),
        upload.as_secs_f64() / copy_sync.as_secs_f64()
    );
    let (frames, took) = ingest_rate(work.path());
    let _ = writeln!(
        out,
        "ingest bench: {frames} frames of 200 KB (+ 40 Hz scans, 20 Hz poses) in {:.3} s = {:.0} frames/s",
        took.as_secs_f64(),
        frames as f64 / took.as_secs_f64()
    );
}
