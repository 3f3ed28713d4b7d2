//! Times one HL step on a UTM-30LX-like scan (1081 beams over 270°) of a store aisle with the
//! photographed shelf 0.6 m to the right, the opposite shelf 1.8 m to the left and three people,
//! and compares it with a naive every-point-against-every-heading free-distance sweep.
//!
//! `cargo bench -p robot --bench avoid`

use robot::navigate::avoid::{Hl, HlParams, ShelfSide, Twist};
use shared::geometry::Point2;
use std::hint::black_box;
use std::time::Instant;

const BEAMS: usize = 1081;
const SCENES: usize = 64;
const WARMUP: usize = 2_000;
const TIMED: usize = 40_000;

/// Range along the beam (c, s) from the origin to the first of the scene's surfaces.
fn cast(c: f64, s: f64, people: &[Point2; 3]) -> f64 {
    let mut r: f64 = 30.0;
    // Shelves: y = -0.6 and y = +1.8 from x = -3 to 9, an end wall at x = 9.
    for (y, sign) in [(-0.6, -1.0), (1.8, 1.0)] {
        if s * sign > 0.0 {
            let t = y / s;
            if (-3.0..=9.0).contains(&(t * c)) {
                r = r.min(t);
            }
        }
    }
    if c > 0.0 {
        let t = 9.0 / c;
        if (-0.6..=1.8).contains(&(t * s)) {
            r = r.min(t);
        }
    }
    for p in people {
        // A person seen by the laser at leg height: a 0.22 m disc.
        let b = p.x * c + p.y * s;
        let disc = b * b - (p.x * p.x + p.y * p.y - 0.22 * 0.22);
        if b > 0.0 && disc >= 0.0 {
            r = r.min(b - disc.sqrt());
        }
    }
    r
}

fn scene(k: usize) -> Vec<Point2> {
    let t = k as f64 / SCENES as f64 * std::f64::consts::TAU;
    let people = [
        Point2::new(1.8 + 0.3 * t.cos(), 0.1 + 0.2 * t.sin()),
        Point2::new(3.2 - 0.4 * t.sin(), 1.0 + 0.3 * t.cos()),
        Point2::new(5.0 + 0.5 * t.cos(), -0.2 + 0.1 * t.sin()),
    ];
    (0..BEAMS)
        .map(|i| {
            let a = (-135.0 + 0.25 * i as f64).to_radians();
            let (s, c) = a.sin_cos();
            let r = cast(c, s, &people);
            Point2::new(r * c, r * s)
        })
        .collect()
}

/// The reference: every point against every heading, no pruning.
fn naive_free(params: &HlParams, headings: &[f64], pts: &[Point2], out: &mut [f64]) {
    let r = params.robot_radius_m + params.safety_margin_m;
    let r2 = r * r;
    for (a, f) in headings.iter().zip(out.iter_mut()) {
        let (s, c) = a.sin_cos();
        let mut best = params.horizon_m;
        for q in pts {
            let along = q.x * c + q.y * s;
            let d2 = q.x * q.x + q.y * q.y;
            let t = if d2 <= r2 {
                if along > 0.0 {
                    0.0
                } else {
                    f64::INFINITY
                }
            } else {
                let across = q.y * c - q.x * s;
                let disc = r2 - across * across;
                if along > 0.0 && disc >= 0.0 {
                    along - disc.sqrt()
                } else {
                    f64::INFINITY
                }
            };
            best = best.min(t);
        }
        *f = best;
    }
}

fn percentiles(mut ns: Vec<u64>) -> (f64, f64, f64, f64) {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    let mean = ns.iter().sum::<u64>() as f64 / ns.len() as f64 / 1e3;
    (at(0.5), at(0.99), ns[ns.len() - 1] as f64 / 1e3, mean)
}

fn main() {
    let scenes: Vec<Vec<Point2>> = (0..SCENES).map(scene).collect();
    let params = HlParams::default();
    let mut hl = Hl::new(params);
    let target = Point2::new(2.0, 0.0);
    let current = Twist {
        v_mps: 0.45,
        w_radps: 0.05,
    };
    let reach = params.horizon_m + params.robot_radius_m + params.safety_margin_m;
    let near: usize = scenes
        .iter()
        .map(|s| s.iter().filter(|q| q.norm() <= reach).count())
        .sum::<usize>()
        / SCENES;
    println!(
        "scene: {BEAMS} beams, {near} points within horizon + inflation (mean), {} headings",
        params.headings
    );

    let mut deflected = 0;
    for k in 0..WARMUP {
        let out = hl.step(
            &scenes[k % SCENES],
            target,
            current,
            0.025,
            ShelfSide::Right,
        );
        if out.heading_rad != 0.0 {
            deflected += 1;
        }
    }
    let mut ns = Vec::with_capacity(TIMED);
    for k in 0..TIMED {
        let pts = &scenes[k % SCENES];
        let t0 = Instant::now();
        let out = hl.step(black_box(pts), target, current, 0.025, ShelfSide::Right);
        ns.push(t0.elapsed().as_nanos() as u64);
        black_box(out);
    }
    let (p50, p99, max, mean) = percentiles(ns);
    println!(
        "Hl::step          p50 {p50:7.1} µs  p99 {p99:7.1} µs  max {max:7.1} µs  mean {mean:7.1} µs  \
         ({TIMED} steps; {deflected}/{WARMUP} warm-up steps deflected)"
    );

    let headings = hl.headings().to_vec();
    let mut naive = vec![0.0; headings.len()];
    let mut worst: f64 = 0.0;
    for pts in &scenes {
        hl.step(pts, target, current, 0.025, ShelfSide::Right);
        naive_free(&params, &headings, pts, &mut naive);
        for (a, b) in hl.free_distances().iter().zip(&naive) {
            worst = worst.max((a - b).abs());
        }
    }
    let mut ns = Vec::with_capacity(TIMED / 10);
    for k in 0..TIMED / 10 {
        let pts = &scenes[k % SCENES];
        let t0 = Instant::now();
        naive_free(&params, &headings, black_box(pts), &mut naive);
        ns.push(t0.elapsed().as_nanos() as u64);
        black_box(&naive);
    }
    let (p50, p99, max, mean) = percentiles(ns);
    println!(
        "naive free dist.  p50 {p50:7.1} µs  p99 {p99:7.1} µs  max {max:7.1} µs  mean {mean:7.1} µs  \
         (free distances only; max |Δ| vs Hl {worst:.2e} m)"
    );
}
