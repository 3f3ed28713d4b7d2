//! A local detour when the reactive avoidance stays blocked: a box in a narrow aisle or on a shelf
//! corner leaves the HL controller (which only looks along straight headings toward the carrot)
//! without a way forward, although the aisle around the box is open. The detour planner searches
//! a small window of the map around the robot, with the current scan's obstacles added, for a
//! path to the first clear tour waypoint beyond the blockage (A* over an 8-connected grid whose
//! cells pay extra near obstacles, so the path keeps its distance where there is room).
//!
//! Every buffer is sized once in [`Detour::new`]: planning allocates nothing, so it may run
//! inside the control cycle (it costs a few milliseconds, and only when the robot is stuck).

use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetourParams {
    /// Side of the square window searched around the robot.
    pub window_m: f64,
    pub resolution_m: f64,
    /// Cells nearer than this to an obstacle are not entered (the footprint would touch it).
    pub hard_clearance_m: f64,
    /// Cells nearer than this cost extra, growing toward the hard clearance.
    pub soft_clearance_m: f64,
    /// Weight of the extra cost: a cell at the hard clearance costs `1 + penalty` per metre.
    pub penalty: f64,
    /// A goal waypoint must be at least this far from the robot, and this clear of obstacles.
    pub min_goal_distance_m: f64,
    pub goal_clearance_m: f64,
    /// How many waypoints ahead are considered as goals.
    pub max_lookahead_waypoints: usize,
}

impl Default for DetourParams {
    /// The soft clearance sets the berth round a box: at 0.6 m the path kept 0.75 m from a
    /// box's centre where 0.42 m is enough, and on aws_small_warehouse_005 (three boxes on a
    /// 65 m tour) 6 of 20 seeds drove more than 5 % over the plan; at 0.5 m none did (mean
    /// +3.7 → +2.3 %), with no collision there or on ten seeds of each other map
    /// (docs/hil-sweep.md).
    fn default() -> Self {
        Self {
            window_m: 8.0,
            resolution_m: 0.05,
            hard_clearance_m: 0.27,
            soft_clearance_m: 0.5,
            penalty: 4.0,
            min_goal_distance_m: 1.0,
            goal_clearance_m: 0.35,
            max_lookahead_waypoints: 40,
        }
    }
}

/// How far along the tour from the robot a blocked stretch counts as the blockage ahead.
const BLOCKAGE_AHEAD_M: f64 = 2.0;

/// A planned detour: the path (map frame, from the robot to the goal) and the goal's index
/// among the waypoints the planner was given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planned {
    pub goal: usize,
    pub length_m: f64,
}

