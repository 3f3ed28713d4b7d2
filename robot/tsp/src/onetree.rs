//! Branch-and-bound for symmetric instances on the Held–Karp 1-tree bound (a spanning tree on
//! nodes 1..n plus two edges at node 0, degree constraints relaxed with node penalties). Same
//! value as the arborescence bound on a symmetric matrix — both are the subtour LP — but the
//! symmetric form explores a tour and its reverse once, and branches on edges in the manner
//! of Volgenant and Jonker: at a node of degree > 2 with free tree edges e1, e2, the children
//! are "without e1", "with e1, without e2" and "with both".

use std::time::Instant;

use crate::heldkarp::{ceil_bound, tolerance};
use crate::{tour_length, Matrix};

const NONE: usize = usize::MAX;
/// Forced edges are taken first by Prim's algorithm: their key is lowered by this much.
const FORCE: f64 = 1e15;

enum Change {
    Cost(usize, f64),
    Force(usize, usize),
}

struct Tree {
    value: f64,
    /// Tree edges: `par[v]` for v ≥ 2 in Prim order (v = `order[k]`, k ≥ 1), and node 0's two.
    par: Vec<usize>,
    order: Vec<usize>,
    zero: [usize; 2],
    deg: Vec<u32>,
}

impl Tree {
    fn is_tour(&self) -> bool {
        self.deg.iter().all(|&d| d == 2)
    }

    fn edges(&self) -> Vec<(usize, usize)> {
        let mut e: Vec<(usize, usize)> =
            self.order[1..].iter().map(|&v| (self.par[v], v)).collect();
        e.push((0, self.zero[0]));
        e.push((0, self.zero[1]));
        e
    }

    fn tour(&self) -> Vec<usize> {
        let n = self.deg.len();
        let mut adj = vec![Vec::with_capacity(2); n];
        for (a, b) in self.edges() {
            adj[a].push(b);
            adj[b].push(a);
        }
        let mut order = vec![0];
        let (mut prev, mut x) = (0, adj[0][0]);
        while x != 0 && order.len() < n {
            order.push(x);
            let next = if adj[x][0] == prev {
                adj[x][1]
            } else {
                adj[x][0]
            };
            prev = x;
            x = next;
        }
        order
    }
}

/// State of a symmetric search.
pub struct SymSearch<'a> {
    m: &'a Matrix,
    n: usize,
    /// Symmetric costs, `INFINITY` = forbidden.
    w: Vec<f64>,
    forced: Vec<bool>,
    fdeg: Vec<u32>,
    trail: Vec<Change>,
    pub best_len: i64,
    pub best_tour: Vec<usize>,
    deadline: Instant,
    pub timed_out: bool,
    pub open_min: i64,
    pub nodes: u64,
    iters: usize,
    /// Adjacency of the allowed edges when they are few enough for a heap-based Prim to beat
    /// the dense O(n²) one (rebuilt by `sync`); empty means dense.
    adj_start: Vec<usize>,
    adj: Vec<u32>,
}

/// Heap entry ordered by key, smallest first.
struct Item(f64, usize, usize);

impl PartialEq for Item {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o).is_eq()
    }
}
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

