//! Occupancy maps from laser scans taken at known poses (`robot map from-log`): every beam is
//! traced from the laser through the grid; cells it crosses count a pass, the cell it ends in
//! counts a hit. A cell is occupied when hits are at least `occupied_ratio` of its visits, free
//! when visited otherwise, unknown when no beam reached it. This is the counting ("reflection")
//! model GMapping writes its maps with (its `occ_thresh` is 0.25), so a map built from a
//! corrected log's poses is the map those poses were estimated against.

use crate::laser::LaserScan;
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaycastParams {
    /// Metres per cell.
    pub resolution_m: f64,
    /// Returns at or beyond this range (m) are left out: far beams spread over many cells
    /// per degree and blur the map.
    pub max_range_m: f64,
    /// Share of a cell's visits that must be hits for it to be occupied.
    pub occupied_ratio: f64,
    /// Free border (m) around everything observed.
    pub margin_m: f64,
}

impl Default for RaycastParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            max_range_m: 30.0,
            occupied_ratio: 0.25,
            margin_m: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingError {
    #[error("bad parameter `{name}`: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("no scan has a return within range: nothing to map")]
    Empty,
    #[error("the scans span {w} x {h} cells, more than {limit} at this resolution")]
    TooLarge { w: usize, h: usize, limit: usize },
}

/// Largest grid built (cells): 400 M cells of counters is 3.2 GB.
const MAX_CELLS: usize = 100_000_000;

/// The beam endpoints of `scan` taken by a laser at `laser` (map frame), returns within range.
fn endpoints<'a>(
    laser: Pose2,
    scan: &'a LaserScan,
    max_range_m: f64,
) -> impl Iterator<Item = Point2> + 'a {
    (0..scan.ranges.len()).filter_map(move |i| {
        let r = f64::from(scan.ranges[i]);
        (scan.is_valid(i) && r < max_range_m).then(|| {
            let (s, c) = scan.angle(i).sin_cos();
            laser.transform_point(Point2::new(r * c, r * s))
        })
    })
}

fn check(p: &RaycastParams) -> Result<(), MappingError> {
    let bad = |name, msg: &str| {
        Err(MappingError::BadParameter {
            name,
            msg: msg.into(),
        })
    };
    if !(p.resolution_m.is_finite() && p.resolution_m >= 0.005) {
        return bad("resolution_m", "must be at least 0.005 m");
    }
    if !(p.max_range_m.is_finite() && p.max_range_m > 0.0) {
        return bad("max_range_m", "must be a positive range");
    }
    if !(p.occupied_ratio > 0.0 && p.occupied_ratio <= 1.0) {
        return bad("occupied_ratio", "must be in (0, 1]");
    }
    if !(p.margin_m.is_finite() && p.margin_m >= 0.0) {
        return bad("margin_m", "must be a non-negative distance");
    }
    Ok(())
}

/// Hit and pass counts per cell.
struct Counts {
    grid: OccupancyGrid,
    hits: Vec<u32>,
    passes: Vec<u32>,
}

impl Counts {
    fn index(&self, c: (i64, i64)) -> Option<usize> {
        self.grid
            .in_bounds(c.0, c.1)
            .then(|| c.1 as usize * self.grid.width() + c.0 as usize)
    }