pub struct Detour {
    params: DetourParams,
    side: usize,
    /// Window origin (map frame, lower-left corner) of the last plan.
    origin: Point2,
    /// Chamfer distance to the nearest obstacle, in thirds of a cell.
    dist: Vec<u16>,
    g: Vec<f32>,
    parent: Vec<u32>,
    closed: Vec<bool>,
    open: BinaryHeap<Node>,
    path: Vec<Point2>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Node {
    f: f32,
    cell: u32,
}

impl Eq for Node {}

impl Ord for Node {
    /// Reversed, so the max-heap pops the smallest `f`; ties by cell for determinism.
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.total_cmp(&self.f).then(o.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

const NO_PARENT: u32 = u32::MAX;
const FAR: u16 = u16::MAX;

impl Detour {
    pub fn new(params: DetourParams) -> Self {
        let res = if params.resolution_m.is_finite() && params.resolution_m > 0.01 {
            params.resolution_m
        } else {
            DetourParams::default().resolution_m
        };
        let window = if params.window_m.is_finite() && params.window_m >= 1.0 {
            params.window_m.min(30.0)
        } else {
            DetourParams::default().window_m
        };
        let params = DetourParams {
            resolution_m: res,
            window_m: window,
            ..params
        };
        let side = (window / res).ceil() as usize | 1;
        let n = side * side;
        Self {
            params,
            side,
            origin: Point2::new(0.0, 0.0),
            dist: vec![FAR; n],
            g: vec![f32::INFINITY; n],
            parent: vec![NO_PARENT; n],
            closed: vec![false; n],
            // Each cell is expanded once and pushes at most eight neighbours.
            open: BinaryHeap::with_capacity(8 * n + 1),
            path: Vec::with_capacity(n),
        }
    }

    /// The last planned path, robot first, goal last (map frame).
    pub fn path(&self) -> &[Point2] {
        &self.path
    }

    /// Plans from `pose` past the first blocked stretch of `waypoints` (the path ahead, in
    /// order) to the first waypoint after it that is clear, at least the minimum goal distance
    /// away and reachable. With nothing blocked ahead, the first clear waypoint far enough away
    /// is the goal. `obstacles` are scan points in the robot frame.
    pub fn plan(
        &mut self,
        map: &OccupancyGrid,
        pose: Pose2,
        obstacles: &[Point2],
        waypoints: &[Point2],
    ) -> Option<Planned> {
        self.path.clear();
        self.rasterize(map, pose, obstacles);
        let start = self.cell_of(pose.position())?;
        let ahead = &waypoints[..waypoints.len().min(self.params.max_lookahead_waypoints)];
        // Only a blockage the robot is about to drive into is what stopped it. A tour that
        // loops back past the robot brings stretches far along it into the window, and taking
        // a blockage there for this one gave up everything before it (a whole shelf side).
        let mut along = 0.0;
        let blocked_at = (0..ahead.len()).find(|&k| {
            let from = if k == 0 {
                pose.position()
            } else {
                ahead[k - 1]
            };
            let near = along <= BLOCKAGE_AHEAD_M;
            along += from.dist(ahead[k]);
            near && self.segment_blocked(from, ahead[k])
        });
        let goal_clear = self.cells3(self.params.goal_clearance_m);
        let mut tried = 0;
        for (k, &w) in ahead.iter().enumerate().skip(blocked_at.unwrap_or(0)) {
            // A near goal is no detour, unless it lies past the blockage in a straight, clear
            // line: a tour bending back round a post (aws_bookstore's shelf 14) leaves the robot
            // beside the waypoints after the post, and a 1 m goal gave those up too.
            let past_in_line = blocked_at.is_some() && !self.segment_blocked(pose.position(), w);
            if w.dist(pose.position()) < self.params.min_goal_distance_m && !past_in_line {
                continue;
            }
            let Some(goal) = self.cell_of(w) else {
                // Beyond the window: so is everything after it, near enough.
                break;
            };
            if self.dist[goal] < goal_clear {
                continue;
            }
            if let Some(length_m) = self.search(start, goal) {
                return Some(Planned { goal: k, length_m });
            }
            tried += 1;
            if tried == 3 {
                break;
            }
        }
        self.path.clear();
        None
    }

    /// Whether the straight line passes nearer an obstacle than the avoidance allows (the hard
    /// clearance plus the avoidance's margin over it). Off the window counts as clear: it is
    /// too far away to be the reason the robot is stuck.
    fn segment_blocked(&self, a: Point2, b: Point2) -> bool {
        let need = self.cells3(self.params.hard_clearance_m + 0.03);
        let steps = (a.dist(b) / (0.5 * self.params.resolution_m))
            .ceil()
            .max(1.0) as usize;
        (0..=steps).any(|i| {
            self.cell_of(a.lerp(b, i as f64 / steps as f64))
                .is_some_and(|c| self.dist[c] < need)
        })
    }

    /// The pure-pursuit point `lookahead_m` along the path beyond the robot's nearest point.
    pub fn carrot(&self, here: Point2, lookahead_m: f64) -> Option<Point2> {
        let nearest = self
            .path
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.dist(here).total_cmp(&b.1.dist(here)))
            .map(|(i, _)| i)?;
        let mut left = lookahead_m;
        for pair in self.path[nearest..].windows(2) {
            let d = pair[0].dist(pair[1]);
            if d >= left {
                return Some(pair[0].lerp(pair[1], left / d));
            }
            left -= d;
        }
        self.path.last().copied()
    }

    fn cells3(&self, m: f64) -> u16 {
        (3.0 * m / self.params.resolution_m)
            .ceil()
            .min(f64::from(FAR - 1)) as u16
    }

    fn cell_of(&self, p: Point2) -> Option<usize> {
        let res = self.params.resolution_m;
        let i = ((p.x - self.origin.x) / res).floor();
        let j = ((p.y - self.origin.y) / res).floor();
        let side = self.side as f64;
        (i >= 0.0 && j >= 0.0 && i < side && j < side).then(|| j as usize * self.side + i as usize)
    }

    fn center(&self, cell: usize) -> Point2 {
        let res = self.params.resolution_m;
        Point2::new(
            self.origin.x + ((cell % self.side) as f64 + 0.5) * res,
            self.origin.y + ((cell / self.side) as f64 + 0.5) * res,
        )
    }

    /// Marks the map's occupied and unknown cells, the window outside the map and the scan's
    /// points as obstacles, then the chamfer (3-4) distance to them.
    fn rasterize(&mut self, map: &OccupancyGrid, pose: Pose2, obstacles: &[Point2]) {
        let res = self.params.resolution_m;
        let half = 0.5 * self.side as f64 * res;
        self.origin = Point2::new(pose.x - half, pose.y - half);
        for cell in 0..self.dist.len() {
            let (cx, cy) = map.world_to_cell(self.center(cell));
            self.dist[cell] = if map.get(cx, cy) == Cell::Free {
                FAR
            } else {
                0
            };
        }
        // Map cells finer than the window's would slip between window cell centres.
        if map.resolution() < res {
            let lo = map.world_to_cell(self.origin);
            let hi = map.world_to_cell(Point2::new(
                self.origin.x + 2.0 * half,
                self.origin.y + 2.0 * half,
            ));
            for cy in lo.1.min(hi.1)..=lo.1.max(hi.1) {
                for cx in lo.0.min(hi.0)..=lo.0.max(hi.0) {
                    if map.in_bounds(cx, cy) && map.get(cx, cy) != Cell::Free {
                        if let Some(c) = self.cell_of(map.cell_center(cx, cy)) {
                            self.dist[c] = 0;
                        }
                    }
                }
            }
        }
        for &o in obstacles {
            if let Some(c) = self.cell_of(pose.transform_point(o)) {
                self.dist[c] = 0;
            }
        }
        let s = self.side;
        let relax = |d: &mut [u16], to: usize, from: usize, w: u16| {
            let v = d[from].saturating_add(w);
            if v < d[to] {
                d[to] = v;
            }
        };
        for j in 0..s {
            for i in 0..s {
                let c = j * s + i;
                if i > 0 {
                    relax(&mut self.dist, c, c - 1, 3);
                }
                if j > 0 {
                    relax(&mut self.dist, c, c - s, 3);
                    if i > 0 {
                        relax(&mut self.dist, c, c - s - 1, 4);
                    }
                    if i + 1 < s {
                        relax(&mut self.dist, c, c - s + 1, 4);
                    }
                }
            }
        }
        for j in (0..s).rev() {
            for i in (0..s).rev() {
                let c = j * s + i;
                if i + 1 < s {
                    relax(&mut self.dist, c, c + 1, 3);
                }
                if j + 1 < s {
                    relax(&mut self.dist, c, c + s, 3);
                    if i + 1 < s {
                        relax(&mut self.dist, c, c + s + 1, 4);
                    }
                    if i > 0 {
                        relax(&mut self.dist, c, c + s - 1, 4);
                    }
                }
            }
        }
    }

    /// A* from `start` to `goal`; fills `path` and returns its length.
    fn search(&mut self, start: usize, goal: usize) -> Option<f64> {
        let res = self.params.resolution_m as f32;
        let hard = self.cells3(self.params.hard_clearance_m);
        let soft = self.cells3(self.params.soft_clearance_m).max(hard + 1);
        let penalty = self.params.penalty as f32;
        let cost = |d: u16| -> f32 {
            if d >= soft {
                1.0
            } else {
                1.0 + penalty * f32::from(soft - d) / f32::from(soft - hard)
            }
        };
        self.g.iter_mut().for_each(|g| *g = f32::INFINITY);
        self.parent.iter_mut().for_each(|p| *p = NO_PARENT);
        self.closed.iter_mut().for_each(|c| *c = false);
        self.open.clear();
        let s = self.side as i64;
        let (gx, gy) = ((goal as i64 % s) as f32, (goal as i64 / s) as f32);
        let h = |c: usize| {
            let (x, y) = ((c as i64 % s) as f32, (c as i64 / s) as f32);
            res * ((x - gx).powi(2) + (y - gy).powi(2)).sqrt()
        };
        self.g[start] = 0.0;
        self.open.push(Node {
            f: h(start),
            cell: start as u32,
        });
        const STEPS: [(i64, i64, f32); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, core::f32::consts::SQRT_2),
            (1, -1, core::f32::consts::SQRT_2),
            (-1, 1, core::f32::consts::SQRT_2),
            (-1, -1, core::f32::consts::SQRT_2),
        ];
        while let Some(Node { cell, .. }) = self.open.pop() {
            let c = cell as usize;
            if self.closed[c] {
                continue;
            }
            self.closed[c] = true;
            if c == goal {
                return Some(self.trace(goal));
            }
            let (x, y) = (c as i64 % s, c as i64 / s);
            for (dx, dy, len) in STEPS {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= s || ny >= s {
                    continue;
                }
                let n = (ny * s + nx) as usize;
                if self.closed[n] || self.dist[n] < hard {
                    continue;
                }
                let g = self.g[c] + res * len * cost(self.dist[n]);
                if g < self.g[n] {
                    self.g[n] = g;
                    self.parent[n] = c as u32;
                    self.open.push(Node {
                        f: g + h(n),
                        cell: n as u32,
                    });
                }
            }
        }
        None
    }

