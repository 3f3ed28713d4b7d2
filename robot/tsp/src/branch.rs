//! Depth-first branch-and-bound over the Held–Karp bound. A node fixes arcs in or out by
//! editing the bound's cost matrix (with undo); reduced costs remove arcs that cannot be in a
//! tour better than the incumbent; branching splits on the out-arcs of a node the
//! 1-arborescence leaves with several: each child forces one of them, a last child forbids all.

use std::time::Instant;

use crate::heldkarp::{ceil_bound, tolerance, Bounder};
use crate::twins::twin_classes;
use crate::{tour_length, Matrix};

const NONE: usize = usize::MAX;

/// Subgradient effort per branch-and-bound node.
pub struct Effort {
    pub iters: usize,
    pub lambda: f64,
}

/// State of one search.
pub struct Search<'a> {
    m: &'a Matrix,
    pub hk: Bounder,
    pub best_len: i64,
    pub best_tour: Vec<usize>,
    deadline: Instant,
    effort: Effort,
    /// Smallest bound of a node left unexplored when the deadline cut the search.
    pub open_min: i64,
    pub timed_out: bool,
    pub nodes: u64,
    fsucc: Vec<usize>,
    fpred: Vec<usize>,
    rc: Vec<(u32, u32, f64)>,
    /// Class of nodes interchangeable by a cost-preserving swap.
    twin: Vec<usize>,
    /// Branching decisions, row-major: 1 = arc forced in, −1 = forbidden by a branch.
    decision: Vec<i8>,
}

impl<'a> Search<'a> {
    pub fn new(
        m: &'a Matrix,
        hk: Bounder,
        tour: Vec<usize>,
        deadline: Instant,
        effort: Effort,
    ) -> Self {
        let n = m.n();
        Self {
            m,
            hk,
            best_len: tour_length(m, &tour),
            best_tour: tour,
            deadline,
            effort,
            open_min: i64::MAX,
            timed_out: false,
            nodes: 0,
            fsucc: vec![NONE; n],
            fpred: vec![NONE; n],
            rc: Vec::new(),
            twin: twin_classes(m, false),
            decision: vec![0; n * n],
        }
    }

    /// Whether swapping twins `a` and `b` leaves every branching decision unchanged, so the
    /// current subproblem is symmetric under the swap.
    fn swappable(&self, a: usize, b: usize) -> bool {
        let n = self.hk.n();
        let d = |i: usize, j: usize| self.decision[i * n + j];
        self.twin[a] == self.twin[b]
            && d(a, b) == d(b, a)
            && (0..n)
                .filter(|&k| k != a && k != b)
                .all(|k| d(a, k) == d(b, k) && d(k, a) == d(k, b))
    }

    /// Forbids every arc whose reduced cost lifts the bound `value` past the incumbent.
    pub fn fix_by_reduced_costs(&mut self, value: f64) -> usize {
        let limit = self.best_len as f64 - 1.0 + tolerance(self.best_len as f64);
        let mut removed = 0;
        for &(i, j, r) in &self.rc {
            if value + r > limit {
                self.hk.forbid(i as usize, j as usize);
                removed += 1;
            }
        }
        removed
    }

    /// Explores the subtree of the current constraints, starting the ascent from `u`.
    pub fn explore(&mut self, u: &[f64], parent_bound: i64) {
        if self.timed_out || Instant::now() >= self.deadline {
            self.timed_out = true;
            self.open_min = self.open_min.min(parent_bound);
            return;
        }
        self.nodes += 1;
        if !self.hk.degrees_possible() {
            return;
        }
        let asc = self.hk.ascent(
            u,
            self.best_len,
            self.effort.iters,
            self.effort.lambda,
            self.deadline,
        );
        let Some(rel) = asc.best else { return };
        let bound = ceil_bound(asc.value).max(parent_bound);
        if bound >= self.best_len {
            return;
        }
        if rel.is_tour() {
            self.offer(rel.tour());
            return;
        }
        // Re-evaluate at the best multipliers so the duals match them.
        let Some(rel) = self.hk.evaluate(&asc.u) else {
            return;
        };
        let mark = self.hk.mark();
        self.hk.reduced_costs(&rel, &asc.u, &mut self.rc);
        self.fix_by_reduced_costs(asc.value);

        let n = self.hk.n();
        // Branch at a node with the fewest out-arcs above one: fewest children, and forcing one
        // of few arcs moves the arborescence most (5x fewer nodes than the busiest node).
        let mut i = NONE;
        for v in 0..n {
            if rel.outdeg[v] >= 2 && (i == NONE || rel.outdeg[v] < rel.outdeg[i]) {
                i = v;
            }
        }
        if i == NONE {
            self.hk.undo(mark);
            return;
        }
        let mut heads: Vec<usize> = (0..n)
            .filter(|&j| rel.parent[j] == i && self.hk.allowed(i, j))
            .collect();
        heads.sort_by_key(|&j| (self.m.cost(i, j), j));

        // One child per head up to symmetry; the last child also forbids the heads' twins,
        // whose tours are swaps of tours in the children that force a head.
        let mut reps: Vec<usize> = Vec::with_capacity(heads.len());
        for &j in &heads {
            if !reps.iter().any(|&r| self.swappable(r, j)) {
                reps.push(j);
            }
        }
        let mut banned = heads.clone();
        for &r in &reps {
            for t in 0..n {
                if t != r
                    && t != i
                    && self.hk.allowed(i, t)
                    && !banned.contains(&t)
                    && self.swappable(r, t)
                {
                    banned.push(t);
                }
            }
        }
        for &j in &reps {
            if self.timed_out {
                self.open_min = self.open_min.min(bound);
                break;
            }
            let m2 = self.hk.mark();
            self.include(i, j);
            self.decision[i * n + j] = 1;
            self.explore(&asc.u, bound);
            self.decision[i * n + j] = 0;
            self.exclude_fixed(i, j);
            self.hk.undo(m2);
        }
        let m2 = self.hk.mark();
        for &j in &banned {
            self.hk.forbid(i, j);
            self.decision[i * n + j] = -1;
        }
        self.explore(&asc.u, bound);
        for &j in &banned {
            self.decision[i * n + j] = 0;
        }
        self.hk.undo(m2);
        self.hk.undo(mark);
    }

    fn offer(&mut self, tour: Vec<usize>) {
        let len = tour_length(self.m, &tour);
        if len < self.best_len {
            self.best_len = len;
            self.best_tour = tour;
        }
    }

    /// Forces `i → j`: no other arc out of `i` or into `j`, and no arc closing the fixed
    /// path through it into a subtour.
    fn include(&mut self, i: usize, j: usize) {
        let n = self.hk.n();
        for k in 0..n {
            if k != j {
                self.hk.forbid(i, k);
            }
            if k != i {
                self.hk.forbid(k, j);
            }
        }
        self.fsucc[i] = j;
        self.fpred[j] = i;
        let (mut s, mut e, mut len) = (i, j, 2);
        while self.fpred[s] != NONE && s != j {
            s = self.fpred[s];
            len += 1;
        }
        while self.fsucc[e] != NONE && e != i {
            e = self.fsucc[e];
            len += 1;
        }
        if len < n {
            self.hk.forbid(e, s);
        }
    }

    fn exclude_fixed(&mut self, i: usize, j: usize) {
        self.fsucc[i] = NONE;
        self.fpred[j] = NONE;
    }
}
