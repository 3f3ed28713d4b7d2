//! The loop's clock, injectable so simulation and replay run on their own time.

use std::time::Instant;

pub trait Clock {
    fn now_ns(&self) -> u64;
}

/// CLOCK_MONOTONIC: one clock for every process on the machine, so the simulator can pair the
/// robot's records with its ground truth.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The clock's reading at an `Instant` in the past (drivers stamp scans with `Instant`s).
    pub fn at(&self, t: Instant) -> u64 {
        let elapsed = u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.now_ns().saturating_sub(elapsed)
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
            Ok(ts) => (ts.tv_sec() as u64) * 1_000_000_000 + ts.tv_nsec() as u64,
            // CLOCK_MONOTONIC always exists on Linux; keep time moving if it ever fails.
            Err(_) => 0,
        }
    }
}