    /// Traces the segment from `a` to `b` cell by cell (Amanatides & Woo's traversal): every
    /// cell before `b`'s counts a pass, `b`'s a hit.
    fn trace(&mut self, a: Point2, b: Point2) {
        let ga = self.grid.world_to_grid(a);
        let gb = self.grid.world_to_grid(b);
        let (mut cx, mut cy) = (ga.x.floor() as i64, ga.y.floor() as i64);
        let end = (gb.x.floor() as i64, gb.y.floor() as i64);
        let (dx, dy) = (gb.x - ga.x, gb.y - ga.y);
        let step = |d: f64| if d > 0.0 { 1 } else { -1 };
        let (sx, sy) = (step(dx), step(dy));
        let next = |g: f64, c: i64, s: i64, d: f64| {
            if d == 0.0 {
                f64::INFINITY
            } else {
                let edge = if s > 0 { c as f64 + 1.0 } else { c as f64 };
                (edge - g) / d
            }
        };
        let (mut tx, mut ty) = (next(ga.x, cx, sx, dx), next(ga.y, cy, sy, dy));
        let (ddx, ddy) = (
            if dx == 0.0 {
                f64::INFINITY
            } else {
                1.0 / dx.abs()
            },
            if dy == 0.0 {
                f64::INFINITY
            } else {
                1.0 / dy.abs()
            },
        );
        // A ray crosses at most |Δcx| + |Δcy| cell edges.
        let max_steps = (end.0 - cx).abs() + (end.1 - cy).abs();
        for _ in 0..max_steps {
            if (cx, cy) == end {
                break;
            }
            if let Some(i) = self.index((cx, cy)) {
                self.passes[i] += 1;
            }
            if tx < ty {
                cx += sx;
                tx += ddx;
            } else {
                cy += sy;
                ty += ddy;
            }
        }
        if let Some(i) = self.index(end) {
            self.hits[i] += 1;
        }
    }
}

