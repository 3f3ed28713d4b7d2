//! A dock on loopback for the tests: in-process (its own runtime thread) or the real binary.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dock::jobs::Registry;
use dock::server::{self, ServeConfig};

pub struct TestDock {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TestDock {
    pub fn start(config: ServeConfig, registry: Registry) -> TestDock {
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                addr_tx.send(listener.local_addr().unwrap()).unwrap();
                server::serve(listener, config, registry, async {
                    let _ = stop_rx.await;
                })
                .await
                .unwrap();
            });
        });
        let addr = addr_rx.recv_timeout(Duration::from_secs(10)).unwrap();
        TestDock {
            addr,
            stop: Some(stop),
            thread: Some(thread),
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for TestDock {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Fast settings for tests.
pub fn config(dir: &Path) -> ServeConfig {
    let mut c = ServeConfig::new(dir);
    c.pool.workers = 1;
    c.pool.poll = Duration::from_millis(20);
    c.shutdown_deadline = Duration::from_secs(2);
    c
}

/// Registers a robot in the data directory and returns its token.
pub fn add_robot(dir: &Path, name: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let conn = dock::db::open(&server::db_path(dir)).unwrap();
    dock::auth::add_robot(&conn, name).unwrap()
}

/// Writes a segment file `dir/run/seg.rlog` of `len` pseudo-random bytes.
pub fn write_segment(dir: &Path, run: &str, seg: &str, len: usize, seed: u64) -> PathBuf {
    let run_dir = dir.join(run);
    std::fs::create_dir_all(&run_dir).unwrap();
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let bytes: Vec<u8> = (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect();
    let path = run_dir.join(format!("{seg}.rlog"));
    std::fs::write(&path, bytes).unwrap();
    path
}

pub fn uploader(url: &str, token: &str, chunk: usize) -> robot::upload::Uploader {
    let mut c = robot::upload::UploaderConfig::new(url, token);
    c.chunk_bytes = chunk;
    c.retry = robot::upload::RetryPolicy {
        max_attempts: 30,
        initial: Duration::from_millis(5),
        max: Duration::from_millis(40),
    };
    c.read_timeout = Duration::from_secs(10);
    robot::upload::Uploader::new(c)
}

pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .new_agent()
}

pub fn count(dir: &Path, sql: &str) -> i64 {
    let conn = dock::db::open(&server::db_path(dir)).unwrap();
    conn.query_row(sql, [], |r| r.get(0)).unwrap()
}

/// A TCP proxy in front of the dock that cuts each connection after the next byte budget from
/// its list (client → dock bytes), then lets later connections through whole.
pub struct CuttingProxy {
    pub addr: SocketAddr,
    pub cuts: Arc<Mutex<Vec<usize>>>,
}

impl CuttingProxy {
    pub fn start(upstream: SocketAddr, cuts: Vec<usize>) -> CuttingProxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let cuts = Arc::new(Mutex::new(cuts.into_iter().rev().collect::<Vec<_>>()));
        let c = cuts.clone();
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { return };
                let budget = c.lock().unwrap().pop();
                std::thread::spawn(move || relay(client, upstream, budget));
            }
        });
        CuttingProxy { addr, cuts }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub fn cuts_left(&self) -> usize {
        self.cuts.lock().unwrap().len()
    }
}

fn relay(client: TcpStream, upstream: SocketAddr, budget: Option<usize>) {
    let Ok(server) = TcpStream::connect(upstream) else {
        return;
    };
    let (mut c_read, mut s_write) = (client.try_clone().unwrap(), server.try_clone().unwrap());
    let (mut s_read, mut c_write) = (server, client);
    let back = std::thread::spawn(move || {
        let _ = std::io::copy(&mut s_read, &mut c_write);
        let _ = c_write.shutdown(std::net::Shutdown::Both);
    });
    let mut left = budget.unwrap_or(usize::MAX);
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        let n = match c_read.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        let n = n.min(left);
        if s_write.write_all(&buf[..n]).is_err() {
            break;
        }
        left -= n;
        if left == 0 {
            break;
        }
    }
    let _ = s_write.shutdown(std::net::Shutdown::Both);
    let _ = c_read.shutdown(std::net::Shutdown::Both);
    let _ = back.join();
}

/// The real `dock serve` binary as a child, on a free port.
pub struct DockProcess {
    pub child: Child,
    pub addr: SocketAddr,
}

impl DockProcess {
    pub fn spawn(dir: &Path, extra: &[&str]) -> DockProcess {
        let mut child = Command::new(env!("CARGO_BIN_EXE_dock"))
            .args(["serve", "--data"])
            .arg(dir)
            .args(["--listen", "127.0.0.1:0"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .parse()
            .unwrap();
        DockProcess { child, addr }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// SIGKILL: no shutdown code runs.
    pub fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for DockProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