    /// Walks the parents back from `goal`, keeping every few cells (enough for pure pursuit).
    fn trace(&mut self, goal: usize) -> f64 {
        self.path.clear();
        let mut c = goal;
        let mut k = 0usize;
        loop {
            let p = self.parent[c];
            if k.is_multiple_of(4) || p == NO_PARENT {
                self.path.push(self.center(c));
            }
            if p == NO_PARENT {
                break;
            }
            c = p as usize;
            k += 1;
        }
        self.path.reverse();
        self.path.windows(2).map(|w| w[0].dist(w[1])).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 6 × 4 m room, walls one cell thick, 0.05 m cells.
    fn room() -> OccupancyGrid {
        let (w, h) = (120, 80);
        let mut g = OccupancyGrid::new(w, h, 0.05, Pose2::new(0.0, 0.0, 0.0), Cell::Free);
        for x in 0..w as i64 {
            g.set(x, 0, Cell::Occupied);
            g.set(x, h as i64 - 1, Cell::Occupied);
        }
        for y in 0..h as i64 {
            g.set(0, y, Cell::Occupied);
            g.set(w as i64 - 1, y, Cell::Occupied);
        }
        g
    }

    fn wall(g: &mut OccupancyGrid, x: f64, y0: f64, y1: f64) {
        let cx = (x / 0.05) as i64;
        for cy in (y0 / 0.05) as i64..(y1 / 0.05) as i64 {
            g.set(cx, cy, Cell::Occupied);
        }
    }

    fn line(y: f64) -> Vec<Point2> {
        (0..20)
            .map(|k| Point2::new(1.0 + 0.25 * k as f64, y))
            .collect()
    }

    #[test]
    fn goes_around_a_wall_across_the_path_and_keeps_clear_of_it() {
        let mut g = room();
        // A wall from the floor to 2.6 m across the straight line y = 1: the way is above it.
        wall(&mut g, 3.0, 0.0, 2.6);
        let mut d = Detour::new(DetourParams::default());
        let pose = Pose2::new(1.5, 1.0, 0.0);
        let plan = d.plan(&g, pose, &[], &line(1.0)).unwrap();
        let goal = line(1.0)[plan.goal];
        assert!(goal.x > 3.3, "goal {goal:?} must lie beyond the wall");
        let path = d.path();
        assert!(
            path.iter().any(|p| p.y > 2.6),
            "the path must pass above the wall"
        );
        assert!(plan.length_m > 2.0 * (2.6 - 1.0));
        for p in path {
            // Never nearer the wall's cells than the hard clearance (plus a cell of slack).
            let near = (p.x - 3.025).abs().max(0.0);
            assert!(p.y > 2.6 || near >= 0.27 - 0.05, "{p:?}");
        }
    }

    #[test]
    fn scan_obstacles_block_like_map_cells() {
        let g = room();
        let mut d = Detour::new(DetourParams::default());
        let pose = Pose2::new(1.5, 2.0, 0.0);
        // A box 1 m ahead, seen as a 0.4 m wide face in the robot frame.
        let scan: Vec<Point2> = (0..9)
            .map(|k| Point2::new(1.0, -0.2 + 0.05 * k as f64))
            .collect();
        let goals = line(2.0);
        let plan = d.plan(&g, pose, &scan, &goals).unwrap();
        let path = d.path();
        assert!(path
            .iter()
            .all(|p| (p.x - 2.5).abs() > 0.27 || (p.y - 2.0).abs() > 0.2 + 0.27 - 0.05));
        assert!(
            path.iter().any(|p| (p.y - 2.0).abs() > 0.4),
            "it must swerve"
        );
        assert!(goals[plan.goal].x > 2.5);
        // Without the box the planner still answers, and its path is about straight.
        let plan = d.plan(&g, pose, &[], &goals).unwrap();
        assert!(plan.length_m < goals[plan.goal].dist(pose.position()) + 0.1);
    }

    #[test]
    fn a_blockage_where_the_tour_comes_back_does_not_give_up_the_way_there() {
        // The tour runs east along y = 2.0 to x = 5.0, then back west along y = 1.0. A box
        // sits on the way back, 1 m from the robot; the way out is clear.
        let g = room();
        let mut d = Detour::new(DetourParams::default());
        let pose = Pose2::new(1.5, 2.0, 0.0);
        let mut tour: Vec<Point2> = (0..15)
            .map(|k| Point2::new(1.75 + 0.25 * k as f64, 2.0))
            .collect();
        tour.extend((0..16).map(|k| Point2::new(5.0 - 0.25 * k as f64, 1.0)));
        let scan: Vec<Point2> = (0..9)
            .map(|k| Point2::new(0.6 + 0.05 * k as f64, -1.0))
            .collect();
        let plan = d.plan(&g, pose, &scan, &tour).unwrap();
        assert!(
            tour[plan.goal].y > 1.5,
            "goal {} at {:?} gives up the way out",
            plan.goal,
            tour[plan.goal]
        );
    }

    #[test]
    fn a_clear_waypoint_beside_the_robot_past_the_blockage_is_the_goal() {
        // The tour goes back west to (1.5, 2.0) round a post at (1.3, 2.0), then on east along
        // y = 2.3 past the robot, which stands at (2.0, 2.2).
        let mut g = room();
        g.set(26, 40, Cell::Occupied);
        let mut d = Detour::new(DetourParams::default());
        let pose = Pose2::new(2.0, 2.2, 0.0);
        let mut tour = vec![Point2::new(1.75, 2.1), Point2::new(1.5, 2.0)];
        tour.extend((0..12).map(|k| Point2::new(1.9 + 0.25 * k as f64, 2.5)));
        let plan = d.plan(&g, pose, &[], &tour).unwrap();
        assert_eq!(plan.goal, 2, "goal {:?}", tour[plan.goal]);
        assert!(plan.length_m < 0.5);
        // Without the post nothing is blocked, and the goal is a metre away as before.
        let plan = d.plan(&room(), pose, &[], &tour).unwrap();
        assert!(tour[plan.goal].dist(pose.position()) >= 1.0);
    }

    #[test]
    fn no_way_through_means_no_detour() {
        let mut g = room();
        wall(&mut g, 3.0, 0.0, 4.0);
        let mut d = Detour::new(DetourParams::default());
        assert!(d
            .plan(&g, Pose2::new(1.5, 1.0, 0.0), &[], &line(1.0))
            .is_none());
        assert!(d.path().is_empty());
        // A goal behind the robot's own cell window still fails cleanly.
        assert!(d.plan(&g, Pose2::new(1.5, 1.0, 0.0), &[], &[]).is_none());
    }

    #[test]
    fn carrot_walks_along_the_path() {
        let g = room();
        let mut d = Detour::new(DetourParams::default());
        let pose = Pose2::new(1.0, 1.0, 0.0);
        d.plan(&g, pose, &[], &line(1.0)).unwrap();
        let c = d.carrot(pose.position(), 0.5).unwrap();
        assert!((c.dist(pose.position()) - 0.5).abs() < 0.1, "{c:?}");
        let end = *d.path().last().unwrap();
        assert_eq!(d.carrot(end, 0.5), Some(end));
    }
}
