//! The synthetic drugstore: deterministic, drawn as its ground truth says, and drivable.

use robot::synth::{generate, GroundTruth, ShelfKind, SynthParams, SynthStore, TruthShelf};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};
use std::collections::VecDeque;

/// Inclusive-exclusive cell bounds `[x0, x1) × [y0, y1)`.
type Cells = (i64, i64, i64, i64);

fn store(p: &SynthParams) -> SynthStore {
    generate(p).unwrap_or_else(|e| panic!("{p:?}: {e}"))
}

fn params(seed: u64, slam: bool) -> SynthParams {
    SynthParams {
        seed,
        slam_artefacts: slam,
        ..SynthParams::default()
    }
}

/// A spread of stores: several seeds, sizes and resolutions, both drawing styles.
fn variety() -> Vec<SynthParams> {
    let mut out = Vec::new();
    for seed in 0..6 {
        out.push(params(seed, seed % 2 == 1));
    }
    for (w, h, aisles, res) in [
        (12.0, 12.0, 2, 0.05),
        (18.0, 14.0, 4, 0.1),
        (45.0, 32.0, 12, 0.05),
        (24.0, 16.0, 7, 0.03),
        (20.0, 30.0, 5, 0.05),
        // As many aisles as fit: every aisle squeezed towards 1.5 m.
        (30.0, 20.0, 12, 0.05),
    ] {
        for slam in [false, true] {
            out.push(SynthParams {
                seed: 7,
                aisles,
                width_m: w,
                height_m: h,
                resolution: res,
                slam_artefacts: slam,
            });
        }
    }
    out
}

fn to_cells(min: Point2, max: Point2, res: f64) -> Cells {
    let c = |v: f64| (v / res).round() as i64;
    (c(min.x), c(min.y), c(max.x), c(max.y))
}

fn shelf_cells(s: &TruthShelf, res: f64) -> Cells {
    let fold = |f: fn(f64, f64) -> f64, init: f64, get: fn(&Point2) -> f64| {
        s.corners.iter().map(get).fold(init, f)
    };
    let min = Point2::new(
        fold(f64::min, f64::INFINITY, |p| p.x),
        fold(f64::min, f64::INFINITY, |p| p.y),
    );
    let max = Point2::new(
        fold(f64::max, f64::NEG_INFINITY, |p| p.x),
        fold(f64::max, f64::NEG_INFINITY, |p| p.y),
    );
    to_cells(min, max, res)
}

fn cells_of(r: Cells) -> impl Iterator<Item = (i64, i64)> {
    (r.1..r.3).flat_map(move |y| (r.0..r.2).map(move |x| (x, y)))
}

fn overlap(a: Cells, b: Cells) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}

fn inside(outer: Cells, r: Cells) -> bool {
    outer.0 <= r.0 && r.2 <= outer.2 && outer.1 <= r.1 && r.3 <= outer.3
}

/// The strip `depth` cells deep outside side `k` of the shelf.
fn side_strip(s: &TruthShelf, k: usize, depth: i64, res: f64) -> Cells {
    let (a, b) = (s.corners[k], s.corners[(k + 1) % 4]);
    // Outward normal of a CCW polygon side: the edge direction rotated clockwise.
    let d = (b - a).normalized();
    let n = Point2::new(d.y, -d.x);
    let r = shelf_cells(s, res);
    if n.x > 0.5 {
        (r.2, r.1, r.2 + depth, r.3)
    } else if n.x < -0.5 {
        (r.0 - depth, r.1, r.0, r.3)
    } else if n.y > 0.5 {
        (r.0, r.3, r.2, r.3 + depth)
    } else {
        (r.0, r.1 - depth, r.2, r.1)
    }
}

fn interior(t: &GroundTruth) -> Cells {
    to_cells(t.walls.inner.min, t.walls.inner.max, t.resolution)
}

