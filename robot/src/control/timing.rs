//! Cycle durations against the loop's deadline, kept in a fixed histogram so measuring a cycle
//! allocates nothing however long the run.

/// Histogram bin width and range: 10 µs bins up to 100 ms; longer cycles land in the last bin
/// (and `max` keeps the exact worst).
const BIN_NS: u64 = 10_000;
const BINS: usize = 10_000;

#[derive(Debug, Clone)]
pub struct LoopTiming {
    deadline_ns: u64,
    bins: Box<[u32]>,
    cycles: u64,
    misses: u64,
    max_ns: u64,
}

impl LoopTiming {
    pub fn new(deadline_ns: u64) -> Self {
        Self {
            deadline_ns,
            bins: vec![0; BINS].into_boxed_slice(),
            cycles: 0,
            misses: 0,
            max_ns: 0,
        }
    }

    /// Records one cycle; true when it missed the deadline.
    pub fn record(&mut self, duration_ns: u64) -> bool {
        let bin = ((duration_ns / BIN_NS) as usize).min(BINS - 1);
        self.bins[bin] += 1;
        self.cycles += 1;
        self.max_ns = self.max_ns.max(duration_ns);
        let missed = duration_ns > self.deadline_ns;
        self.misses += u64::from(missed);
        missed
    }

    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    pub fn misses(&self) -> u64 {
        self.misses
    }

    pub fn max_ms(&self) -> f64 {
        self.max_ns as f64 * 1e-6
    }

    /// The `q`-quantile (0..=1) in milliseconds, to the bin's upper edge (so never optimistic).
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.cycles == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.cycles as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                let edge = (i as u64 + 1) * BIN_NS;
                return edge.min(self.max_ns.max(BIN_NS)) as f64 * 1e-6;
            }
        }
        self.max_ms()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_misses() {
        let mut t = LoopTiming::new(25_000_000);
        for k in 1..=100u64 {
            assert!(!t.record(k * 100_000)); // 0.1 .. 10 ms
        }
        assert!(t.record(30_000_000));
        assert_eq!(t.cycles(), 101);
        assert_eq!(t.misses(), 1);
        assert!(
            (t.quantile_ms(0.5) - 5.1).abs() < 0.011,
            "{}",
            t.quantile_ms(0.5)
        );
        assert!((t.quantile_ms(0.99) - 10.0).abs() < 0.011);
        assert!((t.max_ms() - 30.0).abs() < 1e-9);
        assert_eq!(LoopTiming::new(1).quantile_ms(0.5), 0.0);
    }
}
