//! Simulated camera cost per frame, single-threaded: render (ray casting, blur, drift, noise)
//! and JPEG encoding, at 640×480 and 1280×1024, looking at a densely stocked 6 m shelf side
//! (five rows of facings, a glass span, a box and a person in view) from 0.61 m at 0.5 m/s.
//!
//! `cargo bench -p hil-sim --bench camera` (env `CAMERA_FRAMES`, default 30 per size;
//! `CAMERA_PITCH=-0.26` tilts the camera down that many radians, rendered by azimuth bins;
//! `CAMERA_SAVE=DIR` writes each size's first frame there as a PNG to look at). Times are the
//! thread's CPU time (CLOCK_THREAD_CPUTIME_ID), which other processes on a shared machine
//! disturb far less than wall time; wall time is printed beside them.

use hil_sim::camera::{calibration, CameraParams, CameraView, SceneAssets, SimCamera};
use hil_sim::world::boxes::BoxObstacle;
use hil_sim::world::lidar::Circle;
use hil_sim::world::store::WallMap;
use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::catalog::{Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::stock::{Facing, Section, SideStock, Span, Stocking, STOCK_FORMAT_VERSION};
use std::collections::HashMap;
use std::error::Error;
use std::sync::Arc;
use std::time::Instant;

const PRODUCTS: usize = 40;

/// Packaging-like templates: a base colour, a band, stripes and a dark "logo" block.
fn template(rng: &mut ChaCha8Rng) -> RgbImage {
    let base = [rng.random::<u8>(), rng.random::<u8>(), rng.random::<u8>()];
    let band = [rng.random::<u8>(), rng.random::<u8>(), rng.random::<u8>()];
    let period = rng.random_range(6..20);
    RgbImage::from_fn(240, 360, |x, y| {
        if (120..170).contains(&y) && (40..200).contains(&x) {
            Rgb([20, 20, 30])
        } else if (60..100).contains(&y) {
            Rgb(band)
        } else if (x / period) % 2 == 0 && y > 250 {
            Rgb([240, 240, 240])
        } else {
            Rgb(base)
        }
    })
}

fn store(rng: &mut ChaCha8Rng) -> (Stocking, Catalog, HashMap<String, Vec<RgbImage>>) {
    let mut products = Vec::new();
    let mut images = HashMap::new();
    for i in 0..PRODUCTS {
        let upc = format!("{i:012}");
        products.push(Product {
            upc: upc.clone(),
            name: upc.clone(),
            width_m: rng.random_range(0.05..0.15),
            height_m: rng.random_range(0.1..0.3),
            depth_m: 0.05,
            departments: vec!["d".into()],
            templates: vec![Template {
                image: format!("{upc}.png"),
                mask: None,
            }],
        });
        images.insert(upc, vec![template(rng)]);
    }
    let mut facings = Vec::new();
    for bottom in [0.1, 0.45, 0.8, 1.15, 1.5] {
        let mut along = 0.0;
        while along < 5.85 {
            let p = &products[rng.random_range(0..PRODUCTS)];
            let h: f64 = p.height_m;
            facings.push(Facing {
                upc: p.upc.clone(),
                along_m: along,
                bottom_m: bottom,
                width_m: p.width_m,
                height_m: h.min(0.32),
            });
            along += p.width_m + 0.005;
        }
    }
    let stocking = Stocking {
        version: STOCK_FORMAT_VERSION,
        map: "bench".into(),
        catalog: "bench".into(),
        sides: vec![SideStock {
            shelf: 0,
            side: 0,
            start: Point2::new(1.0, 3.0),
            end: Point2::new(7.0, 3.0),
            sections: vec![Section {
                department: "d".into(),
                start_m: 0.0,
                end_m: 6.0,
            }],
            facings,
            glass: vec![Span {
                start_m: 3.2,
                end_m: 3.8,
            }],
        }],
    };
    let catalog = Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: "bench".into(),
        departments: vec![Department {
            id: "d".into(),
            name: "D".into(),
        }],
        products,
    };
    (stocking, catalog, images)
}

/// This thread's CPU time, ms.
fn cpu_ms() -> f64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID) {
        Ok(ts) => ts.tv_sec() as f64 * 1e3 + ts.tv_nsec() as f64 * 1e-6,
        Err(_) => 0.0,
    }
}

