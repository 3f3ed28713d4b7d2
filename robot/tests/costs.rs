//! Travel costs against cases with known answers, and on the shared store maps.

use rand::{Rng, SeedableRng};
use robot::plan::clearance::Clearance;
use robot::plan::costs::{polyline_length, CostParams, TravelGraph};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::path::PathBuf;
use std::time::Instant;

const R: f64 = 0.25;

/// An empty `w_m × h_m` room with one-cell walls around it.
fn room(w_m: f64, h_m: f64, res: f64) -> OccupancyGrid {
    let (w, h) = ((w_m / res).round() as i64, (h_m / res).round() as i64);
    let mut g = OccupancyGrid::new(w as usize, h as usize, res, Pose2::default(), Cell::Free);
    for cx in 0..w {
        g.set(cx, 0, Cell::Occupied);
        g.set(cx, h - 1, Cell::Occupied);
    }
    for cy in 0..h {
        g.set(0, cy, Cell::Occupied);
        g.set(w - 1, cy, Cell::Occupied);
    }
    g
}

/// Marks the cells whose centres lie in `[x0, x1] × [y0, y1]` (metres) occupied.
fn fill(g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64) {
    for cy in 0..g.height() as i64 {
        for cx in 0..g.width() as i64 {
            let c = g.cell_center(cx, cy);
            if c.x >= x0 && c.x <= x1 && c.y >= y0 && c.y <= y1 {
                g.set(cx, cy, Cell::Occupied);
            }
        }
    }
}

/// Asserts every vertex and every point sampled at a quarter cell along each piece has
/// clearance ≥ R.
fn assert_drivable(g: &OccupancyGrid, c: &Clearance, path: &[Point2]) {
    let step = g.resolution() / 4.0;
    for w in path.windows(2) {
        let n = (w[0].dist(w[1]) / step).ceil().max(1.0) as usize;
        for i in 0..=n {
            let p = w[0].lerp(w[1], i as f64 / n as f64);
            assert!(
                c.at(g, p) >= R,
                "{p:?} on {:?}–{:?} too close: {}",
                w[0],
                w[1],
                c.at(g, p)
            );
        }
    }
    for &p in path {
        assert!(c.at(g, p) >= R, "vertex {p:?}");
    }
}

/// `path(a, b)` agrees with the matrix value `cost`: no longer, no shorter than a straight line,
/// ends where asked (for free points), drivable.
fn assert_path_consistent(
    tg: &TravelGraph,
    g: &OccupancyGrid,
    c: &Clearance,
    a: Point2,
    b: Point2,
    cost: f64,
) -> Vec<Point2> {
    let path = tg.path(a, b).expect("path where the matrix has a cost");
    let len = polyline_length(&path);
    assert!(len <= cost + 1e-6, "path {len} longer than cost {cost}");
    assert!(len >= a.dist(b) - 1e-9);
    assert_eq!((path[0], path[path.len() - 1]), (a, b));
    assert_drivable(g, c, &path);
    path
}

/// Whether the robot fits in cell `(cx, cy)` with `margin` to spare: clear of obstacles and of
/// the map border (outside the map is unknown, so an obstacle).
fn fits(g: &OccupancyGrid, c: &Clearance, cx: i64, cy: i64, margin: f64) -> bool {
    let res = g.resolution();
    let inside = |v: i64, n: usize| (v as f64 + 0.5).min(n as f64 - v as f64 - 0.5) * res;
    let need = R + margin;
    c.at_cell(cx, cy) >= need && inside(cx, g.width()) >= need && inside(cy, g.height()) >= need
}

/// Free points (a little room to spare around the robot) drawn uniformly from the map.
fn free_points(g: &OccupancyGrid, c: &Clearance, n: usize, seed: u64) -> Vec<Point2> {
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let (cx, cy) = (
            rng.random_range(0..g.width() as i64),
            rng.random_range(0..g.height() as i64),
        );
        if fits(g, c, cx, cy, 0.05) {
            out.push(g.cell_center(cx, cy));
        }
    }
    out
}

fn shared_map(rel: &str) -> OccupancyGrid {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/maps")
        .join(rel);
    shared::map_io::load_ros_map(&p).expect("shared map").grid
}

