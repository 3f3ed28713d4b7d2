use std::path::Path;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    for a in &args[1..] {
        let inst = tsp::tsplib::read(Path::new(a)).unwrap();
        let opts = tsp::SolveOptions {
            time_limit: std::time::Duration::from_secs(20),
            seed: 1,
        };
        let s = tsp::solve(&inst.matrix, &opts);
        println!(
            "{} n={} len={} lb={} proven={} {:.3}s",
            inst.name,
            inst.matrix.n(),
            s.length,
            s.lower_bound,
            s.proven_optimal,
            s.seconds
        );
    }
}
