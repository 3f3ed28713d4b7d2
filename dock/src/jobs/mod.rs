//! The job queue in SQLite and the worker pool that drains it. Job kinds are handlers the caller
//! registers; the dock itself queues `ingest` jobs when a segment is stored.

pub mod ingest;
pub mod queue;
pub mod recognize;
pub mod semantic;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use rusqlite::Transaction;

use crate::db::{self, DbError};
pub use queue::{Claimed, RetryPolicy};

/// Writes a job's results in the transaction that completes it, so results exist exactly when
/// the job is `done`. Use unique keys or upserts: a job re-run after a crash writes again.
pub type ResultWriter = Box<dyn FnOnce(&Transaction<'_>) -> Result<(), DbError> + Send>;

/// What a handler sees of its job.
pub struct JobContext<'a> {
    pub data_dir: &'a Path,
    pub job_id: i64,
    pub attempt: u32,
    pub payload: &'a str,
}

/// The work of one job kind. It runs outside any transaction (it may be long: the lease is
/// extended meanwhile) and returns what to write on completion; an `Err` is a failed attempt.
pub trait JobHandler: Send + Sync {
    fn run(&self, ctx: &JobContext<'_>) -> Result<ResultWriter, String>;
}

impl<F> JobHandler for F
where
    F: Fn(&JobContext<'_>) -> Result<ResultWriter, String> + Send + Sync,
{
    fn run(&self, ctx: &JobContext<'_>) -> Result<ResultWriter, String> {
        self(ctx)
    }
}

/// The job kinds a pool runs; jobs of other kinds wait in the queue.
#[derive(Clone, Default)]
pub struct Registry {
    handlers: BTreeMap<String, Arc<dyn JobHandler>>,
}

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn register(mut self, kind: &str, handler: impl JobHandler + 'static) -> Self {
        self.handlers.insert(kind.to_string(), Arc::new(handler));
        self
    }

    pub fn kinds(&self) -> Vec<&str> {
        self.handlers.keys().map(String::as_str).collect()
    }

    fn get(&self, kind: &str) -> Option<&Arc<dyn JobHandler>> {
        self.handlers.get(kind)
    }
}

/// Worker pool settings.
#[derive(Debug, Clone)]
pub struct PoolConfig {
    pub workers: usize,
    /// Lease length; a heartbeat renews it every third of it.
    pub lease: Duration,
    /// How often an idle worker looks for work.
    pub poll: Duration,
    pub retry: RetryPolicy,
}

impl Default for PoolConfig {
    fn default() -> Self {
        Self {
            workers: 2,
            lease: Duration::from_secs(30),
            poll: Duration::from_millis(200),
            retry: RetryPolicy::default(),
        }
    }
}

/// Running workers; dropped without [`Pool::stop`] they are detached.
pub struct Pool {
    stop: Arc<AtomicBool>,
    done: mpsc::Receiver<()>,
    threads: Vec<JoinHandle<()>>,
}

impl Pool {
    /// Starts `config.workers` threads, each with its own connections to `db_path`.
    pub fn start(
        db_path: &Path,
        data_dir: &Path,
        registry: Registry,
        config: PoolConfig,
    ) -> Result<Pool, DbError> {
        let stop = Arc::new(AtomicBool::new(false));
        let (done_tx, done) = mpsc::channel();
        let instance = format!(
            "{}-{}",
            std::process::id(),
            crate::auth::random_hex(6).map_err(|e| DbError::Task(e.to_string()))?
        );
        let mut threads = Vec::new();
        for w in 0..config.workers.max(1) {
            let worker = Worker {
                conn: db::open(db_path)?,
                beat: db::open(db_path)?,
                data_dir: data_dir.to_path_buf(),
                registry: registry.clone(),
                config: config.clone(),
                name: format!("{instance}/{w}"),
                seq: AtomicU64::new(0),
            };
            let stop = stop.clone();
            let done_tx = done_tx.clone();
            let handle = std::thread::Builder::new()
                .name(format!("dock-worker-{w}"))
                .spawn(move || {
                    worker.run(&stop);
                    let _ = done_tx.send(());
                })
                .map_err(|e| DbError::Task(e.to_string()))?;
            threads.push(handle);
        }
        Ok(Pool {
            stop,
            done,
            threads,
        })
    }

