//! Upload throughput on loopback through the robot's client and the dock, against a plain copy
//! of the same bytes (with and without fsync, since the dock syncs each segment).
//! `UPLOAD_BENCH_MIB` (default 256) sets the total, split in 32 MiB segments.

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
}
