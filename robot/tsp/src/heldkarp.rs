//! The Held–Karp bound for the ATSP: Lagrangian relaxation of the out-degree constraints over
//! 1-arborescences (a spanning arborescence rooted at node 0 plus one arc into 0), maximised
//! by subgradient ascent. Its optimum equals the subtour-elimination LP value, which does not
//! collapse on near-zero 2-cycles the way the assignment bound does.

use crate::arborescence::Workspace;

/// Margin below which two `f64` bounds are treated as equal when rounding to integers.
pub fn tolerance(scale: f64) -> f64 {
    1e-6 + 1e-10 * scale.abs()
}

/// Smallest integer ≥ the fractional bound `x`, allowing for rounding error.
pub fn ceil_bound(x: f64) -> i64 {
    (x - tolerance(x)).ceil() as i64
}

/// One evaluation of the relaxation at given multipliers.
pub struct Relaxed {
    pub value: f64,
    /// `parent[v]` for v ≠ 0; `parent[0]` is the tail of the arc into the root.
    pub parent: Vec<usize>,
    pub outdeg: Vec<u32>,
}

impl Relaxed {
    /// Whether the 1-arborescence is a Hamiltonian cycle (then it is an optimal tour of the
    /// subproblem).
    pub fn is_tour(&self) -> bool {
        self.outdeg.iter().all(|&d| d == 1)
    }

    /// The tour as a node order from 0 (only meaningful when `is_tour`).
    pub fn tour(&self) -> Vec<usize> {
        let n = self.parent.len();
        let mut succ = vec![0; n];
        for (v, &p) in self.parent.iter().enumerate() {
            succ[p] = v;
        }
        let mut order = Vec::with_capacity(n);
        let mut x = 0;
        for _ in 0..n {
            order.push(x);
            x = succ[x];
        }
        order
    }
}

/// Result of an ascent.
pub struct Ascent {
    /// Best bound seen (−∞ if the subproblem has no tour).
    pub value: f64,
    pub u: Vec<f64>,
    /// Relaxation at the best multipliers (`None` if infeasible).
    pub best: Option<Relaxed>,
}

/// The relaxation on a working cost matrix that branch-and-bound edits in place.
pub struct Bounder {
    n: usize,
    /// Head-major costs: `base[j * n + i]` is the cost of `i → j`; `INFINITY` = forbidden.
    pub base: Vec<f64>,
    work: Vec<f64>,
    ws: Workspace,
    /// Undo log of `base` edits.
    trail: Vec<(usize, f64)>,
}

