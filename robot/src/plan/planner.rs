//! The planning pipeline: occupancy map → shelves → segments → travel costs → greedy and optimal
//! tours → the tour the robot follows.
//!
//! The tour problem is the paper's directed rural postman problem, turned into an asymmetric TSP
//! with one node per required segment plus one for the dock; the cost of arc (i, j) is the
//! shortest collision-free path from the end of segment i to the start of segment j. Costs go to
//! the solver in whole millimetres, so the solver's bound and length are exact integers and the
//! metre figures reported here are those integers plus the (fixed) shelf-segment length.

use crate::plan::clearance::Clearance;
use crate::plan::costs::{polyline_length, CostParams, TravelGraph};
use crate::plan::denoise::remove_speckle;
use crate::plan::segments::{keep_clear, shelf_segments, DroppedSide, Segment, SegmentParams};
use crate::plan::shelves::{extract_shelves, Shelf, ShelfParams};
use crate::plan::waypoints::resample;
use shared::geometry::{Point2, Pose2};
use shared::map::OccupancyGrid;
use shared::tour::{
    Connection, SegmentMode, Tour, TourSegment, Waypoint, WaypointKind, TOUR_FORMAT_VERSION,
};
use std::time::Instant;

/// Cost the solver sees for an arc that has no path: large enough never to be chosen while any
/// real tour exists, small enough that sums of a few hundred of them cannot overflow an i64.
const NO_PATH_MM: i64 = 1_000_000_000;

/// Everything the planner can be told.
#[derive(Debug, Clone)]
pub struct PlanParams {
    pub shelves: ShelfParams,
    pub segments: SegmentParams,
    pub costs: CostParams,
    /// Waypoint spacing along segments and connections.
    pub spacing_m: f64,
    /// Non-free blobs smaller than this (m²) are SLAM speckle, ignored for navigation.
    pub speckle_area_m2: f64,
    /// Dock pose; `None` picks one (see [`DockChoice`]).
    pub dock: Option<Pose2>,
    pub solver: tsp::SolveOptions,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            shelves: ShelfParams::default(),
            segments: SegmentParams::default(),
            costs: CostParams::default(),
            spacing_m: 0.30,
            // 8 cells at 0.05 m: specks, not the smallest real obstacle (a 0.3 m pillar is 36).
            speckle_area_m2: 0.02,
            dock: None,
            solver: tsp::SolveOptions::default(),
        }
    }
}

/// Why no tour could be planned.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("no shelves found in the map (nothing to photograph); check the map and the shelf thresholds")]
    NoShelves,
    #[error("{shelves} shelves found, but none has a side the robot can drive along ({dropped} sides dropped)")]
    NoSegments { shelves: usize, dropped: usize },
    #[error("the dock pose ({x:.2}, {y:.2}) is not traversable for a robot of radius {radius} m")]
    DockBlocked { x: f64, y: f64, radius: f64 },
    #[error("the map has no cell the robot fits in")]
    NoFreeSpace,
    #[error("none of the {0} shelf segments can be reached from the dock")]
    NothingReachable(usize),
    #[error("no path found for the tour's leg {0} although its cost was finite")]
    MissingPath(usize),
}

/// How the dock pose was chosen, for the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DockChoice {
    pub pose: Pose2,
    /// `given`, or `default`.
    pub source: &'static str,
    pub rule: String,
}

/// A segment left out of the tour because no path connects it to the dock.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Unreachable {
    pub shelf: usize,
    pub side: usize,
    pub length_m: f64,
    pub reason: String,
}

/// One tour's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TourFigures {
    /// Node order: segment indices (into `ModePlan::segments`), dock excluded.
    pub order: Vec<usize>,
    pub length_m: f64,
}

/// The plan for one segment mode.
#[derive(Debug, Clone)]
pub struct ModePlan {
    pub mode: SegmentMode,
    /// The segments the tour visits (reachable ones).
    pub segments: Vec<Segment>,
    pub dropped: Vec<DroppedSide>,
    pub unreachable: Vec<Unreachable>,
    pub shelf_length_m: f64,
    pub greedy: TourFigures,
    pub optimal: TourFigures,
    pub lower_bound_m: f64,
    pub proven_optimal: bool,
    pub solve_seconds: f64,
    pub cost_seconds: f64,
    pub tour: Tour,
    /// The ATSP the solver saw (node 0 the dock, node i the segment `order`-index i − 1), in mm.
    pub matrix: tsp::Matrix,
}

