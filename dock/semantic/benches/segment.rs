//! Department segmentation cost at s = 200 and 2000 objects (T = 8 departments, k_max = 64):
//! `cargo bench -p semantic --bench segment`.

use semantic::segment::{mdl_code_length, optimal_segments};
use std::time::Instant;

fn main() {
    let t = 8;
    let k_max = 64;
    for s in [200usize, 2000] {
        // Deterministic noisy log-likelihoods with a department change every 50 objects.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut ll = Vec::with_capacity(s * t);
        for o in 0..s {
            for d in 0..t {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let noise = (state >> 11) as f64 / (1u64 << 53) as f64;
                let base = if d == (o / 50) % t { -0.3 } else { -2.5 };
                ll.push(base - noise);
            }
        }
        let penalty = move |k: usize| mdl_code_length(s, t, k);
        let reps = if s <= 200 { 50 } else { 3 };
        let start = Instant::now();
        let mut segments = 0;
        for _ in 0..reps {
            segments = optimal_segments(&ll, t, k_max, &penalty).len();
        }
        let per = start.elapsed().as_secs_f64() / reps as f64;
        println!(
            "segment s={s:5} T={t} k_max={k_max}: {:9.3} ms per side ({segments} departments)",
            per * 1e3
        );
    }
}
