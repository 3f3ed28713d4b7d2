//! Minimum-cost spanning arborescence (Chu–Liu/Edmonds) on a dense matrix in O(n²): cycles are
//! contracted one at a time as a path of cheapest in-arcs runs into itself (Tarjan's order),
//! so each contraction only merges the rows of the cycle's members. The contraction also yields
//! the LP duals, which give each arc a reduced cost: a valid lower bound on the extra cost of
//! forcing it in. The Held–Karp bound for the ATSP minimises over these arborescences.
//!
//! Matrices here are head-major: `inc[v * n + u]` is the cost of the arc `u → v`, so finding
//! the cheapest arc into a node reads contiguous memory. `f64::INFINITY` marks forbidden arcs.

const NONE: usize = usize::MAX;

/// Reusable buffers; also holds the result and the duals of the last [`Workspace::solve`].
///
/// Super nodes: `0..n` are the original nodes, `n..` the contracted cycles in creation order
/// (a cycle's id is larger than its members').
#[derive(Default)]
pub struct Workspace {
    n: usize,
    /// `parent[v]`: tail of the arc into `v` of the last arborescence (`parent[root]` unused).
    pub parent: Vec<usize>,
    /// In-rows of contracted super nodes (`rows[(s - n) * n + u]`, reduced costs from
    /// original tail `u`) and the original head each entry enters.
    rows: Vec<f64>,
    heads: Vec<u32>,
    /// Per super node: dual, cheapest in-arc (original tail and head), enclosing cycle.
    y: Vec<f64>,
    tail: Vec<usize>,
    head: Vec<usize>,
    up: Vec<usize>,
    /// Outermost super node currently holding each original node.
    top: Vec<usize>,
    state: Vec<u8>,
    path: Vec<usize>,
    arc: Vec<(usize, usize)>,
}

const FRESH: u8 = 0;
const ON_PATH: u8 = 1;
const DONE: u8 = 2;

impl Workspace {
    /// Minimum arborescence rooted at `root` of the `n`-node head-major matrix `inc`, or
    /// `None` when some node cannot be reached by finite arcs.
    pub fn solve(&mut self, n: usize, root: usize, inc: &[f64]) -> Option<f64> {
        self.n = n;
        self.parent.clear();
        self.parent.resize(n, root);
        self.rows.clear();
        self.heads.clear();
        for v in [&mut self.tail, &mut self.head, &mut self.up] {
            v.clear();
            v.resize(n, NONE);
        }
        self.y.clear();
        self.y.resize(n, 0.0);
        self.top.clear();
        self.top.extend(0..n);
        self.state.clear();
        self.state.resize(n, FRESH);
        self.state[root] = DONE;
        for start in 0..n {
            if self.state[self.top[start]] != FRESH {
                continue;
            }
            self.path.clear();
            let mut cur = self.top[start];
            loop {
                self.state[cur] = ON_PATH;
                self.path.push(cur);
                let (cost, u) = self.cheapest_in(cur, inc);
                if u == NONE {
                    return None;
                }
                self.y[cur] = cost;
                self.tail[cur] = u;
                self.head[cur] = self.head_of(cur, u);
                let next = self.top[u];
                match self.state[next] {
                    DONE => break,
                    ON_PATH => cur = self.contract(next, inc),
                    _ => cur = next,
                }
            }
            for &s in &self.path {
                self.state[s] = DONE;
            }
        }
        self.expand(root);
        let mut value = 0.0;
        for v in 0..n {
            if v != root {
                value += inc[v * n + self.parent[v]];
            }
        }
        Some(value)
    }

    fn row<'a>(&'a self, s: usize, inc: &'a [f64]) -> &'a [f64] {
        let n = self.n;
        if s < n {
            &inc[s * n..(s + 1) * n]
        } else {
            &self.rows[(s - n) * n..(s - n + 1) * n]
        }
    }

    fn head_of(&self, s: usize, u: usize) -> usize {
        if s < self.n {
            s
        } else {
            self.heads[(s - self.n) * self.n + u] as usize
        }
    }

    /// Cheapest arc into super node `s` from outside it: (reduced cost, original tail).
    fn cheapest_in(&self, s: usize, inc: &[f64]) -> (f64, usize) {
        let row = self.row(s, inc);
        let mut best = f64::INFINITY;
        let mut arg = NONE;
        for (u, &c) in row.iter().enumerate() {
            if c < best && self.top[u] != s {
                best = c;
                arg = u;
            }
        }
        (best, arg)
    }

