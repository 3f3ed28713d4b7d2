//! Cross-check against exact dynamic programming on many small random instances shaped like
//! store maps: asymmetric, near-zero 2-cycles (two sides of an aisle), forbidden big-M arcs,
//! twins; plus the degenerate sizes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use tsp::{Matrix, SolveOptions};

/// Optimal tour length by Held–Karp dynamic programming over subsets.
fn optimum(m: &Matrix) -> i64 {
    let n = m.n();
    if n == 1 {
        return 0;
    }
    let full = 1usize << (n - 1);
    let mut dp = vec![i64::MAX; full * n];
    for j in 1..n {
        dp[(1 << (j - 1)) * n + j] = m.cost(0, j);
    }
    for set in 1..full {
        for j in 1..n {
            let cur = dp[set * n + j];
            if cur == i64::MAX || set & (1 << (j - 1)) == 0 {
                continue;
            }
            for k in 1..n {
                if set & (1 << (k - 1)) == 0 {
                    let next = set | (1 << (k - 1));
                    let v = cur + m.cost(j, k);
                    if v < dp[next * n + k] {
                        dp[next * n + k] = v;
                    }
                }
            }
        }
    }
    (1..n)
        .map(|j| dp[(full - 1) * n + j] + m.cost(j, 0))
        .min()
        .unwrap()
}

const BIG_M: i64 = 1_000_000_000;

fn store_like(rng: &mut ChaCha8Rng, n: usize) -> Matrix {
    let mut c: Vec<i64> = (0..n * n).map(|_| rng.random_range(1..100)).collect();
    // Pair up nodes as the two sides of an aisle: nearly free to cross.
    for k in (0..n.saturating_sub(1)).step_by(2) {
        if rng.random_bool(0.7) {
            c[k * n + k + 1] = rng.random_range(0..2);
            c[(k + 1) * n + k] = rng.random_range(0..2);
        }
    }
    for _ in 0..n {
        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
        c[i * n + j] = BIG_M;
    }
    Matrix::new(n, c).unwrap()
}

fn with_twins(rng: &mut ChaCha8Rng, n: usize) -> Matrix {
    // Nodes 2k and 2k+1 share their rows and columns and are 0 apart.
    let base: Vec<i64> = (0..n * n).map(|_| rng.random_range(1..60)).collect();
    let rep = |v: usize| {
        if v > 0 && v.is_multiple_of(2) {
            v - 1
        } else {
            v
        }
    };
    let c = (0..n * n)
        .map(|x| {
            let (i, j) = (x / n, x % n);
            if rep(i) == rep(j) {
                0
            } else {
                base[rep(i) * n + rep(j)]
            }
        })
        .collect();
    Matrix::new(n, c).unwrap()
}

fn symmetric(rng: &mut ChaCha8Rng, n: usize) -> Matrix {
    let pts: Vec<(f64, f64)> = (0..n)
        .map(|_| (rng.random_range(0.0..100.0), rng.random_range(0.0..100.0)))
        .collect();
    let c = (0..n * n)
        .map(|x| {
            let (a, b) = (pts[x / n], pts[x % n]);
            ((a.0 - b.0).hypot(a.1 - b.1) + 0.5) as i64
        })
        .collect();
    Matrix::new(n, c).unwrap()
}

fn check(m: &Matrix, what: &str) {
    let opts = SolveOptions {
        time_limit: Duration::from_secs(10),
        seed: 3,
    };
    let sol = tsp::solve(m, &opts);
    let opt = optimum(m);
    let n = m.n();
    let mut seen = sol.tour.clone();
    seen.sort_unstable();
    assert_eq!(
        seen,
        (0..n).collect::<Vec<_>>(),
        "{what}: not a permutation"
    );
    assert_eq!(sol.tour[0], 0, "{what}");
    assert_eq!(sol.length, tsp::tour_length(m, &sol.tour), "{what}");
    assert!(
        sol.lower_bound <= opt,
        "{what}: bound {} > optimum {opt}",
        sol.lower_bound
    );
    assert!(sol.lower_bound <= sol.length, "{what}");
    assert_eq!(sol.length, opt, "{what}: not optimal");
    assert!(sol.proven_optimal, "{what}: not proven");
    assert!(
        tsp::tour_length(m, &tsp::greedy(m, 0)) >= opt,
        "{what}: greedy below optimum"
    );
}

