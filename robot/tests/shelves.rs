//! Shelf extraction and shelf-side segments on the shared maps and on small hand-made grids.

use robot::plan::clearance::Clearance;
use robot::plan::segments::{shelf_segments, SegmentMode, SegmentParams, Segments};
use robot::plan::shelves::{extract_shelves, Shelf, ShelfParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::path::PathBuf;
use std::time::Instant;

mod common;
use common::{area, iou, overlap};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel)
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

/// A free room `w × h` metres at 5 cm with a 0.15 m wall round it.
fn room(w: f64, h: f64) -> OccupancyGrid {
    let res = 0.05;
    let mut g = OccupancyGrid::new(
        (w / res).round() as usize,
        (h / res).round() as usize,
        res,
        Pose2::new(-1.0, 2.0, 0.0),
        Cell::Free,
    );
    let (x1, y1) = (w - 1.0, h + 2.0);
    rect(&mut g, -1.0, 2.0, x1, 2.15, Cell::Occupied);
    rect(&mut g, -1.0, y1 - 0.15, x1, y1, Cell::Occupied);
    rect(&mut g, -1.0, 2.0, -0.85, y1, Cell::Occupied);
    rect(&mut g, x1 - 0.15, 2.0, x1, y1, Cell::Occupied);
    g
}

/// Sets the cells whose centres lie in `[x0, x1) × [y0, y1)` (map metres).
fn rect(g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64, c: Cell) {
    for cy in 0..g.height() as i64 {
        for cx in 0..g.width() as i64 {
            let p = g.cell_center(cx, cy);
            if p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1 {
                g.set(cx, cy, c);
            }
        }
    }
}

/// An outline one cell thick round `[x0, x1) × [y0, y1)`, filled with `inside`.
fn outlined(g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64, inside: Cell) {
    rect(g, x0, y0, x1, y1, Cell::Occupied);
    let t = g.resolution();
    rect(g, x0 + t, y0 + t, x1 - t, y1 - t, inside);
}

fn corners(x0: f64, y0: f64, x1: f64, y1: f64) -> [Point2; 4] {
    [
        Point2::new(x0, y0),
        Point2::new(x1, y0),
        Point2::new(x1, y1),
        Point2::new(x0, y1),
    ]
}

/// The shelf best overlapping `want`, which it must match closely.
fn shelf_like<'a>(shelves: &'a [Shelf], want: &[Point2; 4], min_iou: f64) -> &'a Shelf {
    let best = shelves
        .iter()
        .max_by(|a, b| iou(&a.corners, want).total_cmp(&iou(&b.corners, want)))
        .expect("a shelf");
    let o = iou(&best.corners, want);
    assert!(o >= min_iou, "iou {o} for {best:?}");
    best
}

/// Checks what every segment must satisfy, and returns the total length.
fn check_segments(
    grid: &OccupancyGrid,
    clearance: &Clearance,
    shelves: &[Shelf],
    segs: &Segments,
    p: &SegmentParams,
) -> f64 {
    let mut total = 0.0;
    for s in &segs.segments {
        assert!(s.points.len() >= 2, "{s:?}");
        let shelf = &shelves[s.shelf];
        assert_eq!(shelf.id, s.shelf);
        let len: f64 = s.points.windows(2).map(|w| w[0].dist(w[1])).sum();
        assert!((len - s.length).abs() < 1e-6 && len >= p.min_segment_m - 1e-9);
        for q in &s.points {
            assert!(
                clearance.at(grid, *q) >= p.robot_radius_m,
                "{q:?} too close to obstacles"
            );
        }
        for w in s.points.windows(2) {
            let d = w[1] - w[0];
            if d.norm() > 1e-9 {
                // The shelf (its nearest point) lies to the right of the direction of travel.
                let near = nearest_on_box(&shelf.corners, w[0].lerp(w[1], 0.5));
                assert!(d.cross(near - w[0]) < 0.0, "{s:?} runs the wrong way");
            }
        }
        if p.mode == SegmentMode::Line {
            let (a, b) = (shelf.corners[s.side], shelf.corners[(s.side + 1) % 4]);
            let n = Point2::new((b - a).y, -(b - a).x).normalized();
            for q in &s.points {
                assert!(
                    ((*q - a).dot(n) - p.offset_m).abs() < 1e-9,
                    "{q:?} not offset"
                );
            }
        }
        total += s.length;
    }
    total
}