#[test]
fn open_room_costs_are_straight_line_distances() {
    let g = room(20.0, 12.0, 0.05);
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let pts = free_points(&g, &c, 25, 1);
    let m = tg.cost_matrix(&pts, &pts);
    let mut worst = 0.0_f64;
    for (i, a) in pts.iter().enumerate() {
        for (j, b) in pts.iter().enumerate() {
            let cost = m[i][j].expect("open room is connected");
            let straight = a.dist(*b);
            assert!(
                cost >= straight - 1e-9 && cost <= straight * 1.01 + 1e-3,
                "{cost} vs {straight}"
            );
            worst = worst.max(cost - straight);
            if i != j {
                assert_path_consistent(&tg, &g, &c, *a, *b, cost);
            }
        }
    }
    eprintln!("open room: worst excess over straight line {worst:.2e} m");
}

/// Shortest path for the disc around the axis-aligned square `[cx ± h]²` from `a` (left of it) to
/// `b` (right of it): tangent to an inflated corner, along the inflated side, tangent from the
/// other corner, over the top or under the bottom, whichever is shorter.
fn around_the_square(a: Point2, b: Point2, centre: Point2, h: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    // `v` runs from a corner to a point on its left; the arc ends at the top of the corner circle.
    let wrap = |v: Point2| {
        let d = v.norm();
        let mut phi = v.y.atan2(v.x);
        if phi < 0.0 {
            phi += 2.0 * PI;
        }
        let arc = phi - (R / d).acos() - FRAC_PI_2;
        assert!(arc >= 0.0, "the tangent does not touch the corner");
        (d * d - R * R).sqrt() + R * arc
    };
    let over = |a: Point2, b: Point2| {
        let tl = Point2::new(centre.x - h, centre.y + h);
        let tr = Point2::new(centre.x + h, centre.y + h);
        let vb = b - tr;
        wrap(a - tl) + 2.0 * h + wrap(Point2::new(-vb.x, vb.y))
    };
    let flip = |p: Point2| Point2::new(p.x, 2.0 * centre.y - p.y);
    over(a, b).min(over(flip(a), flip(b)))
}

#[test]
fn detour_around_a_block_matches_the_analytic_length() {
    for res in [0.05, 0.03] {
        let mut g = room(16.0, 10.0, res);
        let centre = Point2::new(8.0, 5.0);
        fill(&mut g, 7.0, 4.0, 9.0, 6.0);
        let c = Clearance::new(&g);
        let tg = TravelGraph::new(&g, &c, &CostParams::default());
        for (a, b) in [
            (Point2::new(3.0, 5.0), Point2::new(13.0, 5.0)),
            (Point2::new(2.5, 5.4), Point2::new(13.5, 5.9)),
            (Point2::new(6.0, 4.8), Point2::new(10.0, 5.3)),
        ] {
            let exact = around_the_square(a, b, centre, 1.0);
            let cost = tg.cost_matrix(&[a], &[b])[0][0].expect("around the block");
            let path = assert_path_consistent(&tg, &g, &c, a, b, cost);
            let len = polyline_length(&path);
            eprintln!(
                "res {res}: {a:?}→{b:?} exact {exact:.4}, matrix {cost:.4} (+{:.2} %), \
                 path {len:.4} (+{:.2} %)",
                (cost / exact - 1.0) * 100.0,
                (len / exact - 1.0) * 100.0
            );
            // Fitting cells reach up to half a cell diagonal into the inflated block; a piece
            // must avoid every cell it touches, which keeps it up to a cell outside.
            assert!(
                cost >= exact - res && cost <= exact * 1.03 + res,
                "{cost} vs {exact}"
            );
            assert!(
                len >= exact - res && len <= exact * 1.005 + res,
                "{len} vs {exact}"
            );
        }
    }
}

#[test]
fn enclosed_targets_are_unreachable() {
    let mut g = room(12.0, 8.0, 0.05);
    // A closed box, walls 0.1 m thick, interior 2 × 2 m.
    fill(&mut g, 7.0, 3.0, 9.2, 3.1);
    fill(&mut g, 7.0, 5.1, 9.2, 5.2);
    fill(&mut g, 7.0, 3.0, 7.1, 5.2);
    fill(&mut g, 9.1, 3.0, 9.2, 5.2);
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let outside = [Point2::new(2.0, 2.0), Point2::new(10.5, 6.5)];
    let inside = [Point2::new(7.7, 3.7), Point2::new(8.5, 4.5)];
    let all: Vec<Point2> = outside.iter().chain(&inside).copied().collect();
    let m = tg.cost_matrix(&all, &all);
    for i in 0..4 {
        for j in 0..4 {
            let same_side = (i < 2) == (j < 2);
            assert_eq!(m[i][j].is_some(), same_side, "{i}→{j}: {:?}", m[i][j]);
            assert_eq!(tg.path(all[i], all[j]).is_some(), same_side);
        }
    }
    // A point inside a shelf, farther than the snap radius from free space.
    let mut g2 = room(12.0, 8.0, 0.05);
    fill(&mut g2, 4.0, 2.0, 8.0, 6.0);
    let c2 = Clearance::new(&g2);
    let tg2 = TravelGraph::new(&g2, &c2, &CostParams::default());
    let m2 = tg2.cost_matrix(&[Point2::new(6.0, 4.0)], &[Point2::new(1.0, 1.0)]);
    assert_eq!(m2, vec![vec![None]]);
}

