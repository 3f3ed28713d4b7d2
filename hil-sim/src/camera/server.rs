//! The simulator's end of the camera link: a Unix-socket server that renders a frame from the
//! world's true pose at each tick of the frame rate, stamps it with CLOCK_MONOTONIC at render
//! time (the robot's clock too), and streams it to the one connected robot. A robot that goes
//! away is waited for again; the server never blocks the simulation (it asks for the view
//! through a closure).

use super::render::{CameraView, SimCamera};
use robot::control::clock::{Clock, MonotonicClock};
use shared::camera_link::{encode, Message, CAMERA_LINK_VERSION};
use std::io::{ErrorKind, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest a frame may take to leave; a robot that reads slower than this is disconnected.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    pub path: PathBuf,
    pub rate_hz: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("frame rate {0} Hz is not within (0, 120]")]
    Rate(f64),
    #[error("cannot listen on {path}: {source}")]
    Bind {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A running server; dropping it without [`CameraServer::stop`] leaves the thread running.
pub struct CameraServer {
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    clients: Arc<AtomicU64>,
    handle: JoinHandle<()>,
    path: PathBuf,
}

impl CameraServer {
    /// Listens on `config.path` (replacing a stale socket file) and serves frames rendered by
    /// `camera` from `view()`.
    pub fn spawn(
        config: &ServerConfig,
        camera: SimCamera,
        mut view: impl FnMut() -> CameraView + Send + 'static,
    ) -> Result<Self, ServerError> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 120.0) {
            return Err(ServerError::Rate(config.rate_hz));
        }
        let bind = |source| ServerError::Bind {
            path: config.path.clone(),
            source,
        };
        if let Ok(meta) = std::fs::symlink_metadata(&config.path) {
            use std::os::unix::fs::FileTypeExt;
            if meta.file_type().is_socket() {
                std::fs::remove_file(&config.path).map_err(bind)?;
            }
        }
        let listener = UnixListener::bind(&config.path).map_err(bind)?;
        listener.set_nonblocking(true).map_err(bind)?;
        let stop = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let clients = Arc::new(AtomicU64::new(0));
        let (stop_t, sent_t, clients_t) =
            (Arc::clone(&stop), Arc::clone(&sent), Arc::clone(&clients));
        let period = Duration::from_secs_f64(1.0 / config.rate_hz);
        let rate_millihz = (config.rate_hz * 1000.0).round() as u32;
        let handle = std::thread::Builder::new()
            .name("camera-server".into())
            .spawn(move || {
                let clock = MonotonicClock;
                let mut seq = 0u64;
                while !stop_t.load(Ordering::Relaxed) {
                    let mut stream = match listener.accept() {
                        Ok((s, _)) => s,
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(10));
                            continue;
                        }
                        Err(_) => {
                            std::thread::sleep(Duration::from_millis(50));
                            continue;
                        }
                    };
                    clients_t.fetch_add(1, Ordering::Relaxed);
                    // A robot that stops reading is dropped rather than stalling the server
                    // (and its stop).
                    if stream.set_write_timeout(Some(WRITE_TIMEOUT)).is_err() {
                        continue;
                    }
                    let k = camera.calibration().intrinsics;
                    let hello = Message::Hello {
                        version: CAMERA_LINK_VERSION,
                        width: k.width,
                        height: k.height,
                        rate_millihz,
                    };
                    if send(&mut stream, &hello).is_err() {
                        continue;
                    }
                    let mut next = Instant::now();
                    while !stop_t.load(Ordering::Relaxed) {
                        let stamp_ns = clock.now_ns();
                        let v = view();
                        let Ok(frame) = camera.frame(&v, stamp_ns, seq) else {
                            break;
                        };
                        seq += 1;
                        if send(&mut stream, &Message::Frame(frame)).is_err() {
                            break;
                        }
                        sent_t.fetch_add(1, Ordering::Relaxed);
                        next += period;
                        let now = Instant::now();
                        if next > now {
                            std::thread::sleep(next - now);
                        } else {
                            // Rendering is slower than the rate: keep going without a backlog.
                            next = now;
                        }
                    }
                }
            })
            .map_err(bind)?;
        Ok(Self {
            stop,
            sent,
            clients,
            handle,
            path: config.path.clone(),
        })
    }

    pub fn frames_sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Robots that connected so far.
    pub fn connections(&self) -> u64 {
        self.clients.load(Ordering::Relaxed)
    }

    /// Stops serving (within one frame period) and removes the socket file.
    pub fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.handle.join();
        let _ = std::fs::remove_file(&self.path);
    }
}

fn send(stream: &mut UnixStream, msg: &Message) -> std::io::Result<()> {
    let mut out = Vec::new();
    encode(msg, &mut out).map_err(std::io::Error::other)?;
    stream.write_all(&out)
}
