//! Exponential backoff between attempts to reopen a lost device, so a missing device costs the
//! control loop little and a returning one is picked up within a second.

use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    delay: Duration,
    next_attempt: Option<Instant>,
}

impl Backoff {
    pub fn new(initial: Duration, max: Duration) -> Self {
        Self {
            initial,
            max,
            delay: initial,
            next_attempt: None,
        }
    }

    /// How long until the next attempt is due (zero when it is due now).
    pub fn wait(&self, now: Instant) -> Duration {
        self.next_attempt
            .map_or(Duration::ZERO, |t| t.saturating_duration_since(now))
    }

    /// Records a failed attempt and doubles the delay, up to the maximum.
    pub fn failed(&mut self, now: Instant) {
        self.next_attempt = Some(now + self.delay);
        self.delay = (self.delay * 2).min(self.max);
    }

    pub fn succeeded(&mut self) {
        self.delay = self.initial;
        self.next_attempt = None;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new(Duration::from_millis(50), Duration::from_secs(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_double_up_to_the_maximum_and_reset() {
        let mut b = Backoff::new(Duration::from_millis(10), Duration::from_millis(35));
        let t = Instant::now();
        assert_eq!(b.wait(t), Duration::ZERO);
        b.failed(t);
        assert_eq!(b.wait(t), Duration::from_millis(10));
        b.failed(t);
        assert_eq!(b.wait(t), Duration::from_millis(20));
        b.failed(t);
        b.failed(t);
        assert_eq!(b.wait(t), Duration::from_millis(35));
        assert_eq!(b.wait(t + Duration::from_secs(1)), Duration::ZERO);
        b.succeeded();
        assert_eq!(b.wait(t), Duration::ZERO);
        b.failed(t);
        assert_eq!(b.wait(t), Duration::from_millis(10));
    }
}
