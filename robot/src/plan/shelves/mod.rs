//! Shelf extraction from the occupancy grid (paper IV-A-2, Fig. 6).
//!
//! The paper's steps, and how each is done here:
//! 1. Morphological closing with a disk joins the dashes and speckle of SLAM-mapped outlines.
//! 2. Hole filling makes outlined shelves solid. Only interiors are filled: enclosed regions the
//!    sensor never saw (unknown cells bounded by occupied ones) or too narrow to be a room;
//!    outlines with gaps up to `gap_close_m` count as closed here ("closing of nearly-closed
//!    edges"). The store itself, enclosed by its outer wall, is never filled.
//! 3. Walls are told apart from shelves by thickness: an opening with a disk wider than any wall
//!    removes walls, room partitions and thin clutter, and cuts shelves loose from the walls
//!    they stand against (the wall strip behind such a shelf is given back afterwards).
//! 4. Border tracing (interior points removed, edge linked) gives each blob's edge; edges
//!    shorter than `clutter_length_m` are clutter.
//! 5. An oriented bounding box per edge. Blobs that fill their box poorly are shelves that touch
//!    each other (L and T shapes) and are split into rectangles.

mod masks;
mod outline;
mod rects;

use image::Luma;
use imageproc::contours::{find_contours, BorderType};
use imageproc::geometry::arc_length;
use imageproc::region_labelling::{connected_components, Connectivity};
use masks::Frame;
use rects::Rect;
use serde::{Deserialize, Serialize};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};

/// Extraction thresholds, all in metres, converted to cells with the grid's resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShelfParams {
    /// Disk radius of the first closing: joins outline dashes and speckle up to twice this apart.
    pub closing_radius_m: f64,
    /// Shorter boxes are pillars, stands or clutter (drugstore shelf units are ≥ 1 m long).
    pub min_shelf_length_m: f64,
    /// Traced edges shorter than this (perimeter) are clutter (a 1 × 0.4 m unit has 2.8 m).
    pub clutter_length_m: f64,
    /// Outline gaps up to this wide still enclose a shelf interior.
    pub gap_close_m: f64,
    /// Structures up to this thick are walls or clutter, never shelves (0.35 m: a brick wall in
    /// a floor plan; SLAM walls are 1–3 cells).
    pub max_wall_thickness_m: f64,
    /// Deeper blobs are rooms or unexplored space, not shelves (warehouse racks reach ~2 m).
    pub max_shelf_depth_m: f64,
    /// Enclosed free regions wider than this are rooms, not the insides of outlined shelves.
    pub max_hollow_width_m: f64,
    /// Blobs covering less of their box are split into touching shelves.
    pub min_fill: f64,
    /// Douglas–Peucker tolerance of the contours.
    pub contour_tolerance_m: f64,
}

impl Default for ShelfParams {
    fn default() -> Self {
        Self {
            closing_radius_m: 0.1,
            min_shelf_length_m: 1.0,
            clutter_length_m: 2.0,
            gap_close_m: 0.5,
            max_wall_thickness_m: 0.4,
            max_shelf_depth_m: 3.0,
            max_hollow_width_m: 1.5,
            min_fill: 0.7,
            contour_tolerance_m: 0.05,
        }
    }
}

/// One shelf unit (or a run of units standing end to end).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shelf {
    pub id: usize,
    /// Oriented bounding box, counter-clockwise, map frame (metres); side `k` runs from
    /// `corners[k]` to `corners[k + 1]`, sides 0 and 2 are the long ones.
    pub corners: [Point2; 4],
    pub center: Point2,
    pub length: f64,
    pub depth: f64,
    /// Direction of the long axis, in (−π/2, π/2].
    pub angle: f64,
    /// The shelf's outer boundary, counter-clockwise, map frame, simplified.
    pub contour: Vec<Point2>,
}

