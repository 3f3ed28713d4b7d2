//! Times the whole planner (`robot plan`'s work: load, extract, segments, costs, both tours) on
//! every shared map with shelving and on the default synthetic store.
//!
//! `cargo bench -p robot --bench plan_maps` (needs `../shared/data/maps` beside the checkout).

use robot::plan::planner::{Maps, PlanParams, Planner};
use robot::synth::{generate, SynthParams};
use shared::map::OccupancyGrid;
use shared::map_io::load_ros_map;
use shared::tour::SegmentMode;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let maps_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps");
    println!(
        "{:<32} {:>9} {:>7} {:>5} {:>9} {:>9} {:>9} {:>7} {:>8}",
        "map", "cells", "shelves", "segs", "load s", "extract s", "tours s", "proven", "total s"
    );
    let mut cases: Vec<(String, Option<PathBuf>)> = [
        "vrai_store28/map.yaml",
        "aws_bookstore/map.yaml",
        "svl_warehouse/warehouse.yaml",
        "nav2_warehouse/warehouse.yaml",
    ]
    .iter()
    .map(|m| (m.to_string(), Some(maps_dir.join(m))))
    .collect();
    cases.push(("synth (default)".into(), None));
    for (name, path) in cases {
        let t0 = Instant::now();
        let grid: OccupancyGrid = match &path {
            Some(p) => match load_ros_map(p) {
                Ok(m) => m.grid,
                Err(e) => {
                    println!("{name:<32} skipped: {e}");
                    continue;
                }
            },
            None => match generate(&SynthParams::default()) {
                Ok(s) => s.grid,
                Err(e) => {
                    println!("{name:<32} skipped: {e}");
                    continue;
                }
            },
        };
        let load = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let cells = grid.width() * grid.height();
        let maps = Maps::new(grid, &PlanParams::default());
        let planner = match Planner::new(&maps, &name, PlanParams::default()) {
            Ok(p) => p,
            Err(e) => {
                println!("{name:<32} {e}");
                continue;
            }
        };
        let extract = t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let segs = planner.segments(SegmentMode::Line).segments;
        let result = planner.dock(&segs).and_then(|dock| {
            let line = planner.plan_mode(SegmentMode::Line, dock.pose)?;
            let contour = planner.plan_mode(SegmentMode::Contour, dock.pose)?;
            Ok((line, contour))
        });
        let tours = t2.elapsed().as_secs_f64();
        match result {
            Ok((line, contour)) => println!(
                "{:<32} {:>9} {:>7} {:>5} {:>9.3} {:>9.3} {:>9.3} {:>7} {:>8.3}",
                name,
                cells,
                planner.shelves().len(),
                line.segments.len(),
                load,
                extract,
                tours,
                line.proven_optimal && contour.proven_optimal,
                t0.elapsed().as_secs_f64()
            ),
            Err(e) => println!("{name:<32} {e}"),
        }
    }
}
