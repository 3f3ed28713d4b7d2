//! Whole recognition per frame (dense SIFT + per-class NN + voting) at 640×480 and 1280×1024
//! against 60-, 500- and 5000-product libraries, on 2 threads, exact and approximate (IVF)
//! matching side by side on the same frame. Templates are random 120×160 textures described
//! like real ones (`Library::from_images`); each frame pastes some of them (true products) at
//! known places onto another texture, so besides the time per stage the bench prints how often
//! the two matchers agree on a descriptor's best product, the true products' recall (a
//! candidate of the right product within 20 px of its centre) and the approximate candidates'
//! agreement with the exact ones, and the approximate run against the same library without its
//! per-product calibration (`vision::calibrate`) beside it. Env: FRAME_PER_PRODUCT (descriptors per product, default 100),
//! FRAME_BINS (frame bin sizes, default 4), FRAME_PROBES (IVF probes, default the recommended
//! ones), FRAME_PRODUCTS (library sizes, default 60,500,5000), FRAME_MAX_WORK (skip exact
//! runs above this many query × library descriptor pairs, default 2e10).

use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vision::calibrate::Calibration;
use vision::library::{BuildParams, Library, LibraryProduct, TemplateImage};
use vision::recognize::{describe, match_descriptors, votes, Matcher, Params, DEFAULT_PROBES};
use vision::vote::{candidates, Candidate};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn list(name: &str, default: &str) -> Vec<usize> {
    std::env::var(name)
        .unwrap_or_else(|_| default.into())
        .split(',')
        .filter_map(|v| v.parse().ok())
        .collect()
}

/// Random rectangles of random grey on a mid-grey field.
fn texture(w: u32, h: u32, rng: &mut ChaCha8Rng) -> GrayImage {
    let mut img = GrayImage::from_pixel(w, h, image::Luma([128]));
    for _ in 0..(w * h / 50) {
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        let (rw, rh) = (rng.random_range(2..9), rng.random_range(2..9));
        let v = rng.random_range(0..=255u8);
        for y in y0..(y0 + rh).min(h) {
            for x in x0..(x0 + rw).min(w) {
                img.put_pixel(x, y, image::Luma([v]));
            }
        }
    }
    img
}

const TW: u32 = 120;
const TH: u32 = 160;

/// A frame with true products pasted on a grid of slots: (product, centre x, centre y).
fn frame(
    w: u32,
    h: u32,
    templates: &[GrayImage],
    rng: &mut ChaCha8Rng,
) -> (GrayImage, Vec<(usize, f32, f32)>) {
    let mut img = texture(w, h, rng);
    let mut truth = Vec::new();
    let (cols, rows) = (w / (TW + 8), h / (TH + 8));
    for r in 0..rows {
        for c in 0..cols {
            let p = rng.random_range(0..templates.len());
            let x0 = c * (TW + 8) + rng.random_range(0..8);
            let y0 = r * (TH + 8) + rng.random_range(0..8);
            for (x, y, v) in templates[p].enumerate_pixels() {
                img.put_pixel(x0 + x, y0 + y, *v);
            }
            truth.push((p, x0 as f32 + TW as f32 / 2.0, y0 as f32 + TH as f32 / 2.0));
        }
    }
    (img, truth)
}

/// This process's user + system CPU seconds (Linux, 100 ticks/s), 0 elsewhere: on a shared
/// machine CPU seconds ÷ 2 estimates the wall time on an idle 2-core one.
fn cpu_secs() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1;
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(0.0)
}

struct Run {
    cpu: f64,
    nn: f64,
    voting: f64,
    best: Vec<u32>,
    cands: Vec<Candidate>,
}

fn run(
    lib: &Library,
    q: &[f32],
    kps: &[vision::Keypoint],
    size: (u32, u32),
    params: &Params,
    matcher: Matcher,
) -> Result<Run, Box<dyn std::error::Error + Send + Sync>> {
    let c0 = cpu_secs();
    let t = Instant::now();
    let top = match_descriptors(lib, q, params.top_k, matcher)?;
    let t1 = Instant::now();
    let v = votes(lib, &top, kps, params.calibrated);
    let sizes = lib.mean_template_size();
    let cands = candidates(&v, size, &params.vote, |c| sizes[c as usize])?;
    Ok(Run {
        cpu: cpu_secs() - c0,
        nn: (t1 - t).as_secs_f64(),
        voting: t1.elapsed().as_secs_f64(),
        best: (0..kps.len()).map(|i| top.of_query(i)[0].class).collect(),
        cands,
    })
}