fn flood_from(
    grid: &OccupancyGrid,
    start: (i64, i64),
    passable: impl Fn(i64, i64) -> bool,
) -> Vec<bool> {
    let w = grid.width() as i64;
    let mut seen = vec![false; grid.width() * grid.height()];
    let mut queue = VecDeque::from([start]);
    assert!(
        passable(start.0, start.1),
        "start {start:?} is not passable"
    );
    seen[(start.1 * w + start.0) as usize] = true;
    while let Some((x, y)) = queue.pop_front() {
        for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if grid.in_bounds(nx, ny) && !seen[(ny * w + nx) as usize] && passable(nx, ny) {
                seen[(ny * w + nx) as usize] = true;
                queue.push_back((nx, ny));
            }
        }
    }
    seen
}

#[test]
fn same_seed_same_store_different_seed_different_store() {
    for slam in [false, true] {
        let a = store(&params(42, slam));
        let b = store(&params(42, slam));
        assert_eq!(a.grid, b.grid);
        assert_eq!(a.truth, b.truth);
        let c = store(&params(43, slam));
        assert_ne!(a.grid, c.grid);
        assert_ne!(a.truth.shelves, c.truth.shelves);
    }
}

#[test]
fn slam_artefacts_change_the_drawing_not_the_layout() {
    let solid = store(&params(5, false));
    let slam = store(&params(5, true));
    assert_ne!(solid.grid, slam.grid);
    assert_eq!(solid.truth.shelves.len(), slam.truth.shelves.len());
    for (a, b) in solid.truth.shelves.iter().zip(&slam.truth.shelves) {
        assert_eq!(
            (a.corners, a.free_sides, a.kind),
            (b.corners, b.free_sides, b.kind)
        );
        assert!(!a.outline_only);
    }
    assert_eq!(solid.truth.pillars, slam.truth.pillars);
    assert!(slam.truth.shelves.iter().any(|s| s.outline_only));
    assert!(slam.truth.shelves.iter().any(|s| !s.outline_only));
}

#[test]
fn shelves_are_drawn_where_the_truth_says() {
    for p in variety() {
        let s = store(&p);
        let res = s.truth.resolution;
        for sh in &s.truth.shelves {
            let r = shelf_cells(sh, res);
            assert!(
                r.2 - r.0 >= 4 && r.3 - r.1 >= 4,
                "{p:?}: shelf {} too small",
                sh.id
            );
            let cells: Vec<Cell> = cells_of(r).map(|(x, y)| s.grid.get(x, y)).collect();
            if !sh.outline_only {
                assert!(
                    cells.iter().all(|&c| c == Cell::Occupied),
                    "{p:?}: shelf {} not solid",
                    sh.id
                );
                continue;
            }
            assert!(p.slam_artefacts);
            assert!(
                cells.iter().all(|&c| c != Cell::Free),
                "{p:?}: shelf {} has free cells",
                sh.id
            );
            let ring: Vec<Cell> = cells_of(r)
                .filter(|&(x, y)| x == r.0 || x == r.2 - 1 || y == r.1 || y == r.3 - 1)
                .map(|(x, y)| s.grid.get(x, y))
                .collect();
            // At most one gap of up to three cells.
            let open = ring.iter().filter(|&&c| c != Cell::Occupied).count();
            assert!(
                open <= 3,
                "{p:?}: shelf {} outline has {open} open cells",
                sh.id
            );
            let core = (r.0 + 2, r.1 + 2, r.2 - 2, r.3 - 2);
            assert!(
                cells_of(core).all(|(x, y)| s.grid.get(x, y) == Cell::Unknown),
                "{p:?}: shelf {} interior not unknown",
                sh.id
            );
        }
        for pl in &s.truth.pillars {
            let r = to_cells(pl.min, pl.max, res);
            assert!(cells_of(r).all(|(x, y)| s.grid.get(x, y) == Cell::Occupied));
        }
    }
}

#[test]
fn shelves_and_pillars_do_not_overlap_and_stay_inside() {
    for p in variety() {
        let s = store(&p);
        let res = s.truth.resolution;
        let inner = interior(&s.truth);
        let mut boxes: Vec<Cells> = s
            .truth
            .shelves
            .iter()
            .map(|sh| shelf_cells(sh, res))
            .collect();
        boxes.extend(s.truth.pillars.iter().map(|b| to_cells(b.min, b.max, res)));
        for (i, a) in boxes.iter().enumerate() {
            assert!(inside(inner, *a), "{p:?}: box {i} leaves the floor");
            for (j, b) in boxes.iter().enumerate().skip(i + 1) {
                assert!(!overlap(*a, *b), "{p:?}: boxes {i} and {j} overlap");
            }
        }
    }
}