/// The point of the box outline `c` nearest to `q`.
fn nearest_on_box(c: &[Point2; 4], q: Point2) -> Point2 {
    (0..4)
        .map(|k| {
            let (a, b) = (c[k], c[(k + 1) % 4]);
            let t = ((q - a).dot(b - a) / (b - a).dot(b - a)).clamp(0.0, 1.0);
            a.lerp(b, t)
        })
        .min_by(|x, y| x.dist(q).total_cmp(&y.dist(q)))
        .unwrap()
}

fn segments(grid: &OccupancyGrid, shelves: &[Shelf], mode: SegmentMode) -> (Segments, f64) {
    let clearance = Clearance::new(grid);
    let p = SegmentParams {
        mode,
        ..SegmentParams::default()
    };
    let segs = shelf_segments(grid, &clearance, shelves, &p);
    let total = check_segments(grid, &clearance, shelves, &segs, &p);
    (segs, total)
}

fn sides_with_segments(segs: &Segments, shelf: usize) -> Vec<usize> {
    let mut v: Vec<usize> = segs
        .segments
        .iter()
        .filter(|s| s.shelf == shelf)
        .map(|s| s.side)
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The side of `s` whose outward normal points most along `dir`.
fn side_facing(s: &Shelf, dir: Point2) -> usize {
    (0..4)
        .max_by(|&i, &j| {
            let n = |k: usize| {
                let d = s.corners[(k + 1) % 4] - s.corners[k];
                Point2::new(d.y, -d.x).normalized().dot(dir)
            };
            n(i).total_cmp(&n(j))
        })
        .unwrap()
}

#[test]
fn solid_block_gets_four_clockwise_sides() {
    let mut g = room(12.0, 8.0);
    rect(&mut g, 3.0, 5.0, 7.0, 6.2, Cell::Occupied);
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    let s = shelf_like(&shelves, &corners(3.0, 5.0, 7.0, 6.2), 0.95);
    assert!(
        (s.length - 4.0).abs() < 0.06 && (s.depth - 1.2).abs() < 0.06,
        "{s:?}"
    );
    assert!(s.angle.abs() < 0.01);
    let (line, line_len) = segments(&g, &shelves, SegmentMode::Line);
    assert_eq!(sides_with_segments(&line, 0), vec![0, 1, 2, 3]);
    assert!(line.dropped.is_empty(), "{:?}", line.dropped);
    assert!((line_len - 2.0 * (s.length + s.depth)).abs() < 1e-6);
    let (contour, contour_len) = segments(&g, &shelves, SegmentMode::Contour);
    assert_eq!(sides_with_segments(&contour, 0), vec![0, 1, 2, 3]);
    // The grown outline adds the rounded corners: a quarter circle of 0.61 m at each.
    let corners_len = 2.0 * std::f64::consts::PI * 0.61;
    assert!(
        (contour_len - line_len - corners_len).abs() < 0.25,
        "{contour_len} vs {line_len}"
    );
}

#[test]
fn outlines_with_unknown_or_free_interiors() {
    for inside in [Cell::Unknown, Cell::Free] {
        let mut g = room(12.0, 9.0);
        outlined(&mut g, 2.0, 4.0, 8.0, 5.0, inside);
        outlined(&mut g, 2.0, 7.0, 6.0, 8.5, inside);
        let shelves = extract_shelves(&g, &ShelfParams::default());
        assert_eq!(shelves.len(), 2, "{inside:?}: {shelves:?}");
        shelf_like(&shelves, &corners(2.0, 4.0, 8.0, 5.0), 0.9);
        shelf_like(&shelves, &corners(2.0, 7.0, 6.0, 8.5), 0.9);
        let (segs, _) = segments(&g, &shelves, SegmentMode::Line);
        for s in &shelves {
            assert_eq!(sides_with_segments(&segs, s.id), vec![0, 1, 2, 3]);
        }
    }
}

#[test]
fn outline_with_gaps_is_closed() {
    let mut g = room(12.0, 8.0);
    outlined(&mut g, 2.0, 4.0, 8.0, 5.0, Cell::Unknown);
    // Gaps of 0.3 m every metre along both long sides.
    let mut x = 2.5;
    while x < 7.5 {
        rect(&mut g, x, 3.9, x + 0.3, 4.1, Cell::Free);
        rect(&mut g, x, 4.9, x + 0.3, 5.1, Cell::Free);
        x += 1.0;
    }
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    shelf_like(&shelves, &corners(2.0, 4.0, 8.0, 5.0), 0.85);
}

#[test]
fn shelf_against_a_wall() {
    let mut g = room(12.0, 8.0);
    // Against the top wall (inner face at y = 9.85), 0.6 m deep.
    rect(&mut g, 3.0, 9.25, 8.0, 9.85, Cell::Occupied);
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    let s = shelf_like(&shelves, &corners(3.0, 9.25, 8.0, 9.85), 0.85);
    assert!(
        (s.depth - 0.6).abs() < 0.08,
        "the wall is not part of the shelf: {s:?}"
    );
    let wall_side = side_facing(s, Point2::new(0.0, 1.0));
    for mode in [SegmentMode::Line, SegmentMode::Contour] {
        let (segs, _) = segments(&g, &shelves, mode);
        let sides = sides_with_segments(&segs, s.id);
        assert!(!sides.contains(&wall_side), "{mode:?}: {sides:?}");
        assert_eq!(sides.len(), 3, "{mode:?}: {sides:?}");
        assert!(
            segs.dropped
                .iter()
                .any(|d| d.side == wall_side && d.length_m > 4.0),
            "{:?}",
            segs.dropped
        );
    }
}

#[test]
fn walls_pillars_and_clutter_are_not_shelves() {
    let mut g = room(14.0, 10.0);
    // A partition wall with a door, pillars, a small table, and speckle.
    rect(&mut g, 6.0, 2.15, 6.15, 7.0, Cell::Occupied);
    rect(&mut g, 6.0, 8.2, 6.15, 11.85, Cell::Occupied);
    for (x, y) in [(2.0, 5.0), (2.0, 9.0), (10.0, 5.0), (10.0, 9.0)] {
        rect(&mut g, x, y, x + 0.4, y + 0.4, Cell::Occupied);
    }
    rect(&mut g, 8.0, 7.0, 8.7, 7.6, Cell::Occupied);
    // Speckle on 0.2 % of the cells (the synthetic SLAM maps have 0.05–0.15 %).
    let mut state = 12345u64;
    for _ in 0..112 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let (cx, cy) = ((state >> 20) % 280, (state >> 40) % 200);
        g.set(cx as i64, cy as i64, Cell::Occupied);
    }
    let none = extract_shelves(&g, &ShelfParams::default());
    assert!(none.is_empty(), "{none:?}");
    // A real shelf among all that is still found, alone.
    rect(&mut g, 8.0, 10.0, 12.0, 11.0, Cell::Occupied);
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    shelf_like(&shelves, &corners(8.0, 10.0, 12.0, 11.0), 0.8);
}

