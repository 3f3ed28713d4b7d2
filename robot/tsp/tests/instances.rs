//! Every shared TSPLIB instance reaches its published optimum, with a proof.

use std::path::PathBuf;
use std::time::Duration;

fn data(dir: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(dir)
}

/// Published optimum from the directory's optimal.tsv.
fn optimum(dir: &str, name: &str) -> i64 {
    let text = std::fs::read_to_string(data(dir).join("optimal.tsv")).unwrap();
    text.lines()
        .skip(1)
        .find_map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (f[0] == name).then(|| f[2].trim().parse().unwrap())
        })
        .unwrap_or_else(|| panic!("{name} not in optimal.tsv"))
}

fn check(dir: &str, file: &str, limit_s: u64) {
    let inst = tsp::tsplib::read(&data(dir).join(file)).unwrap();
    let want = optimum(dir, &inst.name);
    let m = &inst.matrix;
    let sol = tsp::solve(
        m,
        &tsp::SolveOptions {
            time_limit: Duration::from_secs(limit_s),
            seed: 1,
        },
    );
    let mut seen = sol.tour.clone();
    seen.sort_unstable();
    assert_eq!(
        seen,
        (0..m.n()).collect::<Vec<_>>(),
        "{file}: not a permutation"
    );
    assert_eq!(sol.tour[0], 0);
    assert_eq!(tsp::tour_length(m, &sol.tour), sol.length);
    assert!(
        sol.lower_bound <= want,
        "{file}: bound {} above the optimum",
        sol.lower_bound
    );
    assert_eq!(sol.length, want, "{file}: length");
    assert!(
        sol.proven_optimal,
        "{file}: bound {} not closed",
        sol.lower_bound
    );
    assert!(tsp::tour_length(m, &tsp::greedy(m, 0)) >= want);
}

#[test]
fn br17() {
    check("tsplib-atsp", "br17.atsp", 20);
}
#[test]
fn ft53() {
    check("tsplib-atsp", "ft53.atsp", 20);
}
#[test]
fn ftv33() {
    check("tsplib-atsp", "ftv33.atsp", 20);
}
#[test]
fn ftv44() {
    check("tsplib-atsp", "ftv44.atsp", 20);
}
#[test]
fn ftv55() {
    check("tsplib-atsp", "ftv55.atsp", 20);
}
#[test]
fn ftv70() {
    check("tsplib-atsp", "ftv70.atsp", 20);
}
#[test]
fn p43() {
    check("tsplib-atsp", "p43.atsp", 20);
}
#[test]
fn kro124p() {
    check("tsplib-atsp", "kro124p.atsp", 20);
}
#[test]
fn rbg323() {
    check("tsplib-atsp", "rbg323.atsp", 20);
}
#[test]
fn rbg403() {
    check("tsplib-atsp", "rbg403.atsp", 20);
}
#[test]
fn eil51() {
    check("tsplib-tsp", "eil51.tsp", 20);
}
#[test]
#[ignore = "about 5-10 s; covered by the benchmark"]
fn kroa100() {
    check("tsplib-tsp", "kroA100.tsp", 60);
}
#[test]
#[ignore = "the proof needs minutes; covered by the benchmark"]
fn a280() {
    check("tsplib-tsp", "a280.tsp", 600);
}

/// The shipped optimal tours have the published length under our EUC_2D rounding.
#[test]
fn optimal_tour_files_match() {
    for name in ["eil51", "kroA100", "a280"] {
        let inst = tsp::tsplib::read(&data("tsplib-tsp").join(format!("{name}.tsp"))).unwrap();
        let text =
            std::fs::read_to_string(data("tsplib-tsp").join(format!("{name}.opt.tour"))).unwrap();
        let start = text.find("TOUR_SECTION").unwrap() + "TOUR_SECTION".len();
        let tour: Vec<usize> = text[start..]
            .split_whitespace()
            .map_while(|t| t.parse::<i64>().ok().filter(|&v| v > 0))
            .map(|v| v as usize - 1)
            .collect();
        assert_eq!(tour.len(), inst.matrix.n());
        assert_eq!(
            tsp::tour_length(&inst.matrix, &tour),
            optimum("tsplib-tsp", name),
            "{name}"
        );
    }
}

#[test]
fn shared_files_parse_with_declared_shapes() {
    let text = std::fs::read_to_string(data("tsplib-atsp").join("optimal.tsv")).unwrap();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split('\t').collect();
        let inst = tsp::tsplib::read(&data("tsplib-atsp").join(format!("{}.atsp", f[0]))).unwrap();
        assert_eq!(inst.kind, tsp::tsplib::Kind::Atsp);
        assert_eq!(inst.matrix.n().to_string(), f[1]);
        assert_eq!(inst.name, f[0]);
    }
}
