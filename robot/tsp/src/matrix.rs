//! The cost matrix every algorithm in this crate reads, and tour evaluation.

use crate::Error;

/// Largest magnitude accepted for a cost: leaves room for summing thousands of arcs in `i64`
/// and keeps costs exact in the `f64` arithmetic of the bounds (2^53 ≫ n · 2^40).
pub const MAX_ABS_COST: i64 = 1 << 40;

/// A dense asymmetric cost matrix; `cost(i, j)` is the cost of going from `i` to `j`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Matrix {
    n: usize,
    costs: Vec<i64>,
}

impl Matrix {
    /// Builds an `n`×`n` matrix from row-major costs; the diagonal is ignored (set to 0).
    pub fn new(n: usize, mut costs: Vec<i64>) -> Result<Self, Error> {
        if n == 0 {
            return Err(Error::Empty);
        }
        let want = n.checked_mul(n).ok_or(Error::TooLarge(n))?;
        if costs.len() != want {
            return Err(Error::SizeMismatch {
                n,
                expected: want,
                got: costs.len(),
            });
        }
        for i in 0..n {
            costs[i * n + i] = 0;
            for j in 0..n {
                let c = costs[i * n + j];
                if c.unsigned_abs() > MAX_ABS_COST.unsigned_abs() {
                    return Err(Error::CostOutOfRange { i, j, cost: c });
                }
            }
        }
        Ok(Self { n, costs })
    }

    /// Number of nodes.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Cost of the arc `i → j` (0 on the diagonal).
    #[inline]
    pub fn cost(&self, i: usize, j: usize) -> i64 {
        self.costs[i * self.n + j]
    }

    /// True when `cost(i, j) == cost(j, i)` for all pairs.
    pub fn is_symmetric(&self) -> bool {
        (0..self.n).all(|i| (0..i).all(|j| self.cost(i, j) == self.cost(j, i)))
    }
}

/// Length of the closed tour visiting `tour` in order and returning to its first node.
/// Saturates instead of overflowing.
pub fn tour_length(m: &Matrix, tour: &[usize]) -> i64 {
    let k = tour.len();
    if k < 2 {
        return 0;
    }
    (0..k).fold(0i64, |acc, p| {
        acc.saturating_add(m.cost(tour[p], tour[(p + 1) % k]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_shapes_and_costs() {
        assert!(matches!(Matrix::new(0, vec![]), Err(Error::Empty)));
        assert!(matches!(
            Matrix::new(2, vec![0, 1, 2]),
            Err(Error::SizeMismatch { .. })
        ));
        assert!(matches!(
            Matrix::new(2, vec![0, i64::MAX, 1, 0]),
            Err(Error::CostOutOfRange { i: 0, j: 1, .. })
        ));
        // A huge diagonal filler (as in TSPLIB files) is accepted and ignored.
        let m = Matrix::new(2, vec![i64::MAX, 3, 4, 9999]).unwrap();
        assert_eq!(m.cost(0, 0), 0);
        assert_eq!(m.cost(0, 1), 3);
    }

    #[test]
    fn tour_length_closes_the_tour() {
        let m = Matrix::new(3, vec![0, 1, 10, 100, 0, 2, 3, 1000, 0]).unwrap();
        assert_eq!(tour_length(&m, &[0, 1, 2]), 1 + 2 + 3);
        assert_eq!(tour_length(&m, &[0, 2, 1]), 10 + 1000 + 100);
        assert_eq!(tour_length(&m, &[1]), 0);
        assert!(!m.is_symmetric());
    }
}
