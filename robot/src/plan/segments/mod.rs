//! Shelf-side segments (paper IV-A-2): the paths the robot drives to photograph each shelf side
//! that faces free space, a fixed distance (2 ft) off the side, run clockwise around the shelf so
//! that the right-facing camera sees it.
//!
//! Two variants, as in the paper: straight lines parallel to the shelf's bounding box ("line"),
//! or the shelf's outline grown by the offset ("contour"), which follows irregular shelves and
//! rounds the corners, so it is the longer of the two. A side is kept where the robot can drive
//! its segment and see the shelf from it: the robot's disc fits (clearance), the map covers it,
//! and nothing stands between the path and the shelf (a wall, another shelf). What is cut away
//! is reported with the reason.

mod keep_clear;
mod offset;

pub(crate) use keep_clear::keep_clear;

use crate::plan::clearance::Clearance;
use crate::plan::shelves::Shelf;
use serde::{Deserialize, Serialize};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};

/// Which path a shelf side is followed on (shared with the tour format).
pub use shared::tour::SegmentMode;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SegmentParams {
    /// Distance from the shelf (0.61 m = 2 ft: products in focus, the robot clear of the shelf).
    pub offset_m: f64,
    /// Radius of the robot's footprint; the path keeps at least this clearance.
    pub robot_radius_m: f64,
    /// Traversable pieces shorter than this are not worth a detour.
    pub min_segment_m: f64,
    pub mode: SegmentMode,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            offset_m: 0.61,
            robot_radius_m: 0.25,
            min_segment_m: 0.3,
            mode: SegmentMode::Line,
        }
    }
}

/// A path along one side of one shelf, in travel direction (the shelf on the right).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub shelf: usize,
    /// Box side `corners[side] → corners[side + 1]` of the shelf.
    pub side: usize,
    /// At least two points.
    pub points: Vec<Point2>,
    pub length: f64,
}

/// A side, or part of one, left without a segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroppedSide {
    pub shelf: usize,
    pub side: usize,
    /// Length of the path given up for this reason (the whole side, or the trimmed part).
    pub length_m: f64,
    pub reason: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Segments {
    pub segments: Vec<Segment>,
    pub dropped: Vec<DroppedSide>,
}

/// Why a point of a path is unusable (or, last, why a usable piece is dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Status {
    Ok,
    OffMap,
    Blocked,
    Tight,
    Short,
}

impl Status {
    fn reason(self) -> &'static str {
        match self {
            Status::Ok => "usable",
            Status::OffMap => "off the map",
            Status::Blocked => "not free-facing: an obstacle stands between path and shelf",
            Status::Tight => "not traversable: clearance below the robot radius",
            Status::Short => "traversable piece shorter than the minimum segment",
        }
    }
}

/// The segments of every free-facing side of `shelves`, and what was dropped.
pub fn shelf_segments(
    grid: &OccupancyGrid,
    clearance: &Clearance,
    shelves: &[Shelf],
    p: &SegmentParams,
) -> Segments {
    let mut out = Segments::default();
    let res = grid.resolution();
    if !(res.is_finite() && res > 0.0 && p.offset_m.is_finite() && p.offset_m > 0.0) {
        return out;
    }
    let check = Checker {
        grid,
        clearance,
        radius: p.robot_radius_m.max(0.0),
        offset: p.offset_m,
        margin: (2.0 * res).max(0.1),
        step: res / 2.0,
    };
    for shelf in shelves {
        let sides = match p.mode {
            SegmentMode::Line => line_paths(shelf, p.offset_m),
            SegmentMode::Contour => contour_paths(shelf, p.offset_m, res / 2.0),
        };
        for (side, paths) in sides.iter().enumerate() {
            let mut lost = [0.0; 5];
            for path in paths {
                check.cut(
                    shelf,
                    side,
                    path,
                    p.min_segment_m,
                    &mut out.segments,
                    &mut lost,
                );
            }
            for status in [
                Status::OffMap,
                Status::Blocked,
                Status::Tight,
                Status::Short,
            ] {
                let length_m = lost[status as usize];
                if length_m > 0.0 {
                    out.dropped.push(DroppedSide {
                        shelf: shelf.id,
                        side,
                        length_m,
                        reason: status.reason().to_string(),
                    });
                }
            }
        }
    }
    out
}

/// Side `k` of a shelf's box: start corner, direction (counter-clockwise), outward normal.
fn box_side(s: &Shelf, k: usize) -> (Point2, Point2, Point2) {
    let (a, b) = (s.corners[k % 4], s.corners[(k + 1) % 4]);
    let d = (b - a).normalized();
    (a, d, Point2::new(d.y, -d.x))
}

/// How far `q` lies outside the line of box side `k`.
fn beyond(s: &Shelf, k: usize, q: Point2) -> f64 {
    let (a, _, n) = box_side(s, k);
    (q - a).dot(n)
}

/// One straight path per box side, offset outwards and run clockwise.
fn line_paths(s: &Shelf, offset: f64) -> [Vec<Vec<Point2>>; 4] {
    std::array::from_fn(|k| {
        let (a, b) = (s.corners[k], s.corners[(k + 1) % 4]);
        let (_, _, n) = box_side(s, k);
        vec![vec![b + n * offset, a + n * offset]]
    })
}

