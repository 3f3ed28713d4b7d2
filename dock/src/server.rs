//! `dock serve`: the HTTP server and the worker pool over one data directory, with a graceful
//! shutdown that gives up after a deadline.

use std::future::{Future, IntoFuture};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::api::{self, AppState, Limits};
use crate::db::{Db, DbError};
use crate::jobs::{Pool, PoolConfig, Registry};

/// Errors of starting or running the server.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("data directory {0}: {1}")]
    DataDir(PathBuf, std::io::Error),
    #[error(transparent)]
    Db(#[from] DbError),
    #[error("server: {0}")]
    Io(#[from] std::io::Error),
}

/// Settings of a running dock.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub data_dir: PathBuf,
    pub limits: Limits,
    pub pool: PoolConfig,
    /// How long in-flight requests and jobs get to finish after the shutdown signal.
    pub shutdown_deadline: Duration,
}

impl ServeConfig {
    pub fn new(data_dir: &Path) -> Self {
        Self {
            data_dir: data_dir.to_path_buf(),
            limits: Limits::default(),
            pool: PoolConfig::default(),
            shutdown_deadline: Duration::from_secs(10),
        }
    }
}

/// The database file of a data directory.
pub fn db_path(data_dir: &Path) -> PathBuf {
    data_dir.join("dock.sqlite")
}

/// The job handlers of a processing dock: ingestion, recognition and the semantic map, the
/// last two sharing one cache of store profiles. `attempts` is the queue's attempt count for
/// the jobs they queue.
pub fn processing_registry(data_dir: &Path, attempts: u32) -> Registry {
    processing_registry_with(data_dir, attempts, semantic::ProjectionConfig::default())
}

/// [`processing_registry`] with recognition's detections placed by `projection`.
pub fn processing_registry_with(
    data_dir: &Path,
    attempts: u32,
    projection: semantic::ProjectionConfig,
) -> Registry {
    use crate::ingest::{ingest_segment, IngestConfig};
    use crate::jobs::{ingest, recognize, semantic};
    let profiles = Arc::new(crate::store::ProfileCache::default());
    let dir = data_dir.to_path_buf();
    let config = IngestConfig {
        recognize_attempts: attempts,
        ..IngestConfig::default()
    };
    Registry::new()
        .register(
            ingest::INGEST,
            ingest::handler(move |input| ingest_segment(input, &dir, &config)),
        )
        .register(
            recognize::RECOGNIZE,
            recognize::Recognizer {
                projection,
                ..recognize::Recognizer::new(profiles.clone(), attempts)
            },
        )
        .register(semantic::SEMANTIC, semantic::SemanticMapper::new(profiles))
}

/// Serves on `listener` and runs `registry`'s jobs until `shutdown` completes, then drains for at
/// most the configured deadline.
pub async fn serve(
    listener: tokio::net::TcpListener,
    config: ServeConfig,
    registry: Registry,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    std::fs::create_dir_all(&config.data_dir)
        .map_err(|e| ServeError::DataDir(config.data_dir.clone(), e))?;
    let db_file = db_path(&config.data_dir);
    let db = Db::open(&db_file)?;
    if registry.kinds().is_empty() {
        tracing::info!("no job handlers registered: queued jobs wait");
    }
    let pool = Pool::start(&db_file, &config.data_dir, registry, config.pool.clone())?;
    let state = Arc::new(AppState::new(
        db,
        config.data_dir.clone(),
        config.limits.clone(),
        config.pool.retry.max_attempts,
    ));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    });
    let mut graceful = stop_rx.clone();
    let server = axum::serve(listener, api::router(state))
        .with_graceful_shutdown(async move {
            let _ = graceful.wait_for(|stop| *stop).await;
        })
        .into_future();
    let mut deadline = stop_rx;
    let after_deadline = async move {
        let _ = deadline.wait_for(|stop| *stop).await;
        tokio::time::sleep(config.shutdown_deadline).await;
    };
    tokio::select! {
        result = server => result?,
        () = after_deadline => tracing::warn!("shutdown deadline passed: dropping open requests"),
    }
    let drained = tokio::task::spawn_blocking(move || pool.stop(config.shutdown_deadline))
        .await
        .unwrap_or(false);
    if !drained {
        tracing::warn!("workers still busy at the deadline: their jobs re-run after lease expiry");
    }
    Ok(())
}

/// Completes on ctrl-c or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}
