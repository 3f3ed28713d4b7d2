//! The camera thread: captures at the configured rate and hands each frame to a sink, off the
//! control loop. Errors are counted and the thread goes on: a camera that fails must never stop
//! the robot. The run-log writer plugs in as the sink (a closure or [`channel_sink`]).

use super::{Camera, Frame};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureConfig {
    /// Frames per second handed on; a faster device is decimated by frame stamps.
    pub rate_hz: f64,
    /// Wait between reconnect attempts while the device is gone.
    pub retry: Duration,
}

impl CaptureConfig {
    /// How long the camera may stay silent before that is an error: three frame periods, and
    /// never under a second.
    pub fn silence(&self) -> Duration {
        let period = if self.rate_hz > 0.0 {
            3.0 / self.rate_hz
        } else {
            0.0
        };
        Duration::from_secs_f64(period.clamp(1.0, 3600.0))
    }
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            retry: Duration::from_millis(200),
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Frames handed to the sink.
    pub frames: u64,
    /// Frames read but not handed on (faster than the configured rate).
    pub decimated: u64,
    pub errors: u64,
    /// Reads that timed out while frames were still due; expected when the device's period is
    /// longer than its read timeout, so not errors until the camera stays silent.
    pub timeouts: u64,
    /// Errors that meant the device was gone (each followed by a reconnect wait).
    pub disconnects: u64,
    pub last_error: Option<String>,
    pub last_stamp_ns: Option<u64>,
}

pub struct CaptureThread {
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<CaptureStats>>,
    handle: JoinHandle<()>,
}

/// Starts capturing from `camera` into `sink` until [`CaptureThread::stop`].
pub fn spawn(
    mut camera: Box<dyn Camera>,
    config: CaptureConfig,
    mut sink: impl FnMut(Frame) + Send + 'static,
) -> std::io::Result<CaptureThread> {
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(Mutex::new(CaptureStats::default()));
    let (stop_t, stats_t) = (Arc::clone(&stop), Arc::clone(&stats));
    let handle = std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || {
            let mut rate = Decimator::new(config.rate_hz);
            let silence = config.silence();
            let mut heard = Instant::now();
            while !stop_t.load(Ordering::Relaxed) {
                match camera.next_frame() {
                    Err(e) if e.is_timeout() && heard.elapsed() < silence => {
                        if let Ok(mut s) = stats_t.lock() {
                            s.timeouts += 1;
                        }
                    }
                    Err(e) if e.is_timeout() => {
                        if let Ok(mut s) = stats_t.lock() {
                            s.errors += 1;
                            s.last_error = Some(format!(
                                "no frame for {:.1} s ({e})",
                                heard.elapsed().as_secs_f64()
                            ));
                        }
                        // One error per silent period.
                        heard = Instant::now();
                    }
                    Ok(frame) => {
                        heard = Instant::now();
                        let keep = rate.keep(frame.stamp_ns);
                        if let Ok(mut s) = stats_t.lock() {
                            s.last_stamp_ns = Some(frame.stamp_ns);
                            if keep {
                                s.frames += 1;
                            } else {
                                s.decimated += 1;
                            }
                        }
                        if keep {
                            sink(frame);
                        }
                    }
                    Err(e) => {
                        let gone = e.is_disconnect();
                        if let Ok(mut s) = stats_t.lock() {
                            s.errors += 1;
                            s.disconnects += u64::from(gone);
                            s.last_error = Some(e.to_string());
                        }
                        if gone {
                            sleep_unless_stopped(config.retry, &stop_t);
                        }
                    }
                }
            }
        })?;
    Ok(CaptureThread {
        stop,
        stats,
        handle,
    })
}

