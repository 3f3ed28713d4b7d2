//! Worker pool with registered handlers, and `kill -9` of a dock during an upload and during a
//! job: after restart everything comes back exactly once.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use dock::jobs::{ingest, queue, JobContext, Pool, PoolConfig, Registry, ResultWriter};
use dock::server::db_path;
use robot::upload::Segment;

fn results_table(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let c = dock::db::open(&db_path(dir)).unwrap();
    c.execute_batch(
        "CREATE TABLE IF NOT EXISTS results (key TEXT PRIMARY KEY, value TEXT NOT NULL, writes INTEGER NOT NULL)",
    )
    .unwrap();
}

fn enqueue(dir: &Path, kind: &str, payloads: &[&str]) {
    let mut c = dock::db::open(&db_path(dir)).unwrap();
    let tx = c.transaction().unwrap();
    for p in payloads {
        queue::enqueue(&tx, kind, p, None, 3, dock::db::now_ms()).unwrap();
    }
    tx.commit().unwrap();
}

/// A handler whose result is an upsert keyed by its payload, so a re-run cannot duplicate it.
fn upsert(ctx: &JobContext<'_>) -> ResultWriter {
    let key = ctx.payload.to_string();
    let value = ctx.payload.to_uppercase();
    Box::new(move |tx| {
        tx.execute(
            "INSERT INTO results (key, value, writes) VALUES (?1, ?2, 1)
             ON CONFLICT (key) DO UPDATE SET value = excluded.value, writes = writes + 1",
            (key, value),
        )?;
        Ok(())
    })
}

fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + limit;
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn fast_pool(workers: usize, lease_ms: u64) -> PoolConfig {
    PoolConfig {
        workers,
        lease: Duration::from_millis(lease_ms),
        poll: Duration::from_millis(10),
        retry: queue::RetryPolicy {
            max_attempts: 3,
            base_delay_ms: 20,
            max_delay_ms: 100,
        },
    }
}

#[test]
fn registered_handlers_run_failures_retry_and_unknown_kinds_wait() {
    let dir = tempfile::tempdir().unwrap();
    results_table(dir.path());
    enqueue(dir.path(), "echo", &["a", "b", "c", "flaky"]);
    enqueue(dir.path(), "never", &["x"]);
    enqueue(dir.path(), "broken", &["y"]);
    let flaky_failures = Arc::new(AtomicU32::new(0));
    let f = flaky_failures.clone();
    let registry = Registry::new()
        .register("echo", move |ctx: &JobContext<'_>| {
            if ctx.payload == "flaky" && f.fetch_add(1, Ordering::SeqCst) == 0 {
                return Err("first attempt fails".to_string());
            }
            Ok(upsert(ctx))
        })
        .register(
            "broken",
            |_: &JobContext<'_>| -> Result<ResultWriter, String> { Err("always".into()) },
        );
    assert_eq!(registry.kinds(), ["broken", "echo"]);
    let pool = Pool::start(
        &db_path(dir.path()),
        dir.path(),
        registry,
        fast_pool(2, 2000),
    )
    .unwrap();
    wait_until("jobs to settle", Duration::from_secs(10), || {
        count(
            dir.path(),
            "SELECT COUNT(*) FROM jobs WHERE state IN ('done', 'dead')",
        ) == 5
    });
    assert!(pool.stop(Duration::from_secs(5)));
    assert_eq!(count(dir.path(), "SELECT COUNT(*) FROM results"), 4);
    assert_eq!(count(dir.path(), "SELECT MAX(writes) FROM results"), 1);
    assert_eq!(
        count(
            dir.path(),
            "SELECT attempts FROM jobs WHERE payload = 'flaky'"
        ),
        2
    );
    assert_eq!(
        count(
            dir.path(),
            "SELECT attempts FROM jobs WHERE kind = 'broken' AND state = 'dead'"
        ),
        3
    );
    assert_eq!(
        count(
            dir.path(),
            "SELECT attempts FROM jobs WHERE kind = 'never' AND state = 'pending'"
        ),
        0
    );
}

