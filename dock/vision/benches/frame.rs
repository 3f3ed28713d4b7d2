//! Whole recognition per frame (dense SIFT + per-class NN + voting) at 640×480 and 1280×1024
//! against 60-, 500- and 5000-product libraries, on 2 threads. The libraries are synthetic
//! (random unit descriptors, 120×160 templates), the frames random textures: the cost does not
//! depend on what the pixels show. Env: FRAME_PER_PRODUCT (descriptors per product, default
//! 100), FRAME_BINS (frame bin sizes, default 4), FRAME_MAX_WORK (skip runs above this many
//! query × library descriptor pairs, default 2e10).

use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vision::library::{Library, LibraryProduct, LibraryTemplate, Parts};
use vision::recognize::{recognize_frame, Params};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn library(
    products: usize,
    per: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Library, Box<dyn std::error::Error>> {
    let dim = 128;
    let n = products * per;
    let mut descriptors: Vec<f32> = (0..n * dim).map(|_| rng.random::<f32>()).collect();
    for d in descriptors.chunks_exact_mut(dim) {
        let norm = d.iter().map(|x| x * x).sum::<f32>().sqrt();
        d.iter_mut().for_each(|x| *x /= norm);
    }
    Ok(Library::from_parts(Parts {
        products: (0..products)
            .map(|i| LibraryProduct {
                upc: format!("{i:012}"),
                name: format!("p{i}"),
                size_m: Some([0.1, 0.15, 0.05]),
                departments: vec![format!("d{}", i % 8)],
            })
            .collect(),
        templates: (0..products as u32)
            .map(|product| LibraryTemplate {
                product,
                width: 120,
                height: 160,
            })
            .collect(),
        dim,
        descriptors,
        template_of: (0..n).map(|i| (i / per) as u32).collect(),
        x: (0..n).map(|_| rng.random_range(10.0..110.0)).collect(),
        y: (0..n).map(|_| rng.random_range(10.0..150.0)).collect(),
        scale: (0..n).map(|i| if i % 2 == 0 { 4.0 } else { 8.0 }).collect(),
    })?)
}

fn frame(w: u32, h: u32, rng: &mut ChaCha8Rng) -> GrayImage {
    let mut img = GrayImage::from_pixel(w, h, image::Luma([128]));
    for _ in 0..(w * h / 40) {
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        let v = rng.random_range(0..=255u8);
        for y in y0..(y0 + 6).min(h) {
            for x in x0..(x0 + 6).min(w) {
                img.put_pixel(x, y, image::Luma([v]));
            }
        }
    }
    img
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let per: usize = env("FRAME_PER_PRODUCT", 100);
    let max_work: f64 = env("FRAME_MAX_WORK", 2e10);
    let bins: Vec<usize> = std::env::var("FRAME_BINS")
        .unwrap_or_else(|_| "4".into())
        .split(',')
        .filter_map(|v| v.parse().ok())
        .collect();
    let params = Params {
        bin_sizes: bins,
        ..Params::default()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for products in [60, 500, 5000] {
        let lib = library(products, per, &mut rng)?;
        for (w, h) in [(640, 480), (1280, 1024)] {
            let img = frame(w, h, &mut rng);
            let (q, _) = vision::recognize::describe(&img, params.step, &params.bin_sizes)?;
            let queries = q.len() / 128;
            let work = queries as f64 * lib.len() as f64;
            if work > max_work {
                println!(
                    "{w}x{h}, {products} products x {per}: skipped ({queries} queries x {} descriptors > FRAME_MAX_WORK)",
                    lib.len()
                );
                continue;
            }
            let t = Instant::now();
            let c = pool.install(|| recognize_frame(&lib, &img, &params))?;
            println!(
                "{w}x{h}, {products} products x {per} descriptors, frame bins {:?}: {queries} queries, {:.3} s/frame ({} candidates)",
                params.bin_sizes,
                t.elapsed().as_secs_f64(),
                c.len()
            );
        }
    }
    Ok(())
}