#[test]
fn an_obstacle_near_a_side_trims_its_segment() {
    let mut g = room(12.0, 8.0);
    rect(&mut g, 2.0, 5.0, 8.0, 6.0, Cell::Occupied);
    // A pillar 0.3 m below the middle of the bottom side.
    rect(&mut g, 4.8, 4.3, 5.2, 4.7, Cell::Occupied);
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    let bottom = side_facing(&shelves[0], Point2::new(0.0, -1.0));
    let (segs, _) = segments(&g, &shelves, SegmentMode::Line);
    let pieces: Vec<_> = segs.segments.iter().filter(|s| s.side == bottom).collect();
    assert_eq!(pieces.len(), 2, "{pieces:?}");
    let kept: f64 = pieces.iter().map(|s| s.length).sum();
    let gone: f64 = segs
        .dropped
        .iter()
        .filter(|d| d.side == bottom)
        .map(|d| d.length_m)
        .sum();
    assert!((kept + gone - 6.0).abs() < 0.05, "{kept} + {gone}");
    assert!(gone > 0.4 && gone < 2.0, "{:?}", segs.dropped);
}

#[test]
fn contour_follows_an_irregular_shelf() {
    let mut g = room(12.0, 8.0);
    // A gondola with a deeper end stand on its right.
    rect(&mut g, 2.0, 5.0, 6.0, 6.0, Cell::Occupied);
    rect(&mut g, 6.0, 4.8, 7.0, 6.2, Cell::Occupied);
    let shelves = extract_shelves(&g, &ShelfParams::default());
    assert_eq!(shelves.len(), 1, "{shelves:?}");
    assert!(shelves[0].contour.len() > 4, "{:?}", shelves[0].contour);
    let (line, line_len) = segments(&g, &shelves, SegmentMode::Line);
    let (contour, contour_len) = segments(&g, &shelves, SegmentMode::Contour);
    assert_eq!(sides_with_segments(&line, 0), vec![0, 1, 2, 3]);
    assert_eq!(sides_with_segments(&contour, 0), vec![0, 1, 2, 3]);
    assert!(contour_len > line_len + 1.0, "{contour_len} vs {line_len}");
    println!("irregular shelf: line {line_len:.2} m, contour {contour_len:.2} m");
}

