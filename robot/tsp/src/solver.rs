//! The solver pipeline: bounds and heuristics in order of cost, stopping as soon as the lower
//! bound meets the incumbent.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::branch::{Effort, Search};
use crate::heldkarp::{ceil_bound, Bounder};
use crate::localsearch::{improve, Candidates};
use crate::{assignment, tour_length, Matrix};

/// Limits and the random seed of the heuristics.
#[derive(Debug, Clone)]
pub struct SolveOptions {
    /// Wall-clock budget; when it runs out the best tour so far is returned, unproven.
    pub time_limit: Duration,
    pub seed: u64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            time_limit: Duration::from_secs(10),
            seed: 1,
        }
    }
}

/// A tour, its length, and a valid lower bound on every tour's length.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Solution {
    /// A permutation of 0..n starting at 0; the tour returns to 0 after the last node.
    pub tour: Vec<usize>,
    pub length: i64,
    pub lower_bound: i64,
    /// `lower_bound == length`.
    pub proven_optimal: bool,
    pub seconds: f64,
}

/// Nearest-unvisited-neighbour tour from `start` (ties to the lower index), rotated to begin
/// at 0 like every tour this crate returns.
pub fn greedy(m: &Matrix, start: usize) -> Vec<usize> {
    let n = m.n();
    let start = start.min(n - 1);
    let mut seen = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let mut x = start;
    seen[x] = true;
    order.push(x);
    for _ in 1..n {
        let mut best: Option<usize> = None;
        for (j, &s) in seen.iter().enumerate() {
            if !s && best.is_none_or(|b| m.cost(x, j) < m.cost(x, b)) {
                best = Some(j);
            }
        }
        let Some(j) = best else { break };
        seen[j] = true;
        order.push(j);
        x = j;
    }
    rotate_to_zero(order)
}

fn rotate_to_zero(mut order: Vec<usize>) -> Vec<usize> {
    if let Some(p) = order.iter().position(|&x| x == 0) {
        order.rotate_left(p);
    }
    order
}

fn succ_to_order(succ: &[usize]) -> Vec<usize> {
    let mut order = Vec::with_capacity(succ.len());
    let mut x = 0;
    for _ in 0..succ.len() {
        order.push(x);
        x = succ[x];
    }
    order
}

/// Solves the ATSP on `m` (see the crate documentation for the method).
pub fn solve(m: &Matrix, opts: &SolveOptions) -> Solution {
    let start = Instant::now();
    let deadline = start + opts.time_limit;
    let n = m.n();
    let finish = |tour: Vec<usize>, lower: i64| solution(m, tour, lower, start);
    if n <= 3 {
        let a = (0..n).collect::<Vec<_>>();
        let b = if n == 3 { vec![0, 2, 1] } else { a.clone() };
        let best = if tour_length(m, &b) < tour_length(m, &a) {
            b
        } else {
            a
        };
        let len = tour_length(m, &best);
        return finish(best, len);
    }

    if n >= 8 && m.is_symmetric() {
        return finish_sym(m, opts, start, deadline);
    }
    // Assignment bound, and patching its cycles into a first tour.
    let ap = assignment::solve(m);
    let mut lower = ap.value;
    let patched = succ_to_order(&assignment::patch(m, &ap.succ));
    let greedy_tour = greedy(m, 0);
    let mut tour = if tour_length(m, &greedy_tour) < tour_length(m, &patched) {
        greedy_tour
    } else {
        patched
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let cand = Candidates::new(n, 8, |i, j| Some((ap.reduced(m, i, j), m.cost(i, j))));
    let mut upper = improve(m, &mut tour, &cand, &mut rng, 30 * n, deadline);
    if lower >= upper {
        return finish(tour, lower);
    }

    // Held–Karp bound in both orientations (relaxing out-degrees of the matrix or of its
    // transpose): the subgradient converges much better in one of them on some instances
    // (p43), and branch-and-bound continues in the better one.
    // The two ascents are independent: run them side by side.
    let mt = transpose(m);
    let run_fwd = || {
        root_bound(
            m,
            upper,
            deadline,
            |i, j| ap.reduced(m, i, j),
            &ap.u,
            ap.value,
        )
    };
    let run_bwd = || {
        root_bound(
            &mt,
            upper,
            deadline,
            |i, j| ap.reduced(m, j, i),
            &ap.v,
            ap.value,
        )
    };
    let (fwd, bwd) = std::thread::scope(|scope| {
        let other = scope.spawn(run_bwd);
        let fwd = run_fwd();
        (fwd, other.join().unwrap_or_else(|_| run_bwd()))
    });
    let ((hk, root), mm, flipped) = match (fwd, bwd) {
        // No tour better than the incumbent uses only the arcs left.
        (None, _) | (_, None) => return finish(tour, upper),
        (Some(f), Some(b)) if b.1.value > f.1.value => (b, &mt, true),
        (Some(f), _) => (f, m, false),
    };
    lower = lower.max(ceil_bound(root.value));
    if lower >= upper {
        return finish(tour, lower);
    }
    // Groups of twins: the contracted metric closure may close the gap (p43) where
    // branch-and-bound would enumerate the twins' permutations.
    let rest = deadline.saturating_duration_since(Instant::now());
    let sub = SolveOptions {
        time_limit: rest / 2,
        seed: opts.seed,
    };
    if let Some((b, expanded)) = crate::twins::contracted_bound(m, &sub) {
        lower = lower.max(b);
        let len = tour_length(m, &expanded);
        if len < upper {
            upper = len;
            tour = rotate_to_zero(expanded);
        }
        if lower >= upper {
            return finish(tour, lower);
        }
    }
    let start_tour = if flipped { reverse(&tour) } else { tour };
    let mut search = Search::new(
        mm,
        hk,
        start_tour,
        deadline,
        Effort {
            iters: 40,
            lambda: 2.0,
        },
    );
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get().min(2));
    if threads > 1 {
        search.explore_parallel(&root.u, lower, threads);
    } else {
        search.explore(&root.u, lower);
    }
    let best = if flipped {
        reverse(&search.best_tour)
    } else {
        search.best_tour.clone()
    };
    upper = search.best_len;
    if search.timed_out {
        lower = lower.max(search.open_min.min(upper));
    } else {
        lower = upper;
    }
    finish(best, lower)
}

