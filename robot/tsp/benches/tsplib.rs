//! Solves every shared TSPLIB instance and prints our result beside LKH-3 (through the `elkai`
//! Python package, one run) on the same machine in the same run.
//!
//! `cargo bench -p tsp --bench tsplib` (release build). Environment: `ELKAI_PYTHON` is the
//! Python with elkai installed (default /work/venv-elkai/bin/python); `TSP_BENCH_LIMIT` our
//! time limit per instance in seconds (default 60); `TSP_BENCH_ONLY` a comma-separated list of
//! instance names to run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const ELKAI_SCRIPT: &str = r#"
import json, sys, time, elkai
m = json.load(open(sys.argv[1]))
t = time.perf_counter()
tour = elkai.DistanceMatrix(m).solve_tsp(runs=1)
s = time.perf_counter() - t
print(json.dumps({"tour": tour[:-1], "seconds": s}))
"#;

struct Lkh {
    python: String,
}

impl Lkh {
    /// The configured Python, if it can import elkai.
    fn find() -> Option<Self> {
        let python = std::env::var("ELKAI_PYTHON")
            .unwrap_or_else(|_| "/work/venv-elkai/bin/python".to_string());
        let ok = Command::new(&python)
            .args(["-c", "import elkai"])
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then_some(Self { python })
    }

    /// LKH-3's tour length and seconds for the matrix, or a reason it failed.
    fn run(&self, name: &str, m: &tsp::Matrix) -> Result<(i64, f64), String> {
        let n = m.n();
        let rows: Vec<Vec<i64>> = (0..n)
            .map(|i| (0..n).map(|j| m.cost(i, j)).collect())
            .collect();
        let path =
            std::env::temp_dir().join(format!("tsp-bench-{}-{name}.json", std::process::id()));
        let json = serde_json::to_string(&rows).map_err(|e| e.to_string())?;
        std::fs::write(&path, json).map_err(|e| e.to_string())?;
        let out = Command::new(&self.python)
            .args(["-c", ELKAI_SCRIPT])
            .arg(&path)
            .output()
            .map_err(|e| e.to_string());
        let _ = std::fs::remove_file(&path);
        let out = out?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).into_owned());
        }
        let v: serde_json::Value =
            serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
        let tour: Vec<usize> = v["tour"]
            .as_array()
            .ok_or("no tour")?
            .iter()
            .filter_map(|x| x.as_u64().map(|x| x as usize))
            .collect();
        let mut seen = tour.clone();
        seen.sort_unstable();
        if seen != (0..n).collect::<Vec<_>>() {
            return Err("LKH-3 returned no permutation".into());
        }
        let secs = v["seconds"].as_f64().ok_or("no time")?;
        Ok((tsp::tour_length(m, &tour), secs))
    }
}

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

/// (directory, name, optimum) from each optimal.tsv.
fn instances() -> Vec<(String, String, i64)> {
    let mut out = Vec::new();
    for (dir, ext) in [("tsplib-atsp", "atsp"), ("tsplib-tsp", "tsp")] {
        let Ok(text) = std::fs::read_to_string(data().join(dir).join("optimal.tsv")) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split('\t').collect();
            if let (Some(name), Some(opt)) =
                (f.first(), f.get(2).and_then(|s| s.trim().parse().ok()))
            {
                out.push((format!("{dir}/{name}.{ext}"), name.to_string(), opt));
            }
        }
    }
    out
}

/// A store-like instance: `n` shelf sides in aisles of two (one scanned up, the other down,
/// 2 m apart), aisles 30 m apart in rows 50 m apart; cost from the end of one side to the start
/// of another is their Manhattan distance in decimetres, and 1% of arcs are forbidden (10^9).
fn store_like(n: usize, seed: u64) -> tsp::Matrix {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let sides: Vec<((f64, f64), (f64, f64))> = (0..n)
        .map(|k| {
            let aisle = k / 2;
            let x = (aisle % 10) as f64 * 30.0 + if k % 2 == 0 { 0.0 } else { 2.0 };
            let y = (aisle / 10) as f64 * 50.0;
            let len = rng.random_range(10.0..40.0);
            if k % 2 == 0 {
                ((x, y), (x, y + len))
            } else {
                ((x, y + len), (x, y))
            }
        })
        .collect();
    let mut c = vec![0i64; n * n];
    for i in 0..n {
        for j in 0..n {
            let (a, b) = (sides[i].1, sides[j].0);
            let d = ((a.0 - b.0).abs() + (a.1 - b.1).abs()) * 10.0;
            c[i * n + j] = if rng.random_bool(0.01) {
                1_000_000_000
            } else {
                d.round() as i64
            };
        }
    }
    tsp::Matrix::new(n, c).unwrap_or_else(|e| panic!("store-like matrix: {e}"))
}