fn main() -> Result<(), Box<dyn Error>> {
    let frames: usize = std::env::var("CAMERA_FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30)
        .max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (stocking, catalog, images) = store(&mut rng);
    // The shelf's cells behind the face, walls around the room.
    let mut grid = OccupancyGrid::new(180, 120, 0.05, Pose2::new(0.0, 0.0, 0.0), Cell::Free);
    for cx in 0..180 {
        for cy in 0..120 {
            let shelf = (20..140).contains(&cx) && (60..80).contains(&cy);
            let wall = cx == 0 || cy == 0 || cx == 179 || cy == 119;
            if shelf || wall {
                grid.set(cx, cy, Cell::Occupied);
            }
        }
    }
    let walls = Arc::new(WallMap::new(Arc::new(grid)));
    let t = Instant::now();
    let assets = Arc::new(SceneAssets::from_images(
        walls, &stocking, &catalog, &images,
    )?);
    println!(
        "assets: {} facings, {} templates prepared in {:.1} ms",
        stocking.sides[0].facings.len(),
        PRODUCTS,
        t.elapsed().as_secs_f64() * 1e3
    );
    let pitch: f64 = std::env::var("CAMERA_PITCH")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let calibration = |w, h| {
        let mut c = calibration(w, h);
        c.mount.pitch = pitch;
        c
    };
    for (w, h) in [(640, 480), (1280, 1024)] {
        let cam = SimCamera::new(
            calibration(w, h),
            Arc::clone(&assets),
            CameraParams::default(),
        )?;
        let (mut render_ms, mut encode_ms, mut bytes) = (Vec::new(), Vec::new(), 0usize);
        let mut wall_ms = Vec::new();
        for i in 0..frames {
            // Driving along the face (heading −x, camera to the right looks at +y).
            let x = 5.0 - 0.05 * i as f64;
            let view = CameraView {
                pose: Pose2::new(x, 3.0 - 0.61, std::f64::consts::PI),
                speed_mps: 0.5,
                yaw_rate_radps: 0.0,
                boxes: vec![BoxObstacle {
                    center: Point2::new(4.6, 2.85),
                    yaw: 0.3,
                    size: [0.3, 0.3],
                }],
                people: vec![Circle {
                    center: Point2::new(4.2, 2.7),
                    radius: 0.2,
                }],
            };
            let (t, c) = (Instant::now(), cpu_ms());
            let img = cam.render(&view, i as f64 * 0.1);
            render_ms.push(cpu_ms() - c);
            wall_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let c = cpu_ms();
            let jpeg = cam.encode(&img)?;
            encode_ms.push(cpu_ms() - c);
            bytes += jpeg.len();
            if let (0, Some(dir)) = (i, std::env::var_os("CAMERA_SAVE")) {
                img.save(std::path::Path::new(&dir).join(format!("camera_{w}x{h}.png")))?;
            }
        }
        let ideal = SimCamera::new(
            calibration(w, h),
            Arc::clone(&assets),
            CameraParams::ideal(),
        )?;
        let mut ideal_ms: Vec<f64> = (0..frames.min(10))
            .map(|i| {
                let view = CameraView {
                    pose: Pose2::new(5.0 - 0.05 * i as f64, 3.0 - 0.61, std::f64::consts::PI),
                    ..CameraView::default()
                };
                let c = cpu_ms();
                let _ = ideal.render(&view, 0.0);
                cpu_ms() - c
            })
            .collect();
        let q = |v: &mut Vec<f64>, p: f64| {
            v.sort_by(f64::total_cmp);
            v[((v.len() - 1) as f64 * p).round() as usize]
        };
        println!(
            "{w}x{h}: ray casting and shading alone (no blur, drift, noise) CPU p50 {:.1} ms",
            q(&mut ideal_ms, 0.5)
        );
        println!(
            "{w}x{h}: render CPU p50 {:.1} ms p90 {:.1} ms (wall p50 {:.1} ms); JPEG q{} CPU p50 {:.1} ms p90 {:.1} ms, {:.0} kB/frame ({frames} frames)",
            q(&mut render_ms, 0.5),
            q(&mut render_ms, 0.9),
            q(&mut wall_ms, 0.5),
            CameraParams::default().jpeg_quality,
            q(&mut encode_ms, 0.5),
            q(&mut encode_ms, 0.9),
            bytes as f64 / frames as f64 / 1e3
        );
    }
    Ok(())
}
