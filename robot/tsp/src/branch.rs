//! Depth-first branch-and-bound over the Held–Karp bound. A node fixes arcs in or out by
//! editing the bound's cost matrix (with undo); reduced costs remove arcs that cannot be in a
//! tour better than the incumbent; branching splits on the out-arcs of a node the
//! 1-arborescence leaves with several: each child forces one of them, a last child forbids all.

use std::time::Instant;

use crate::heldkarp::{ceil_bound, tolerance, Bounder};
use crate::twins::twin_classes;
use crate::{tour_length, Matrix};

const NONE: usize = usize::MAX;

/// A branching decision: force one arc in, or forbid arcs out of one node.
#[derive(Clone)]
enum Step {
    Include(usize, usize),
    Forbid(usize, Vec<usize>),
}

/// An open subproblem's bound, multipliers and children.
struct Expansion {
    u: Vec<f64>,
    bound: i64,
    steps: Vec<Step>,
    /// Undo mark of the reduced-cost fixing done while expanding.
    mark: usize,
}

/// Subgradient effort per branch-and-bound node.
#[derive(Clone)]
pub struct Effort {
    pub iters: usize,
    pub lambda: f64,
}

/// State of one search.
#[derive(Clone)]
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

    /// Evaluates the current subproblem: `None` if it is closed (pruned, solved by a tour,
    /// or out of time), else its bound, multipliers and the branching steps of its children.
    /// Reduced-cost fixing stays in force until `undo(mark)`.
    fn expand(&mut self, u: &[f64], parent_bound: i64) -> Option<Expansion> {
        if self.timed_out || Instant::now() >= self.deadline {
            self.timed_out = true;
            self.open_min = self.open_min.min(parent_bound);
            return None;
        }
        self.nodes += 1;
        if !self.hk.degrees_possible() {
            return None;
        }
        let asc = self.hk.ascent(
            u,
            self.best_len,
            self.effort.iters,
            self.effort.lambda,
            self.deadline,
        );
        let rel = asc.best?;
        let bound = ceil_bound(asc.value).max(parent_bound);
        if bound >= self.best_len {
            return None;
        }
        if rel.is_tour() {
            self.offer(rel.tour());
            return None;
        }
        // Re-evaluate at the best multipliers so the duals match them.
        let rel = self.hk.evaluate(&asc.u)?;
        let mark = self.hk.mark();
        self.hk.reduced_costs(&rel, &asc.u, &mut self.rc);
        self.fix_by_reduced_costs(asc.value);

        let n = self.hk.n();
        // Cheapest reduced cost of an arc out of each node that the arborescence does not
        // use: a lower estimate of what the last child (all used out-arcs forbidden) adds.
        let mut spare = vec![f64::INFINITY; n];
        for &(t, h, r) in &self.rc {
            let (t, h) = (t as usize, h as usize);
            if rel.parent[h] != t && self.hk.allowed(t, h) {
                spare[t] = spare[t].min(r);
            }
        }
        // Branch at a node with the fewest out-arcs above one: fewest children, and forcing one
        // of few arcs moves the arborescence most (5x fewer nodes than the busiest node). Among
        // those, the one whose last child gains most: it is pruned soonest (2.6x fewer nodes on
        // synthetic store contours, 1.7x on the real store's line instance).
        let mut i = NONE;
        for v in 0..n {
            if rel.outdeg[v] >= 2
                && (i == NONE
                    || rel.outdeg[v] < rel.outdeg[i]
                    || (rel.outdeg[v] == rel.outdeg[i] && spare[v] > spare[i]))
            {
                i = v;
            }
        }
        if i == NONE {
            self.hk.undo(mark);
            return None;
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
        let mut steps: Vec<Step> = reps.iter().map(|&j| Step::Include(i, j)).collect();
        steps.push(Step::Forbid(i, banned));
        Some(Expansion {
            u: asc.u,
            bound,
            steps,
            mark,
        })
    }

    fn apply(&mut self, step: &Step) -> usize {
        let n = self.hk.n();
        let mark = self.hk.mark();
        match step {
            Step::Include(i, j) => {
                self.include(*i, *j);
                self.decision[i * n + j] = 1;
            }
            Step::Forbid(i, js) => {
                for &j in js {
                    self.hk.forbid(*i, j);
                    self.decision[i * n + j] = -1;
                }
            }
        }
        mark
    }

    fn retract(&mut self, step: &Step, mark: usize) {
        let n = self.hk.n();
        match step {
            Step::Include(i, j) => {
                self.decision[i * n + j] = 0;
                self.exclude_fixed(*i, *j);
            }
            Step::Forbid(i, js) => {
                for &j in js {
                    self.decision[i * n + j] = 0;
                }
            }
        }
        self.hk.undo(mark);
    }

    /// Explores the subtree of the current constraints, starting the ascent from `u`.
    pub fn explore(&mut self, u: &[f64], parent_bound: i64) {
        let Some(x) = self.expand(u, parent_bound) else {
            return;
        };
        for step in &x.steps {
            if self.timed_out {
                self.open_min = self.open_min.min(x.bound);
                break;
            }
            let mark = self.apply(step);
            self.explore(&x.u, x.bound);
            self.retract(step, mark);
        }
        self.hk.undo(x.mark);
    }

    /// Like [`Search::explore`] on `threads` threads: the top of the tree is expanded here,
    /// best bound first, for a fixed number of subproblems; thread `t` then explores subproblems
    /// t, t + threads, … on its own copy, without sharing the incumbent, so every thread's
    /// search — and the tour kept, the first of the shortest by thread order — does not depend
    /// on timing.
    pub fn explore_parallel(&mut self, u: &[f64], parent_bound: i64, threads: usize) {
        // (steps from the root, multipliers, bound) of open subproblems.
        let mut frontier: Vec<(Vec<Step>, Vec<f64>, i64)> =
            vec![(Vec::new(), u.to_vec(), parent_bound)];
        let mut expanded = 0;
        while expanded < 64 && !frontier.is_empty() {
            // Lowest bound first (the earliest of equals): the open subproblems handed to the
            // threads then have higher bounds, which is the bound reported when the deadline
            // cuts the search (real store contour: 79290 instead of 76973 after 10 s).
            let mut k = 0;
            for (idx, item) in frontier.iter().enumerate() {
                if item.2 < frontier[k].2 {
                    k = idx;
                }
            }
            let (path, u, pb) = frontier.remove(k);
            expanded += 1;
            let marks: Vec<usize> = path.iter().map(|st| self.apply(st)).collect();
            if let Some(x) = self.expand(&u, pb) {
                for st in &x.steps {
                    let mut p = path.clone();
                    p.push(st.clone());
                    frontier.push((p, x.u.clone(), x.bound));
                }
                self.hk.undo(x.mark);
            }
            for (st, mark) in path.iter().zip(marks).rev() {
                self.retract(st, mark);
            }
            if self.timed_out {
                break;
            }
        }
        if frontier.is_empty() || self.timed_out {
            for (_, _, b) in &frontier {
                self.open_min = self.open_min.min(*b);
            }
            return;
        }
        let results: Vec<Search<'a>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let mut worker = self.clone();
                    let items: Vec<&(Vec<Step>, Vec<f64>, i64)> =
                        frontier.iter().skip(t).step_by(threads).collect();
                    std::thread::Builder::new()
                        .stack_size(256 << 20)
                        .spawn_scoped(scope, move || {
                            for (path, u, b) in items {
                                let marks: Vec<usize> =
                                    path.iter().map(|st| worker.apply(st)).collect();
                                worker.explore(u, *b);
                                for (st, mark) in path.iter().zip(marks).rev() {
                                    worker.retract(st, mark);
                                }
                            }
                            worker
                        })
                })
                .collect();
            handles
                .into_iter()
                .filter_map(|h| h.ok().and_then(|h| h.join().ok()))
                .collect()
        });
        if results.len() < threads {
            // A thread could not be started: fall back to searching here.
            for (path, u, b) in &frontier {
                let marks: Vec<usize> = path.iter().map(|st| self.apply(st)).collect();
                self.explore(u, *b);
                for (st, mark) in path.iter().zip(marks).rev() {
                    self.retract(st, mark);
                }
            }
            return;
        }
        for w in results {
            self.nodes += w.nodes;
            self.timed_out |= w.timed_out;
            self.open_min = self.open_min.min(w.open_min);
            if w.best_len < self.best_len {
                self.best_len = w.best_len;
                self.best_tour = w.best_tour;
            }
        }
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
