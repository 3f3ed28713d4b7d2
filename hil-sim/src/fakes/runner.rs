//! Runs a fake device on its pseudo-terminal: feeds it the host's bytes, lets time pass, sends
//! its output through the fault injector, and unplugs/replugs it on schedule.

use super::faults::Faults;
use super::pty::{Pty, PtyError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the runner looks at the pty and the clock; bounds a fake's timing error.
const TICK: Duration = Duration::from_millis(2);
/// How long a write may wait for the host to read before output is dropped.
const WRITE_PATIENCE: Duration = Duration::from_millis(20);

/// The device-level fault decisions a fake takes while building a reply.
pub struct Injector {
    faults: Faults,
    rng: ChaCha8Rng,
}

impl Injector {
    pub fn new(faults: Faults, seed: u64) -> Self {
        Self {
            faults,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Whether the reply being built should carry a wrong sum or CRC.
    pub fn bad_checksum(&mut self) -> bool {
        self.faults.bad_checksum(&mut self.rng)
    }

    /// Whether the reply being built should carry a wrong echo line.
    pub fn wrong_echo(&mut self) -> bool {
        self.faults.wrong_echo(&mut self.rng)
    }

    pub fn rng(&mut self) -> &mut impl Rng {
        &mut self.rng
    }
}

/// A device the runner can drive: bytes in, bytes out, time passing.
pub trait FakeDevice: Send {
    /// Bytes from the host.
    fn receive(&mut self, data: &[u8], now: Instant, inj: &mut Injector, out: &mut Vec<u8>);
    /// Time passing with nothing received: streamed scans, the motor model.
    fn tick(&mut self, now: Instant, inj: &mut Injector, out: &mut Vec<u8>);
    /// The device was unplugged and is back: half-received input is gone.
    fn replugged(&mut self, now: Instant);
}

/// A fake running on its own thread; dropping the handle stops it and removes its link.
pub struct FakeHandle {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), PtyError>>>,
}

impl FakeHandle {
    /// Stops the fake and reports how its run ended.
    pub fn stop(mut self) -> Result<(), PtyError> {
        self.finish()
    }

    fn finish(&mut self) -> Result<(), PtyError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(PtyError::Io(nix::Error::EIO)),
            None => Ok(()),
        }
    }
}

impl Drop for FakeHandle {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// Starts `device` on a new pty linked at `link`; the link exists when this returns.
pub fn spawn<D: FakeDevice + 'static>(
    device: Arc<Mutex<D>>,
    link: &Path,
    faults: Faults,
    seed: u64,
) -> Result<FakeHandle, PtyError> {
    let pty = Pty::create(link)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let link = link.to_owned();
    let thread = std::thread::spawn(move || run(&device, pty, link, faults, seed, &flag));
    Ok(FakeHandle {
        stop,
        thread: Some(thread),
    })
}

/// Runs until `stop` is set, on `pty` (re-created at `link` after each vanishing).
pub fn run<D: FakeDevice>(
    device: &Mutex<D>,
    pty: Pty,
    link: PathBuf,
    faults: Faults,
    seed: u64,
    stop: &AtomicBool,
) -> Result<(), PtyError> {
    let start = Instant::now();
    let mut inj = Injector::new(faults.clone(), seed);
    let mut bytes_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut pty = Some(pty);
    let mut pending: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let elapsed = now - start;
        if faults.vanish.is_some_and(|w| w.active(elapsed)) {
            // Unplugged: closing both ends hangs up the client and removes the link.
            pty = None;
            pending.clear();
            std::thread::sleep(TICK);
            continue;
        }
        let p = match pty.as_ref() {
            Some(p) => p,
            None => {
                lock(device).replugged(now);
                pty.insert(Pty::create(&link)?)
            }
        };
        if faults.stall.is_some_and(|w| w.active(elapsed)) {
            std::thread::sleep(TICK);
            continue;
        }
        let n = p.read(&mut buf, TICK)?;
        let now = Instant::now();
        let mut out = Vec::new();
        {
            let mut d = lock(device);
            if n > 0 {
                d.receive(&buf[..n], now, &mut inj, &mut out);
            }
            d.tick(now, &mut inj, &mut out);
        }
        if !out.is_empty() {
            faults.mangle(&mut out, &mut bytes_rng);
            pending.push_back((now + faults.latency, out));
        }
        while pending.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((_, data)) = pending.pop_front() {
                p.write(&data, WRITE_PATIENCE)?;
            }
        }
    }
    Ok(())
}

/// A poisoned lock only means a test thread panicked while holding it; the state is still the
/// device's.
fn lock<D>(device: &Mutex<D>) -> MutexGuard<'_, D> {
    device
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}