/// The map as loaded, and the view of it the robot navigates on.
pub struct Maps {
    /// As loaded: shelves are extracted from this.
    pub grid: OccupancyGrid,
    /// Speckle removed: segments, costs and the dock are judged on this.
    pub nav: OccupancyGrid,
    /// Clearance of `nav`.
    pub clearance: Clearance,
    /// Clearance of the map as loaded: what the robot's laser will find, specks included.
    pub raw_clearance: Clearance,
}

impl Maps {
    pub fn new(grid: OccupancyGrid, params: &PlanParams) -> Self {
        let nav = remove_speckle(&grid, params.speckle_area_m2);
        let clearance = Clearance::new(&nav);
        let raw_clearance = Clearance::new(&grid);
        Self {
            grid,
            nav,
            clearance,
            raw_clearance,
        }
    }
}

/// Planning for the map, shared by every mode.
pub struct Planner<'a> {
    grid: &'a OccupancyGrid,
    map_name: String,
    params: PlanParams,
    clearance: &'a Clearance,
    raw_clearance: &'a Clearance,
    shelves: Vec<Shelf>,
    graph: TravelGraph<'a>,
    pub extract_seconds: f64,
}

impl<'a> Planner<'a> {
    /// Extracts shelves and prepares the travel graph.
    pub fn new(maps: &'a Maps, map_name: &str, params: PlanParams) -> Result<Self, PlanError> {
        let t = Instant::now();
        let shelves = extract_shelves(&maps.grid, &params.shelves);
        if shelves.is_empty() {
            return Err(PlanError::NoShelves);
        }
        let (grid, clearance) = (&maps.nav, &maps.clearance);
        let graph = TravelGraph::new(grid, clearance, &params.costs);
        Ok(Self {
            grid,
            map_name: map_name.to_string(),
            clearance,
            raw_clearance: &maps.raw_clearance,
            shelves,
            graph,
            params,
            extract_seconds: t.elapsed().as_secs_f64(),
        })
    }

    pub fn shelves(&self) -> &[Shelf] {
        &self.shelves
    }

    /// Segments for `mode`, before reachability is known.
    pub fn segments(&self, mode: SegmentMode) -> crate::plan::segments::Segments {
        let p = SegmentParams {
            mode,
            ..self.params.segments
        };
        let mut segs = shelf_segments(self.grid, self.clearance, &self.shelves, &p);
        // Kept as clear of the loaded map's specks as the robot keeps from what it sees.
        let need = self.params.costs.robot_radius_m;
        for seg in &mut segs.segments {
            if let Some(points) = keep_clear(&seg.points, self.grid, self.raw_clearance, need) {
                seg.length = polyline_length(&points);
                seg.points = points;
            }
        }
        segs
    }

