//! Timing of the travel-cost matrix on the largest shared maps. Not part of the normal run:
//! `cargo test --release -p robot --test costs_bench -- --ignored --nocapture --test-threads 1`.

use rand::{Rng, SeedableRng};
use robot::plan::clearance::Clearance;
use robot::plan::costs::{polyline_length, CostParams, TravelGraph};
use shared::geometry::Point2;
use shared::map::OccupancyGrid;
use std::path::PathBuf;
use std::time::Instant;

fn free_points(g: &OccupancyGrid, c: &Clearance, n: usize, seed: u64) -> Vec<Point2> {
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let (cx, cy) = (
            rng.random_range(0..g.width() as i64),
            rng.random_range(0..g.height() as i64),
        );
        if c.at_cell(cx, cy) >= 0.3 {
            out.push(g.cell_center(cx, cy));
        }
    }
    out
}

fn bench(map: &str) {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/maps")
        .join(map);
    let t = Instant::now();
    let g = shared::map_io::load_ros_map(&p).expect("map").grid;
    let c = Clearance::new(&g);
    eprintln!(
        "{map} {}×{} at {} m: load + clearance {:.2} s",
        g.width(),
        g.height(),
        g.resolution(),
        t.elapsed().as_secs_f64()
    );
    for working in [0.1, 0.15] {
        for threads in [1, 2] {
            let p = CostParams {
                working_resolution_m: working,
                threads,
                ..CostParams::default()
            };
            let t = Instant::now();
            let tg = TravelGraph::new(&g, &c, &p);
            let built = t.elapsed().as_secs_f64();
            for n in [151, 201] {
                let pts = free_points(&g, &c, n, 11);
                let t = Instant::now();
                let m = tg.cost_matrix(&pts, &pts);
                let secs = t.elapsed().as_secs_f64();
                let reached = m.iter().flatten().filter(|c| c.is_some()).count();
                eprintln!(
                    "  working {working} m, {threads} thread(s): graph {built:.2} s, \
                     {n}×{n} matrix {secs:.2} s ({reached} reachable)"
                );
                if threads == 1 || n != 201 {
                    continue;
                }
                // A tour's worth of paths, and how far the matrix lies above them (each path is
                // drivable, so at least the true shortest length).
                let t = Instant::now();
                let (mut worst, mut sum, mut count) = (0.0_f64, 0.0, 0);
                for i in 0..n - 1 {
                    let (Some(cost), Some(path)) = (m[i][i + 1], tg.path(pts[i], pts[i + 1]))
                    else {
                        continue;
                    };
                    let len = polyline_length(&path);
                    if len > 1.0 {
                        worst = worst.max(cost / len - 1.0);
                        sum += cost / len - 1.0;
                        count += 1;
                    }
                }
                eprintln!(
                    "    {} paths {:.2} s; matrix above path: mean {:.2} %, worst {:.2} % \
                     ({count} pairs)",
                    n - 1,
                    t.elapsed().as_secs_f64(),
                    100.0 * sum / f64::from(count.max(1)),
                    100.0 * worst
                );
            }
        }
    }
}

fn shared_map(rel: &str) -> OccupancyGrid {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/maps")
        .join(rel);
    shared::map_io::load_ros_map(&p).expect("map").grid
}

/// The headline figure: default parameters, nav2_warehouse, 150 points plus a dock.
#[test]
#[ignore = "timing run, see the module doc"]
fn nav2_warehouse_default_matrix() {
    let g = shared_map("nav2_warehouse/warehouse.yaml");
    let c = Clearance::new(&g);
    let t = Instant::now();
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let pts = free_points(&g, &c, 151, 11);
    let m = tg.cost_matrix(&pts, &pts);
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(m.len(), 151);
    eprintln!("nav2_warehouse, defaults: graph + 151×151 matrix {secs:.2} s");
}

#[test]
#[ignore = "timing run, see the module doc"]
fn cost_matrix_timing_on_the_largest_maps() {
    bench("nav2_warehouse/warehouse.yaml");
    bench("svl_warehouse/warehouse.yaml");
}
