//! The demo's dock: `dock serve`'s server and job pool started in this process on a loopback
//! port, with the robot registered and the store's profile added before it opens.

use super::store::Store;
use super::{DemoConfig, ROBOT_NAME, STORE_NAME};
use anyhow::{Context, Result};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A dock serving on a thread of its own until [`Dock::stop`].
pub struct Dock {
    addr: SocketAddr,
    /// The demo robot's token; empty for a dock [`Dock::open`]ed again.
    pub token: String,
    pub data_dir: PathBuf,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<(), dock::server::ServeError>>>,
}

impl Dock {
    /// Registers the robot, adds the store profile and starts serving `cfg.dock_dir()`.
    pub fn start(cfg: &DemoConfig, store: &Store) -> Result<Self> {
        let data_dir = cfg.dock_dir();
        std::fs::create_dir_all(&data_dir)
            .with_context(|| format!("cannot create {}", data_dir.display()))?;
        let token = {
            let conn = dock::db::open(&dock::server::db_path(&data_dir))?;
            let token = dock::auth::add_robot(&conn, ROBOT_NAME)?;
            add_store_profile(&conn, &data_dir, STORE_NAME, store, cfg)?;
            token
        };
        let mut dock = Self::open(&data_dir, cfg.port)?;
        dock.token = token;
        println!("dock: {} (data {})", dock.url(), dock.data_dir.display());
        Ok(dock)
    }

    /// Serves an existing dock folder on loopback `port` (0: any free port), as
    /// `dock serve --data DIR` does: what a finished demo's `DIR/dock` shows again.
    pub fn open(data_dir: &Path, port: u16) -> Result<Self> {
        Self::open_with(data_dir, port, semantic::ProjectionConfig::default())
    }

    /// [`Dock::open`] with detections placed by `projection`.
    pub fn open_with(
        data_dir: &Path,
        port: u16,
        projection: semantic::ProjectionConfig,
    ) -> Result<Self> {
        let data_dir = data_dir.to_path_buf();
        let listener = std::net::TcpListener::bind(("127.0.0.1", port))
            .with_context(|| format!("cannot listen on 127.0.0.1:{port}"))?;
        listener
            .set_nonblocking(true)
            .context("cannot make the listener non-blocking")?;
        let addr = listener.local_addr()?;
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let serve_dir = data_dir.clone();
        let thread = std::thread::Builder::new()
            .name("dock".into())
            .spawn(move || serve(listener, &serve_dir, projection, stop_rx))
            .context("cannot start the dock's thread")?;
        let dock = Self {
            addr,
            token: String::new(),
            data_dir,
            stop: Some(stop_tx),
            thread: Some(thread),
        };
        dock.api()
            .wait_up(Duration::from_secs(10))
            .context("the dock did not come up")?;
        Ok(dock)
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub fn api(&self) -> Api {
        Api::new(&self.url())
    }

    /// Stops serving and waits for the pool to drain.
    pub fn stop(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => Ok(r?),
            Some(Err(_)) => anyhow::bail!("the dock's thread panicked"),
            None => Ok(()),
        }
    }
}

impl Drop for Dock {
    fn drop(&mut self) {
        // A demo that failed mid-way still closes its port and lets running jobs finish.
        let _ = self.shutdown();
    }
}

fn serve(
    listener: std::net::TcpListener,
    data_dir: &Path,
    projection: semantic::ProjectionConfig,
    stop: tokio::sync::oneshot::Receiver<()>,
) -> Result<(), dock::server::ServeError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        let config = dock::server::ServeConfig::new(data_dir);
        let shutdown = async {
            let _ = stop.await;
        };
        // The same job kinds `dock serve` runs: ingestion, recognition, the semantic map.
        let attempts = config.pool.retry.max_attempts;
        let registry = dock::server::processing_registry_with(data_dir, attempts, projection);
        dock::server::serve(listener, config, registry, shutdown).await
    })
}

/// The store profile, through the same code as `dock store add` (C1): the map, the plan's
/// `tour.json` and `sides.json`, the catalog and a library built from it, checked and copied
/// under `DATA/stores/STORE/`.
pub fn add_store_profile(
    conn: &rusqlite::Connection,
    data_dir: &Path,
    name: &str,
    store: &Store,
    cfg: &DemoConfig,
) -> Result<PathBuf> {
    let plan = cfg.plan_dir();
    let catalog = cfg.catalog_dir();
    let info = dock::store::add_store(
        conn,
        data_dir,
        name,
        &dock::store::StoreSource {
            map: &store.map,
            plan: &plan,
            catalog: &catalog,
            library: None,
        },
    )
    .with_context(|| format!("cannot add the store {name} to the dock"))?;
    println!("store {name}: {} products in {}", info.products, info.dir);
    Ok(data_dir.join(info.dir))
}

/// Blocks until Ctrl-C or SIGTERM.
pub fn wait_for_ctrl_c() -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(200));
    }
    Ok(())
}

/// The dock's JSON API as the demo reads it.
pub struct Api {
    agent: ureq::Agent,
    base: String,
}

impl Api {
    pub fn new(base: &str) -> Self {
        let agent = ureq::Agent::config_builder()
            .timeout_connect(Some(Duration::from_secs(5)))
            .timeout_global(Some(Duration::from_secs(60)))
            .build()
            .new_agent();
        Self {
            agent,
            base: base.trim_end_matches('/').to_string(),
        }
    }

    /// `GET path` (from `/api/...`) as JSON; an error status is an error naming the URL.
    pub fn get_json(&self, path: &str) -> Result<serde_json::Value> {
        let url = format!("{}{path}", self.base);
        let mut resp = self
            .agent
            .get(&url)
            .call()
            .with_context(|| format!("GET {url}"))?;
        let text = resp
            .body_mut()
            .read_to_string()
            .with_context(|| format!("GET {url}: cannot read the body"))?;
        serde_json::from_str(&text).with_context(|| format!("GET {url}: not JSON"))
    }

    /// `GET path` into `T`.
    pub fn get<T: serde::de::DeserializeOwned>(&self, path: &str) -> Result<T> {
        let v = self.get_json(path)?;
        serde_json::from_value(v).with_context(|| format!("GET {path}: unexpected JSON"))
    }

    fn wait_up(&self, limit: Duration) -> Result<()> {
        let deadline = std::time::Instant::now() + limit;
        loop {
            match self.get_json("/api/v1/robots") {
                Ok(_) => return Ok(()),
                Err(e) if std::time::Instant::now() > deadline => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }
}