/// The Held–Karp root bound for `m`: arcs the assignment bound already excludes (its value
/// plus reduced cost reaches `upper`) are removed first, and the ascent starts from the
/// assignment duals `row_duals`, where it is at least the assignment bound. `None` when no
/// arborescence is left, i.e. no tour better than `upper` exists.
fn root_bound(
    m: &Matrix,
    upper: i64,
    deadline: Instant,
    ap_reduced: impl Fn(usize, usize) -> i64,
    row_duals: &[i64],
    ap_value: i64,
) -> Option<(Bounder, crate::heldkarp::Ascent)> {
    let n = m.n();
    let mut hk = Bounder::new(m);
    for i in 0..n {
        for j in 0..n {
            if i != j && ap_value.saturating_add(ap_reduced(i, j)) >= upper {
                hk.forbid(i, j);
            }
        }
    }
    let u0: Vec<f64> = row_duals.iter().map(|&x| -(x as f64)).collect();
    // A short ascent, then its reduced costs thin the graph for the long one.
    let first = hk.ascent(&u0, upper, 10 * n.max(20), 2.0, deadline);
    let rel = hk.evaluate(&first.u)?;
    let mut rc = Vec::new();
    hk.reduced_costs(&rel, &first.u, &mut rc);
    let limit = upper as f64 - 1.0 + crate::heldkarp::tolerance(upper as f64);
    for &(i, j, r) in &rc {
        if first.value + r > limit {
            hk.forbid(i as usize, j as usize);
        }
    }
    let root = hk.ascent(&first.u, upper, 100 * n.max(20), 1.0, deadline);
    let root = if root.value >= first.value {
        root
    } else {
        first
    };
    root.best.as_ref()?;
    Some((hk, root))
}

fn transpose(m: &Matrix) -> Matrix {
    let n = m.n();
    let costs = (0..n * n).map(|k| m.cost(k % n, k / n)).collect();
    Matrix::new(n, costs).unwrap_or_else(|_| m.clone())
}

/// The same closed tour walked backwards, still from its first node.
fn reverse(order: &[usize]) -> Vec<usize> {
    let mut r = order.to_vec();
    if r.len() > 1 {
        r[1..].reverse();
    }
    r
}

/// Symmetric instances: 2-opt/Or-opt upper bound, 1-tree bound and its branch-and-bound.
fn finish_sym(m: &Matrix, opts: &SolveOptions, start: Instant, deadline: Instant) -> Solution {
    let n = m.n();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let neighbours: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            let mut v: Vec<usize> = (0..n).filter(|&j| j != i).collect();
            v.sort_by_key(|&j| (m.cost(i, j), j));
            v.truncate(10);
            v
        })
        .collect();
    let mut tour = greedy(m, 0);
    crate::symmetric_ls::improve(m, &mut tour, &neighbours, &mut rng, 50 * n, deadline);
    let mut search = crate::onetree::SymSearch::new(m, tour, deadline);
    let lower;
    if let Some((value, pi)) = search.root(100 * n.max(20)) {
        let root = ceil_bound(value);
        lower = if root >= search.best_len {
            root
        } else {
            search.explore(&pi, root);
            if search.timed_out {
                root.max(search.open_min.min(search.best_len))
            } else {
                search.best_len
            }
        };
    } else {
        // Unreachable on a complete matrix; fall back to the cheapest-exit bound.
        lower = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| j != i)
                    .map(|j| m.cost(i, j))
                    .min()
                    .unwrap_or(0)
            })
            .fold(0i64, i64::saturating_add);
    }
    solution(m, search.best_tour.clone(), lower, start)
}

/// The result for `tour` with bound `lower`: proven exactly when the bound reaches the length.
fn solution(m: &Matrix, tour: Vec<usize>, lower: i64, start: Instant) -> Solution {
    let tour = rotate_to_zero(tour);
    let length = tour_length(m, &tour);
    let lower_bound = lower.min(length);
    Solution {
        proven_optimal: lower_bound == length,
        tour,
        length,
        lower_bound,
        seconds: start.elapsed().as_secs_f64(),
    }
}