fn main() {
    let limit: f64 = std::env::var("TSP_BENCH_LIMIT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let only: Option<Vec<String>> = std::env::var("TSP_BENCH_ONLY")
        .ok()
        .map(|s| s.split(',').map(str::to_string).collect());
    let lkh = Lkh::find();
    if lkh.is_none() {
        println!("LKH-3 not available (set ELKAI_PYTHON to a Python with elkai installed)");
    }
    println!(
        "{:<9} {:>4} {:>7} {:>7} {:>7} {:>6} {:>9} | {:>7} {:>9} {:>8}",
        "name",
        "n",
        "length",
        "optimum",
        "bound",
        "proven",
        "ours [s]",
        "LKH-3",
        "LKH [s]",
        "ours/LKH"
    );
    let (mut total_ours, mut total_lkh) = (0.0, 0.0);
    for (file, name, opt) in instances() {
        if only.as_ref().is_some_and(|o| !o.contains(&name)) {
            continue;
        }
        let inst = match tsp::tsplib::read(Path::new(&data().join(&file))) {
            Ok(i) => i,
            Err(e) => {
                println!("{name:<9} cannot read: {e}");
                continue;
            }
        };
        let m = &inst.matrix;
        let opts = tsp::SolveOptions {
            time_limit: Duration::from_secs_f64(limit),
            seed: 1,
        };
        let sol = tsp::solve(m, &opts);
        total_ours += sol.seconds;
        let lkh_cols = match lkh.as_ref().map(|l| l.run(&name, m)) {
            Some(Ok((len, secs))) => {
                total_lkh += secs;
                format!("{len:>7} {secs:>9.3} {:>8.2}", sol.seconds / secs)
            }
            Some(Err(e)) => format!("failed: {}", e.lines().last().unwrap_or("")),
            None => "n/a".to_string(),
        };
        println!(
            "{name:<9} {:>4} {:>7} {:>7} {:>7} {:>6} {:>9.3} | {lkh_cols}",
            m.n(),
            sol.length,
            opt,
            sol.lower_bound,
            if sol.proven_optimal { "yes" } else { "no" },
            sol.seconds
        );
    }
    println!("total: ours {total_ours:.2} s, LKH-3 {total_lkh:.2} s");

    // Synthetic store-like instances (no known optimum; LKH-3 cannot take the 10^9 arcs).
    println!();
    println!(
        "{:<12} {:>4} {:>7} {:>7} {:>7} {:>6} {:>9} {:>7}",
        "store-like", "n", "length", "bound", "gap %", "proven", "ours [s]", "greedy"
    );
    let store_limit = limit.min(10.0);
    for (n, seed) in [(40, 1), (100, 2), (200, 3)] {
        let m = store_like(n, seed);
        let sol = tsp::solve(
            &m,
            &tsp::SolveOptions {
                time_limit: Duration::from_secs_f64(store_limit),
                seed: 1,
            },
        );
        let gap = 100.0 * (sol.length - sol.lower_bound) as f64 / sol.lower_bound.max(1) as f64;
        println!(
            "{:<12} {n:>4} {:>7} {:>7} {gap:>7.2} {:>6} {:>9.3} {:>7}",
            format!("seed {seed}"),
            sol.length,
            sol.lower_bound,
            if sol.proven_optimal { "yes" } else { "no" },
            sol.seconds,
            tsp::tour_length(&m, &tsp::greedy(&m, 0))
        );
    }
}
