//! Exact per-class nearest neighbours, 50k queries × (100 classes × 1000 descriptors), 128-D,
//! on 2 threads, side by side with faiss `IndexFlatL2` per class (benches/peers/faiss_nbnn.py,
//! run with the venv in target/faiss-venv when it exists). `NBNN_QUERIES` shrinks the run.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;
use vision::nbnn::ClassIndex;

const DIM: usize = 128;
const CLASSES: usize = 100;
const PER_CLASS: usize = 1000;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let nq: usize = std::env::var("NBNN_QUERIES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50_000);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // SIFT-like: non-negative, unit length.
    let mut gen = |n: usize| -> Vec<f32> {
        let mut v: Vec<f32> = (0..n * DIM).map(|_| rng.random::<f32>()).collect();
        for d in v.chunks_exact_mut(DIM) {
            let norm = d.iter().map(|x| x * x).sum::<f32>().sqrt();
            d.iter_mut().for_each(|x| *x /= norm);
        }
        v
    };
    let lib = gen(CLASSES * PER_CLASS);
    let queries = gen(nq);
    let labels: Vec<u32> = (0..CLASSES * PER_CLASS)
        .map(|i| (i / PER_CLASS) as u32)
        .collect();
    let index = ClassIndex::new(DIM, &lib, &labels, CLASSES)?;
    let t = Instant::now();
    let out = pool.install(|| index.nearest_per_class(&queries))?;
    let secs = t.elapsed().as_secs_f64();
    let checksum: f64 = out.dist.iter().map(|&d| d as f64).sum();
    println!(
        "vision exact per-class NN: {nq} queries x {CLASSES}x{PER_CLASS} x {DIM}-D, 2 threads: \
         {secs:.2} s, {:.0} queries/s, {:.1} GFLOP/s (checksum {checksum:.3})",
        nq as f64 / secs,
        2.0 * (nq * CLASSES * PER_CLASS * DIM) as f64 / secs / 1e9
    );

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join("../../target/faiss-venv/bin/python");
    let script = root.join("benches/peers/faiss_nbnn.py");
    if !python.is_file() {
        println!(
            "faiss: skipped (no venv at {}; see the script's header)",
            python.display()
        );
        return Ok(());
    }
    let status = std::process::Command::new(python)
        .arg(script)
        .arg(nq.to_string())
        .arg(CLASSES.to_string())
        .arg(PER_CLASS.to_string())
        .arg(DIM.to_string())
        .status()?;
    if !status.success() {
        println!("faiss: the peer script failed ({status})");
    }
    Ok(())
}
