//! KLD-sampling's particle count (Fox 2003): enough particles that, with probability 1 − δ, the
//! Kullback-Leibler divergence between the sample-based and the true posterior stays below ε,
//! given how many histogram bins the posterior covers.

/// Histogram bin sizes: 0.5 m × 0.5 m × 10°, ROS amcl's, also the scale Fox reports good
/// results at.
const BIN_XY_M: f64 = 0.5;
const BIN_YAW_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Fox's bound for `k` occupied bins, error `err` and normal quantile `z`.
pub(crate) fn required_particles(k: usize, err: f64, z: f64) -> f64 {
    if k <= 1 {
        return 0.0;
    }
    let km1 = (k - 1) as f64;
    let b = 2.0 / (9.0 * km1);
    let t = 1.0 - b + b.sqrt() * z;
    km1 / (2.0 * err) * t * t * t
}

/// Counts distinct occupied bins with an open-addressing set sized once, cleared in O(1) by a
/// generation stamp: no allocation and no hashing library in the update.
#[derive(Debug, Clone)]
pub(crate) struct BinCounter {
    keys: Vec<u64>,
    stamps: Vec<u32>,
    generation: u32,
    mask: usize,
    count: usize,
}

impl BinCounter {
    /// A set for up to `capacity` distinct bins (kept at most half full).
    pub(crate) fn new(capacity: usize) -> Self {
        let size = (capacity.max(8) * 2).next_power_of_two();
        Self {
            keys: vec![0; size],
            stamps: vec![0; size],
            generation: 1,
            mask: size - 1,
            count: 0,
        }
    }

    pub(crate) fn clear(&mut self) {
        self.count = 0;
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamps.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
    }

    pub(crate) fn count(&self) -> usize {
        self.count
    }

    /// Adds the bin of a pose (map frame).
    pub(crate) fn insert(&mut self, x: f64, y: f64, yaw: f64) {
        let bx = floor_i32(x / BIN_XY_M);
        let by = floor_i32(y / BIN_XY_M);
        let ba = floor_i32(yaw / BIN_YAW_RAD);
        // 21 bits per axis (±500 km at 0.5 m): distinct bins get distinct keys.
        let field = |v: i32| u64::from(v as u32) & 0x1F_FFFF;
        let key = (field(bx) << 42) | (field(by) << 21) | field(ba);
        if self.count * 2 >= self.keys.len() {
            // Full (more bins than the set was sized for): the count is already past any bound
            // that matters, so further bins are not told apart.
            return;
        }
        // Fibonacci hashing spreads neighbouring bins over the table.
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & self.mask;
        loop {
            if self.stamps[i] != self.generation {
                self.stamps[i] = self.generation;
                self.keys[i] = key;
                self.count += 1;
                return;
            }
            if self.keys[i] == key {
                return;
            }
            i = (i + 1) & self.mask;
        }
    }
}

/// `v.floor() as i32` without the libm call `floor` is on baseline x86-64; the saturating cast
/// keeps absurd poses in some (edge) bin.
#[inline]
fn floor_i32(v: f64) -> i32 {
    let t = v as i32;
    if f64::from(t) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_grows_with_bins_and_confidence() {
        assert_eq!(required_particles(1, 0.05, 2.33), 0.0);
        let a = required_particles(10, 0.05, 2.33);
        assert!(a > required_particles(5, 0.05, 2.33));
        assert!(a > required_particles(10, 0.05, 0.99));
        assert!(a < required_particles(10, 0.01, 2.33));
        // Fox 2003: k − 1 over 2ε times the Wilson-Hilferty cube, here by hand for k = 10.
        let b: f64 = 2.0 / 81.0;
        let want = 9.0 / 0.1 * (1.0 - b + b.sqrt() * 2.33).powi(3);
        assert!((a - want).abs() < 1e-9);
    }

    #[test]
    fn floor_without_libm() {
        for v in [-2.5, -2.0, -0.1, 0.0, 0.3, 1.0, 7.9, -1e12, 1e12] {
            assert_eq!(floor_i32(v), (v.floor() as i32), "{v}");
        }
    }

    #[test]
    fn counts_distinct_bins() {
        let mut c = BinCounter::new(100);
        for i in 0..50 {
            c.insert(0.1 * f64::from(i % 10), 0.2, 0.01);
            c.insert(-3.0, -0.01, -3.1);
        }
        // x from 0 to 0.9: bins 0 and 1; plus the one at (-3, -0.01, -3.1).
        assert_eq!(c.count(), 3);
        c.clear();
        assert_eq!(c.count(), 0);
        c.insert(0.0, 0.0, 0.0);
        assert_eq!(c.count(), 1);
    }
}