/// Builds the map of `scans`, each with the map-frame pose of the laser that took it.
pub fn map_from_scans(
    scans: &[(Pose2, &LaserScan)],
    p: &RaycastParams,
) -> Result<OccupancyGrid, MappingError> {
    check(p)?;
    let (mut lo, mut hi) = (
        Point2::new(f64::INFINITY, f64::INFINITY),
        Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    let mut any = false;
    for (laser, scan) in scans {
        for q in endpoints(*laser, scan, p.max_range_m).chain([laser.position()]) {
            lo = Point2::new(lo.x.min(q.x), lo.y.min(q.y));
            hi = Point2::new(hi.x.max(q.x), hi.y.max(q.y));
        }
        any |= endpoints(*laser, scan, p.max_range_m).next().is_some();
    }
    if !any {
        return Err(MappingError::Empty);
    }
    let res = p.resolution_m;
    let origin = Point2::new(
        ((lo.x - p.margin_m) / res).floor() * res,
        ((lo.y - p.margin_m) / res).floor() * res,
    );
    let w = ((hi.x + p.margin_m - origin.x) / res).ceil() as usize + 1;
    let h = ((hi.y + p.margin_m - origin.y) / res).ceil() as usize + 1;
    if w.saturating_mul(h) > MAX_CELLS {
        return Err(MappingError::TooLarge {
            w,
            h,
            limit: MAX_CELLS,
        });
    }
    let grid = OccupancyGrid::new(
        w,
        h,
        res,
        Pose2::new(origin.x, origin.y, 0.0),
        Cell::Unknown,
    );
    let mut counts = Counts {
        grid,
        hits: vec![0; w * h],
        passes: vec![0; w * h],
    };
    for (laser, scan) in scans {
        for q in endpoints(*laser, scan, p.max_range_m) {
            counts.trace(laser.position(), q);
        }
    }
    let cells = counts
        .hits
        .iter()
        .zip(&counts.passes)
        .map(|(&hit, &pass)| {
            let visits = hit + pass;
            if visits == 0 {
                Cell::Unknown
            } else if f64::from(hit) >= p.occupied_ratio * f64::from(visits) {
                Cell::Occupied
            } else {
                Cell::Free
            }
        })
        .collect();
    OccupancyGrid::from_cells(w, h, res, counts.grid.origin(), cells).ok_or(MappingError::Empty)
}

/// How many distinct cells of `resolution_m` the scans' returns land in: the sharper the
/// poses and the beam geometry agree, the fewer (a wall seen from many poses stays one line).
pub fn distinct_hit_cells(
    scans: &[(Pose2, &LaserScan)],
    resolution_m: f64,
    max_range_m: f64,
) -> usize {
    let mut cells: Vec<(i64, i64)> = scans
        .iter()
        .flat_map(|(laser, scan)| {
            endpoints(*laser, scan, max_range_m).map(|q| {
                (
                    (q.x / resolution_m).floor() as i64,
                    (q.y / resolution_m).floor() as i64,
                )
            })
        })
        .collect();
    cells.sort_unstable();
    cells.dedup();
    cells.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A scan from inside a 4 m × 2 m box of walls centred on the origin, laser at `at`.
    fn scan_in_box(at: Pose2) -> LaserScan {
        let n = 360;
        let inc = 2.0 * PI / n as f64;
        let ranges = (0..n)
            .map(|i| {
                let a = at.theta - PI + i as f64 * inc;
                let (s, c) = a.sin_cos();
                let tx = if c > 0.0 {
                    (2.0 - at.x) / c
                } else if c < 0.0 {
                    (-2.0 - at.x) / c
                } else {
                    f64::INFINITY
                };
                let ty = if s > 0.0 {
                    (1.0 - at.y) / s
                } else if s < 0.0 {
                    (-1.0 - at.y) / s
                } else {
                    f64::INFINITY
                };
                tx.min(ty) as f32
            })
            .collect();
        LaserScan {
            stamp_ns: 0,
            angle_min_rad: -PI,
            angle_increment_rad: inc,
            range_max_m: 30.0,
            ranges,
        }
    }

    #[test]
    fn walls_are_occupied_inside_is_free_outside_unknown() {
        let poses = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.3, 0.7)];
        let scans: Vec<LaserScan> = poses.iter().map(|&p| scan_in_box(p)).collect();
        let input: Vec<(Pose2, &LaserScan)> = poses.iter().copied().zip(&scans).collect();
        let p = RaycastParams {
            resolution_m: 0.05,
            margin_m: 0.5,
            ..RaycastParams::default()
        };
        let g = map_from_scans(&input, &p).unwrap();
        let at = |x: f64, y: f64| {
            let (cx, cy) = g.world_to_cell(Point2::new(x, y));
            g.get(cx, cy)
        };
        assert_eq!(at(0.5, 0.5), Cell::Free);
        assert_eq!(at(-1.5, -0.7), Cell::Free);
        assert_eq!(at(2.01, 0.0), Cell::Occupied);
        assert_eq!(at(0.0, -1.01), Cell::Occupied);
        assert_eq!(at(2.3, 0.0), Cell::Unknown, "behind the wall");
        let (free, occ, _) = g.counts();
        // About 12 m of wall, one or two cells thick, and the 8 m² inside.
        assert!((200..=600).contains(&occ), "{occ} occupied");
        assert!(free >= 2800, "{free} free");
    }

    #[test]
    fn a_wrong_pose_blurs_the_hits() {
        let poses = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.3, 0.7)];
        let scans: Vec<LaserScan> = poses.iter().map(|&p| scan_in_box(p)).collect();
        let right: Vec<(Pose2, &LaserScan)> = poses.iter().copied().zip(&scans).collect();
        let mut wrong = right.clone();
        wrong[1].0 = Pose2::new(1.1, 0.4, 0.7);
        let (a, b) = (
            distinct_hit_cells(&right, 0.05, 30.0),
            distinct_hit_cells(&wrong, 0.05, 30.0),
        );
        assert!(b as f64 > 1.2 * a as f64, "right {a}, wrong {b}");
    }

    #[test]
    fn bad_input_is_refused() {
        let s = LaserScan {
            stamp_ns: 0,
            angle_min_rad: 0.0,
            angle_increment_rad: 0.1,
            range_max_m: 30.0,
            ranges: vec![f32::NAN; 4],
        };
        let p = RaycastParams::default();
        assert_eq!(
            map_from_scans(&[(Pose2::default(), &s)], &p),
            Err(MappingError::Empty)
        );
        let bad = RaycastParams {
            resolution_m: 0.0,
            ..p
        };
        assert!(matches!(
            map_from_scans(&[], &bad),
            Err(MappingError::BadParameter {
                name: "resolution_m",
                ..
            })
        ));
        let far = LaserScan {
            ranges: vec![5.0; 4],
            ..s
        };
        let huge = [(Pose2::default(), &far), (Pose2::new(1e5, 1e5, 0.0), &far)];
        assert!(matches!(
            map_from_scans(&huge, &p),
            Err(MappingError::TooLarge { .. })
        ));
    }
}