/// The grown outline cut into the stretches beyond each box side (split where two sides are
/// equally far, i.e. on the box's corner bisectors), each run clockwise.
fn contour_paths(s: &Shelf, offset: f64, step: f64) -> [Vec<Vec<Point2>>; 4] {
    let mut out: [Vec<Vec<Point2>>; 4] = Default::default();
    let ring = offset::grow_outline(&s.contour, offset, step);
    if ring.len() < 3 {
        return line_paths(s, offset);
    }
    let side_of = |q: Point2| {
        (0..4)
            .max_by(|&i, &j| beyond(s, i, q).total_cmp(&beyond(s, j, q)))
            .unwrap_or(0)
    };
    // The ring with the points where it passes from one side's stretch to the next.
    let n = ring.len();
    let mut pts: Vec<(Point2, usize)> = Vec::with_capacity(n + 8);
    let mut cuts = Vec::new();
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let (sa, sb) = (side_of(a), side_of(b));
        pts.push((a, sa));
        if sa != sb {
            // Where the two sides' distances are equal along a → b.
            let fa = beyond(s, sa, a) - beyond(s, sb, a);
            let fb = beyond(s, sa, b) - beyond(s, sb, b);
            let t = if (fa - fb).abs() > 1e-12 {
                (fa / (fa - fb)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            cuts.push(pts.len());
            pts.push((a.lerp(b, t), sb));
        }
    }
    let Some(&start) = cuts.first() else {
        // The whole ring beyond one side: nothing to cut, follow the box instead.
        return line_paths(s, offset);
    };
    // Walk once round from the first cut; each cut point ends one run and starts the next.
    let m = pts.len();
    let mut run: Vec<Point2> = vec![pts[start].0];
    let mut side = pts[start].1;
    for i in 1..=m {
        let (q, sq) = pts[(start + i) % m];
        run.push(q);
        let at_cut = cuts.contains(&((start + i) % m));
        if at_cut || i == m {
            run.reverse();
            if run.len() >= 2 {
                out[side].push(std::mem::take(&mut run));
            }
            run = vec![q];
            side = sq;
        }
    }
    out
}

struct Checker<'a> {
    grid: &'a OccupancyGrid,
    clearance: &'a Clearance,
    radius: f64,
    offset: f64,
    margin: f64,
    step: f64,
}

impl Checker<'_> {
    /// Whether the robot can stand at `q` on the path of box side `k` and see the shelf.
    fn status(&self, shelf: &Shelf, k: usize, q: Point2) -> Status {
        let g = self.grid.world_to_grid(q);
        let res = self.grid.resolution();
        let (w, h) = (self.grid.width() as f64, self.grid.height() as f64);
        // The footprint must lie on the map: the clearance field knows nothing beyond it.
        let edge = g.x.min(g.y).min(w - g.x).min(h - g.y) * res;
        if edge < self.radius || edge <= 0.0 {
            return Status::OffMap;
        }
        let (_, _, n) = box_side(shelf, k);
        let view = (self.offset.min(beyond(shelf, k, q)) - self.margin).max(0.0);
        let steps = (view / self.step).ceil() as usize;
        for i in 0..=steps {
            let t = (i as f64 * self.step).min(view);
            let (cx, cy) = self.grid.world_to_cell(q - n * t);
            if self.grid.get(cx, cy) != Cell::Free {
                return Status::Blocked;
            }
        }
        if self.clearance.at(self.grid, q) < self.radius {
            return Status::Tight;
        }
        Status::Ok
    }

    /// Samples `path` at most `step` apart, keeps its usable runs as segments and books the
    /// rest, by reason, into `lost`.
    fn cut(
        &self,
        shelf: &Shelf,
        side: usize,
        path: &[Point2],
        min_len: f64,
        segments: &mut Vec<Segment>,
        lost: &mut [f64; 5],
    ) {
        // (point, is a vertex of the path)
        let mut samples: Vec<(Point2, bool)> = Vec::new();
        for w in path.windows(2) {
            let n = (w[0].dist(w[1]) / self.step).ceil().max(1.0) as usize;
            for i in 0..n {
                samples.push((w[0].lerp(w[1], i as f64 / n as f64), i == 0));
            }
        }
        if let Some(&last) = path.last() {
            samples.push((last, true));
        }
        if samples.len() < 2 {
            return;
        }
        let status: Vec<Status> = samples
            .iter()
            .map(|&(q, _)| self.status(shelf, side, q))
            .collect();
        // Each sample stands for half the path to each neighbour.
        let m = samples.len();
        let weight = |i: usize| {
            let prev = if i > 0 {
                samples[i].0.dist(samples[i - 1].0)
            } else {
                0.0
            };
            let next = if i + 1 < m {
                samples[i].0.dist(samples[i + 1].0)
            } else {
                0.0
            };
            0.5 * (prev + next)
        };
        let mut i = 0;
        while i < m {
            let mut j = i;
            while j + 1 < m && (status[j + 1] == Status::Ok) == (status[i] == Status::Ok) {
                j += 1;
            }
            if status[i] == Status::Ok {
                let mut points = vec![samples[i].0];
                points.extend((i + 1..j).filter(|&k| samples[k].1).map(|k| samples[k].0));
                if j > i {
                    points.push(samples[j].0);
                }
                let length: f64 = points.windows(2).map(|w| w[0].dist(w[1])).sum();
                if points.len() >= 2 && length >= min_len {
                    segments.push(Segment {
                        shelf: shelf.id,
                        side,
                        points,
                        length,
                    });
                } else {
                    lost[Status::Short as usize] += (i..=j).map(weight).sum::<f64>();
                }
            } else {
                for k in i..=j {
                    lost[status[k] as usize] += weight(k);
                }
            }
            i = j + 1;
        }
    }
}