    /// The dock: the given pose (checked), or the traversable cell nearest the map origin (0, 0)
    /// within the free region that holds the most segment starts, so a stray free pocket near the
    /// origin cannot strand the robot.
    pub fn dock(&self, segments: &[Segment]) -> Result<DockChoice, PlanError> {
        let r = self.params.costs.robot_radius_m;
        if let Some(pose) = self.params.dock {
            if self.clearance.at(self.grid, pose.position()) < r {
                return Err(PlanError::DockBlocked {
                    x: pose.x,
                    y: pose.y,
                    radius: r,
                });
            }
            return Ok(DockChoice {
                pose,
                source: "given",
                rule: "--dock on the command line".into(),
            });
        }
        let labels = free_regions(self.clearance, r);
        let mut votes = std::collections::BTreeMap::<u32, usize>::new();
        for s in segments {
            if let Some(&p) = s.points.first() {
                let (cx, cy) = self.grid.world_to_cell(p);
                if let Some(l) = labels.get(cx, cy) {
                    *votes.entry(l).or_default() += 1;
                }
            }
        }
        // Most segment starts wins; the lower label (found first in scan order) breaks ties.
        let region = votes
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(&l, _)| l);
        let origin = Point2::new(0.0, 0.0);
        let mut best: Option<(f64, i64, i64)> = None;
        for cy in 0..self.grid.height() as i64 {
            for cx in 0..self.grid.width() as i64 {
                let Some(l) = labels.get(cx, cy) else {
                    continue;
                };
                if region.is_some_and(|r| r != l) {
                    continue;
                }
                let d = self.grid.cell_center(cx, cy).dist(origin);
                if best.is_none_or(|(bd, _, _)| d < bd) {
                    best = Some((d, cx, cy));
                }
            }
        }
        let (_, cx, cy) = best.ok_or(PlanError::NoFreeSpace)?;
        let p = self.grid.cell_center(cx, cy);
        Ok(DockChoice {
            pose: Pose2::new(p.x, p.y, 0.0),
            source: "default",
            rule: format!(
                "the traversable cell ({cx}, {cy}) nearest the map origin (0, 0) in the free \
                 region holding the most segment starts; heading 0"
            ),
        })
    }

    /// Plans the tour for one mode from `dock`.
    pub fn plan_mode(&self, mode: SegmentMode, dock: Pose2) -> Result<ModePlan, PlanError> {
        let segs = self.segments(mode);
        if segs.segments.is_empty() {
            return Err(PlanError::NoSegments {
                shelves: self.shelves.len(),
                dropped: segs.dropped.len(),
            });
        }
        let t_cost = Instant::now();
        let ends_and_starts = |s: &Segment| {
            let first = s.points.first().copied().unwrap_or(dock.position());
            let last = s.points.last().copied().unwrap_or(dock.position());
            (first, last)
        };
        let mut sources = vec![dock.position()];
        let mut targets = vec![dock.position()];
        for s in &segs.segments {
            let (first, last) = ends_and_starts(s);
            sources.push(last);
            targets.push(first);
        }
        let full = self.graph.cost_matrix(&sources, &targets);
        // A segment is kept when the robot can get to it from the dock, drive it, and come back.
        let mut keep = Vec::new();
        let mut unreachable = Vec::new();
        for (k, s) in segs.segments.iter().enumerate() {
            let to = full[0][k + 1];
            let back = full[k + 1][0];
            if to.is_some() && back.is_some() {
                keep.push(k);
            } else {
                unreachable.push(Unreachable {
                    shelf: s.shelf,
                    side: s.side,
                    length_m: s.length,
                    reason: if to.is_none() {
                        "no collision-free path from the dock to its start".into()
                    } else {
                        "no collision-free path from its end back to the dock".into()
                    },
                });
            }
        }
        if keep.is_empty() {
            return Err(PlanError::NothingReachable(segs.segments.len()));
        }
        let segments: Vec<Segment> = keep.iter().map(|&k| segs.segments[k].clone()).collect();
        // Node 0 is the dock, node i ≥ 1 is `segments[i - 1]`.
        let nodes: Vec<usize> = std::iter::once(0)
            .chain(keep.iter().map(|k| k + 1))
            .collect();
        let n = nodes.len();
        let mut costs = vec![0i64; n * n];
        for (i, &a) in nodes.iter().enumerate() {
            for (j, &b) in nodes.iter().enumerate() {
                if i != j {
                    costs[i * n + j] =
                        full[a][b].map_or(NO_PATH_MM, |m| (m * 1000.0).round() as i64);
                }
            }
        }
        let cost_seconds = t_cost.elapsed().as_secs_f64();
        let matrix = tsp::Matrix::new(n, costs).map_err(|_| PlanError::NothingReachable(n))?;
        let shelf_length_m: f64 = segments.iter().map(|s| s.length).sum();
        let figures = |tour: &[usize]| TourFigures {
            order: tour.iter().filter(|&&v| v != 0).map(|&v| v - 1).collect(),
            length_m: shelf_length_m + tsp::tour_length(&matrix, tour) as f64 / 1000.0,
        };
        let greedy_tour = tsp::greedy(&matrix, 0);
        let greedy = figures(&greedy_tour);
        let sol = tsp::solve(&matrix, &self.params.solver);
        let optimal = figures(&sol.tour);
        let tour = self.build_tour(mode, dock, &segments, &optimal.order)?;
        Ok(ModePlan {
            mode,
            segments,
            dropped: segs.dropped,
            unreachable,
            shelf_length_m,
            greedy,
            optimal,
            lower_bound_m: shelf_length_m + sol.lower_bound as f64 / 1000.0,
            proven_optimal: sol.proven_optimal,
            solve_seconds: sol.seconds,
            cost_seconds,
            tour,
            matrix,
        })
    }

    /// Lays the visiting order out as connections, segments and waypoints.
    fn build_tour(
        &self,
        mode: SegmentMode,
        dock: Pose2,
        segments: &[Segment],
        order: &[usize],
    ) -> Result<Tour, PlanError> {
        let spacing = self.params.spacing_m;
        let mut tour_segments = Vec::with_capacity(order.len());
        let mut connections = Vec::with_capacity(order.len() + 1);
        let mut waypoints: Vec<Waypoint> = Vec::new();
        let push = |wps: Vec<Waypoint>, out: &mut Vec<Waypoint>| {
            for w in wps {
                let dup = out
                    .last()
                    .is_some_and(|l| (l.x - w.x).abs() < 1e-9 && (l.y - w.y).abs() < 1e-9);
                if !dup {
                    out.push(w);
                }
            }
        };
        let mut here = dock.position();
        for (leg, &k) in order.iter().enumerate() {
            let s = &segments[k];
            let start = s.points.first().copied().unwrap_or(here);
            let path = self
                .graph
                .path(here, start)
                .ok_or(PlanError::MissingPath(leg))?;
            push(
                resample(&path, spacing, WaypointKind::Transit, None),
                &mut waypoints,
            );
            connections.push(Connection {
                length_m: polyline_length(&path),
                points: path,
            });
            push(
                resample(&s.points, spacing, WaypointKind::Capture, Some(leg)),
                &mut waypoints,
            );
            tour_segments.push(TourSegment {
                shelf: s.shelf,
                side: s.side,
                points: s.points.clone(),
                length_m: s.length,
            });
            here = s.points.last().copied().unwrap_or(start);
        }
        let home = self
            .graph
            .path(here, dock.position())
            .ok_or(PlanError::MissingPath(order.len()))?;
        push(
            resample(&home, spacing, WaypointKind::Transit, None),
            &mut waypoints,
        );
        connections.push(Connection {
            length_m: polyline_length(&home),
            points: home,
        });
        let shelf_length_m: f64 = tour_segments.iter().map(|s| s.length_m).sum();
        let connection_length_m: f64 = connections.iter().map(|c| c.length_m).sum();
        Ok(Tour {
            version: TOUR_FORMAT_VERSION,
            map: self.map_name.clone(),
            mode,
            dock,
            offset_m: self.params.segments.offset_m,
            spacing_m: spacing,
            robot_radius_m: self.params.costs.robot_radius_m,
            segments: tour_segments,
            connections,
            waypoints,
            shelf_length_m,
            connection_length_m,
            total_length_m: shelf_length_m + connection_length_m,
        })
    }
}