#[test]
fn shelf_sizes_follow_the_brief() {
    for p in variety() {
        let s = store(&p);
        let t = &s.truth;
        let tol = t.resolution / 2.0 + 1e-9;
        let within = |v: f64, lo: f64, hi: f64| v >= lo - tol && v <= hi + tol;
        let gondolas: Vec<&TruthShelf> = t
            .shelves
            .iter()
            .filter(|s| s.kind == ShelfKind::Gondola)
            .collect();
        assert!(gondolas.len() >= p.aisles - 1, "{p:?}");
        for g in &gondolas {
            assert!(
                within(g.depth, 0.9, 1.2),
                "{p:?}: gondola depth {}",
                g.depth
            );
            assert!(
                within(g.length, 4.0, 12.0),
                "{p:?}: gondola length {}",
                g.length
            );
            assert_eq!(g.free_sides, [true; 4]);
        }
        let walls: Vec<&TruthShelf> = t
            .shelves
            .iter()
            .filter(|s| s.kind == ShelfKind::WallShelf)
            .collect();
        assert!(
            walls.len() >= 3,
            "{p:?}: back and both side walls carry shelving"
        );
        for w in walls {
            assert!(
                within(w.depth, 0.4, 0.6),
                "{p:?}: wall shelf depth {}",
                w.depth
            );
            // Exactly one long side stands against the wall.
            assert_ne!(
                w.free_sides[0], w.free_sides[2],
                "{p:?}: wall shelf {} faces",
                w.id
            );
        }
        assert_eq!(
            t.shelves
                .iter()
                .filter(|s| s.kind == ShelfKind::Checkout)
                .count(),
            1
        );
        for pl in &t.pillars {
            let (sx, sy) = (pl.max.x - pl.min.x, pl.max.y - pl.min.y);
            assert!(
                within(sx, 0.3, 0.6) && (sx - sy).abs() < 1e-9,
                "{p:?}: pillar {sx} x {sy}"
            );
        }
        assert!(within(t.walls.thickness, 0.15, 0.2), "{p:?}");
        assert!(within(t.door.width, 1.5, 2.0), "{p:?}");
        for (i, s) in t.shelves.iter().enumerate() {
            assert_eq!(s.id, i);
        }
    }
}

#[test]
fn adjacent_gondola_columns_are_at_least_five_feet_apart() {
    for p in variety() {
        let s = store(&p);
        let res = s.truth.resolution;
        let mut xs: Vec<(i64, i64)> = s
            .truth
            .shelves
            .iter()
            .filter(|sh| sh.kind != ShelfKind::Checkout)
            .filter(|sh| sh.angle != 0.0)
            .map(|sh| {
                let r = shelf_cells(sh, res);
                (r.0, r.2)
            })
            .collect();
        xs.sort();
        xs.dedup();
        for w in xs.windows(2) {
            let gap = (w[1].0 - w[0].1) as f64 * res;
            assert!(
                gap >= 1.5 - 1e-9,
                "{p:?}: columns {:?} only {gap} m apart",
                w
            );
        }
    }
}

