//! The assignment relaxation: every node gets one successor, subtours allowed. Exact in `i64`;
//! its duals give reduced costs that remove arcs which cannot be in a better tour, and its
//! cycles are the starting point of the patching heuristic.

use crate::Matrix;

/// An optimal assignment without self-loops, with its LP duals.
#[derive(Debug, Clone)]
pub struct Assignment {
    /// `succ[i]` is the node assigned after `i` (never `i` itself when n ≥ 2).
    pub succ: Vec<usize>,
    pub value: i64,
    /// Row duals `u` and column duals `v`: `cost(i,j) - u[i] - v[j] ≥ 0`, equality on `succ`.
    pub u: Vec<i64>,
    pub v: Vec<i64>,
}

impl Assignment {
    /// Reduced cost of the arc `i → j`.
    pub fn reduced(&self, m: &Matrix, i: usize, j: usize) -> i64 {
        m.cost(i, j) - self.u[i] - self.v[j]
    }
}

/// Solves the assignment problem by shortest augmenting paths (the Hungarian method in its
/// O(n³) form), with the diagonal forbidden. Needs n ≥ 2.
pub fn solve(m: &Matrix) -> Assignment {
    let n = m.n();
    // 1-based columns; column 0 is the virtual start of each augmenting path.
    let mut u = vec![0i64; n + 1];
    let mut v = vec![0i64; n + 1];
    let mut row_of = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    let mut minv = vec![i64::MAX; n + 1];
    let mut used = vec![false; n + 1];
    for row in 1..=n {
        row_of[0] = row;
        let mut col0 = 0usize;
        minv.iter_mut().for_each(|x| *x = i64::MAX);
        used.iter_mut().for_each(|x| *x = false);
        loop {
            used[col0] = true;
            let r = row_of[col0];
            let mut delta = i64::MAX;
            let mut next = 0usize;
            for col in 1..=n {
                if used[col] {
                    continue;
                }
                if col != r {
                    let cur = m.cost(r - 1, col - 1) - u[r] - v[col];
                    if cur < minv[col] {
                        minv[col] = cur;
                        way[col] = col0;
                    }
                }
                if minv[col] < delta {
                    delta = minv[col];
                    next = col;
                }
            }
            for col in 0..=n {
                if used[col] {
                    u[row_of[col]] += delta;
                    v[col] -= delta;
                } else if minv[col] != i64::MAX {
                    minv[col] -= delta;
                }
            }
            col0 = next;
            if row_of[col0] == 0 {
                break;
            }
        }
        loop {
            let prev = way[col0];
            row_of[col0] = row_of[prev];
            col0 = prev;
            if col0 == 0 {
                break;
            }
        }
    }
    let mut succ = vec![0usize; n];
    for col in 1..=n {
        succ[row_of[col] - 1] = col - 1;
    }
    let value = (0..n).map(|i| m.cost(i, succ[i])).sum();
    Assignment {
        succ,
        value,
        u: u[1..].to_vec(),
        v: v[1..].to_vec(),
    }
}

/// The cycles of a successor array, each listed from its smallest node.
pub fn cycles(succ: &[usize]) -> Vec<Vec<usize>> {
    let mut seen = vec![false; succ.len()];
    let mut out = Vec::new();
    for s in 0..succ.len() {
        if seen[s] {
            continue;
        }
        let mut c = Vec::new();
        let mut x = s;
        while !seen[x] {
            seen[x] = true;
            c.push(x);
            x = succ[x];
        }
        out.push(c);
    }
    out
}

/// Karp's patching: merges the assignment's cycles two at a time, always by the cheapest
/// exchange of one arc from each, into one tour (as a successor array).
pub fn patch(m: &Matrix, succ: &[usize]) -> Vec<usize> {
    let mut succ = succ.to_vec();
    let mut cyc = cycles(&succ);
    while cyc.len() > 1 {
        // Merge the largest cycle with the one it patches to most cheaply.
        cyc.sort_by_key(|c| std::cmp::Reverse(c.len()));
        let big = &cyc[0];
        let mut best = (i64::MAX, 1usize, 0usize, 0usize);
        for (k, other) in cyc.iter().enumerate().skip(1) {
            for &a in big {
                for &b in other {
                    let (sa, sb) = (succ[a], succ[b]);
                    let d = m
                        .cost(a, sb)
                        .saturating_add(m.cost(b, sa))
                        .saturating_sub(m.cost(a, sa))
                        .saturating_sub(m.cost(b, sb));
                    if d < best.0 {
                        best = (d, k, a, b);
                    }
                }
            }
        }
        let (_, k, a, b) = best;
        let (sa, sb) = (succ[a], succ[b]);
        succ[a] = sb;
        succ[b] = sa;
        let merged = cyc.swap_remove(k);
        cyc[0].extend(merged);
    }
    succ
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every assignment without fixed points, by enumerating permutations.
    fn brute(m: &Matrix) -> i64 {
        fn rec(m: &Matrix, i: usize, used: &mut Vec<bool>, acc: i64, best: &mut i64) {
            let n = m.n();
            if i == n {
                *best = (*best).min(acc);
                return;
            }
            for j in 0..n {
                if j != i && !used[j] {
                    used[j] = true;
                    rec(m, i + 1, used, acc + m.cost(i, j), best);
                    used[j] = false;
                }
            }
        }
        let mut best = i64::MAX;
        rec(m, 0, &mut vec![false; m.n()], 0, &mut best);
        best
    }

    #[test]
    fn matches_brute_force_and_duals_are_feasible() {
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) % 50
        };
        for n in 2..=7 {
            for _ in 0..20 {
                let costs: Vec<i64> = (0..n * n).map(|_| rnd() as i64 - 5).collect();
                let m = Matrix::new(n, costs).unwrap();
                let a = solve(&m);
                assert_eq!(a.value, brute(&m));
                assert_eq!(a.value, a.u.iter().sum::<i64>() + a.v.iter().sum::<i64>());
                for i in 0..n {
                    assert_ne!(a.succ[i], i);
                    assert_eq!(a.reduced(&m, i, a.succ[i]), 0);
                    for j in 0..n {
                        if i != j {
                            assert!(a.reduced(&m, i, j) >= 0);
                        }
                    }
                }
                let t = patch(&m, &a.succ);
                assert_eq!(cycles(&t).len(), 1);
            }
        }
    }
}
