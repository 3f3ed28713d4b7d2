//! Mapping the sensor's 24-bit millisecond clock (it wraps every ~4.66 h) onto the host clock.

use std::time::{Duration, Instant};

/// The sensor clock's period.
pub const WRAP_MS: u32 = 1 << 24;

/// The signed difference `later − earlier` of two 24-bit timestamps.
pub fn delta_ms(earlier: u32, later: u32) -> i64 {
    let d = later.wrapping_sub(earlier) & (WRAP_MS - 1);
    if d >= WRAP_MS / 2 {
        i64::from(d) - i64::from(WRAP_MS)
    } else {
        i64::from(d)
    }
}

/// One TM1 round trip: host times around the request and the sensor's answer.
#[derive(Debug, Clone, Copy)]
pub struct ClockSample {
    pub sent: Instant,
    pub received: Instant,
    pub sensor_ms: u32,
}

/// A host instant paired with a sensor timestamp; moved forward with every conversion so the
/// 24-bit unwrapping stays well inside its ±2.3 h range.
#[derive(Debug, Clone, Copy)]
pub struct SensorClock {
    host: Instant,
    sensor_ms: u32,
}

impl SensorClock {
    /// From TM1 samples: the one with the shortest round trip has the smallest error; its
    /// sensor time is taken to sit at the middle of the round trip.
    pub fn from_samples(samples: &[ClockSample]) -> Option<Self> {
        let best = samples
            .iter()
            .min_by_key(|s| s.received.saturating_duration_since(s.sent))?;
        let rtt = best.received.saturating_duration_since(best.sent);
        Some(Self {
            host: best.sent + rtt / 2,
            sensor_ms: best.sensor_ms,
        })
    }

    /// Assumes the sensor's timestamp was taken at `host` (used until TM has run).
    pub fn assume(host: Instant, sensor_ms: u32) -> Self {
        Self { host, sensor_ms }
    }

    /// The host instant of a sensor timestamp, never later than `now` (a scan cannot be taken
    /// after it arrived; clock drift would otherwise put it there).
    pub fn to_host(&mut self, sensor_ms: u32, now: Instant) -> Instant {
        let d = delta_ms(self.sensor_ms, sensor_ms);
        let magnitude = Duration::from_millis(d.unsigned_abs());
        let t = if d >= 0 {
            self.host.checked_add(magnitude)
        } else {
            self.host.checked_sub(magnitude)
        }
        .unwrap_or(self.host)
        .min(now);
        self.host = t;
        self.sensor_ms = sensor_ms;
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deltas_across_the_wrap() {
        assert_eq!(delta_ms(WRAP_MS - 10, 15), 25);
        assert_eq!(delta_ms(15, WRAP_MS - 10), -25);
        assert_eq!(delta_ms(1000, 1025), 25);
    }

    #[test]
    fn best_sample_wins_and_conversion_unwraps() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let samples = [
            ClockSample {
                sent: t0,
                received: t0 + ms(30),
                sensor_ms: 999,
            },
            ClockSample {
                sent: t0 + ms(100),
                received: t0 + ms(104),
                sensor_ms: WRAP_MS - 100,
            },
        ];
        let mut clock = SensorClock::from_samples(&samples).unwrap();
        let now = t0 + ms(10_000);
        // 250 ms of sensor time later, across the wrap.
        let t = clock.to_host(150, now);
        assert_eq!(t, t0 + ms(102) + ms(250));
        // And onwards, many wraps of steps.
        let t2 = clock.to_host(175, now);
        assert_eq!(t2 - t, ms(25));
        // Never after `now`.
        assert_eq!(clock.to_host(5000, t2 + ms(1)), t2 + ms(1));
        assert!(SensorClock::from_samples(&[]).is_none());
    }
}
