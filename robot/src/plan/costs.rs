//! Travel costs between shelf-side segments (paper IV-A-3): the length of the shortest path a
//! disc of the robot's radius can drive on the occupancy map, never a straight line through a
//! shelf.
//!
//! Searches run on a coarser working grid ([`lattice`]) whose moves are checked against the
//! full-resolution clearance field, so every path found is drivable; lengths come from a
//! 16-connected search (at most ≈2.7 % above the true length, less once a path bends) and are
//! exact when the two points see each other. Points a little inside blocked space — discretised
//! segment ends — are snapped to the nearest cell where the robot fits.
//!
//! The matrix needs one search per source over the whole store, so that search is kept cheap:
//! a compact lattice (0.15 m cells by default), an exact bucket queue, threads over sources, and
//! a stop once every target's nodes are settled. Paths use A* on the same lattice, then are
//! pulled taut against the full-resolution map.

mod lattice;
mod search;
mod sight;

use crate::plan::clearance::Clearance;
use lattice::{units, Lattice, NO_COMPONENT, UNITS_PER_CELL};
use search::{Hop, Workspace};
use shared::geometry::Point2;
use shared::map::OccupancyGrid;
use sight::FitMask;

/// Knobs of the travel-cost search.
#[derive(Debug, Clone, PartialEq)]
pub struct CostParams {
    /// Radius of the disc that must not touch obstacles or unknown space.
    pub robot_radius_m: f64,
    /// How far a point inside blocked space may be moved to free space before it counts as
    /// unreachable.
    pub snap_radius_m: f64,
    /// Side of a working-grid cell, rounded to a whole number of map cells.
    pub working_resolution_m: f64,
    /// Threads for [`TravelGraph::cost_matrix`]; 0 uses every available core.
    pub threads: usize,
}

impl Default for CostParams {
    fn default() -> Self {
        Self {
            robot_radius_m: 0.25,
            snap_radius_m: 0.2,
            working_resolution_m: 0.15,
            threads: 0,
        }
    }
}

/// How far (in working-grid cells) a point looks for lattice nodes it can reach in a straight
/// line: far enough that a free point always sees some, near enough to stay cheap.
const HOP_REACH: i64 = 2;

/// A pair is checked for a direct line of sight only when the graph length is within this factor
/// (plus [`STRAIGHT_SLACK_NODES`] working cells) of the straight line: a 16-connected path is at
/// most ≈2.7 % longer than a straight one it follows, so longer ones must go around something.
const STRAIGHT_FACTOR: f64 = 1.06;
const STRAIGHT_SLACK_NODES: f64 = 4.0;

/// The map prepared for travel-cost queries, built once per map.
#[derive(Debug, Clone)]
pub struct TravelGraph<'a> {
    grid: &'a OccupancyGrid,
    fits: FitMask,
    lattice: Lattice,
    /// Snap radius in map cells.
    snap_cells: f64,
    threads: usize,
}

/// One source's lengths to every target.
type Row = Vec<Option<f64>>;

/// A query point resolved on the map.
struct Endpoint {
    /// Map-frame point paths start or end at (the snapped one when the given one was blocked).
    world: Point2,
    /// The same point in grid coordinates.
    grid: Point2,
    /// Lattice nodes reachable in a straight line, with the hop length.
    hops: Vec<Hop>,
}

