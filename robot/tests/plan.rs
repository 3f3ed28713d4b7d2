//! The planner end to end on real and synthetic maps: every segment visited once in its
//! direction, optimal ≤ greedy, lower bound ≤ length, everything in traversable space.

use robot::plan::clearance::Clearance;
use robot::plan::planner::{Maps, ModePlan, PlanError, PlanParams, Planner};
use robot::synth::{generate, SynthParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::map_io::load_ros_map;
use shared::tour::{SegmentMode, WaypointKind};
use std::path::PathBuf;

fn map(rel: &str) -> OccupancyGrid {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/maps")
        .join(rel);
    load_ros_map(&p).unwrap_or_else(|e| panic!("{e}")).grid
}

/// Samples a polyline every half cell and checks the robot's disc fits everywhere on it.
fn assert_traversable(grid: &OccupancyGrid, c: &Clearance, line: &[Point2], r: f64, what: &str) {
    let step = grid.resolution() / 2.0;
    for w in line.windows(2) {
        let n = (w[0].dist(w[1]) / step).ceil().max(1.0) as usize;
        for k in 0..=n {
            let p = w[0].lerp(w[1], k as f64 / n as f64);
            // One and a half cells of slack: endpoints are snapped to cell centres.
            let ok = c.at(grid, p) >= r - grid.resolution() * 1.5;
            assert!(
                ok,
                "{what}: ({:.2}, {:.2}) has clearance {:.3} < {r}",
                p.x,
                p.y,
                c.at(grid, p)
            );
        }
    }
}

fn check_mode_plan(grid: &OccupancyGrid, c: &Clearance, p: &ModePlan, name: &str) {
    let n = p.segments.len();
    assert!(n > 0, "{name}: no segments");
    // Every segment exactly once, in its own direction.
    let mut seen = vec![false; n];
    for &k in &p.optimal.order {
        assert!(!seen[k], "{name}: segment {k} visited twice");
        seen[k] = true;
    }
    assert!(
        seen.iter().all(|&s| s),
        "{name}: a segment was never visited"
    );
    assert_eq!(p.tour.segments.len(), n);
    for (ts, &k) in p.tour.segments.iter().zip(&p.optimal.order) {
        assert_eq!(
            ts.points, p.segments[k].points,
            "{name}: segment driven off its direction"
        );
    }
    assert_eq!(p.tour.connections.len(), n + 1);
    // Connections join up: dock → segment → … → dock.
    let mut here = p.tour.dock.position();
    for (con, seg) in p.tour.connections.iter().zip(&p.tour.segments) {
        let first = con.points.first().copied().expect("connection has points");
        let last = con.points.last().copied().expect("connection has points");
        assert!(
            first.dist(here) < 0.25,
            "{name}: connection starts off the robot"
        );
        assert!(
            last.dist(seg.points[0]) < 0.25,
            "{name}: connection misses its segment"
        );
        here = *seg.points.last().expect("segment has points");
    }
    assert!(
        p.greedy.length_m + 1e-6 >= p.optimal.length_m,
        "{name}: optimal worse than greedy"
    );
    assert!(
        p.lower_bound_m <= p.optimal.length_m + 1e-6,
        "{name}: bound above length"
    );
    assert!(p.optimal.length_m >= p.shelf_length_m);
    let r = p.tour.robot_radius_m;
    for s in &p.segments {
        assert_traversable(grid, c, &s.points, r, &format!("{name}: segment"));
    }
    for con in &p.tour.connections {
        assert_traversable(grid, c, &con.points, r, &format!("{name}: connection"));
    }
    // Capture waypoints come segment by segment, in visiting order.
    let mut last_seg = None;
    for w in &p.tour.waypoints {
        if w.kind == WaypointKind::Capture {
            let s = w.segment.expect("capture waypoints name their segment");
            assert!(
                last_seg.is_none_or(|l| s == l || s == l + 1),
                "{name}: waypoint order"
            );
            last_seg = Some(s);
        }
    }
    assert_eq!(last_seg, Some(n - 1));
}

fn plan_both(grid: &OccupancyGrid, name: &str) -> (ModePlan, ModePlan) {
    let maps = Maps::new(grid.clone(), &PlanParams::default());
    let (grid, c) = (&maps.nav, &maps.clearance);
    let planner =
        Planner::new(&maps, name, PlanParams::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
    let dock = planner
        .dock(&planner.segments(SegmentMode::Line).segments)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let line = planner
        .plan_mode(SegmentMode::Line, dock.pose)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let contour = planner
        .plan_mode(SegmentMode::Contour, dock.pose)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    check_mode_plan(grid, c, &line, &format!("{name}/line"));
    check_mode_plan(grid, c, &contour, &format!("{name}/contour"));
    (line, contour)
}

#[test]
fn shared_maps_with_shelving_plan() {
    for m in [
        "vrai_store28/map.yaml",
        "aws_bookstore/map.yaml",
        "nav2_warehouse/warehouse.yaml",
        "svl_warehouse/warehouse.yaml",
        "nav2_depot/depot.yaml",
        "aws_small_warehouse_005/map.yaml",
    ] {
        let (line, _) = plan_both(&map(m), m);
        assert!(line.proven_optimal, "{m}: not proven optimal");
    }
}

#[test]
fn an_office_map_has_no_shelves() {
    let g = map("willow_garage_2010/willow-2010-02-18-0.10.yaml");
    let maps = Maps::new(g, &PlanParams::default());
    assert!(matches!(
        Planner::new(&maps, "willow", PlanParams::default()),
        Err(PlanError::NoShelves)
    ));
}

#[test]
fn synthetic_stores_plan_optimally() {
    for seed in 0..4 {
        for slam in [false, true] {
            let store = generate(&SynthParams {
                seed,
                slam_artefacts: slam,
                ..SynthParams::default()
            })
            .expect("synthetic store");
            let name = format!("synth seed {seed} slam {slam}");
            let (line, contour) = plan_both(&store.grid, &name);
            // Line tours (≈50 nodes) prove in well under a second. Contour tours split sides at
            // corners and take seconds to prove on an idle machine: timing on a loaded CI
            // machine is the benchmark's business, so here the bound must be valid and close.
            assert!(line.proven_optimal, "{name}: line tour not proven");
            let gap = (contour.optimal.length_m - contour.lower_bound_m) / contour.optimal.length_m;
            assert!(gap < 0.05, "{name}: contour gap {gap:.3}");
        }
    }
}

#[test]
fn no_shelves_is_an_error() {
    let mut g = OccupancyGrid::new(200, 200, 0.05, Pose2::default(), Cell::Free);
    for k in 0..200 {
        for (x, y) in [(k, 0), (k, 199), (0, k), (199, k)] {
            g.set(x, y, Cell::Occupied);
        }
    }
    let maps = Maps::new(g, &PlanParams::default());
    assert!(matches!(
        Planner::new(&maps, "empty", PlanParams::default()),
        Err(PlanError::NoShelves)
    ));
}

#[test]
fn given_dock_must_be_free() {
    let store = generate(&SynthParams::default()).expect("store");
    let shelf = store.truth.shelves[0].center;
    let params = PlanParams {
        dock: Some(Pose2::new(shelf.x, shelf.y, 0.0)),
        ..PlanParams::default()
    };
    let maps = Maps::new(store.grid, &params);
    let planner = Planner::new(&maps, "synth", params).expect("planner");
    assert!(matches!(
        planner.dock(&[]),
        Err(PlanError::DockBlocked { .. })
    ));
}