impl CaptureThread {
    pub fn stats(&self) -> CaptureStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Asks the thread to stop, waits for it (at most the device's read timeout) and returns
    /// the final counts.
    pub fn stop(self) -> CaptureStats {
        self.stop.store(true, Ordering::Relaxed);
        // A panicking sink ended the thread early; its counts so far still stand.
        let _ = self.handle.join();
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let step = Duration::from_millis(20);
    let mut left = d;
    while !left.is_zero() && !stop.load(Ordering::Relaxed) {
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
}

/// A sink into a bounded queue that never blocks the camera: a full queue drops the frame and
/// counts it in `dropped` (the run log drops camera frames first when storage is slow).
pub fn channel_sink(tx: SyncSender<Frame>, dropped: Arc<AtomicU64>) -> impl FnMut(Frame) + Send {
    move |frame| match tx.try_send(frame) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Keeps frames at most `rate_hz` apart by their stamps, with a tenth of a period's slack for
/// a device running at exactly the rate with jitter.
#[derive(Debug, Clone, Copy)]
struct Decimator {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl Decimator {
    fn new(rate_hz: f64) -> Self {
        let period_ns = if rate_hz.is_finite() && rate_hz > 0.0 {
            (1e9 / rate_hz) as u64
        } else {
            0
        };
        Self {
            period_ns,
            next_ns: None,
        }
    }

    fn keep(&mut self, stamp_ns: u64) -> bool {
        let slack = self.period_ns / 10;
        match self.next_ns {
            Some(next) if stamp_ns.saturating_add(slack) < next => false,
            Some(next) => {
                // Behind by more than a period (a gap): restart the schedule from this frame.
                let base = next.max(stamp_ns.saturating_sub(slack));
                self.next_ns = Some(base + self.period_ns);
                true
            }
            None => {
                self.next_ns = Some(stamp_ns + self.period_ns);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::sim::SimError;
    use crate::camera::CameraError;
    use std::sync::mpsc::sync_channel;

    #[test]
    fn decimation_keeps_the_rate_from_a_faster_source() {
        let mut d = Decimator::new(10.0);
        // A 30 Hz source with a little jitter for 3 s.
        let kept = (0..90u64)
            .map(|i| i * 33_333_333 + (i % 3) * 1_000_000)
            .filter(|t| d.keep(*t))
            .count();
        assert!((29..=31).contains(&kept), "{kept}");
        let mut same = Decimator::new(10.0);
        let all = (0..50u64)
            .map(|i| i * 100_000_000 + (i % 2) * 3_000_000)
            .filter(|t| same.keep(*t))
            .count();
        assert_eq!(all, 50);
    }

    /// A camera that fails in each way in turn, then delivers.
    struct Scripted {
        n: u64,
    }

    impl Camera for Scripted {
        fn next_frame(&mut self) -> Result<Frame, CameraError> {
            self.n += 1;
            std::thread::sleep(Duration::from_millis(2));
            match self.n % 4 {
                1 => Err(SimError::Disconnected { path: "s".into() }.into()),
                2 => Err(SimError::Timeout { path: "s".into() }.into()),
                _ => Ok(Frame {
                    stamp_ns: self.n * 200_000_000,
                    seq: self.n,
                    width: 1,
                    height: 1,
                    jpeg: vec![1],
                }),
            }
        }
    }

    #[test]
    fn errors_are_counted_and_capture_goes_on_into_a_bounded_queue() {
        let (tx, rx) = sync_channel(3);
        let dropped = Arc::new(AtomicU64::new(0));
        let cfg = CaptureConfig {
            rate_hz: 100.0,
            retry: Duration::from_millis(5),
        };
        let t = spawn(
            Box::new(Scripted { n: 0 }),
            cfg,
            channel_sink(tx, Arc::clone(&dropped)),
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(300));
        let stats = t.stop();
        let got: Vec<Frame> = rx.try_iter().collect();
        assert_eq!(got.len(), 3);
        assert!(stats.frames >= 5, "{stats:?}");
        assert_eq!(stats.frames, 3 + dropped.load(Ordering::Relaxed));
        // Timeouts between frames are not errors: only the disconnects are.
        assert!(stats.disconnects >= 2 && stats.errors == stats.disconnects);
        assert!(stats.timeouts >= 2, "{stats:?}");
        assert!(stats.last_error.is_some());
    }

    /// Never delivers: every read times out.
    struct Silent;

    impl Camera for Silent {
        fn next_frame(&mut self) -> Result<Frame, CameraError> {
            std::thread::sleep(Duration::from_millis(20));
            Err(SimError::Timeout { path: "s".into() }.into())
        }
    }

    #[test]
    fn a_camera_silent_past_three_periods_is_an_error_once_per_silence() {
        let cfg = CaptureConfig {
            rate_hz: 10.0,
            retry: Duration::from_millis(5),
        };
        assert_eq!(cfg.silence(), Duration::from_secs(1));
        assert_eq!(
            CaptureConfig {
                rate_hz: 0.5,
                ..cfg
            }
            .silence(),
            Duration::from_secs(6)
        );
        let t = spawn(Box::new(Silent), cfg, |_| {}).unwrap();
        std::thread::sleep(Duration::from_millis(2300));
        let stats = t.stop();
        assert_eq!(stats.errors, 2, "{stats:?}");
        assert!(stats.timeouts > 50, "{stats:?}");
        assert!(stats
            .last_error
            .is_some_and(|e| e.starts_with("no frame for 1.")));
    }
}
