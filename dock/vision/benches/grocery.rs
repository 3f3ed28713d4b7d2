//! Top-1 accuracy on the Grocery Store photos (../shared/data/shelves/grocerystore, SOURCE.md):
//! library from the 31 Packages iconic images (department = coarse class), every Packages photo
//! classified by (a) the highest heatmap peak (voting) and (b) plain image-level NBNN (least
//! summed distance), fine and coarse. Env: GROCERY_EVERY (photo stride), GROCERY_MAX_PER,
//! GROCERY_BINS (frame bin sizes, comma-separated), GROCERY_SIGMA, GROCERY_TOPK.

use std::path::Path;
use std::time::Instant;
use vision::library::{BuildParams, Library};
use vision::recognize::{describe, votes, Params};
use vision::vote::candidates;

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/shelves/grocerystore/dataset");
    let every: usize = env("GROCERY_EVERY", 1);
    let build = BuildParams {
        max_per_product: env("GROCERY_MAX_PER", BuildParams::default().max_per_product),
        ..BuildParams::default()
    };
    let mut params = Params::default();
    if let Ok(b) = std::env::var("GROCERY_BINS") {
        params.bin_sizes = b.split(',').filter_map(|v| v.parse().ok()).collect();
    }
    params.vote.sigma = env("GROCERY_SIGMA", params.vote.sigma);
    params.top_k = env("GROCERY_TOPK", params.top_k);
    let t = Instant::now();
    let lib = Library::from_folders(
        &data.join("iconic-images-and-descriptions/Packages"),
        &build,
    )?;
    println!(
        "library: {} products, {} descriptors, built in {:.1} s",
        lib.products.len(),
        lib.len(),
        t.elapsed().as_secs_f64()
    );
    let sizes = lib.mean_template_size();
    let list = std::fs::read_to_string(data.join("train_subset.txt"))?;
    let (mut n, mut vote_fine, mut vote_coarse, mut nbnn_fine, mut nbnn_coarse) = (0, 0, 0, 0, 0);
    let t = Instant::now();
    let mut stages = [0.0f64; 3];
    let mut queries = 0usize;
    for line in list
        .lines()
        .filter(|l| l.starts_with("train/Packages/"))
        .step_by(every.max(1))
    {
        let rel = line.split(',').next().unwrap_or_default();
        let parts: Vec<&str> = rel.split('/').collect();
        let (Some(coarse), Some(fine)) = (parts.get(2), parts.get(3)) else {
            continue;
        };
        let img = image::open(data.join(rel))?.to_luma8();
        let t0 = Instant::now();
        let (q, kps) = describe(&img, params.step, &params.bin_sizes)?;
        let t1 = Instant::now();
        let top = lib.index().nearest_top_k(&q, params.top_k)?;
        let t2 = Instant::now();
        let v = votes(&lib, &top, &kps);
        let c = candidates(&v, (img.width(), img.height()), &params.vote, |c| {
            sizes[c as usize]
        })?;
        stages[0] += (t1 - t0).as_secs_f64();
        stages[1] += (t2 - t1).as_secs_f64();
        stages[2] += t2.elapsed().as_secs_f64();
        queries += kps.len();
        let by_vote = c
            .first()
            .and_then(|c| c.labels.first())
            .map(|l| l.0 as usize);
        let by_nbnn = top
            .class_sums
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i);
        n += 1;
        for (guess, fine_ok, coarse_ok) in [
            (by_vote, &mut vote_fine, &mut vote_coarse),
            (by_nbnn, &mut nbnn_fine, &mut nbnn_coarse),
        ] {
            if let Some(p) = guess.map(|g| &lib.products[g]) {
                *fine_ok += usize::from(p.name == *fine);
                *coarse_ok += usize::from(p.departments.first().is_some_and(|d| d == coarse));
            }
        }
    }
    let pct = |k: usize| 100.0 * k as f64 / n.max(1) as f64;
    println!(
        "{n} photos, frame bins {:?}, sigma {} px, top_k {}, {:.2} s/photo",
        params.bin_sizes,
        params.vote.sigma,
        params.top_k,
        t.elapsed().as_secs_f64() / n.max(1) as f64
    );
    println!(
        "per photo: {:.0} descriptors; dense SIFT {:.3} s, NN {:.3} s, voting {:.3} s",
        queries as f64 / n.max(1) as f64,
        stages[0] / n.max(1) as f64,
        stages[1] / n.max(1) as f64,
        stages[2] / n.max(1) as f64
    );
    println!(
        "voting (highest peak): top-1 fine {:.1} %, coarse {:.1} %",
        pct(vote_fine),
        pct(vote_coarse)
    );
    println!(
        "plain NBNN (no voting): top-1 fine {:.1} %, coarse {:.1} %",
        pct(nbnn_fine),
        pct(nbnn_coarse)
    );
    Ok(())
}