#[test]
fn free_sides_face_clear_floor_and_the_others_face_a_wall() {
    for p in variety() {
        let s = store(&p);
        let res = s.truth.resolution;
        let inner = interior(&s.truth);
        let clear = (1.0 / res).round() as i64;
        let mut boxes: Vec<Cells> = s
            .truth
            .shelves
            .iter()
            .map(|sh| shelf_cells(sh, res))
            .collect();
        boxes.extend(s.truth.pillars.iter().map(|b| to_cells(b.min, b.max, res)));
        for sh in &s.truth.shelves {
            for k in 0..4 {
                if !sh.free_sides[k] {
                    assert!(
                        !inside(inner, side_strip(sh, k, 1, res)),
                        "{p:?}: shelf {} side {k}",
                        sh.id
                    );
                    continue;
                }
                let strip = side_strip(sh, k, clear, res);
                assert!(
                    inside(inner, strip),
                    "{p:?}: shelf {} side {k} near a wall",
                    sh.id
                );
                let own = shelf_cells(sh, res);
                for b in boxes.iter().filter(|b| **b != own) {
                    assert!(
                        !overlap(strip, *b),
                        "{p:?}: shelf {} side {k} blocked",
                        sh.id
                    );
                }
                // SLAM walls may bulge one cell into the floor: leave that ring out there.
                let floor = if p.slam_artefacts {
                    (inner.0 + 1, inner.1 + 1, inner.2 - 1, inner.3 - 1)
                } else {
                    inner
                };
                let cells: Vec<Cell> = cells_of(strip)
                    .filter(|&(x, y)| inside(floor, (x, y, x + 1, y + 1)))
                    .map(|(x, y)| s.grid.get(x, y))
                    .collect();
                let free = cells.iter().filter(|&&c| c == Cell::Free).count();
                if p.slam_artefacts {
                    // Speckle may fall in the strip.
                    assert!(
                        free * 100 >= cells.len() * 97,
                        "{p:?}: shelf {} side {k}",
                        sh.id
                    );
                } else {
                    assert_eq!(
                        free,
                        cells.len(),
                        "{p:?}: shelf {} side {k} not free",
                        sh.id
                    );
                }
            }
        }
    }
}

#[test]
fn the_door_crosses_the_front_wall_and_nothing_else_does() {
    for p in variety() {
        let s = store(&p);
        let t = &s.truth;
        let res = t.resolution;
        let outer = to_cells(t.walls.outer.min, t.walls.outer.max, res);
        let inner = interior(t);
        let door_x0 = ((t.door.center.x - t.door.width / 2.0) / res).round() as i64;
        let door_x1 = ((t.door.center.x + t.door.width / 2.0) / res).round() as i64;
        assert_eq!((t.door.center.y / res).round() as i64, inner.1);
        // Every door column is free through the whole wall thickness.
        for x in door_x0..door_x1 {
            for y in outer.1..inner.1 {
                assert_eq!(s.grid.get(x, y), Cell::Free, "{p:?}: door cell ({x}, {y})");
            }
        }
        // Outside the door, the wall ring has no free cells.
        for (x, y) in cells_of(outer) {
            let in_wall = !(inner.0 <= x && x < inner.2 && inner.1 <= y && y < inner.3);
            let in_door = door_x0 <= x && x < door_x1 && y < inner.1;
            if in_wall && !in_door {
                assert_ne!(
                    s.grid.get(x, y),
                    Cell::Free,
                    "{p:?}: wall cell ({x}, {y}) free"
                );
            }
        }
        // Outside the building is unknown.
        for (x, y) in cells_of((0, 0, s.grid.width() as i64, s.grid.height() as i64)) {
            if !(outer.0 <= x && x < outer.2 && outer.1 <= y && y < outer.3) {
                assert_eq!(
                    s.grid.get(x, y),
                    Cell::Unknown,
                    "{p:?}: exterior ({x}, {y})"
                );
            }
        }
        // The dock is near the door, inside, with room for the robot around it.
        let dock = t.dock.position();
        assert!(
            dock.dist(t.door.center) < 2.5,
            "{p:?}: dock {dock:?} far from the door"
        );
        let (dx, dy) = s.grid.world_to_cell(dock);
        let r = (0.4 / res).ceil() as i64;
        for y in dy - r..=dy + r {
            for x in dx - r..=dx + r {
                if s.grid.cell_center(x, y).dist(dock) <= 0.4 {
                    assert_eq!(
                        s.grid.get(x, y),
                        Cell::Free,
                        "{p:?}: near the dock ({x}, {y})"
                    );
                }
            }
        }
    }
}