    /// Asks the workers to stop after their current job and waits up to `deadline`; returns
    /// whether all stopped in time (the others' jobs are re-run once their lease expires).
    pub fn stop(self, deadline: Duration) -> bool {
        self.stop.store(true, Ordering::SeqCst);
        let end = std::time::Instant::now() + deadline;
        let mut stopped = 0;
        while stopped < self.threads.len() {
            let left = end.saturating_duration_since(std::time::Instant::now());
            if self.done.recv_timeout(left).is_err() {
                return false;
            }
            stopped += 1;
        }
        for t in self.threads {
            let _ = t.join();
        }
        true
    }
}

struct Worker {
    conn: rusqlite::Connection,
    beat: rusqlite::Connection,
    data_dir: PathBuf,
    registry: Registry,
    config: PoolConfig,
    name: String,
    seq: AtomicU64,
}

impl Worker {
    fn run(mut self, stop: &AtomicBool) {
        let kinds: Vec<String> = self
            .registry
            .kinds()
            .iter()
            .map(|k| k.to_string())
            .collect();
        let kinds: Vec<&str> = kinds.iter().map(String::as_str).collect();
        while !stop.load(Ordering::SeqCst) {
            match self.step(&kinds) {
                Ok(true) => {}
                Ok(false) => std::thread::sleep(self.config.poll),
                Err(e) => {
                    tracing::warn!(worker = %self.name, "job queue: {e}");
                    std::thread::sleep(self.config.poll);
                }
            }
        }
    }

    /// Claims and runs one job; false when there was none.
    fn step(&mut self, kinds: &[&str]) -> Result<bool, DbError> {
        let lease_ms = i64::try_from(self.config.lease.as_millis()).unwrap_or(i64::MAX);
        let holder = format!("{}#{}", self.name, self.seq.fetch_add(1, Ordering::Relaxed));
        let Some(job) = queue::claim(&mut self.conn, kinds, &holder, lease_ms, db::now_ms())?
        else {
            return Ok(false);
        };
        let Some(handler) = self.registry.get(&job.kind).cloned() else {
            return Ok(true);
        };
        let ctx = JobContext {
            data_dir: &self.data_dir,
            job_id: job.id,
            attempt: job.attempt,
            payload: &job.payload,
        };
        let (stop_beat, beat_rx) = mpsc::channel::<()>();
        let beat = &mut self.beat;
        let (job_id, holder_ref) = (job.id, &holder);
        let interval = self.config.lease / 3;
        let outcome = std::thread::scope(|s| {
            s.spawn(move || {
                while let Err(mpsc::RecvTimeoutError::Timeout) = beat_rx.recv_timeout(interval) {
                    match queue::heartbeat(beat, job_id, holder_ref, lease_ms, db::now_ms()) {
                        Ok(true) => {}
                        Ok(false) => break,
                        Err(e) => tracing::warn!("heartbeat of job {job_id}: {e}"),
                    }
                }
            });
            let outcome = handler.run(&ctx);
            let _ = stop_beat.send(());
            outcome
        });
        match outcome {
            Ok(write) => {
                let mut write = Some(write);
                let ok = queue::complete(&mut self.conn, job.id, &holder, db::now_ms(), |tx| {
                    write.take().map_or(Ok(()), |w| w(tx))
                })?;
                if !ok {
                    tracing::warn!(
                        "job {} finished after losing its lease: result dropped",
                        job.id
                    );
                }
            }
            Err(error) => {
                tracing::warn!(
                    "job {} ({}) attempt {} failed: {error}",
                    job.id,
                    job.kind,
                    job.attempt
                );
                queue::fail(
                    &self.conn,
                    job.id,
                    &holder,
                    &error,
                    &self.config.retry,
                    db::now_ms(),
                )?;
            }
        }
        Ok(true)
    }
}
