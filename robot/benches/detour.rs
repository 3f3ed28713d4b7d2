//! Times one detour plan (paper IV-B's reactive layer gets stuck; `navigate::detour` plans
//! around): an 8 m window of a store aisle 2.4 m wide, a box across the path 1 m ahead and the
//! path continuing 6 m beyond it. The plan runs inside the control cycle, so its cost is the
//! worst cycle the loop sees while stuck.
//!
//! `cargo bench -p robot --bench detour`

use robot::navigate::detour::{Detour, DetourParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::hint::black_box;
use std::time::Instant;

fn main() {
    // 20 m × 6 m at 0.05 m: shelves along y = 1 and y = 3.4, the aisle between them.
    let (w, h) = (400i64, 120i64);
    let mut g = OccupancyGrid::new(w as usize, h as usize, 0.05, Pose2::default(), Cell::Free);
    for x in 0..w {
        for y in (0..20).chain(68..h) {
            g.set(x, y, Cell::Occupied);
        }
    }
    let pose = Pose2::new(5.0, 1.6, 0.0);
    // A box's face 1 m ahead, 0.3 m wide, on the path y = 1.6.
    let scan: Vec<Point2> = (0..7)
        .map(|k| Point2::new(1.0, -0.15 + 0.05 * k as f64))
        .collect();
    let path: Vec<Point2> = (0..40)
        .map(|k| Point2::new(5.3 + 0.3 * k as f64, 1.6))
        .collect();
    let mut d = Detour::new(DetourParams::default());
    let mut times = Vec::new();
    let mut length = 0.0;
    for i in 0..220 {
        let t = Instant::now();
        let plan = black_box(d.plan(&g, pose, &scan, &path));
        if i >= 20 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        length = plan.map_or(f64::NAN, |p| p.length_m);
    }
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p) as usize];
    println!(
        "detour plan, 8 m window at 0.05 m (161 x 161 cells): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; path {length:.2} m",
        q(0.5),
        q(0.99),
        q(1.0)
    );
}