#[test]
fn every_free_cell_is_reachable_from_the_dock() {
    for p in variety() {
        let s = store(&p);
        let start = s.grid.world_to_cell(s.truth.dock.position());
        let seen = flood_from(&s.grid, start, |x, y| s.grid.get(x, y) == Cell::Free);
        let unreached = s
            .grid
            .cells()
            .iter()
            .zip(&seen)
            .filter(|(c, seen)| **c == Cell::Free && !**seen)
            .count();
        assert_eq!(
            unreached, 0,
            "{p:?}: {unreached} free cells cut off from the dock"
        );
    }
}

#[test]
fn the_robot_can_reach_every_free_shelf_side() {
    // A 0.25 m robot: its centre must stay 0.25 m from anything not free. It drives 0.61 m from
    // each free face.
    for p in variety() {
        let s = store(&p);
        let res = s.truth.resolution;
        let (w, h) = (s.grid.width() as u32, s.grid.height() as u32);
        let blocked = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([u8::from(s.grid.get(x as i64, y as i64) != Cell::Free) * 255])
        });
        let d2 = imageproc::distance_transform::euclidean_squared_distance_transform(&blocked);
        let radius_cells = 0.25 / res;
        let passable = |x: i64, y: i64| {
            let d = d2.get_pixel(x as u32, y as u32).0[0].sqrt();
            d > radius_cells
        };
        let start = s.grid.world_to_cell(s.truth.dock.position());
        let seen = flood_from(&s.grid, start, passable);
        // Speckle may sit on a drive point in a SLAM map; the robot then stops close by.
        let near = if p.slam_artefacts {
            (0.35 / res) as i64
        } else {
            0
        };
        let mut checked = 0;
        for sh in &s.truth.shelves {
            for k in (0..4).filter(|&k| sh.free_sides[k]) {
                let (a, b) = (sh.corners[k], sh.corners[(k + 1) % 4]);
                // The 0.4–0.6 m ends of wall shelving are too short to photograph head-on.
                if a.dist(b) < 0.8 {
                    continue;
                }
                let d = (b - a).normalized();
                let n = Point2::new(d.y, -d.x);
                let mid = a.lerp(b, 0.5) + n * 0.61;
                let (cx, cy) = s.grid.world_to_cell(mid);
                let reached = (cy - near..=cy + near)
                    .any(|y| (cx - near..=cx + near).any(|x| seen[(y * w as i64 + x) as usize]));
                assert!(
                    reached,
                    "{p:?}: shelf {} side {k} drive point {mid:?} unreachable",
                    sh.id
                );
                checked += 1;
            }
        }
        assert!(
            checked >= 4 * (p.aisles - 1),
            "{p:?}: only {checked} sides checked"
        );
    }
}

#[test]
fn bad_parameters_are_refused_with_a_reason() {
    let d = SynthParams::default();
    let cases = [
        (
            SynthParams {
                aisles: 0,
                ..d.clone()
            },
            "aisles",
        ),
        (
            SynthParams {
                aisles: 40,
                ..d.clone()
            },
            "40 aisles",
        ),
        (
            SynthParams {
                aisles: usize::MAX,
                ..d.clone()
            },
            "at most 12 fit",
        ),
        (
            SynthParams {
                resolution: 0.5,
                ..d.clone()
            },
            "resolution",
        ),
        (
            SynthParams {
                resolution: f64::NAN,
                ..d.clone()
            },
            "resolution",
        ),
        (
            SynthParams {
                width_m: 5.0,
                ..d.clone()
            },
            "width",
        ),
        (
            SynthParams {
                height_m: 500.0,
                ..d.clone()
            },
            "height",
        ),
        (
            SynthParams {
                width_m: 200.0,
                height_m: 200.0,
                resolution: 0.02,
                ..d.clone()
            },
            "cells",
        ),
        (
            SynthParams {
                height_m: 9.0,
                ..d.clone()
            },
            "deep",
        ),
        (
            SynthParams {
                width_m: 10.0,
                aisles: 5,
                ..d.clone()
            },
            "at most 4 fit",
        ),
    ];
    for (p, needle) in cases {
        match generate(&p) {
            Ok(_) => panic!("{p:?} was accepted"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(needle),
                    "{p:?}: message {msg:?} lacks {needle:?}"
                );
            }
        }
    }
}
