//! Minimum-cost spanning arborescence (Chu–Liu/Edmonds): cycles are contracted one at a time
//! as a path of cheapest in-arcs runs into itself (Tarjan's order), so a contraction only
//! merges the in-arc lists of the cycle's members. The contraction also yields the LP duals,
//! which give each arc a reduced cost: a valid lower bound on the extra cost of forcing it in.
//! The Held–Karp bound for the ATSP minimises over these arborescences.
//!
//! The graph is given as in-arc lists (branch-and-bound removes most arcs), each arc's cost
//! raised by a penalty on its tail: the Lagrangian multipliers.

const NONE: usize = usize::MAX;

/// In-arc lists: the arcs into `v` are `tails[start[v]..start[v + 1]]` with `costs` alike.
#[derive(Default, Clone)]
pub struct Graph {
    pub start: Vec<usize>,
    pub tails: Vec<u32>,
    pub costs: Vec<f64>,
}

impl Graph {
    /// Builds the lists from a head-major dense matrix, `INFINITY` meaning no arc.
    pub fn load_dense(&mut self, n: usize, inc: &[f64]) {
        self.start.clear();
        self.tails.clear();
        self.costs.clear();
        for v in 0..n {
            self.start.push(self.tails.len());
            for (u, &c) in inc[v * n..(v + 1) * n].iter().enumerate() {
                if u != v && c.is_finite() {
                    self.tails.push(u as u32);
                    self.costs.push(c);
                }
            }
        }
        self.start.push(self.tails.len());
    }

    pub fn n(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// Arc indices into `v`.
    pub fn arcs_into(&self, v: usize) -> std::ops::Range<usize> {
        self.start[v]..self.start[v + 1]
    }
}

/// An arc of a contracted super node's list: index in the graph, original head, reduced cost.
#[derive(Clone, Copy)]
struct Entry {
    arc: u32,
    head: u32,
    cost: f64,
}

/// Reusable buffers; also holds the result and the duals of the last [`Workspace::solve`].
///
/// Super nodes: `0..n` are the original nodes, `n..` the contracted cycles in creation order
/// (a cycle's id is larger than its members').
#[derive(Default, Clone)]
pub struct Workspace {
    n: usize,
    /// `parent[v]`: tail of the arc into `v` of the last arborescence (`parent[root]` unused).
    pub parent: Vec<usize>,
    /// In-lists of contracted super nodes: `pool[lists[s - n].0..lists[s - n].1]`.
    pool: Vec<Entry>,
    lists: Vec<(usize, usize)>,
    /// Per super node: dual, cheapest in-arc (index in the graph, original head), enclosing
    /// cycle.
    y: Vec<f64>,
    tail: Vec<usize>,
    head: Vec<usize>,
    up: Vec<usize>,
    /// Union–find over super nodes (path halving): the root of `x` is the outermost super
    /// node currently holding it.
    uf: Vec<usize>,
    state: Vec<u8>,
    path: Vec<usize>,
    /// Scratch for merging lists: entry index per source super node, and the sources used.
    slot: Vec<usize>,
    pool_src: Vec<usize>,
    arc: Vec<(usize, usize)>,
    chain: Vec<(usize, f64)>,
    mark: Vec<usize>,
}

/// Root of `x` in the union–find `uf`, halving the path on the way.
fn find(uf: &mut [usize], mut x: usize) -> usize {
    while uf[x] != x {
        uf[x] = uf[uf[x]];
        x = uf[x];
    }
    x
}

const FRESH: u8 = 0;
const ON_PATH: u8 = 1;
const DONE: u8 = 2;

impl Workspace {
    /// Minimum arborescence rooted at `root` of `g` with arc costs `cost + pen[tail]`, or
    /// `None` when some node cannot be reached.
    pub fn solve(&mut self, g: &Graph, pen: &[f64], root: usize) -> Option<f64> {
        let n = g.n();
        self.n = n;
        self.parent.clear();
        self.parent.resize(n, root);
        self.pool.clear();
        self.lists.clear();
        for v in [&mut self.tail, &mut self.head, &mut self.up] {
            v.clear();
            v.resize(n, NONE);
        }
        self.y.clear();
        self.y.resize(n, 0.0);
        self.uf.clear();
        self.uf.extend(0..n);
        self.state.clear();
        self.state.resize(n, FRESH);
        self.state[root] = DONE;
        for first in 0..n {
            let top = find(&mut self.uf, first);
            if self.state[top] != FRESH {
                continue;
            }
            self.path.clear();
            let mut cur = top;
            loop {
                self.state[cur] = ON_PATH;
                self.path.push(cur);
                let (cost, k, h) = self.cheapest_in(cur, g, pen);
                if k == NONE {
                    return None;
                }
                self.y[cur] = cost;
                self.tail[cur] = k;
                self.head[cur] = h;
                let next = find(&mut self.uf, g.tails[k] as usize);
                match self.state[next] {
                    DONE => break,
                    ON_PATH => cur = self.contract(next, g, pen),
                    _ => cur = next,
                }
            }
            for &s in &self.path {
                self.state[s] = DONE;
            }
        }
        self.expand(g, root);
        let mut value = 0.0;
        for v in 0..n {
            if v != root {
                let k = self.arc[v].0;
                value += g.costs[k] + pen[g.tails[k] as usize];
            }
        }
        Some(value)
    }