impl<'a> TravelGraph<'a> {
    pub fn new(grid: &'a OccupancyGrid, clearance: &'a Clearance, p: &CostParams) -> Self {
        let res = grid.resolution();
        let fits = FitMask::new(clearance, p.robot_radius_m);
        let k = (p.working_resolution_m / res).round();
        // The lattice clamps this to what it supports.
        let k = if k.is_finite() && k >= 1.0 {
            k as usize
        } else {
            1
        };
        let lattice = Lattice::new(&fits, k);
        let snap_cells = if p.snap_radius_m.is_finite() && p.snap_radius_m > 0.0 {
            p.snap_radius_m / res
        } else {
            0.0
        };
        let threads = if p.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            p.threads
        };
        Self {
            grid,
            fits,
            lattice,
            snap_cells,
            threads,
        }
    }

    /// `lengths[i][j]` = shortest path length in metres from `sources[i]` to `targets[j]`, or
    /// `None` when unreachable (or a point is blocked beyond the snap radius). Lengths are
    /// between the snapped points.
    pub fn cost_matrix(&self, sources: &[Point2], targets: &[Point2]) -> Vec<Vec<Option<f64>>> {
        let srcs: Vec<Option<Endpoint>> = sources.iter().map(|&p| self.endpoint(p)).collect();
        let tgts: Vec<Option<Endpoint>> = targets.iter().map(|&p| self.endpoint(p)).collect();
        // Nodes the targets hop from, and how many of them each component holds, so a search
        // stops once all it can reach are settled.
        let mut needed = vec![false; self.lattice.len()];
        let mut needed_in = std::collections::HashMap::<u32, usize>::new();
        for &(i, _) in tgts.iter().flatten().flat_map(|t| t.hops.iter()) {
            if !needed[i] {
                needed[i] = true;
                *needed_in.entry(self.lattice.component(i)).or_default() += 1;
            }
        }
        let mut rows: Vec<Row> = vec![Vec::new(); sources.len()];
        let threads = self.threads.clamp(1, sources.len().max(1));
        // Small interleaved chunks balance the threads; each row depends only on its source.
        let mut shares: Vec<Vec<(usize, &mut [Row])>> = (0..threads).map(|_| Vec::new()).collect();
        const CHUNK: usize = 4;
        for (c, chunk) in rows.chunks_mut(CHUNK).enumerate() {
            shares[c % threads].push((c * CHUNK, chunk));
        }
        let job = |share: Vec<(usize, &mut [Row])>| {
            let mut ws = Workspace::new(self.lattice.len());
            for (first, chunk) in share {
                for (offset, row) in chunk.iter_mut().enumerate() {
                    *row = match &srcs[first + offset] {
                        Some(s) => self.row(s, &tgts, &needed, &needed_in, &mut ws),
                        None => vec![None; tgts.len()],
                    };
                }
            }
        };
        if threads == 1 {
            shares.into_iter().for_each(job);
        } else {
            std::thread::scope(|scope| {
                for share in shares {
                    scope.spawn(|| job(share));
                }
            });
        }
        rows
    }

    /// The shortest path as a polyline in map metres, from the (snapped) start to the (snapped)
    /// goal, shortened by line of sight; `None` when unreachable. It follows the same lattice
    /// route the cost matrix measured, then only shortens it, so it is never longer than the
    /// matrix's length for the pair.
    pub fn path(&self, from: Point2, to: Point2) -> Option<Vec<Point2>> {
        let s = self.endpoint(from)?;
        let t = self.endpoint(to)?;
        if self.fits.segment_clear(s.grid, t.grid) {
            return Some(vec![s.world, t.world]);
        }
        let mut ws = Workspace::new(self.lattice.len());
        let (_, nodes) = search::route(&self.lattice, &s.hops, t.grid, &t.hops, &mut ws)?;
        let mut points = Vec::with_capacity(nodes.len() + 2);
        points.push(s.grid);
        points.extend(nodes.iter().filter_map(|&i| self.lattice.position(i)));
        points.push(t.grid);
        let pulled = self.pull_taut(&self.tighten(subdivide(&self.pull_taut(&points), 4)));
        let last = pulled.len().saturating_sub(1);
        Some(
            pulled
                .iter()
                .enumerate()
                .map(|(n, &g)| match n {
                    0 => s.world,
                    n if n == last => t.world,
                    _ => self.grid.grid_to_world(g),
                })
                .collect(),
        )
    }

    /// One cost-matrix row: a Dijkstra from `s`, then each target's best hop.
    fn row(
        &self,
        s: &Endpoint,
        tgts: &[Option<Endpoint>],
        needed: &[bool],
        needed_in: &std::collections::HashMap<u32, usize>,
        ws: &mut Workspace,
    ) -> Vec<Option<f64>> {
        let mut components: Vec<u32> = s
            .hops
            .iter()
            .map(|&(i, _)| self.lattice.component(i))
            .filter(|&c| c != NO_COMPONENT)
            .collect();
        components.sort_unstable();
        components.dedup();
        let remaining = components
            .iter()
            .map(|c| needed_in.get(c).copied().unwrap_or(0))
            .sum();
        if remaining > 0 {
            search::distances(&self.lattice, &s.hops, needed, remaining, ws);
        }
        let metres_per_unit = self.grid.resolution() / UNITS_PER_CELL;
        let slack = STRAIGHT_SLACK_NODES * self.lattice.cells_per_node() as f64 * UNITS_PER_CELL;
        tgts.iter()
            .map(|t| {
                let t = t.as_ref()?;
                let via_graph = if remaining > 0 {
                    t.hops
                        .iter()
                        .filter_map(|&(i, leg)| ws.reached(i).map(|d| d.saturating_add(leg)))
                        .min()
                } else {
                    None
                };
                let straight = units(s.grid.dist(t.grid));
                let worth_checking = via_graph
                    .is_none_or(|g| f64::from(g) <= STRAIGHT_FACTOR * f64::from(straight) + slack);
                let direct =
                    (worth_checking && self.fits.segment_clear(s.grid, t.grid)).then_some(straight);
                let best = match (via_graph, direct) {
                    (Some(g), Some(d)) => Some(g.min(d)),
                    (g, d) => g.or(d),
                };
                best.map(|u| f64::from(u) * metres_per_unit)
            })
            .collect()
    }

    /// Resolves a query point: snapped to where the robot fits, with its hops onto the lattice.
    fn endpoint(&self, p: Point2) -> Option<Endpoint> {
        let g = self.grid.world_to_grid(p);
        if !(g.x.is_finite() && g.y.is_finite()) {
            return None;
        }
        let (world, grid) = if self.fits.fits(g.x.floor() as i64, g.y.floor() as i64) {
            (p, g)
        } else {
            let s = self.snap(g)?;
            (self.grid.grid_to_world(s), s)
        };
        let (cx, cy) = self.lattice.coarse_of(grid);
        let mut hops = Vec::new();
        for y in cy - HOP_REACH..=cy + HOP_REACH {
            for x in cx - HOP_REACH..=cx + HOP_REACH {
                let Some(i) = self.lattice.node_at(x, y) else {
                    continue;
                };
                let Some(n) = self.lattice.position(i) else {
                    continue;
                };
                if self.fits.segment_clear(grid, n) {
                    hops.push((i, units(grid.dist(n))));
                }
            }
        }
        Some(Endpoint { world, grid, hops })
    }

    /// Centre of the nearest cell where the robot fits within the snap radius (first in scan
    /// order on ties).
    fn snap(&self, g: Point2) -> Option<Point2> {
        let reach = self.snap_cells.ceil() as i64;
        let (cx, cy) = (g.x.floor() as i64, g.y.floor() as i64);
        let mut best: Option<(f64, Point2)> = None;
        for y in cy - reach..=cy + reach {
            for x in cx - reach..=cx + reach {
                if !self.fits.fits(x, y) {
                    continue;
                }
                let c = Point2::new(x as f64 + 0.5, y as f64 + 0.5);
                let d = c.dist(g);
                if d <= self.snap_cells && best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, c));
                }
            }
        }
        best.map(|(_, c)| c)
    }

    /// Greedy string pulling: from each kept point, skip ahead while the straight line stays
    /// clear. Every shortcut replaces a clear polyline by a clear straight line, so the result
    /// is no longer than the input.
    fn pull_taut(&self, points: &[Point2]) -> Vec<Point2> {
        let Some(&first) = points.first() else {
            return Vec::new();
        };
        let mut out = vec![first];
        let mut anchor = 0;
        while anchor + 1 < points.len() {
            let mut reach = anchor + 1;
            while reach + 1 < points.len()
                && self.fits.segment_clear(points[anchor], points[reach + 1])
            {
                reach += 1;
            }
            out.push(points[reach]);
            anchor = reach;
        }
        out
    }

    /// Slides each corner towards the chord of its neighbours as far as both pieces stay clear,
    /// pass after pass, so corners settle against the obstacles instead of on lattice nodes.
    /// Every accepted move shortens the polyline.
    fn tighten(&self, mut points: Vec<Point2>) -> Vec<Point2> {
        const PASSES: usize = 12;
        const BISECTIONS: usize = 10;
        for _ in 0..PASSES {
            let mut gain = 0.0;
            for i in 1..points.len().saturating_sub(1) {
                let (prev, at, next) = (points[i - 1], points[i], points[i + 1]);
                let chord = next - prev;
                let along = chord.dot(at - prev) / chord.dot(chord).max(f64::MIN_POSITIVE);
                let goal = prev + chord * along.clamp(0.0, 1.0);
                let clear = |t: f64| {
                    let c = at.lerp(goal, t);
                    self.fits.segment_clear(prev, c) && self.fits.segment_clear(c, next)
                };
                let (mut lo, mut hi) = (0.0, 1.0);
                if clear(hi) {
                    lo = hi;
                } else {
                    for _ in 0..BISECTIONS {
                        let mid = 0.5 * (lo + hi);
                        if clear(mid) {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                }
                if lo > 0.0 {
                    let moved = at.lerp(goal, lo);
                    gain += prev.dist(at) + at.dist(next) - prev.dist(moved) - moved.dist(next);
                    points[i] = moved;
                }
            }
            if gain < 1e-3 {
                break;
            }
        }
        points
    }
}

/// Splits every piece of a polyline into `parts` equal pieces, giving [`TravelGraph::tighten`]
/// vertices to wrap around a corner with.
fn subdivide(points: &[Point2], parts: usize) -> Vec<Point2> {
    let mut out: Vec<Point2> = Vec::with_capacity(points.len() * parts + 1);
    for w in points.windows(2) {
        out.extend((0..parts).map(|i| w[0].lerp(w[1], i as f64 / parts as f64)));
    }
    out.extend(points.last());
    out
}

/// Total length of a polyline.
pub fn polyline_length(points: &[Point2]) -> f64 {
    points.windows(2).map(|w| w[0].dist(w[1])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use shared::geometry::Pose2;
    use shared::map::Cell;

    /// The lattice alone (no direct line of sight) against straight lines in an empty room:
    /// never shorter, and no more than the 16-connected bound 1/cos(atan(1/2)/2) ≈ 1.0275 longer
    /// (plus the hops on and off the lattice).
    #[test]
    fn lattice_lengths_in_open_floor_stay_within_the_16_connected_bound() {
        let (w, h, res) = (400, 300, 0.05);
        let mut g = OccupancyGrid::new(w, h, res, Pose2::default(), Cell::Free);
        for cx in 0..w as i64 {
            g.set(cx, 0, Cell::Occupied);
            g.set(cx, h as i64 - 1, Cell::Occupied);
        }
        for cy in 0..h as i64 {
            g.set(0, cy, Cell::Occupied);
            g.set(w as i64 - 1, cy, Cell::Occupied);
        }
        let c = Clearance::new(&g);
        let tg = TravelGraph::new(&g, &c, &CostParams::default());
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        let mut point = || Point2::new(rng.random_range(0.5..19.5), rng.random_range(0.5..14.5));
        let mut ws = Workspace::new(tg.lattice.len());
        let (mut worst, mut sum, mut n) = (0.0_f64, 0.0, 0);
        for _ in 0..300 {
            let (a, b) = (point(), point());
            let (s, t) = (tg.endpoint(a).expect("free"), tg.endpoint(b).expect("free"));
            let straight = a.dist(b);
            if straight < 1.0 {
                continue;
            }
            let (u, _) =
                search::route(&tg.lattice, &s.hops, t.grid, &t.hops, &mut ws).expect("reachable");
            let len = f64::from(u) * res / UNITS_PER_CELL;
            let err = len / straight - 1.0;
            assert!(err >= -1e-9, "{len} below straight {straight}");
            assert!(
                err <= 0.0276 + 0.02 / straight,
                "{a:?}→{b:?}: {len} vs {straight}"
            );
            worst = worst.max(err);
            sum += err;
            n += 1;
        }
        eprintln!(
            "lattice-only excess over straight lines: worst {:.2} %, mean {:.2} % ({n} pairs)",
            worst * 100.0,
            sum / f64::from(n) * 100.0
        );
        // A search that ignored the 16-connectivity (8 or 4 moves) would show far more.
        assert!(worst > 0.0 && sum / f64::from(n) < 0.015);
    }

    #[test]
    fn polyline_length_sums_the_pieces() {
        let p = [
            Point2::new(0.0, 0.0),
            Point2::new(3.0, 4.0),
            Point2::new(3.0, 6.0),
        ];
        assert!((polyline_length(&p) - 7.0).abs() < 1e-12);
        assert_eq!(polyline_length(&p[..1]), 0.0);
    }
}
