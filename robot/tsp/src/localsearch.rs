//! Direction-respecting local search for the upper bound: moves that never reverse a path, so
//! they are exact for asymmetric costs. The neighbourhood is the segment swap (reversal-free
//! 3-opt; Or-opt is the case of a short segment) restricted to candidate arcs; iterated local
//! search kicks the tour with a random reordering of three short segments, which a single
//! segment swap cannot undo.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::Matrix;

/// For each node, its most promising successors and predecessors.
pub struct Candidates {
    out: Vec<Vec<usize>>,
    inn: Vec<Vec<usize>>,
}

impl Candidates {
    /// The `k` best arcs out of and into every node under `key` (smaller is better); `key`
    /// returns `None` for arcs never worth using.
    pub fn new<K: PartialOrd + Copy>(
        n: usize,
        k: usize,
        key: impl Fn(usize, usize) -> Option<K>,
    ) -> Self {
        let pick = |mut v: Vec<(K, usize)>| -> Vec<usize> {
            v.sort_by(|a, b| {
                a.0.partial_cmp(&b.0)
                    .unwrap_or(std::cmp::Ordering::Equal)
                    .then(a.1.cmp(&b.1))
            });
            v.truncate(k);
            v.into_iter().map(|(_, j)| j).collect()
        };
        let out = (0..n)
            .map(|i| {
                pick(
                    (0..n)
                        .filter(|&j| j != i)
                        .filter_map(|j| key(i, j).map(|c| (c, j)))
                        .collect(),
                )
            })
            .collect();
        let inn = (0..n)
            .map(|j| {
                pick(
                    (0..n)
                        .filter(|&i| i != j)
                        .filter_map(|i| key(i, j).map(|c| (c, i)))
                        .collect(),
                )
            })
            .collect();
        Self { out, inn }
    }
}

/// A tour with node positions, for O(1) successor and order queries (shared with the
/// symmetric local search, which adds reversal).
pub(crate) struct Tour {
    pub(crate) order: Vec<usize>,
    pub(crate) pos: Vec<usize>,
}

impl Tour {
    pub(crate) fn new(order: Vec<usize>) -> Self {
        let mut pos = vec![0; order.len()];
        for (p, &x) in order.iter().enumerate() {
            pos[x] = p;
        }
        Self { order, pos }
    }

    pub(crate) fn n(&self) -> usize {
        self.order.len()
    }

    pub(crate) fn succ(&self, x: usize) -> usize {
        self.order[(self.pos[x] + 1) % self.n()]
    }

    pub(crate) fn pred(&self, x: usize) -> usize {
        self.order[(self.pos[x] + self.n() - 1) % self.n()]
    }

    /// Position of `x` counted from position `base`.
    fn rel(&self, base: usize, x: usize) -> usize {
        (self.pos[x] + self.n() - base) % self.n()
    }

    /// Rebuilds the tour from position `base` as the given relative ranges, in that order.
    fn rebuild(&mut self, base: usize, ranges: &[(usize, usize)], scratch: &mut Vec<usize>) {
        let n = self.n();
        scratch.clear();
        for &(from, to) in ranges {
            scratch.extend((from..=to).map(|r| self.order[(base + r) % n]));
        }
        std::mem::swap(&mut self.order, scratch);
        for (p, &x) in self.order.iter().enumerate() {
            self.pos[x] = p;
        }
    }
}