    /// Cheapest arc into super node `s` from outside it: (reduced cost, arc index, head).
    fn cheapest_in(&mut self, s: usize, g: &Graph, pen: &[f64]) -> (f64, usize, usize) {
        let mut best = f64::INFINITY;
        let (mut arg, mut head) = (NONE, NONE);
        let uf = &mut self.uf;
        if s < self.n {
            for k in g.arcs_into(s) {
                let u = g.tails[k] as usize;
                let c = g.costs[k] + pen[u];
                if c < best && find(uf, u) != s {
                    best = c;
                    arg = k;
                }
            }
            head = s;
        } else {
            let (a, b) = self.lists[s - self.n];
            for e in &self.pool[a..b] {
                if e.cost < best && find(uf, g.tails[e.arc as usize] as usize) != s {
                    best = e.cost;
                    arg = e.arc as usize;
                    head = e.head as usize;
                }
            }
        }
        (best, arg, head)
    }

    /// Adds `e` from super node `src` to the list being built for `c`, or lowers the entry
    /// already there from `src`.
    fn keep(&mut self, c: usize, src: usize, e: Entry) {
        if src == c {
            return;
        }
        match self.slot[src] {
            NONE => {
                self.slot[src] = self.pool.len();
                self.pool_src.push(src);
                self.pool.push(e);
            }
            k => {
                if e.cost < self.pool[k].cost {
                    self.pool[k] = e;
                }
            }
        }
    }

    /// Merges the cycle `from → … → end of path` into a new super node and returns it.
    fn contract(&mut self, from: usize, g: &Graph, pen: &[f64]) -> usize {
        let n = self.n;
        let c = self.y.len();
        let pos = self.path.iter().rposition(|&s| s == from).unwrap_or(0);
        let members: Vec<usize> = self.path.drain(pos..).collect();
        self.uf.push(c);
        for &w in &members {
            self.up[w] = c;
            self.uf[w] = c;
        }
        // Keep only the cheapest arc from each outside super node: lists stay at most as long
        // as the number of super nodes instead of growing with every nesting level.
        let begin = self.pool.len();
        self.slot.resize(c + 1, NONE);
        for &w in &members {
            let yw = self.y[w];
            if w < n {
                for k in g.arcs_into(w) {
                    let u = g.tails[k] as usize;
                    let e = Entry {
                        arc: k as u32,
                        head: w as u32,
                        cost: g.costs[k] + pen[u] - yw,
                    };
                    let src = find(&mut self.uf, u);
                    self.keep(c, src, e);
                }
            } else {
                let (a, b) = self.lists[w - n];
                for k in a..b {
                    let e = self.pool[k];
                    let src = find(&mut self.uf, g.tails[e.arc as usize] as usize);
                    self.keep(
                        c,
                        src,
                        Entry {
                            cost: e.cost - yw,
                            ..e
                        },
                    );
                }
            }
        }
        for k in begin..self.pool.len() {
            let src = self.pool_src[k - begin];
            self.slot[src] = NONE;
        }
        self.pool_src.clear();
        self.lists.push((begin, self.pool.len()));
        self.y.push(0.0);
        self.tail.push(NONE);
        self.head.push(NONE);
        self.up.push(NONE);
        self.state.push(FRESH);
        c
    }

    /// Assigns each original node its in-arc: every super node starts with its own cheapest
    /// in-arc; going down from the outermost cycles, the member holding the head of the arc
    /// that enters a cycle takes that arc instead.
    fn expand(&mut self, g: &Graph, root: usize) {
        let total = self.y.len();
        self.arc.clear();
        self.arc
            .extend((0..total).map(|s| (self.tail[s], self.head[s])));
        for s in (self.n..total).rev() {
            let (t, h) = self.arc[s];
            let mut x = h;
            while self.up[x] != s {
                x = self.up[x];
            }
            self.arc[x] = (t, h);
        }
        for v in 0..self.n {
            if v != root {
                self.parent[v] = g.tails[self.arc[v].0] as usize;
            }
        }
    }