#[test]
fn points_just_inside_blocked_space_are_snapped() {
    let mut g = room(12.0, 8.0, 0.05);
    fill(&mut g, 4.0, 2.0, 8.0, 6.0);
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    // 0.1 m too close to the block's left face (the robot fits from x = 3.75 outward).
    let near = Point2::new(3.85, 4.0);
    assert!(c.at(&g, near) < R);
    let far = Point2::new(1.0, 4.0);
    let cost = tg.cost_matrix(&[near], &[far])[0][0].expect("snapped");
    assert!((cost - 2.75).abs() < 0.1, "{cost}");
    let path = tg.path(near, far).expect("snapped");
    assert!(path[0].dist(near) <= 0.2 && path[0] != near);
    assert_drivable(&g, &c, &path);
}

#[test]
fn gaps_narrower_than_the_robot_block_and_wider_ones_pass() {
    for res in [0.05, 0.03] {
        for (gap, passes) in [(2.0 * R - 0.1, false), (2.0 * R + 0.1, true)] {
            let mut g = room(10.0, 6.0, res);
            // A wall across the room at x ∈ [4.9, 5.1] with a gap centred at y = 1.5.
            fill(&mut g, 4.9, 0.0, 5.1, 1.5 - gap / 2.0);
            fill(&mut g, 4.9, 1.5 + gap / 2.0, 5.1, 6.0);
            let c = Clearance::new(&g);
            let tg = TravelGraph::new(&g, &c, &CostParams::default());
            let (a, b) = (Point2::new(2.0, 4.0), Point2::new(8.0, 4.0));
            let cost = tg.cost_matrix(&[a], &[b])[0][0];
            assert_eq!(cost.is_some(), passes, "res {res}, gap {gap}: {cost:?}");
            if let Some(cost) = cost {
                let via_gap = a.dist(Point2::new(5.0, 1.5)) + Point2::new(5.0, 1.5).dist(b);
                assert!(
                    cost >= via_gap - 0.05 && cost <= via_gap * 1.03,
                    "{cost} vs {via_gap}"
                );
                assert_path_consistent(&tg, &g, &c, a, b, cost);
            } else {
                assert!(tg.path(a, b).is_none());
            }
        }
    }
}

#[test]
fn costs_are_symmetric_on_a_mirror_symmetric_map() {
    let mut g = room(16.0, 10.0, 0.05);
    // Blocks mirrored about x = 8.
    for (x0, y0, x1, y1) in [
        (3.0, 2.0, 5.0, 8.0),
        (6.5, 0.0, 7.0, 6.0),
        (1.0, 8.5, 6.0, 9.0),
    ] {
        fill(&mut g, x0, y0, x1, y1);
        fill(&mut g, 16.0 - x1, y0, 16.0 - x0, y1);
    }
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let left: Vec<Point2> = free_points(&g, &c, 60, 5)
        .into_iter()
        .filter(|p| p.x < 8.0)
        .take(12)
        .collect();
    let mirrored: Vec<Point2> = left.iter().map(|p| Point2::new(16.0 - p.x, p.y)).collect();
    let all: Vec<Point2> = left.iter().chain(&mirrored).copied().collect();
    let m = tg.cost_matrix(&all, &all);
    let n = left.len();
    let mut detours = 0;
    for i in 0..all.len() {
        for j in 0..all.len() {
            let (a, b) = (m[i][j].expect("connected"), m[j][i].expect("connected"));
            assert!((a - b).abs() <= 1e-6 * a.max(1.0), "{i}↔{j}: {a} vs {b}");
            if i < n && j < n {
                let mirror = m[i + n][j + n].expect("connected");
                assert!(
                    (a - mirror).abs() <= 0.02 * a + 0.05,
                    "{i}→{j}: {a} vs mirror {mirror}"
                );
            }
            detours += usize::from(a > all[i].dist(all[j]) * 1.05);
        }
    }
    // The blocks make many pairs go around something.
    assert!(detours > all.len() * 4, "only {detours} detours");
}