#[test]
fn store_like_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..300 {
        let n = 4 + trial % 6;
        check(
            &store_like(&mut rng, n),
            &format!("store-like #{trial} n={n}"),
        );
    }
}

#[test]
fn twin_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for trial in 0..100 {
        let n = 5 + trial % 8;
        check(&with_twins(&mut rng, n), &format!("twins #{trial} n={n}"));
    }
}

#[test]
fn symmetric_instances() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for trial in 0..100 {
        let n = 6 + trial % 4;
        check(
            &symmetric(&mut rng, n),
            &format!("symmetric #{trial} n={n}"),
        );
    }
}

#[test]
fn tiny_sizes() {
    let one = Matrix::new(1, vec![7]).unwrap();
    let s = tsp::solve(&one, &SolveOptions::default());
    assert_eq!(
        (s.tour.clone(), s.length, s.proven_optimal),
        (vec![0], 0, true)
    );
    assert_eq!(tsp::greedy(&one, 0), vec![0]);
    let two = Matrix::new(2, vec![0, BIG_M, 5, 0]).unwrap();
    let s = tsp::solve(&two, &SolveOptions::default());
    assert_eq!((s.length, s.lower_bound), (BIG_M + 5, BIG_M + 5));
    let three = Matrix::new(3, vec![0, 1, 100, 100, 0, 1, 1, 100, 0]).unwrap();
    let s = tsp::solve(&three, &SolveOptions::default());
    assert_eq!(
        (s.tour.clone(), s.length, s.proven_optimal),
        (vec![0, 1, 2], 3, true)
    );
}

#[test]
fn extreme_costs_do_not_overflow() {
    // Every arc but one tour is at the largest accepted cost.
    let n = 12;
    let big = tsp::MAX_ABS_COST;
    let mut c = vec![big; n * n];
    for k in 0..n {
        c[k * n + (k + 5) % n] = 1;
    }
    let m = Matrix::new(n, c).unwrap();
    let s = tsp::solve(&m, &SolveOptions::default());
    assert!(s.proven_optimal);
    // 5 and 12 are coprime: the planted arcs form one tour of n arcs of cost 1.
    assert_eq!(s.length, n as i64);
}

#[test]
fn same_seed_same_tour() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let m = store_like(&mut rng, 60);
    let opts = SolveOptions {
        time_limit: Duration::from_secs(20),
        seed: 5,
    };
    let a = tsp::solve(&m, &opts);
    let b = tsp::solve(&m, &opts);
    assert_eq!(a.tour, b.tour);
    assert_eq!((a.length, a.lower_bound), (b.length, b.lower_bound));
    assert!(a.lower_bound <= a.length);
}

#[test]
fn solution_serializes_with_its_fields() {
    let m = Matrix::new(3, vec![0, 1, 9, 9, 0, 1, 1, 9, 0]).unwrap();
    let s = tsp::solve(&m, &SolveOptions::default());
    let v: serde_json::Value = serde_json::to_value(&s).unwrap();
    assert_eq!(v["length"], 3);
    assert_eq!(v["lower_bound"], 3);
    assert_eq!(v["proven_optimal"], true);
    assert_eq!(v["tour"], serde_json::json!([0, 1, 2]));
}

#[test]
fn negative_costs() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    for trial in 0..100 {
        let n = 4 + trial % 5;
        let c: Vec<i64> = (0..n * n).map(|_| rng.random_range(-50..50)).collect();
        check(
            &Matrix::new(n, c).unwrap(),
            &format!("negative #{trial} n={n}"),
        );
    }
}

#[test]
fn zero_time_limit_still_gives_a_valid_answer() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    for n in [5, 30, 80] {
        let m = store_like(&mut rng, n);
        let opts = SolveOptions {
            time_limit: Duration::ZERO,
            seed: 1,
        };
        let s = tsp::solve(&m, &opts);
        let mut seen = s.tour.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..n).collect::<Vec<_>>());
        assert_eq!(s.length, tsp::tour_length(&m, &s.tour));
        assert!(s.lower_bound <= s.length);
        assert_eq!(s.proven_optimal, s.lower_bound == s.length);
        if n <= 9 {
            assert!(s.lower_bound <= optimum(&m));
        }
    }
}