/// Improves `order` in place by iterated local search; returns its length. Deterministic for
/// a given `rng` state; stops after `kicks` kicks or at `deadline`.
pub fn improve(
    m: &Matrix,
    order: &mut Vec<usize>,
    cand: &Candidates,
    rng: &mut ChaCha8Rng,
    kicks: usize,
    deadline: std::time::Instant,
) -> i64 {
    let n = m.n();
    if n < 5 {
        return crate::tour_length(m, order);
    }
    let mut cur = Tour::new(std::mem::take(order));
    let mut scratch = Vec::with_capacity(n);
    let mut queue: Vec<usize> = (0..n).rev().collect();
    let mut queued = vec![true; n];
    descend(m, &mut cur, cand, &mut queue, &mut queued, &mut scratch);
    let mut cur_len = crate::tour_length(m, &cur.order);
    let mut best = cur.order.clone();
    let mut best_len = cur_len;
    let mut trial = Tour::new(cur.order.clone());
    let max_seg = (n / 4).clamp(1, 50);
    for it in 0..kicks {
        if it % 64 == 0 && std::time::Instant::now() >= deadline {
            break;
        }
        trial.order.clone_from(&cur.order);
        trial.pos.clone_from(&cur.pos);
        // A B C D E → A D C B E with short B, C, D starting at a random position.
        let base = rng.random_range(0..n);
        let lb = rng.random_range(1..=max_seg);
        let lc = rng.random_range(1..=max_seg);
        let ld = rng.random_range(1..=max_seg);
        let end = lb + lc + ld;
        if end >= n {
            continue;
        }
        let touched = [0, lb, lb + 1, lb + lc, lb + lc + 1, end, end + 1];
        trial.rebuild(
            base,
            &[
                (0, 0),
                (lb + lc + 1, end),
                (lb + 1, lb + lc),
                (1, lb),
                (end + 1, n - 1),
            ],
            &mut scratch,
        );
        for &r in &touched {
            let x = cur.order[(base + r) % n];
            if !queued[x] {
                queued[x] = true;
                queue.push(x);
            }
        }
        descend(m, &mut trial, cand, &mut queue, &mut queued, &mut scratch);
        let len = crate::tour_length(m, &trial.order);
        if len <= cur_len {
            std::mem::swap(&mut cur, &mut trial);
            cur_len = len;
            if len < best_len {
                best_len = len;
                best.clone_from(&cur.order);
            }
        }
    }
    *order = best;
    best_len
}

/// First-improvement descent over segment swaps from the queued nodes.
fn descend(
    m: &Matrix,
    t: &mut Tour,
    cand: &Candidates,
    queue: &mut Vec<usize>,
    queued: &mut [bool],
    scratch: &mut Vec<usize>,
) {
    let c = |i: usize, j: usize| m.cost(i, j);
    while let Some(a) = queue.pop() {
        queued[a] = false;
        let base = t.pos[a];
        let a1 = t.succ(a);
        let mut applied = None;
        'search: for &b1 in &cand.out[a] {
            if b1 == a1 {
                continue;
            }
            let rb1 = t.rel(base, b1);
            let b = t.pred(b1);
            let g1 = c(a, a1) + c(b, b1) - c(a, b1);
            if g1 <= 0 {
                continue;
            }
            for &cc in &cand.inn[a1] {
                let rc = t.rel(base, cc);
                if rc < rb1 {
                    continue;
                }
                let c1 = t.succ(cc);
                let gain = g1 + c(cc, c1) - c(cc, a1) - c(b, c1);
                if gain > 0 {
                    applied = Some((rb1, rc, [a, a1, b, b1, cc, c1]));
                    break 'search;
                }
            }
        }
        if let Some((rb1, rc, touched)) = applied {
            let n = t.n();
            let mut ranges = vec![(0, 0), (rb1, rc), (1, rb1 - 1)];
            if rc + 1 < n {
                ranges.push((rc + 1, n - 1));
            }
            t.rebuild(base, &ranges, scratch);
            for x in touched {
                if !queued[x] {
                    queued[x] = true;
                    queue.push(x);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn finds_the_hidden_cheap_tour() {
        // A random asymmetric matrix with one planted tour of cost 1 per arc.
        let n = 60;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut costs: Vec<i64> = (0..n * n).map(|_| rng.random_range(50..1000)).collect();
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            perm.swap(i, rng.random_range(0..=i));
        }
        for k in 0..n {
            costs[perm[k] * n + perm[(k + 1) % n]] = 1;
        }
        let m = Matrix::new(n, costs).unwrap();
        let cand = Candidates::new(n, 6, |i, j| Some(m.cost(i, j)));
        let mut order: Vec<usize> = (0..n).collect();
        let start = crate::tour_length(&m, &order);
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let len = improve(&m, &mut order, &cand, &mut rng, 3000, deadline);
        assert_eq!(len, crate::tour_length(&m, &order));
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..n).collect::<Vec<_>>());
        assert!(len < start);
        assert_eq!(len, n as i64, "planted optimum not found");
    }
}
