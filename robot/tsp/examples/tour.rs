use std::path::Path;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let inst = tsp::tsplib::read(Path::new(&args[1])).unwrap();
    let opts = tsp::SolveOptions {
        time_limit: std::time::Duration::from_secs(2),
        seed: 1,
    };
    let s = tsp::solve(&inst.matrix, &opts);
    println!("{} {:?}", s.length, s.tour);
}