#[test]
fn the_ingest_kind_hands_its_function_the_stored_segment() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    results_table(data.path());
    let registry = Registry::new().register(
        ingest::INGEST,
        ingest::handler(|input: &ingest::IngestInput| {
            let bytes = std::fs::read(&input.path).map_err(|e| e.to_string())?;
            let key = format!("{}/{}/{}", input.robot, input.run, input.segment_id);
            let value = bytes.len().to_string();
            Ok(Box::new(move |tx: &rusqlite::Transaction<'_>| {
                tx.execute(
                    "INSERT INTO results (key, value, writes) VALUES (?1, ?2, 1)
                     ON CONFLICT (key) DO UPDATE SET writes = writes + 1",
                    (key, value),
                )?;
                Ok(())
            }) as ResultWriter)
        }),
    );
    let dock = TestDock::start(config(data.path()), registry);
    let path = write_segment(logs.path(), "run-9", "seg-0", 77_777, 9);
    let seg = Segment::describe(&path).unwrap();
    uploader(&dock.url(), &token, 32 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    wait_until("ingestion", Duration::from_secs(10), || {
        count(
            data.path(),
            "SELECT COUNT(*) FROM jobs WHERE state = 'done'",
        ) == 1
    });
    dock.stop();
    let c = dock::db::open(&db_path(data.path())).unwrap();
    let (key, value): (String, String) = c
        .query_row("SELECT key, value FROM results", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    assert_eq!(key, "r1/run-9/1");
    assert_eq!(value, "77777");
}

/// The child side of `a_worker_killed_mid_job_is_re_run_once_after_its_lease`: runs a pool whose
/// handler announces the job and then takes far longer than the test waits.
#[test]
#[ignore = "run by its parent test as a separate process"]
fn slow_worker_child() {
    let Ok(dir) = std::env::var("DOCK_TEST_CHILD_DIR") else {
        return;
    };
    let dir = std::path::PathBuf::from(dir);
    let marker = dir.join("started");
    let registry = Registry::new().register("echo", move |ctx: &JobContext<'_>| {
        std::fs::write(&marker, ctx.payload).map_err(|e| e.to_string())?;
        std::thread::sleep(Duration::from_secs(60));
        Ok(upsert(ctx))
    });
    let _pool = Pool::start(&db_path(&dir), &dir, registry, fast_pool(1, 600)).unwrap();
    std::thread::sleep(Duration::from_secs(60));
}

#[test]
fn a_worker_killed_mid_job_is_re_run_once_after_its_lease() {
    let dir = tempfile::tempdir().unwrap();
    results_table(dir.path());
    enqueue(dir.path(), "echo", &["first", "second"]);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "slow_worker_child", "--ignored", "--nocapture"])
        .env("DOCK_TEST_CHILD_DIR", dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let marker = dir.path().join("started");
    wait_until("the child to start a job", Duration::from_secs(15), || {
        marker.exists()
    });
    let killed = std::fs::read_to_string(&marker).unwrap();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert_eq!(
        count(
            dir.path(),
            "SELECT COUNT(*) FROM jobs WHERE state = 'running'"
        ),
        1
    );
    let registry = Registry::new().register("echo", |ctx: &JobContext<'_>| Ok(upsert(ctx)));
    let pool = Pool::start(
        &db_path(dir.path()),
        dir.path(),
        registry,
        fast_pool(1, 600),
    )
    .unwrap();
    wait_until("both jobs done", Duration::from_secs(10), || {
        count(dir.path(), "SELECT COUNT(*) FROM jobs WHERE state = 'done'") == 2
    });
    assert!(pool.stop(Duration::from_secs(5)));
    assert_eq!(count(dir.path(), "SELECT COUNT(*) FROM results"), 2);
    assert_eq!(count(dir.path(), "SELECT MAX(writes) FROM results"), 1);
    let c = dock::db::open(&db_path(dir.path())).unwrap();
    let attempts: i64 = c
        .query_row(
            "SELECT attempts FROM jobs WHERE payload = ?1",
            [&killed],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(attempts, 2, "the killed job ran again, once");
}

#[test]
fn a_dock_killed_mid_upload_resumes_and_records_the_segment_once() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let path = write_segment(logs.path(), "run-k", "seg-0", 4 << 20, 42);
    let seg = Segment::describe(&path).unwrap();
    let first = DockProcess::spawn(data.path(), &["--workers", "1"]);
    let mut cfg = robot::upload::UploaderConfig::new(&first.url(), &token);
    cfg.chunk_bytes = 256 << 10;
    cfg.retry.max_attempts = 1;
    let mut victim = Some(first);
    let result = robot::upload::Uploader::new(cfg).upload(&seg, &mut |p| {
        if p.offset >= 2 << 20 {
            if let Some(d) = victim.take() {
                d.kill9();
            }
        }
    });
    assert!(result.is_err(), "the dock died mid-upload");
    let held = count(data.path(), "SELECT offset FROM uploads");
    assert!((2 << 20..4 << 20).contains(&held), "held {held}");
    let second = DockProcess::spawn(data.path(), &["--workers", "1"]);
    let mut resumed_at = None;
    let receipt = uploader(&second.url(), &token, 256 << 10)
        .upload_and_remove(&seg, false, &mut |p| {
            resumed_at.get_or_insert(p.offset);
        })
        .unwrap();
    assert_eq!(resumed_at, Some(held as u64));
    assert_eq!(receipt.sha256, seg.sha256);
    // Killed again right after the receipt: the record is already durable.
    second.kill9();
    let third = DockProcess::spawn(data.path(), &[]);
    std::fs::write(
        &path,
        std::fs::read(data.path().join("segments/r1/run-k/seg-0.rlog")).unwrap(),
    )
    .unwrap();
    let again = uploader(&third.url(), &token, 256 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    assert_eq!(again, receipt);
    drop(third);
    assert_eq!(count(data.path(), "SELECT COUNT(*) FROM segments"), 1);
    assert_eq!(
        count(
            data.path(),
            "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest'"
        ),
        1
    );
}
