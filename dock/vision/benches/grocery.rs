//! Top-1 accuracy on the Grocery Store photos (../shared/data/shelves/grocerystore, SOURCE.md):
//! library from the 31 Packages iconic images (department = coarse class), every Packages photo
//! classified by (a) the highest heatmap peak (voting), (b) plain image-level NBNN (least
//! summed distance) and (c) that peak's soft label weighed by colour, fine and coarse, with exact matching and the approximate (IVF) matcher
//! side by side on the same descriptors (image level: without the library's per-product
//! calibration), and the approximate matcher with the calibration beside them. Env: GROCERY_EVERY (photo stride), GROCERY_MAX_PER,
//! GROCERY_BINS (frame bin sizes, comma-separated), GROCERY_SIGMA, GROCERY_TOPK,
//! GROCERY_MATCHER (the approximate matcher, default `ivf`), GROCERY_COLOUR_SIGMA (colour's σ).

use std::path::Path;
use std::time::Instant;
use vision::library::{BuildParams, Library};
use vision::recognize::{
    describe, image_level, match_descriptors, votes, weigh_by_colour, Matcher, Params,
    DEFAULT_COLOUR_SIGMA,
};
use vision::vote::candidates;

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let data = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/shelves/grocerystore/dataset");
    let every: usize = env("GROCERY_EVERY", 1);
    let build = BuildParams {
        max_per_product: env("GROCERY_MAX_PER", BuildParams::default().max_per_product),
        ..BuildParams::default()
    };
    let mut params = image_level(&Params::default());
    if let Ok(b) = std::env::var("GROCERY_BINS") {
        params.bin_sizes = b.split(',').filter_map(|v| v.parse().ok()).collect();
    }
    params.vote.sigma = env("GROCERY_SIGMA", params.vote.sigma);
    params.top_k = env("GROCERY_TOPK", params.top_k);
    let approx: Matcher = env("GROCERY_MATCHER", Matcher::default());
    let t = Instant::now();
    let lib = Library::from_folders(
        &data.join("iconic-images-and-descriptions/Packages"),
        &build,
    )?;
    println!(
        "library: {} products, {} descriptors, {} IVF lists, built in {:.1} s",
        lib.products.len(),
        lib.len(),
        lib.ivf().n_lists(),
        t.elapsed().as_secs_f64()
    );
    print!("{}", discounted(&lib));
    let sizes = lib.mean_template_size();
    let list = std::fs::read_to_string(data.join("train_subset.txt"))?;
    // Image level leaves the calibration off; the approximate matcher also with it, beside.
    let runs: [(String, bool, Matcher); 3] = [
        ("exact".into(), params.calibrated, Matcher::Exact),
        (approx.to_string(), params.calibrated, approx),
        (format!("{approx} calibrated"), true, approx),
    ];
    // Per run: vote fine/coarse, NBNN fine/coarse, vote with colour fine/coarse hits; NN
    // seconds, voting seconds.
    let mut hits = [[0usize; 6]; 3];
    let mut secs = [[0.0f64; 2]; 3];
    let mut same_vote = 0usize;
    let mut n = 0usize;
    let mut sift = 0.0f64;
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
        let colour = image::open(data.join(rel))?.to_rgb8();
        let img = image::imageops::grayscale(&colour);
        let t0 = Instant::now();
        let (q, kps) = describe(&img, params.step, &params.bin_sizes)?;
        sift += t0.elapsed().as_secs_f64();
        queries += kps.len();
        n += 1;
        let mut votes_of = [None; 3];
        for (m, &(_, calibrated, matcher)) in runs.iter().enumerate() {
            let t1 = Instant::now();
            let top = match_descriptors(&lib, &q, params.top_k, matcher)?;
            let t2 = Instant::now();
            let v = votes(&lib, &top, &kps, calibrated);
            let mut c = candidates(&v, (img.width(), img.height()), &params.vote, |c| {
                sizes[c as usize]
            })?;
            secs[m][0] += (t2 - t1).as_secs_f64();
            secs[m][1] += t2.elapsed().as_secs_f64();
            let by_vote = c
                .first()
                .and_then(|c| c.labels.first())
                .map(|l| l.0 as usize);
            votes_of[m] = by_vote;
            let first = c.len().min(1);
            weigh_by_colour(
                &lib,
                &colour,
                &mut c[..first],
                env("GROCERY_COLOUR_SIGMA", DEFAULT_COLOUR_SIGMA),
            );
            let by_colour = c
                .first()
                .and_then(|c| c.labels.first())
                .map(|l| l.0 as usize);
            let by_nbnn = top
                .class_sums
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map(|(i, _)| i);
            for (g, guess) in [by_vote, by_nbnn, by_colour].into_iter().enumerate() {
                if let Some(p) = guess.map(|g| &lib.products[g]) {
                    hits[m][2 * g] += usize::from(p.name == *fine);
                    hits[m][2 * g + 1] +=
                        usize::from(p.departments.first().is_some_and(|d| d == coarse));
                }
            }
        }
        same_vote += usize::from(votes_of[0] == votes_of[1]);
    }
    let per = |x: f64| x / n.max(1) as f64;
    let pct = |k: usize| 100.0 * k as f64 / n.max(1) as f64;
    println!(
        "{n} photos, frame bins {:?}, sigma {} px, top_k {}, {:.0} descriptors and dense SIFT {:.3} s per photo",
        params.bin_sizes,
        params.vote.sigma,
        params.top_k,
        per(queries as f64),
        per(sift)
    );
    for (m, (name, _, _)) in runs.iter().enumerate() {
        println!(
            "{name:<7} NN {:.3} s, voting {:.3} s per photo; voting (highest peak) top-1 fine {:.1} %, coarse {:.1} %; plain NBNN top-1 fine {:.1} %, coarse {:.1} %; voting with colour top-1 fine {:.1} %, coarse {:.1} %",
            per(secs[m][0]),
            per(secs[m][1]),
            pct(hits[m][0]),
            pct(hits[m][1]),
            pct(hits[m][2]),
            pct(hits[m][3]),
            pct(hits[m][4]),
            pct(hits[m][5])
        );
    }
    println!(
        "{approx} picks exact's product (voting) on {:.1} % of the photos",
        pct(same_vote)
    );
    Ok(())
}

/// The products the library's calibration discounted, one line.
fn discounted(lib: &Library) -> String {
    let d = lib.calibration.discounted();
    let names: Vec<String> = d
        .iter()
        .map(|&(p, w)| format!("{} {:.2}", lib.products[p].name, w))
        .collect();
    format!(
        "calibration: {} of {} products discounted: {}\n",
        d.len(),
        lib.products.len(),
        names.join(", ")
    )
}