/// Connected regions (4-neighbour) of cells the robot fits in.
struct Regions {
    width: usize,
    labels: Vec<u32>,
}

impl Regions {
    fn get(&self, cx: i64, cy: i64) -> Option<u32> {
        if cx < 0 || cy < 0 || cx as usize >= self.width {
            return None;
        }
        let l = *self.labels.get(cy as usize * self.width + cx as usize)?;
        (l != 0).then_some(l)
    }
}

fn free_regions(clearance: &Clearance, radius: f64) -> Regions {
    let (w, h) = (clearance.width(), clearance.height());
    let mut labels = vec![0u32; w * h];
    let mut next = 0u32;
    let mut stack = Vec::new();
    for start in 0..w * h {
        let (sx, sy) = ((start % w) as i64, (start / w) as i64);
        if labels[start] != 0 || !clearance.cell_fits(sx, sy, radius) {
            continue;
        }
        next += 1;
        labels[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
                if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if labels[j] == 0 && clearance.cell_fits(nx, ny, radius) {
                    labels[j] = next;
                    stack.push(j);
                }
            }
        }
    }
    Regions { width: w, labels }
}

/// The ATSP in TSPLIB form (`FULL_MATRIX`), so a plan's solver run can be reproduced with
/// `robot solve` or handed to another solver.
pub fn atsp_text(name: &str, m: &tsp::Matrix) -> String {
    use std::fmt::Write;
    let n = m.n();
    let mut s = format!(
        "NAME: {name}\nTYPE: ATSP\nCOMMENT: shelf tour, node 0 = dock, costs in mm\nDIMENSION: {n}\n\
         EDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"
    );
    for i in 0..n {
        let row: Vec<String> = (0..n)
            .map(|j| {
                if i == j {
                    "0".to_string()
                } else {
                    m.cost(i, j).to_string()
                }
            })
            .collect();
        let _ = writeln!(s, "{}", row.join(" "));
    }
    s.push_str("EOF\n");
    s
}