#[test]
fn store28_path_goes_around_a_shelf() {
    let g = shared_map("vrai_store28/map.yaml");
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    // Shelf 6 of shelves.json: pixels x 137..655, rows 188..215 → map x 6.85..32.75 m,
    // y 10.8..12.2 m. Points 0.6 m below and above its middle.
    let (a, b) = (Point2::new(20.0, 10.2), Point2::new(20.0, 12.8));
    assert!(
        c.at(&g, a) >= R && c.at(&g, b) >= R,
        "test points must be free"
    );
    let cost = tg.cost_matrix(&[a], &[b])[0][0].expect("both sides of a shelf connect");
    let path = assert_path_consistent(&tg, &g, &c, a, b, cost);
    let len = polyline_length(&path);
    // Around either end of a 26 m shelf: at least twice the distance to the nearer end.
    assert!(len > 2.0 * (32.75_f64 - 20.0).min(20.0 - 6.85), "{len}");
    assert!(cost >= len && cost <= len * 1.03, "{cost} vs path {len}");
    eprintln!(
        "store28 across shelf 6: straight {:.2}, path {len:.2}, matrix {cost:.2}",
        a.dist(b)
    );
}

/// Timing on the largest shared map: ~150 points, the full matrix, on all cores.
#[test]
fn nav2_warehouse_matrix_is_fast_and_consistent() {
    let t0 = Instant::now();
    let g = shared_map("nav2_warehouse/warehouse.yaml");
    let c = Clearance::new(&g);
    let t1 = Instant::now();
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let t2 = Instant::now();
    let pts = free_points(&g, &c, 151, 11);
    let m = tg.cost_matrix(&pts, &pts);
    let t3 = Instant::now();
    eprintln!(
        "nav2_warehouse {}×{}: load+clearance {:.2} s, graph {:.2} s, 151×151 matrix {:.2} s",
        g.width(),
        g.height(),
        (t1 - t0).as_secs_f64(),
        (t2 - t1).as_secs_f64(),
        (t3 - t2).as_secs_f64()
    );
    let mut reachable = 0;
    for i in 0..pts.len() {
        assert_eq!(m[i][i], Some(0.0));
        for j in 0..pts.len() {
            assert_eq!(m[i][j].is_some(), m[j][i].is_some());
            if let (Some(a), Some(b)) = (m[i][j], m[j][i]) {
                reachable += 1;
                assert!((a - b).abs() <= 1e-6 * a.max(1.0));
                assert!(a >= pts[i].dist(pts[j]) - 1e-9);
            }
        }
    }
    assert!(
        reachable > pts.len() * pts.len() / 2,
        "{reachable} reachable pairs"
    );
    let mut rng = rand::rngs::SmallRng::seed_from_u64(2);
    let t4 = Instant::now();
    let mut checked = 0;
    while checked < 20 {
        let (i, j) = (
            rng.random_range(0..pts.len()),
            rng.random_range(0..pts.len()),
        );
        if let Some(cost) = m[i][j] {
            let path = assert_path_consistent(&tg, &g, &c, pts[i], pts[j], cost);
            assert!(polyline_length(&path) >= cost / 1.03 - 0.05);
            checked += 1;
        }
    }
    eprintln!("20 paths {:.3} s", t4.elapsed().as_secs_f64());
}

#[test]
fn results_do_not_depend_on_threads_or_repetition() {
    let g = shared_map("vrai_store28/map.yaml");
    let c = Clearance::new(&g);
    let one = TravelGraph::new(
        &g,
        &c,
        &CostParams {
            threads: 1,
            ..CostParams::default()
        },
    );
    let two = TravelGraph::new(
        &g,
        &c,
        &CostParams {
            threads: 2,
            ..CostParams::default()
        },
    );
    let pts = free_points(&g, &c, 41, 4);
    let (m1, m2) = (one.cost_matrix(&pts, &pts), two.cost_matrix(&pts, &pts));
    assert_eq!(m1, m2);
    assert_eq!(m1, two.cost_matrix(&pts, &pts));
    // Sources and targets of different sets and sizes, as the planner asks (ends → starts).
    let (ends, starts) = (&pts[..15], &pts[15..]);
    let sub = two.cost_matrix(ends, starts);
    assert_eq!(sub.len(), 15);
    for (i, row) in sub.iter().enumerate() {
        assert_eq!(row.len(), starts.len());
        for (j, &v) in row.iter().enumerate() {
            assert_eq!(v, m1[i][15 + j]);
        }
    }
    for w in pts.windows(2).take(10) {
        assert_eq!(one.path(w[0], w[1]), two.path(w[0], w[1]));
    }
    assert!(two.cost_matrix(&[], &pts).is_empty());
    assert!(two.cost_matrix(&pts[..2], &[]).iter().all(Vec::is_empty));
}