impl Bounder {
    pub fn new(m: &crate::Matrix) -> Self {
        let n = m.n();
        let mut base = vec![f64::INFINITY; n * n];
        for j in 0..n {
            for i in 0..n {
                if i != j {
                    base[j * n + i] = m.cost(i, j) as f64;
                }
            }
        }
        Self {
            n,
            base,
            work: vec![0.0; n * n],
            ws: Workspace::default(),
            trail: Vec::new(),
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// Whether the arc `i → j` is still allowed.
    pub fn allowed(&self, i: usize, j: usize) -> bool {
        self.base[j * self.n + i].is_finite()
    }

    /// Forbids `i → j`, logging the change.
    pub fn forbid(&mut self, i: usize, j: usize) {
        let k = j * self.n + i;
        if self.base[k].is_finite() {
            self.trail.push((k, self.base[k]));
            self.base[k] = f64::INFINITY;
        }
    }

    /// Undo-log position to return to with [`Bounder::undo`].
    pub fn mark(&self) -> usize {
        self.trail.len()
    }

    pub fn undo(&mut self, mark: usize) {
        while self.trail.len() > mark {
            if let Some((k, v)) = self.trail.pop() {
                self.base[k] = v;
            }
        }
    }

    /// Every node still has an allowed arc out and in.
    pub fn degrees_possible(&self) -> bool {
        let n = self.n;
        (0..n).all(|j| self.base[j * n..(j + 1) * n].iter().any(|c| c.is_finite()))
            && (0..n).all(|i| (0..n).any(|j| self.base[j * n + i].is_finite()))
    }

    /// L(u) = min 1-arborescence under costs c_ij + u_i, minus Σu.
    pub fn evaluate(&mut self, u: &[f64]) -> Option<Relaxed> {
        let n = self.n;
        for j in 0..n {
            let (b, w) = (
                &self.base[j * n..(j + 1) * n],
                &mut self.work[j * n..(j + 1) * n],
            );
            for i in 0..n {
                w[i] = b[i] + u[i];
            }
        }
        let arb = self.ws.solve(n, 0, &self.work)?;
        let root_row = &self.work[0..n];
        let (mut best, mut arg) = (f64::INFINITY, usize::MAX);
        for (i, &c) in root_row.iter().enumerate().skip(1) {
            if c < best {
                best = c;
                arg = i;
            }
        }
        if arg == usize::MAX {
            return None;
        }
        let mut parent = self.ws.parent.clone();
        parent[0] = arg;
        let mut outdeg = vec![0u32; n];
        for &p in &parent {
            outdeg[p] += 1;
        }
        let value = arb + best - u.iter().sum::<f64>();
        Some(Relaxed {
            value,
            parent,
            outdeg,
        })
    }

    /// Reduced costs (head-major) of the last evaluation, arcs into the root included: a
    /// tour using `i → j` costs at least the bound plus `rc[j * n + i]`.
    pub fn reduced_costs(&self, last: &Relaxed, out: &mut Vec<f64>) {
        let n = self.n;
        self.ws.reduced_costs(&self.work, out);
        let best = self.work[last.parent[0]];
        for r in out[0..n].iter_mut() {
            *r -= best;
        }
    }

    /// Subgradient ascent from `u` toward target `ub` (Polyak steps, `lambda` halved when
    /// the bound stalls); stops early once the bound exceeds `ub - 1` (nothing better than
    /// `ub` is left) or the relaxation is a tour.
    pub fn ascent(
        &mut self,
        u: &[f64],
        ub: i64,
        iters: usize,
        mut lambda: f64,
        deadline: std::time::Instant,
    ) -> Ascent {
        let mut cur = u.to_vec();
        let mut best_u = cur.clone();
        let mut best_val = f64::NEG_INFINITY;
        let mut best: Option<Relaxed> = None;
        let mut stall = 0;
        let period = (iters / 10).clamp(4, 40);
        let target = ub as f64;
        for it in 0..iters {
            if it % 16 == 15 && std::time::Instant::now() >= deadline {
                break;
            }
            let Some(r) = self.evaluate(&cur) else {
                return Ascent {
                    value: f64::NEG_INFINITY,
                    u: cur,
                    best: None,
                };
            };
            let v = r.value;
            let tour = r.is_tour();
            let norm: f64 = r.outdeg.iter().map(|&d| (d as f64 - 1.0).powi(2)).sum();
            let step = if norm > 0.0 {
                lambda * (target - v).max(1.0) / norm
            } else {
                0.0
            };
            for (x, &d) in cur.iter_mut().zip(&r.outdeg) {
                *x += step * (d as f64 - 1.0);
            }
            if v > best_val + tolerance(v) || tour {
                best_val = best_val.max(v);
                best_u.clone_from(&cur);
                for (x, &d) in best_u.iter_mut().zip(&r.outdeg) {
                    *x -= step * (d as f64 - 1.0);
                }
                best = Some(r);
                stall = 0;
            } else {
                stall += 1;
                if stall >= period {
                    lambda *= 0.5;
                    stall = 0;
                }
            }
            if tour || best_val > target - 1.0 + tolerance(target) || lambda < 1e-3 {
                break;
            }
        }
        Ascent {
            value: best_val,
            u: best_u,
            best,
        }
    }
}
