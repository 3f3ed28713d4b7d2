//! The wall clock the day loop waits on, behind a trait so tests jump through days instantly.

use jiff::{SignedDuration, Timestamp};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// How often a wait looks at the stop flag and the clock (which NTP may step).
const POLL: Duration = Duration::from_millis(200);

pub trait WallClock: Sync {
    fn now(&self) -> Timestamp;
    /// Waits until `until`; `false` when `stop` was set first.
    fn sleep_until(&self, until: Timestamp, stop: &AtomicBool) -> bool;
}

/// The system clock, optionally shifted (`robot run --now`) to rehearse another day.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock {
    offset: SignedDuration,
}

impl SystemClock {
    /// A clock that reads `at` now and runs on from there.
    pub fn starting_at(at: Timestamp) -> Self {
        Self {
            offset: at.duration_since(Timestamp::now()),
        }
    }
}

impl WallClock for SystemClock {
    fn now(&self) -> Timestamp {
        Timestamp::now()
            .checked_add(self.offset)
            .unwrap_or(Timestamp::MAX)
    }

    fn sleep_until(&self, until: Timestamp, stop: &AtomicBool) -> bool {
        loop {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            let left = until.duration_since(self.now());
            if left <= SignedDuration::ZERO {
                return true;
            }
            let left = Duration::try_from(left).unwrap_or(POLL);
            std::thread::sleep(left.min(POLL));
        }
    }
}

/// A clock that only moves when slept on, or by [`TestClock::advance`].
#[derive(Debug)]
pub struct TestClock {
    now: Mutex<Timestamp>,
}

impl TestClock {
    pub fn new(at: Timestamp) -> Self {
        Self {
            now: Mutex::new(at),
        }
    }

    pub fn advance(&self, by: SignedDuration) {
        let mut now = self.now.lock().unwrap_or_else(|e| e.into_inner());
        *now = now.checked_add(by).unwrap_or(Timestamp::MAX);
    }
}

impl WallClock for TestClock {
    fn now(&self) -> Timestamp {
        *self.now.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn sleep_until(&self, until: Timestamp, stop: &AtomicBool) -> bool {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let mut now = self.now.lock().unwrap_or_else(|e| e.into_inner());
        *now = (*now).max(until);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_test_clock_jumps_forward_only_and_honours_stop() {
        let t0: Timestamp = "2026-12-14T05:00:00Z".parse().unwrap();
        let c = TestClock::new(t0);
        let stop = AtomicBool::new(false);
        assert!(c.sleep_until(
            t0.checked_add(SignedDuration::from_hours(2)).unwrap(),
            &stop
        ));
        assert_eq!(c.now(), "2026-12-14T07:00:00Z".parse().unwrap());
        assert!(c.sleep_until(t0, &stop));
        assert_eq!(c.now(), "2026-12-14T07:00:00Z".parse().unwrap());
        stop.store(true, Ordering::Relaxed);
        assert!(!c.sleep_until(Timestamp::MAX, &stop));
    }

    #[test]
    fn a_shifted_system_clock_reads_its_start_and_a_stop_ends_its_wait() {
        let at: Timestamp = "2030-01-01T00:00:00Z".parse().unwrap();
        let c = SystemClock::starting_at(at);
        let drift = c.now().duration_since(at).as_secs_f64();
        assert!((0.0..5.0).contains(&drift), "{drift}");
        let stop = AtomicBool::new(true);
        assert!(!c.sleep_until(Timestamp::MAX, &stop));
    }
}