    /// Merges the cycle `from → … → end of path` into a new super node and returns it.
    fn contract(&mut self, from: usize, inc: &[f64]) -> usize {
        let n = self.n;
        let c = self.y.len();
        let pos = self.path.iter().rposition(|&s| s == from).unwrap_or(0);
        let members: Vec<usize> = self.path.drain(pos..).collect();
        let mut row = vec![f64::INFINITY; n];
        let mut hd = vec![0u32; n];
        for &w in &members {
            let yw = self.y[w];
            let src = self.row(w, inc);
            for u in 0..n {
                let r = src[u] - yw;
                if r < row[u] {
                    row[u] = r;
                    hd[u] = self.head_of(w, u) as u32;
                }
            }
            self.up[w] = c;
        }
        self.rows.extend_from_slice(&row);
        self.heads.extend_from_slice(&hd);
        self.y.push(0.0);
        self.tail.push(NONE);
        self.head.push(NONE);
        self.up.push(NONE);
        self.state.push(FRESH);
        for t in self.top.iter_mut() {
            if self.up[*t] == c {
                *t = c;
            }
        }
        c
    }

    /// Assigns each original node its in-arc: every super node starts with its own cheapest
    /// in-arc; going down from the outermost cycles, the member holding the head of the arc
    /// that enters a cycle takes that arc instead.
    fn expand(&mut self, root: usize) {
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
                self.parent[v] = self.arc[v].0;
            }
        }
    }

    /// Reduced costs of every arc of the matrix of the last `solve` (head-major, like the
    /// input): the input cost minus the duals of the super nodes the arc enters.
    pub fn reduced_costs(&self, inc: &[f64], out: &mut Vec<f64>) {
        let n = self.n;
        out.clear();
        out.extend_from_slice(&inc[..n * n]);
        // Ancestor chains: for each head v, walk up while the super node does not hold u.
        let mut mark = vec![NONE; self.y.len()];
        for v in 0..n {
            // Mark every ancestor of v with its cumulative dual from v upward.
            let mut chain: Vec<(usize, f64)> = Vec::new();
            let mut x = v;
            let mut acc = 0.0;
            while x != NONE {
                acc += self.y[x];
                chain.push((x, acc));
                mark[x] = v;
                x = self.up[x];
            }
            let row = &mut out[v * n..(v + 1) * n];
            for (u, r) in row.iter_mut().enumerate() {
                if u == v {
                    continue;
                }
                // Lowest ancestor of u that is also an ancestor of v.
                let mut a = u;
                while a != NONE && mark[a] != v {
                    a = self.up[a];
                }
                let below = if a == NONE {
                    acc
                } else {
                    // Duals strictly below the common ancestor on v's chain.
                    let k = chain.iter().position(|&(s, _)| s == a).unwrap_or(0);
                    if k == 0 {
                        0.0
                    } else {
                        chain[k - 1].1
                    }
                };
                *r -= below;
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
                let got = ws.solve(n, root, &inc);
                let want = brute(n, root, &inc);
                assert_eq!(got, want, "n={n} trial={trial}");
                let Some(best) = got else { continue };
                // The returned parents form an arborescence of that cost.
                let cost: f64 = (0..n)
                    .filter(|&v| v != root)
                    .map(|v| inc[v * n + ws.parent[v]])
                    .sum();
                assert_eq!(cost, best);
                ws.reduced_costs(&inc, &mut rc);
                for v in 0..n {
                    if v == root {
                        continue;
                    }
                    for u in 0..n {
                        if u == v || !inc[v * n + u].is_finite() {
                            continue;
                        }
                        assert!(rc[v * n + u] >= -1e-9, "negative reduced cost");
                        if ws.parent[v] == u {
                            assert!(rc[v * n + u].abs() < 1e-9, "tree arc not tight");
                        }
                        // Forcing u → v costs at least its reduced cost more.
                        let mut forced = inc.clone();
                        for w in 0..n {
                            if w != u {
                                forced[v * n + w] = f64::INFINITY;
                            }
                        }
                        if let Some(f) = brute(n, root, &forced) {
                            assert!(f + 1e-9 >= best + rc[v * n + u], "reduced cost too large");
                        }
                    }
                }
            }
        }
    }
}
