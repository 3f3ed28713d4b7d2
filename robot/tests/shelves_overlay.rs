//! Overlays of extracted shelves on the shared maps, for looking at by eye. Writes PNGs only when
//! `SHELVES_OVERLAY_DIR` names a folder; otherwise it checks nothing and returns.

use image::{Rgb, RgbImage};
use imageproc::drawing::draw_line_segment_mut;
use robot::plan::clearance::Clearance;
use robot::plan::segments::{shelf_segments, SegmentMode, SegmentParams};
use robot::plan::shelves::{extract_shelves, ShelfParams};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};
use std::path::PathBuf;

const MAPS: [(&str, &str); 7] = [
    ("vrai_store28", "map.yaml"),
    ("nav2_warehouse", "warehouse.yaml"),
    ("svl_warehouse", "warehouse.yaml"),
    ("aws_bookstore", "map.yaml"),
    ("aws_small_warehouse_005", "map.yaml"),
    ("nav2_depot", "depot.yaml"),
    ("willow_garage_2010", "willow-2010-02-18-0.10.yaml"),
];

fn maps() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps")
}

/// Pixels per cell, so small maps stay legible.
fn scale(g: &OccupancyGrid) -> u32 {
    (2400 / g.width().max(g.height()).max(1)).clamp(1, 4) as u32
}

fn render(g: &OccupancyGrid) -> RgbImage {
    let (w, h) = (g.width(), g.height());
    let k = scale(g);
    let mut img = RgbImage::new(w as u32 * k, h as u32 * k);
    for cy in 0..h {
        for cx in 0..w {
            let c = match g.get(cx as i64, cy as i64) {
                Cell::Free => Rgb([255, 255, 255]),
                Cell::Occupied => Rgb([0, 0, 0]),
                Cell::Unknown => Rgb([170, 170, 200]),
            };
            for i in 0..k {
                for j in 0..k {
                    img.put_pixel(cx as u32 * k + i, (h - 1 - cy) as u32 * k + j, c);
                }
            }
        }
    }
    img
}

fn poly(img: &mut RgbImage, g: &OccupancyGrid, pts: &[Point2], closed: bool, c: Rgb<u8>) {
    let h = g.height() as f32;
    let k = scale(g) as f32;
    let px = |p: Point2| {
        let q = g.world_to_grid(p);
        (q.x as f32 * k, (h - q.y as f32) * k)
    };
    let n = pts.len();
    let edges = if closed { n } else { n.saturating_sub(1) };
    for i in 0..edges {
        draw_line_segment_mut(img, px(pts[i]), px(pts[(i + 1) % n]), c);
    }
}

#[test]
fn overlays() {
    let Ok(out) = std::env::var("SHELVES_OVERLAY_DIR") else {
        return;
    };
    let mut grids: Vec<(String, OccupancyGrid)> = MAPS
        .iter()
        .map(|(d, y)| {
            let m = shared::map_io::load_ros_map(&maps().join(d).join(y)).unwrap();
            (d.to_string(), m.grid)
        })
        .collect();
    for slam in [false, true] {
        let p = robot::synth::SynthParams {
            seed: 0,
            slam_artefacts: slam,
            ..Default::default()
        };
        grids.push((
            format!("synth0_{slam}"),
            robot::synth::generate(&p).unwrap().grid,
        ));
    }
    for (d, g) in &grids {
        let d = d.as_str();
        let t = std::time::Instant::now();
        let shelves = extract_shelves(g, &ShelfParams::default());
        let dt = t.elapsed();
        let t = std::time::Instant::now();
        let clearance = Clearance::new(g);
        let dc = t.elapsed();
        let mut img = render(g);
        for s in &shelves {
            poly(&mut img, g, &s.contour, true, Rgb([0, 90, 255]));
            poly(&mut img, g, &s.corners, true, Rgb([0, 200, 0]));
        }
        for (mode, colour) in [
            (SegmentMode::Line, Rgb([230, 0, 0])),
            (SegmentMode::Contour, Rgb([230, 150, 0])),
        ] {
            let p = SegmentParams {
                mode,
                ..SegmentParams::default()
            };
            let t = std::time::Instant::now();
            let segs = shelf_segments(g, &clearance, &shelves, &p);
            let ds = t.elapsed();
            for seg in &segs.segments {
                poly(&mut img, g, &seg.points, false, colour);
            }
            let total: f64 = segs.segments.iter().map(|s| s.length).sum();
            println!(
                "{d} {mode:?}: {} segments, {total:.1} m, {} dropped entries, {ds:?}",
                segs.segments.len(),
                segs.dropped.len()
            );
        }
        println!("{d}: clearance {dc:?}");
        img.save(PathBuf::from(&out).join(format!("{d}_shelves.png")))
            .unwrap();
        // SHELVES_CROP=map:x0:y0:x1:y1 (overlay pixels) also writes that window.
        if let Ok(spec) = std::env::var("SHELVES_CROP") {
            let f: Vec<&str> = spec.split(':').collect();
            if f.len() == 5 && f[0] == d {
                let n: Vec<u32> = f[1..].iter().map(|v| v.parse().unwrap()).collect();
                let c = image::imageops::crop_imm(&img, n[0], n[1], n[2] - n[0], n[3] - n[1]);
                c.to_image()
                    .save(PathBuf::from(&out).join("crop.png"))
                    .unwrap();
            }
        }
        println!("{d}: {} shelves in {dt:?}", shelves.len());
        for s in &shelves {
            println!(
                "  #{} c=({:.2},{:.2}) {:.2}x{:.2} angle {:.1}° contour {} pts",
                s.id,
                s.center.x,
                s.center.y,
                s.length,
                s.depth,
                s.angle.to_degrees(),
                s.contour.len()
            );
        }
    }
}