    /// Reduced costs of the arcs of `g` under the last `solve` (aligned with `g.costs`): the
    /// penalised cost minus the duals of the super nodes the arc enters.
    pub fn reduced_costs(&mut self, g: &Graph, pen: &[f64], out: &mut Vec<f64>) {
        let n = self.n;
        out.clear();
        out.resize(g.costs.len(), 0.0);
        self.mark.clear();
        self.mark.resize(self.y.len(), NONE);
        for v in 0..n {
            // v's ancestors, each with the sum of the duals from v up to it.
            self.chain.clear();
            let mut x = v;
            let mut acc = 0.0;
            while x != NONE {
                acc += self.y[x];
                self.chain.push((x, acc));
                self.mark[x] = v;
                x = self.up[x];
            }
            for k in g.arcs_into(v) {
                let u = g.tails[k] as usize;
                // Lowest common ancestor: the duals strictly below it on v's chain count.
                let mut a = u;
                while a != NONE && self.mark[a] != v {
                    a = self.up[a];
                }
                let below = if a == NONE {
                    acc
                } else {
                    let p = self.chain.iter().position(|&(s, _)| s == a).unwrap_or(0);
                    if p == 0 {
                        0.0
                    } else {
                        self.chain[p - 1].1
                    }
                };
                out[k] = g.costs[k] + pen[u] - below;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cheapest arborescence by enumerating every choice of parents.
    fn brute(n: usize, root: usize, inc: &[f64]) -> Option<f64> {
        let mut best: Option<f64> = None;
        let mut par = vec![0usize; n];
        let total = n.pow(n as u32);
        for code in 0..total {
            let mut c = code;
            for p in par.iter_mut() {
                *p = c % n;
                c /= n;
            }
            if (0..n).any(|v| v != root && par[v] == v) {
                continue;
            }
            let reaches = (0..n).all(|s| {
                let mut x = s;
                for _ in 0..n {
                    if x == root {
                        return true;
                    }
                    x = par[x];
                }
                x == root
            });
            if !reaches {
                continue;
            }
            let cost: f64 = (0..n)
                .filter(|&w| w != root)
                .map(|w| inc[w * n + par[w]])
                .sum();
            if cost.is_finite() && best.is_none_or(|b| cost < b) {
                best = Some(cost);
            }
        }
        best
    }

    #[test]
    fn matches_brute_force_with_valid_duals() {
        let mut state = 99u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) % 20
        };
        let mut ws = Workspace::default();
        let mut rc = Vec::new();
        for n in 2..=6 {
            for trial in 0..60 {
                let inc: Vec<f64> = (0..n * n)
                    .map(|_| {
                        let r = rnd();
                        if trial % 3 == 0 && r < 3 {
                            f64::INFINITY
                        } else {
                            (r % 7) as f64
                        }
                    })
                    .collect();
                let root = trial % n;
                let mut g = Graph::default();
                g.load_dense(n, &inc);
                let pen = vec![0.0; n];
                let got = ws.solve(&g, &pen, root);
                let want = brute(n, root, &inc);
                assert_eq!(got, want, "n={n} trial={trial}");
                let Some(best) = got else { continue };
                // The returned parents form an arborescence of that cost.
                let cost: f64 = (0..n)
                    .filter(|&v| v != root)
                    .map(|v| inc[v * n + ws.parent[v]])
                    .sum();
                assert_eq!(cost, best);
                ws.reduced_costs(&g, &pen, &mut rc);
                for v in 0..n {
                    if v == root {
                        continue;
                    }
                    for k in g.arcs_into(v) {
                        let u = g.tails[k] as usize;
                        assert!(rc[k] >= -1e-9, "negative reduced cost");
                        if ws.parent[v] == u {
                            assert!(rc[k].abs() < 1e-9, "tree arc not tight");
                        }
                        // Forcing u → v costs at least its reduced cost more.
                        let mut forced = inc.clone();
                        for w in 0..n {
                            if w != u {
                                forced[v * n + w] = f64::INFINITY;
                            }
                        }
                        if let Some(f) = brute(n, root, &forced) {
                            assert!(f + 1e-9 >= best + rc[k], "reduced cost too large");
                        }
                    }
                }
            }
        }
    }
}