#[test]
fn rotated_map_origin_and_points_off_the_map() {
    // The same block-in-a-room as above, on a grid whose origin is rotated and shifted.
    let origin = Pose2::new(3.0, -2.0, 0.6);
    let res = 0.05;
    let (w, h) = (320, 200);
    let mut g = OccupancyGrid::new(w, h, res, origin, Cell::Free);
    for cy in 0..h as i64 {
        for cx in 0..w as i64 {
            let border = cx == 0 || cy == 0 || cx == w as i64 - 1 || cy == h as i64 - 1;
            let (lx, ly) = ((cx as f64 + 0.5) * res, (cy as f64 + 0.5) * res);
            let block = (7.0..=9.0).contains(&lx) && (4.0..=6.0).contains(&ly);
            if border || block {
                g.set(cx, cy, Cell::Occupied);
            }
        }
    }
    let c = Clearance::new(&g);
    let tg = TravelGraph::new(&g, &c, &CostParams::default());
    let (a, b) = (
        origin.transform_point(Point2::new(3.0, 5.0)),
        origin.transform_point(Point2::new(13.0, 5.0)),
    );
    let exact = around_the_square(
        Point2::new(3.0, 5.0),
        Point2::new(13.0, 5.0),
        Point2::new(8.0, 5.0),
        1.0,
    );
    let cost = tg.cost_matrix(&[a], &[b])[0][0].expect("around the block");
    assert!(
        cost >= exact - res && cost <= exact * 1.03 + res,
        "{cost} vs {exact}"
    );
    assert_path_consistent(&tg, &g, &c, a, b, cost);
    let off = origin.transform_point(Point2::new(-3.0, 5.0));
    assert_eq!(
        tg.cost_matrix(&[off, a], &[b, off]),
        vec![vec![None, None], vec![Some(cost), None]]
    );
    assert!(tg.path(a, off).is_none());
}

/// Labels the 4-connected regions of map cells where the robot fits. Every lattice move crosses
/// only such cells, 4-connected, so points in different regions can have no length.
fn fine_regions(g: &OccupancyGrid, c: &Clearance) -> Vec<u32> {
    let (w, h) = (g.width(), g.height());
    let mut label = vec![u32::MAX; w * h];
    let mut next = 0;
    let mut stack = Vec::new();
    for start in 0..w * h {
        let (sx, sy) = ((start % w) as i64, (start / w) as i64);
        if label[start] != u32::MAX || !fits(g, c, sx, sy, 0.0) {
            continue;
        }
        label[start] = next;
        stack.push((sx, sy));
        while let Some((x, y)) = stack.pop() {
            for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let i = ny as usize * w + nx as usize;
                if label[i] == u32::MAX && fits(g, c, nx, ny, 0.0) {
                    label[i] = next;
                    stack.push((nx, ny));
                }
            }
        }
        next += 1;
    }
    label
}

#[test]
fn the_lattice_keeps_every_passage_of_the_shared_maps() {
    for map in [
        "vrai_store28/map.yaml",
        "nav2_warehouse/warehouse.yaml",
        "svl_warehouse/warehouse.yaml",
        "willow_garage_2010/willow-2010-02-18-0.10.yaml",
        "aws_bookstore/map.yaml",
    ] {
        let g = shared_map(map);
        let c = Clearance::new(&g);
        let tg = TravelGraph::new(&g, &c, &CostParams::default());
        let regions = fine_regions(&g, &c);
        let pts = free_points(&g, &c, 60, 9);
        let region = |p: Point2| {
            let (cx, cy) = g.world_to_cell(p);
            regions[cy as usize * g.width() + cx as usize]
        };
        let m = tg.cost_matrix(&pts, &pts);
        let mut lost = 0;
        for (i, a) in pts.iter().enumerate() {
            for (j, b) in pts.iter().enumerate() {
                let connected = region(*a) == region(*b);
                // Lattice moves are clear on the map, so a length implies a connection.
                assert!(m[i][j].is_none() || connected, "{map}: {a:?}→{b:?}");
                lost += usize::from(connected && m[i][j].is_none());
            }
        }
        eprintln!(
            "{map}: {lost} of {} connected pairs unreachable on the lattice",
            60 * 60
        );
        assert_eq!(lost, 0, "{map}");
    }
}