/// Shelves of `grid`, sorted by centre (x, then y), with ids `0..n` in that order.
pub fn extract_shelves(grid: &OccupancyGrid, p: &ShelfParams) -> Vec<Shelf> {
    let res = grid.resolution();
    if !(res.is_finite() && res > 0.0) || grid.width() == 0 || grid.height() == 0 {
        return Vec::new();
    }
    let cells = |m: f64| {
        if m.is_finite() {
            (m / res).max(0.0)
        } else {
            0.0
        }
    };
    let radius = |c: f64| c.round().min(255.0) as u8;
    let close_r = radius(cells(p.closing_radius_m));
    let gap_r = radius(cells(p.gap_close_m) / 2.0).max(close_r);
    let wall = cells(p.max_wall_thickness_m);
    let open_r = (wall / 2.0).ceil().clamp(1.0, 255.0) as u8;
    let Some(frame) = Frame::new(grid, u32::from(gap_r.max(open_r)) + 2) else {
        return Vec::new();
    };

    let occ = masks::occupied(grid, &frame);
    let occ_d2 = masks::dist2(&occ);
    drop(occ);
    let closed = masks::close(&occ_d2, close_r);
    let hollow_width = cells(p.max_hollow_width_m);
    // Interiors of closed outlines, and of outlines with gaps (sealed by growing the occupied
    // cells, which fills narrow interiors outright, hence both).
    let inner = masks::enclosed(&closed, 0, &occ_d2, grid, &frame, hollow_width, wall);
    let sealed = masks::within(&occ_d2, gap_r);
    let gappy = masks::enclosed(&sealed, gap_r, &occ_d2, grid, &frame, hollow_width, wall);
    let pockets = masks::unseen_pockets(grid, &frame);
    let solid = masks::union(
        &masks::union(&closed, &inner),
        &masks::union(&gappy, &pockets),
    );
    drop((occ_d2, closed, inner, sealed, gappy, pockets));
    let cores = masks::open(&solid, open_r);
    let labels = connected_components(&cores, Connectivity::Eight, Luma([0u8]));
    let mut sizes = vec![0usize; labels.pixels().map(|l| l.0[0]).max().unwrap_or(0) as usize + 1];
    for l in labels.pixels() {
        sizes[l.0[0] as usize] += 1;
    }
    let pad = f64::from(frame.pad);
    let solid_at = |q: Point2| {
        let (cx, cy) = (q.x.floor() as i64, q.y.floor() as i64);
        if masks::is_on(&solid, &frame, cx, cy) {
            Some(true)
        } else {
            (grid.get(cx, cy) == Cell::Free).then_some(false)
        }
    };

    let mut found: Vec<(Rect, Vec<Point2>)> = Vec::new();
    for contour in find_contours::<i32>(&cores) {
        if contour.border_type != BorderType::Outer
            || arc_length(&contour.points, true) * res < p.clutter_length_m
        {
            continue;
        }
        let Some(first) = contour.points.first() else {
            continue;
        };
        let label = labels.get_pixel(first.x as u32, first.y as u32).0[0];
        let pts: Vec<Point2> = contour
            .points
            .iter()
            .map(|q| Point2::new(f64::from(q.x) - pad + 0.5, f64::from(q.y) - pad + 0.5))
            .collect();
        let Some(rect) = rects::fit(&pts) else {
            continue;
        };
        let fill = sizes[label as usize] as f64 / rect.area();
        let in_blob = |q: Point2| {
            frame
                .pixel(q.x.floor() as i64, q.y.floor() as i64)
                .is_some_and(|(x, y)| labels.get_pixel(x, y).0[0] == label)
        };
        let pieces: Vec<Rect> = if fill >= p.min_fill {
            vec![rects::trim_sparse(&rect, in_blob)]
        } else {
            let simple = outline::simplify_closed(&pts, cells(p.contour_tolerance_m).max(1.0));
            let Some(frame_rect) = rects::fit_along(&pts, rects::dominant_axis(&simple)) else {
                continue;
            };
            rects::split(
                &frame_rect,
                in_blob,
                cells(p.min_shelf_length_m),
                wall.max(1.0),
            )
            .into_iter()
            .map(|r| rects::extend_dense(&r, in_blob, usize::from(open_r) + 1))
            .collect()
        };
        for r in pieces {
            // Giving back the wall strip can leave the ends overhanging (the strip reaches past
            // them), so the ends are trimmed to the shelf again.
            let r = rects::trim_sparse(&rects::trim_walls(&r, solid_at, wall), in_blob);
            let (length, depth) = (2.0 * r.a * res, 2.0 * r.b * res);
            if length < p.min_shelf_length_m
                || depth < p.max_wall_thickness_m
                || depth > p.max_shelf_depth_m
            {
                continue;
            }
            let outline = outline::trace_within(&r, |q| solid_at(q) == Some(true))
                .map(|e| {
                    let simple =
                        outline::ccw(outline::simplify_closed(&e, cells(p.contour_tolerance_m)));
                    outline::clip(&outline::grow(&simple, 0.5), &r)
                })
                .filter(|o| o.len() >= 3)
                .unwrap_or_else(|| r.corners().to_vec());
            found.push((r, outline));
        }
    }

    let mut shelves: Vec<Shelf> = found
        .into_iter()
        .map(|(r, outline)| to_map(grid, &r, &outline))
        .collect();
    shelves.sort_by(|a, b| {
        a.center
            .x
            .total_cmp(&b.center.x)
            .then(a.center.y.total_cmp(&b.center.y))
    });
    for (i, s) in shelves.iter_mut().enumerate() {
        s.id = i;
    }
    shelves
}

/// A shelf in the map frame from its rectangle and outline in cell coordinates.
fn to_map(grid: &OccupancyGrid, r: &Rect, outline: &[Point2]) -> Shelf {
    let res = grid.resolution();
    let to_world = |q: Point2| grid.grid_to_world(q);
    let corners = r.corners().map(to_world);
    let dir = corners[1] - corners[0];
    let mut angle = dir.y.atan2(dir.x);
    if angle <= -std::f64::consts::FRAC_PI_2 {
        angle += std::f64::consts::PI;
    } else if angle > std::f64::consts::FRAC_PI_2 {
        angle -= std::f64::consts::PI;
    }
    Shelf {
        id: 0,
        corners,
        center: to_world(r.c),
        length: 2.0 * r.a * res,
        depth: 2.0 * r.b * res,
        angle,
        contour: outline::ccw(outline.iter().map(|&q| to_world(q)).collect()),
    }
}