/// Fraction of true products with a candidate of that product within 20 px of its centre.
fn recall(c: &[Candidate], truth: &[(usize, f32, f32)]) -> f64 {
    let hit = truth
        .iter()
        .filter(|&&(p, x, y)| {
            c.iter().any(|c| {
                c.labels.first().is_some_and(|l| l.0 as usize == p)
                    && (c.x - x).hypot(c.y - y) < 20.0
            })
        })
        .count();
    hit as f64 / truth.len().max(1) as f64
}

/// Fraction of `reference`'s `n` strongest candidates that `other` has too (same top label
/// within 10 px).
fn agreement(reference: &[Candidate], other: &[Candidate], n: usize) -> f64 {
    let r = &reference[..n.min(reference.len())];
    let same = r
        .iter()
        .filter(|a| {
            other.iter().any(|b| {
                a.labels.first().map(|l| l.0) == b.labels.first().map(|l| l.0)
                    && (a.x - b.x).hypot(a.y - b.y) < 10.0
            })
        })
        .count();
    same as f64 / r.len().max(1) as f64
}

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let per: usize = env("FRAME_PER_PRODUCT", 100);
    let max_work: f64 = env("FRAME_MAX_WORK", 2e10);
    let probes: usize = env("FRAME_PROBES", DEFAULT_PROBES);
    let params = Params {
        bin_sizes: list("FRAME_BINS", "4"),
        ..Params::default()
    };
    let approx = Matcher::Ivf { probes };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at start: {}", load.trim());
    for products in list("FRAME_PRODUCTS", "60,500,5000") {
        let templates: Vec<GrayImage> = (0..products).map(|_| texture(TW, TH, &mut rng)).collect();
        let t = Instant::now();
        let build = BuildParams {
            max_per_product: per,
            ..BuildParams::default()
        };
        let lib = pool.install(|| {
            Library::from_images(
                templates
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        (
                            LibraryProduct {
                                upc: format!("{i:012}"),
                                name: format!("p{i}"),
                                size_m: Some([0.1, 0.15, 0.05]),
                                departments: vec![format!("d{}", i % 8)],
                            },
                            vec![TemplateImage {
                                image: t.clone(),
                                mask: None,
                                colour: None,
                            }],
                        )
                    })
                    .collect(),
                &build,
            )
        })?;
        println!(
            "library: {products} products x {} descriptors, {} IVF lists, built in {:.1} s",
            lib.len() / products,
            lib.ivf().n_lists(),
            t.elapsed().as_secs_f64()
        );
        for (w, h) in [(640, 480), (1280, 1024)] {
            let (img, truth) = frame(w, h, &templates, &mut rng);
            let t = Instant::now();
            let (q, kps) = pool.install(|| describe(&img, params.step, &params.bin_sizes))?;
            let sift = t.elapsed().as_secs_f64();
            let head = format!(
                "{w}x{h}, {products} products, frame bins {:?}, {} queries, {} true products: dsift {sift:.3} s",
                params.bin_sizes,
                kps.len(),
                truth.len()
            );
            let a = pool.install(|| run(&lib, &q, &kps, (w, h), &params, approx))?;
            // The same frame against the library without its calibration, side by side.
            let mut plain = lib.clone();
            plain.calibration = Calibration::neutral(products);
            let u = pool.install(|| run(&plain, &q, &kps, (w, h), &params, approx))?;
            let line = |name: &str, r: &Run| {
                format!(
                    "  {name:<7} {:.3} s/frame (NN {:.3}, voting+peaks {:.3}; NN+voting {:.2} CPU s), {} candidates, true-product recall {:.2}",
                    sift + r.nn + r.voting,
                    r.nn,
                    r.voting,
                    r.cpu,
                    r.cands.len(),
                    recall(&r.cands, &truth)
                )
            };
            println!("{head}");
            println!(
                "{}; calibrated ({} products discounted) ÷ uncalibrated time {:.3}",
                line("uncalib", &u),
                lib.calibration.discounted().len(),
                (sift + a.nn + a.voting) / (sift + u.nn + u.voting)
            );
            if kps.len() as f64 * lib.len() as f64 > max_work {
                println!("  exact   skipped (work > FRAME_MAX_WORK)");
                println!("{}", line(&approx.to_string(), &a));
                continue;
            }
            let e = pool.install(|| run(&lib, &q, &kps, (w, h), &params, Matcher::Exact))?;
            let same = e.best.iter().zip(&a.best).filter(|(x, y)| x == y).count();
            println!("{}", line("exact", &e));
            println!(
                "{}; best product = exact's for {:.1} % of descriptors; {:.2} of exact's top-{} candidates found; speed-up {:.1}x",
                line(&approx.to_string(), &a),
                100.0 * same as f64 / kps.len().max(1) as f64,
                agreement(&e.cands, &a.cands, truth.len()),
                truth.len(),
                (sift + e.nn + e.voting) / (sift + a.nn + a.voting)
            );
        }
    }
    Ok(())
}
