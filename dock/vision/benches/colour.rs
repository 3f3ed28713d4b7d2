//! What the colour step costs beside the rest of a frame's recognition: the dock's default
//! parameters, a library of random colour templates (one per product, with its colour layout),
//! and a 640×480 frame that shows some of them. Prints the time of `recognize_frame` (dense
//! SIFT, exact NN, voting on the luminance) and of `weigh_by_colour` on the candidates it
//! found, per frame, and their ratio. Env: COLOUR_PRODUCTS (default 500), COLOUR_FRAMES
//! (frames timed, default 3).
//!
//! `cargo bench -p vision --bench colour`

use image::{DynamicImage, Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vision::library::{BuildParams, Library, LibraryProduct, TemplateImage};
use vision::recognize::{recognize_frame, weigh_by_colour, Params};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Random rectangles of random colour on a random field.
fn texture(w: u32, h: u32, rng: &mut ChaCha8Rng) -> RgbImage {
    let colour = |rng: &mut ChaCha8Rng| Rgb([rng.random(), rng.random(), rng.random()]);
    let mut img = RgbImage::from_pixel(w, h, colour(rng));
    for _ in 0..(w * h / 60) {
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        let (rw, rh) = (rng.random_range(2..12), rng.random_range(2..12));
        let c = colour(rng);
        for y in y0..(y0 + rh).min(h) {
            for x in x0..(x0 + rw).min(w) {
                img.put_pixel(x, y, c);
            }
        }
    }
    img
}

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let products = env("COLOUR_PRODUCTS", 500).max(1);
    let frames = env("COLOUR_FRAMES", 3).max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let templates: Vec<RgbImage> = (0..products).map(|_| texture(120, 160, &mut rng)).collect();
    let t0 = Instant::now();
    let lib = Library::from_images(
        templates
            .iter()
            .enumerate()
            .map(|(i, t)| {
                (
                    LibraryProduct {
                        upc: format!("{i:012}"),
                        name: format!("product {i}"),
                        size_m: None,
                        departments: vec!["d".into()],
                    },
                    vec![TemplateImage::from_image(
                        &DynamicImage::ImageRgb8(t.clone()),
                        None,
                    )],
                )
            })
            .collect(),
        &BuildParams::default(),
    )?;
    println!(
        "library: {products} products, {} descriptors, built in {:.1} s; {} threads",
        lib.len(),
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    let params = Params::default();
    let (mut recog_s, mut colour_s, mut found) = (0.0, 0.0, 0usize);
    for _ in 0..frames {
        let mut frame = texture(640, 480, &mut rng);
        for k in 0..8 {
            let t = &templates[rng.random_range(0..products)];
            image::imageops::overlay(&mut frame, t, 40 + 150 * (k % 4), 40 + 220 * (k / 4));
        }
        let grey = image::imageops::grayscale(&frame);
        let t = Instant::now();
        let mut cands = recognize_frame(&lib, &grey, &params)?;
        recog_s += t.elapsed().as_secs_f64();
        found += cands.len();
        let t = Instant::now();
        weigh_by_colour(&lib, &frame, &mut cands, params.colour_sigma);
        colour_s += t.elapsed().as_secs_f64();
    }
    let n = frames as f64;
    println!(
        "640x480, per frame: recognize_frame {:.1} ms, weigh_by_colour {:.3} ms on {:.1} candidates \
         ({:.2} % of the frame's recognition)",
        1e3 * recog_s / n,
        1e3 * colour_s / n,
        found as f64 / n,
        100.0 * colour_s / recog_s.max(1e-12)
    );
    Ok(())
}
