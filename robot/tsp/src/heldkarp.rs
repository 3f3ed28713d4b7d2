//! The Held–Karp bound for the ATSP: Lagrangian relaxation of the out-degree constraints over
//! 1-arborescences (a spanning arborescence rooted at node 0 plus one arc into 0), maximised
//! by subgradient ascent. Its optimum equals the subtour-elimination LP value, which does not
//! collapse on near-zero 2-cycles the way the assignment bound does.

use crate::arborescence::{Graph, Workspace};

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
#[derive(Clone)]
pub struct Bounder {
    n: usize,
    /// Head-major costs: `base[j * n + i]` is the cost of `i → j`; `INFINITY` = forbidden.
    pub base: Vec<f64>,
    /// Sparse copy of the allowed arcs of `base`, rebuilt by [`Bounder::sync`].
    graph: Graph,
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
            graph: Graph::default(),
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

    /// Rebuilds the sparse graph after edits of `base`.
    pub fn sync(&mut self) {
        self.graph.load_dense(self.n, &self.base);
    }

    /// L(u) = min 1-arborescence under costs c_ij + u_i, minus Σu (on the graph of the last
    /// [`Bounder::sync`]).
    pub fn evaluate(&mut self, u: &[f64]) -> Option<Relaxed> {
        let n = self.n;
        let g = &self.graph;
        let arb = self.ws.solve(g, u, 0)?;
        let (mut best, mut arg) = (f64::INFINITY, usize::MAX);
        for k in g.arcs_into(0) {
            let t = g.tails[k] as usize;
            let c = g.costs[k] + u[t];
            if c < best {
                best = c;
                arg = t;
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

    /// Reduced costs of the last evaluation at multipliers `u`, as (tail, head, rc) for every
    /// arc of the graph, arcs into the root included: a tour using an arc costs at least the
    /// bound plus its reduced cost.
    pub fn reduced_costs(&mut self, last: &Relaxed, u: &[f64], out: &mut Vec<(u32, u32, f64)>) {
        let g = &self.graph;
        let mut rc = Vec::new();
        self.ws.reduced_costs(g, u, &mut rc);
        let root_in = self.base[last.parent[0]] + u[last.parent[0]];
        out.clear();
        for v in 0..self.n {
            for k in g.arcs_into(v) {
                let t = g.tails[k];
                let r = if v == 0 {
                    g.costs[k] + u[t as usize] - root_in
                } else {
                    rc[k]
                };
                out.push((t, v as u32, r));
            }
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
        self.sync();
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