fn shared_map(dir: &str, yaml: &str) -> OccupancyGrid {
    shared::map_io::load_ros_map(&data("maps").join(dir).join(yaml))
        .unwrap()
        .grid
}

#[test]
fn shared_maps_find_their_shelving() {
    // (map, yaml, fewest shelves expected): the rack rows, bookcases and box stacks seen on the
    // overlays; maps without shelving must merely run. The time is printed, not asserted: a
    // loaded CI machine is no benchmark (the planner's bench measures it).
    let maps = [
        ("nav2_warehouse", "warehouse.yaml", 12),
        ("svl_warehouse", "warehouse.yaml", 10),
        ("aws_bookstore", "map.yaml", 8),
        ("aws_small_warehouse_005", "map.yaml", 0),
        ("nav2_depot", "depot.yaml", 0),
        ("willow_garage_2010", "willow-2010-02-18-0.10.yaml", 0),
    ];
    for (dir, yaml, at_least) in maps {
        let g = shared_map(dir, yaml);
        let t = Instant::now();
        let shelves = extract_shelves(&g, &ShelfParams::default());
        let clearance = Clearance::new(&g);
        let mut totals = Vec::new();
        for mode in [SegmentMode::Line, SegmentMode::Contour] {
            let p = SegmentParams {
                mode,
                ..SegmentParams::default()
            };
            let segs = shelf_segments(&g, &clearance, &shelves, &p);
            totals.push(check_segments(&g, &clearance, &shelves, &segs, &p));
        }
        let dt = t.elapsed();
        println!(
            "{dir}: {} shelves, line {:.1} m, contour {:.1} m, {dt:?}",
            shelves.len(),
            totals[0],
            totals[1]
        );
        assert!(
            shelves.len() >= at_least,
            "{dir}: {} shelves",
            shelves.len()
        );
        for (i, s) in shelves.iter().enumerate() {
            assert_eq!(s.id, i);
            assert!(s.length >= 1.0 && s.depth >= 0.4 && s.depth <= 3.0, "{s:?}");
        }
        if at_least > 0 {
            assert!(
                totals[0] > 0.0 && totals[1] >= totals[0],
                "{dir}: {totals:?}"
            );
        }
    }
}
