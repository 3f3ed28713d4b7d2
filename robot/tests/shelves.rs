//! Shelf extraction and shelf-side segments on the shared maps and on small hand-made grids.

use robot::plan::shelves::{extract_shelves, Shelf, ShelfParams};
use shared::geometry::Point2;
use std::path::PathBuf;

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel)
}

/// Area of the intersection of two convex counter-clockwise polygons.
fn overlap(a: &[Point2], b: &[Point2]) -> f64 {
    let mut out = a.to_vec();
    for i in 0..b.len() {
        let (p, q) = (b[i], b[(i + 1) % b.len()]);
        let side = |x: Point2| (q - p).cross(x - p);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (s, e) = (input[j], input[(j + 1) % input.len()]);
            let (ds, de) = (side(s), side(e));
            if ds >= 0.0 {
                out.push(s);
            }
            if (ds >= 0.0) != (de >= 0.0) {
                out.push(s.lerp(e, ds / (ds - de)));
            }
        }
    }
    area(&out)
}

fn area(p: &[Point2]) -> f64 {
    (0..p.len())
        .map(|i| p[i].cross(p[(i + 1) % p.len()]))
        .sum::<f64>()
        .abs()
        / 2.0
}

fn iou(a: &[Point2], b: &[Point2]) -> f64 {
    let i = overlap(a, b);
    i / (area(a) + area(b) - i)
}

/// Axis-aligned rectangle from store28's pixel convention (top-left corner, rows counted down
/// from the top of a 432-row image, 0.05 m cells, origin at the map's lower-left corner).
fn store28_rect(v: &serde_json::Value) -> [Point2; 4] {
    let g = |k: &str| v[k].as_f64().unwrap();
    let (x0, x1) = (g("x") * 0.05, (g("x") + g("w")) * 0.05);
    let (y0, y1) = ((432.0 - g("y") - g("h")) * 0.05, (432.0 - g("y")) * 0.05);
    [
        Point2::new(x0, y0),
        Point2::new(x1, y0),
        Point2::new(x1, y1),
        Point2::new(x0, y1),
    ]
}

fn inside(r: &[Point2; 4], p: Point2) -> bool {
    p.x >= r[0].x && p.x <= r[1].x && p.y >= r[0].y && p.y <= r[2].y
}

#[test]
fn store28_matches_ground_truth() {
    let dir = data("maps/vrai_store28");
    let map = shared::map_io::load_ros_map(&dir.join("map.yaml")).unwrap();
    let read = |f: &str| -> Vec<[Point2; 4]> {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(f)).unwrap()).unwrap();
        v["shelves"]
            .as_array()
            .unwrap()
            .iter()
            .map(store28_rect)
            .collect()
    };
    let (truth, forbidden) = (read("shelves.json"), read("forbidden.json"));
    // Store28's ground truth leaves out its 1.2–1.4 m display stands.
    let params = ShelfParams {
        min_shelf_length_m: 1.5,
        ..ShelfParams::default()
    };
    let shelves = extract_shelves(&map.grid, &params);
    // Shelves in the areas the upstream planner ignores are neither required nor extra.
    let counted: Vec<&Shelf> = shelves
        .iter()
        .filter(|s| !forbidden.iter().any(|f| inside(f, s.center)))
        .collect();
    // Greedy one-to-one matching by overlap.
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        for (j, s) in counted.iter().enumerate() {
            let o = iou(&s.corners, t);
            if o > 0.0 {
                pairs.push((o, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut t_used, mut s_used) = (vec![None; truth.len()], vec![false; counted.len()]);
    for (_, i, j) in pairs {
        if t_used[i].is_none() && !s_used[j] {
            t_used[i] = Some(j);
            s_used[j] = true;
        }
    }
    let mut ious = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        let j = t_used[i].unwrap_or_else(|| panic!("truth shelf {i} {t:?} unmatched"));
        let s = counted[j];
        let o = iou(&s.corners, t);
        let inter = overlap(&s.corners, t);
        let (tw, th) = (t[1].x - t[0].x, t[2].y - t[1].y);
        let tc = Point2::new(t[0].x + tw / 2.0, t[0].y + th / 2.0);
        let close = s.center.dist(tc) <= 0.2
            && (s.length - tw.max(th)).abs() <= 0.3
            && (s.depth - tw.min(th)).abs() <= 0.3;
        // The ground truth is drawn in 0.2 m cells and takes in a cell of wall here and
        // there (depths of 0.65-0.75 m for shelves 0.6 m deep) and leaves out corner blocks.
        let covers = inter >= 0.8 * area(t) && inter >= 0.8 * area(&s.corners);
        assert!(
            o >= 0.8 || close || covers,
            "truth {i} {t:?}: best #{} iou {o:.2} centre {:?} {}x{}",
            s.id,
            s.center,
            s.length,
            s.depth
        );
        ious.push(o);
    }
    let extra: Vec<_> = counted
        .iter()
        .zip(&s_used)
        .filter(|(_, used)| !**used)
        .map(|(s, _)| (s.id, s.center))
        .collect();
    assert!(extra.is_empty(), "extra shelves {extra:?}");
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    let good = ious.iter().filter(|&&o| o >= 0.8).count();
    println!(
        "store28: {} shelves, mean IoU {mean:.3}, {good}/{} with IoU ≥ 0.8",
        counted.len(),
        ious.len()
    );
    assert!(
        mean >= 0.83 && good * 4 >= ious.len() * 3,
        "mean {mean}, {good} good"
    );
}