impl<'a> SymSearch<'a> {
    pub fn new(m: &'a Matrix, tour: Vec<usize>, deadline: Instant) -> Self {
        let n = m.n();
        let mut w = vec![f64::INFINITY; n * n];
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    w[i * n + j] = m.cost(i, j) as f64;
                }
            }
        }
        Self {
            m,
            n,
            w,
            forced: vec![false; n * n],
            fdeg: vec![0; n],
            trail: Vec::new(),
            best_len: tour_length(m, &tour),
            best_tour: tour,
            deadline,
            timed_out: false,
            open_min: i64::MAX,
            nodes: 0,
            iters: 40,
            adj_start: Vec::new(),
            adj: Vec::new(),
        }
    }

    /// Switches to adjacency lists once fewer than an eighth of the edges remain.
    fn sync(&mut self) {
        let n = self.n;
        let allowed = self.w.iter().filter(|c| c.is_finite()).count();
        self.adj_start.clear();
        self.adj.clear();
        if allowed * 8 >= n * n {
            return;
        }
        for i in 0..n {
            self.adj_start.push(self.adj.len());
            for j in 0..n {
                if self.w[i * n + j].is_finite() {
                    self.adj.push(j as u32);
                }
            }
        }
        self.adj_start.push(self.adj.len());
    }

    /// Prim's algorithm with a heap over the adjacency lists (nodes 1..n).
    fn sparse_tree(&self, pi: &[f64], par: &mut [usize], order: &mut Vec<usize>) -> Option<()> {
        let n = self.n;
        let mut done = vec![false; n];
        let mut heap = std::collections::BinaryHeap::new();
        heap.push(Item(f64::NEG_INFINITY, 1, NONE));
        while let Some(Item(_, v, from)) = heap.pop() {
            if done[v] {
                continue;
            }
            done[v] = true;
            par[v] = from;
            order.push(v);
            for &x in &self.adj[self.adj_start[v]..self.adj_start[v + 1]] {
                let x = x as usize;
                if x != 0 && !done[x] {
                    heap.push(Item(self.key(pi, v, x), x, v));
                }
            }
        }
        (order.len() == n - 1).then_some(())
    }

    fn forbid(&mut self, i: usize, j: usize) {
        let n = self.n;
        if self.w[i * n + j].is_finite() && !self.forced[i * n + j] {
            self.trail.push(Change::Cost(i * n + j, self.w[i * n + j]));
            self.w[i * n + j] = f64::INFINITY;
            self.w[j * n + i] = f64::INFINITY;
        }
    }

    fn undo(&mut self, mark: usize) {
        let n = self.n;
        while self.trail.len() > mark {
            match self.trail.pop() {
                Some(Change::Cost(k, v)) => {
                    self.w[k] = v;
                    self.w[(k % n) * n + k / n] = v;
                }
                Some(Change::Force(i, j)) => {
                    self.forced[i * n + j] = false;
                    self.forced[j * n + i] = false;
                    self.fdeg[i] -= 1;
                    self.fdeg[j] -= 1;
                }
                None => break,
            }
        }
    }

    /// Forces edge i–j, then forbids what it rules out: more edges at a node of forced degree
    /// 2, and the edge closing its forced path early.
    fn force(&mut self, i: usize, j: usize) {
        let n = self.n;
        self.forced[i * n + j] = true;
        self.forced[j * n + i] = true;
        self.fdeg[i] += 1;
        self.fdeg[j] += 1;
        self.trail.push(Change::Force(i, j));
        for v in [i, j] {
            if self.fdeg[v] == 2 {
                for k in 0..n {
                    if k != v {
                        self.forbid(v, k);
                    }
                }
            }
        }
        let (ei, li) = self.path_end(i, j);
        let (ej, lj) = self.path_end(j, i);
        if li + lj < n {
            self.forbid(ei, ej);
        }
    }

    /// Far end of the forced path leaving `from` away from `not`, and its node count.
    fn path_end(&self, from: usize, not: usize) -> (usize, usize) {
        let n = self.n;
        let (mut prev, mut x, mut count) = (not, from, 1);
        loop {
            let next = (0..n).find(|&k| k != prev && k != x && self.forced[x * n + k]);
            match next {
                Some(k) if k != from && count < n => {
                    prev = x;
                    x = k;
                    count += 1;
                }
                _ => return (x, count),
            }
        }
    }

    fn cost(&self, pi: &[f64], i: usize, j: usize) -> f64 {
        self.w[i * self.n + j] + pi[i] + pi[j]
    }

    fn key(&self, pi: &[f64], i: usize, j: usize) -> f64 {
        let c = self.cost(pi, i, j);
        if self.forced[i * self.n + j] {
            c - FORCE
        } else {
            c
        }
    }

    /// Minimum 1-tree under penalties `pi`, or `None` if the allowed edges admit none.
    fn one_tree(&self, pi: &[f64]) -> Option<Tree> {
        let n = self.n;
        let mut key = vec![f64::INFINITY; n];
        let mut par = vec![NONE; n];
        let mut done = vec![false; n];
        let mut order = Vec::with_capacity(n - 1);
        let mut value = 0.0;
        let mut deg = vec![0u32; n];
        key[1] = f64::NEG_INFINITY;
        let sparse = !self.adj_start.is_empty();
        if sparse {
            self.sparse_tree(pi, &mut par, &mut order)?;
            for &v in &order[1..] {
                value += self.cost(pi, par[v], v);
                deg[v] += 1;
                deg[par[v]] += 1;
            }
        }
        for _ in if sparse { n..n } else { 1..n } {
            let mut v = NONE;
            for x in 1..n {
                if !done[x] && (v == NONE || key[x] < key[v]) {
                    v = x;
                }
            }
            if v == NONE || key[v] == f64::INFINITY {
                return None;
            }
            done[v] = true;
            order.push(v);
            if par[v] != NONE {
                value += self.cost(pi, par[v], v);
                deg[v] += 1;
                deg[par[v]] += 1;
            }
            for x in 1..n {
                if !done[x] {
                    let k = self.key(pi, v, x);
                    if k < key[x] {
                        key[x] = k;
                        par[x] = v;
                    }
                }
            }
        }
        let mut zero = [NONE; 2];
        for slot in 0..2 {
            let mut best = f64::INFINITY;
            for x in 1..n {
                if x != zero[0] {
                    let k = self.key(pi, 0, x);
                    if k < best {
                        best = k;
                        zero[slot] = x;
                    }
                }
            }
            if zero[slot] == NONE {
                return None;
            }
            value += self.cost(pi, 0, zero[slot]);
            deg[0] += 1;
            deg[zero[slot]] += 1;
        }
        value -= 2.0 * pi.iter().sum::<f64>();
        Some(Tree {
            value,
            par,
            order,
            zero,
            deg,
        })
    }

    /// Subgradient ascent on the penalties; returns (best bound, its penalties, its tree).
    fn ascent(&self, pi: &[f64], iters: usize, mut lambda: f64) -> Option<(f64, Vec<f64>, Tree)> {
        let mut cur = pi.to_vec();
        let mut best: Option<(f64, Vec<f64>, Tree)> = None;
        let target = self.best_len as f64;
        let mut stall = 0;
        let period = (iters / 10).clamp(4, 40);
        for it in 0..iters {
            if it % 16 == 15 && Instant::now() >= self.deadline {
                break;
            }
            let t = self.one_tree(&cur)?;
            let v = t.value;
            let norm: f64 = t.deg.iter().map(|&d| (d as f64 - 2.0).powi(2)).sum();
            let tour = t.is_tour();
            let step = if norm > 0.0 {
                lambda * (target - v).max(1.0) / norm
            } else {
                0.0
            };
            let improved = best.as_ref().is_none_or(|b| v > b.0 + tolerance(v));
            let snapshot = if improved || tour {
                Some(cur.clone())
            } else {
                None
            };
            for (x, &d) in cur.iter_mut().zip(&t.deg) {
                *x += step * (d as f64 - 2.0);
            }
            if let Some(p) = snapshot {
                let keep = best.as_ref().map_or(v, |b| b.0.max(v));
                best = Some((keep, p, t));
                stall = 0;
                if tour {
                    break;
                }
            } else {
                stall += 1;
                if stall >= period {
                    lambda *= 0.5;
                    stall = 0;
                }
            }
            let bv = best.as_ref().map_or(f64::NEG_INFINITY, |b| b.0);
            if bv > target - 1.0 + tolerance(target) || lambda < 1e-3 {
                break;
            }
        }
        best
    }

    /// Root ascent: many iterations from zero penalties. Returns the bound and penalties.
    pub fn root(&mut self, iters: usize) -> Option<(f64, Vec<f64>)> {
        let pi = vec![0.0; self.n];
        self.sync();
        let (v, p, t) = self.ascent(&pi, iters, 2.0)?;
        if t.is_tour() {
            self.offer(t.tour());
        }
        Some((v, p))
    }

    fn offer(&mut self, tour: Vec<usize>) {
        let len = tour_length(self.m, &tour);
        if len < self.best_len {
            self.best_len = len;
            self.best_tour = tour;
        }
    }

    /// Forbids edges whose 1-tree marginal cost lifts the bound past the incumbent: a non-tree
    /// edge i–j (i, j ≠ 0) replaces the costliest free edge on the tree path between them.
    fn fix_by_marginals(&mut self, pi: &[f64], t: &Tree, value: f64) {
        let n = self.n;
        let limit = self.best_len as f64 - 1.0 + tolerance(self.best_len as f64);
        // maxe[v * n + u]: costliest free edge on the tree path u–v (over nodes 1..n).
        let mut maxe = vec![f64::NEG_INFINITY; n * n];
        for (k, &v) in t.order.iter().enumerate().skip(1) {
            let p = t.par[v];
            let e = if self.forced[p * n + v] {
                f64::NEG_INFINITY
            } else {
                self.cost(pi, p, v)
            };
            for &u in &t.order[..k] {
                let via = if u == p { e } else { maxe[p * n + u].max(e) };
                maxe[v * n + u] = via;
                maxe[u * n + v] = via;
            }
        }
        let second = self.cost(pi, 0, t.zero[1]);
        let mut kill = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if !self.w[i * n + j].is_finite() || self.forced[i * n + j] {
                    continue;
                }
                let c = self.cost(pi, i, j);
                let marginal = if i == 0 {
                    if j == t.zero[0] || j == t.zero[1] {
                        continue;
                    }
                    c - second
                } else {
                    c - maxe[j * n + i]
                };
                if value + marginal > limit {
                    kill.push((i, j));
                }
            }
        }
        for (i, j) in kill {
            self.forbid(i, j);
        }
    }

    /// Explores the subtree of the current constraints from penalties `pi`.
    pub fn explore(&mut self, pi: &[f64], parent_bound: i64) {
        if self.timed_out || Instant::now() >= self.deadline {
            self.timed_out = true;
            self.open_min = self.open_min.min(parent_bound);
            return;
        }
        self.nodes += 1;
        self.sync();
        let Some((value, pi, t)) = self.ascent(pi, self.iters, 2.0) else {
            return;
        };
        let bound = ceil_bound(value).max(parent_bound);
        if bound >= self.best_len {
            return;
        }
        if t.is_tour() {
            self.offer(t.tour());
            return;
        }
        let mark = self.trail.len();
        self.fix_by_marginals(&pi, &t, value);
        let n = self.n;
        // Costliest free tree edge at each node: the edge its first child excludes.
        let mut worst = vec![f64::INFINITY; n];
        for (a, b) in t.edges() {
            if self.w[a * n + b].is_finite() && !self.forced[a * n + b] {
                let c = self.cost(&pi, a, b);
                for v in [a, b] {
                    worst[v] = if worst[v].is_finite() {
                        worst[v].max(c)
                    } else {
                        c
                    };
                }
            }
        }
        // Node of smallest degree above 2, as in the asymmetric search; among those, the one
        // whose costliest free edge is cheapest (measured: 4x fewer nodes on kroA100, 3x on
        // eil51 than the lowest index).
        let mut i = NONE;
        for v in 0..n {
            if t.deg[v] > 2
                && (i == NONE
                    || t.deg[v] < t.deg[i]
                    || (t.deg[v] == t.deg[i] && worst[v] < worst[i]))
            {
                i = v;
            }
        }
        if i == NONE {
            self.undo(mark);
            return;
        }
        let mut free: Vec<usize> = t
            .edges()
            .into_iter()
            .filter_map(|(a, b)| {
                let other = if a == i {
                    b
                } else if b == i {
                    a
                } else {
                    return None;
                };
                let ok = self.w[i * n + other].is_finite() && !self.forced[i * n + other];
                ok.then_some(other)
            })
            .collect();
        // Costliest free edge first: excluding it moves the bound most.
        free.sort_by(|&a, &b| {
            self.cost(&pi, i, b)
                .partial_cmp(&self.cost(&pi, i, a))
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(a.cmp(&b))
        });
        if free.is_empty() {
            self.undo(mark);
            return;
        }
        let e1 = free[0];
        // Without e1.
        let m2 = self.trail.len();
        self.forbid(i, e1);
        self.explore(&pi, bound);
        self.undo(m2);
        if self.fdeg[i] == 0 && free.len() >= 2 {
            let e2 = free[1];
            // With e1, without e2.
            let m2 = self.trail.len();
            self.force(i, e1);
            self.forbid(i, e2);
            self.explore(&pi, bound);
            self.undo(m2);
            // With both.
            let m2 = self.trail.len();
            self.force(i, e1);
            if self.w[i * n + e2].is_finite() {
                self.force(i, e2);
                self.explore(&pi, bound);
            }
            self.undo(m2);
        } else {
            let m2 = self.trail.len();
            self.force(i, e1);
            self.explore(&pi, bound);
            self.undo(m2);
        }
        self.undo(mark);
    }
}
