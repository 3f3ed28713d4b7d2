//! Shoppers who walk the store's aisles while the robot drives its tour (paper §IV-B: the robot
//! must get by "moving people"). They are obstacles for the simulated laser, so they must behave
//! well enough that the robot's reactions are meaningful: never pass through shelves, each other
//! or the robot, and never hold the robot up forever.
//!
//! The model, in layers:
//! - **Floor.** A person of radius `r` may stand where the map's clearance (exact distance to the
//!   nearest occupied or unknown cell, [`Clearance`]) is at least `r + wall_margin_m`, read at
//!   the map cell holding their centre; the margin (0.1 m) more than covers the half-diagonal
//!   of a cell that reading can be off by, so a body never touches a shelf.
//! - **Routes.** A coarse lattice (the multiple of map cells nearest 0.25 m) of floor cells, 8-connected where the straight line
//!   between two centres stays on the floor. Goals are lattice cells of the largest connected
//!   area, 70 % of them close to a shelf or wall (shoppers stop at shelves), at least 3 m away.
//!   A* on the lattice, with a small extra cost near shelves so people keep to aisle centres,
//!   then greedy line-of-sight smoothing: a route is a handful of corner points. Routes are
//!   planned only on a new goal or when a person is stuck, so planning costs little on average.
//! - **Steering** (20 Hz per person, like a walker's reaction time). Among 29 candidate
//!   velocities around the direction to the next corner (full and half speed at 14 angles up
//!   to ±180°, and standing still), pick the one that deviates least from the preferred velocity
//!   while penalising short times to contact with other people and the robot (each extrapolated
//!   at its current velocity, with a comfort margin) and heading into shelves.
//! - **Integration** at every step: velocity relaxes towards the chosen one (τ = 0.25 s) and a
//!   hard constraint checks the move: it must stay on the floor, must not overlap another person
//!   and must not bring the person closer than `robot_gap_m` to the robot. Moves that would not
//!   bring a person closer to a disc are always allowed, so a robot that drives into a person is
//!   not the person's doing, and the person is never trapped by it. A rejected move slides along
//!   the obstacle, or is dropped. Long steps are split so no sub-step crosses a map cell.
//! - **Pauses and turning back.** At a goal a person pauses 1–8 s. While walking, a person turns
//!   back now and then (on average once a minute) towards a new goal behind them.
//! - **Giving way.** A walker who makes little progress towards the next corner for their
//!   patience (1–3 s, drawn anew each time) gives way: plans again with the robot and nearby
//!   people ahead as discs to keep clear of (a detour around them), or, when that fails or they
//!   were blocked again since, turns back to a goal reachable without passing them (or, boxed
//!   in, waits and tries again). Someone blocked within 1.5 m of their goal just stops there.
//!   A pausing person whom the robot keeps close company
//!   for their patience cuts the pause short and walks away from it. Either way the robot, which
//!   may be waiting for the person, can pass.
//!
//! Everything random comes from one seeded ChaCha8 stream: the same seed and the same sequence
//! of `step` calls give bit-identical tracks.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot::plan::clearance::Clearance;
use shared::geometry::Point2;
use shared::map::OccupancyGrid;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// What the crowd is made of and how it behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct CrowdParams {
    pub people: usize,
    pub seed: u64,
    pub radius_m: f64,
    /// Each person walks at their own preferred speed, drawn from this range.
    pub speed_range_mps: (f64, f64),
    /// How long a person stays at a goal.
    pub pause_range_s: (f64, f64),
    /// How long a blocked person waits before giving way.
    pub patience_range_s: (f64, f64),
    /// No one starts closer than this to the robot.
    pub keep_away_m: f64,
    /// Extra distance people keep from shelves and walls beyond their radius.
    pub wall_margin_m: f64,
    /// People never step closer than this to the robot's disc.
    pub robot_gap_m: f64,
    /// Mean walking time between spontaneous turn-backs; infinite for never.
    pub turn_back_mean_s: f64,
}

impl Default for CrowdParams {
    /// Four shoppers of 0.25 m radius at 0.8–1.4 m/s (a typical range of walking speeds).
    fn default() -> Self {
        Self {
            people: 4,
            seed: 0,
            radius_m: 0.25,
            speed_range_mps: (0.8, 1.4),
            pause_range_s: (1.0, 8.0),
            patience_range_s: (1.0, 3.0),
            keep_away_m: 3.0,
            wall_margin_m: 0.1,
            robot_gap_m: 0.1,
            turn_back_mean_s: 60.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CrowdError {
    #[error("bad `{name}`: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("the map has no floor wide enough for a person")]
    NoFloor,
    #[error("room for only {placed} of {wanted} people away from the robot")]
    Crowded { placed: usize, wanted: usize },
}

/// One person as the sensors see them: a disc moving at `velocity`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Person {
    pub position: Point2,
    pub velocity: Point2,
    pub radius_m: f64,
}

/// What one person has done so far, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    pub goals_reached: u32,
    pub pauses: u32,
    /// Spontaneous turn-backs and turn-backs to give way.
    pub turn_backs: u32,
    /// Replans that kept clear of the robot or other people.
    pub give_ways: u32,
    /// Routes planned, for any reason.
    pub plans: u32,
}

/// Steering period: people react at 20 Hz whatever the step rate.
const THINK_S: f64 = 0.05;
/// Longest integration sub-step: at 1.4 m/s a person moves less than a 5 cm map cell.
const MAX_SUBSTEP_S: f64 = 0.02;
/// Longer steps advance only this far, so a wild `dt` cannot stall the caller.
const MAX_STEP_S: f64 = 60.0;
const VELOCITY_TAU_S: f64 = 0.25;
/// Below this speed a standing person is exactly still.
const STILL_MPS: f64 = 1e-3;
const LATTICE_M: f64 = 0.25;
const ARRIVE_M: f64 = 0.3;
const CORNER_M: f64 = 0.3;
/// How far ahead a walker looks for a shortcut to the corner after next.
const SHORTCUT_M: f64 = 6.0;
/// A blocked person this close to the goal takes it as reached.
const CLOSE_ENOUGH_M: f64 = 1.5;
const MIN_TRIP_M: f64 = 3.0;
/// Goal spots within this much of the smallest clearance count as "at a shelf".
const SHELF_BAND_M: f64 = 0.35;
const SHELF_BIAS: f64 = 0.7;
/// Smoothed route legs keep this much more than the minimum clearance where they can.
const COMFORT_M: f64 = 0.1;
/// Route cost grows by up to `TIGHT_COST` near shelves, fading out over `TIGHT_M`.
const TIGHT_M: f64 = 0.5;
const TIGHT_COST: f64 = 1.0;
const SEE_PEOPLE_M: f64 = 4.0;
const SEE_ROBOT_M: f64 = 5.0;
/// Comfort margins between discs when steering; routes that keep clear of the robot or people
/// keep `BLOCKER_PAD_M` more, so following them never feels too close.
const PERSON_COMFORT_M: f64 = 0.1;
const ROBOT_COMFORT_M: f64 = 0.15;
const HORIZON_S: f64 = 4.0;
const PERSON_WEIGHT: f64 = 1.0;
const ROBOT_WEIGHT: f64 = 2.0;
const WALL_PENALTY: f64 = 3.0;
/// Penalty for closing in on a disc already inside its comfort margin.
const INSIDE_PENALTY: f64 = 5.0;
const MIN_TTC_S: f64 = 0.1;
/// A walker slower than this fraction of their speed towards the next corner is not getting on.
const PROGRESS_FRACTION: f64 = 0.3;
const BLOCKER_PEOPLE_M: f64 = 3.0;
const BLOCKER_ROBOT_M: f64 = 4.0;
const BLOCKER_PAD_M: f64 = 0.05;
/// A pausing person this close to the robot (gap between discs) feels in the way.
const CROWDED_GAP_M: f64 = 0.8;
const GOAL_DRAWS: usize = 48;
const SPAWN_DRAWS: usize = 400;
const SPAWN_SPACING_M: f64 = 0.3;
/// Candidate headings relative to the preferred one; each at full and half speed. Fine near
/// straight ahead, where slipping past someone along a shelf needs a small turn.
const HEADINGS_DEG: [f64; 14] = [
    0.0, 8.0, -8.0, 18.0, -18.0, 35.0, -35.0, 60.0, -60.0, 90.0, -90.0, 125.0, -125.0, 180.0,
];

/// The eight lattice neighbours; the first four are mirrored by the last four.
const STEPS: [(i64, i64); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

/// Map frame → cell indices, with the origin's rotation worked out once.
#[derive(Debug, Clone)]
struct Frame {
    origin: Point2,
    cos: f64,
    sin: f64,
    inv_res: f64,
}

impl Frame {
    fn new(grid: &OccupancyGrid) -> Self {
        let o = grid.origin();
        Self {
            origin: o.position(),
            cos: o.theta.cos(),
            sin: o.theta.sin(),
            inv_res: 1.0 / grid.resolution(),
        }
    }

    fn cell(&self, p: Point2) -> (i64, i64) {
        let d = p - self.origin;
        let lx = self.cos * d.x + self.sin * d.y;
        let ly = -self.sin * d.x + self.cos * d.y;
        (
            (lx * self.inv_res).floor() as i64,
            (ly * self.inv_res).floor() as i64,
        )
    }
}

/// A disc routes keep clear of; a route may still leave one it starts inside.
#[derive(Debug, Clone, Copy)]
struct Disc {
    centre: Point2,
    radius: f64,
}

impl Disc {
    /// Whether stepping from `from` to `to` enters the disc or goes deeper into it.
    fn bars(&self, from: Point2, to: Point2) -> bool {
        let d = self.centre.dist(to);
        d < self.radius && d <= self.centre.dist(from)
    }
}

/// The robot as people see it.
#[derive(Debug, Clone, Copy)]
struct Robot {
    position: Point2,
    radius: f64,
    velocity: Point2,
}

/// Where people can stand and the lattice their routes run on.
#[derive(Debug, Clone)]
struct Floor {
    frame: Frame,
    clearance: Clearance,
    /// Minimum clearance of a person's centre.
    min_clear: f64,
    /// Line-of-sight sampling step: half a map cell.
    sample_m: f64,
    /// Map cells per lattice cell side, and the lattice size.
    k: i64,
    lw: usize,
    lh: usize,
    lattice_m: f64,
    centres: Vec<Point2>,
    /// Clearance at each lattice centre; below `min_clear` where no one may stand.
    clear: Vec<f32>,
    /// Bit `d` set when the step `STEPS[d]` to the neighbour stays on the floor.
    links: Vec<u8>,
    /// Lattice cells of the largest connected area: where people start and go.
    spots: Vec<u32>,
    /// The subset of `spots` close to a shelf or wall.
    shelf_spots: Vec<u32>,
    in_main: Vec<bool>,
}

impl Floor {
    fn new(grid: &OccupancyGrid, min_clear: f64) -> Result<Self, CrowdError> {
        let res = grid.resolution();
        if !(res.is_finite() && res > 0.0) {
            return Err(CrowdError::BadParameter {
                name: "map",
                msg: format!("resolution {res} is not a positive number of metres"),
            });
        }
        let clearance = Clearance::new(grid);
        let k = ((LATTICE_M / res).round() as i64).max(1);
        let lw = grid.width().div_ceil(k as usize);
        let lh = grid.height().div_ceil(k as usize);
        let mut floor = Self {
            frame: Frame::new(grid),
            clearance,
            min_clear,
            sample_m: res / 2.0,
            k,
            lw,
            lh,
            lattice_m: k as f64 * res,
            centres: Vec::with_capacity(lw * lh),
            clear: Vec::with_capacity(lw * lh),
            links: vec![0; lw * lh],
            spots: Vec::new(),
            shelf_spots: Vec::new(),
            in_main: vec![false; lw * lh],
        };
        for ly in 0..lh as i64 {
            for lx in 0..lw as i64 {
                let (fx, fy) = (lx * k + k / 2, ly * k + k / 2);
                floor.centres.push(grid.cell_center(fx, fy));
                floor.clear.push(floor.clearance.at_cell(fx, fy) as f32);
            }
        }
        floor.link();
        floor.find_main_area();
        if floor.spots.is_empty() {
            return Err(CrowdError::NoFloor);
        }
        Ok(floor)
    }

    fn open(&self, c: usize) -> bool {
        f64::from(self.clear[c]) >= self.min_clear
    }

    fn link(&mut self) {
        for ly in 0..self.lh as i64 {
            for lx in 0..self.lw as i64 {
                let a = ly as usize * self.lw + lx as usize;
                if !self.open(a) {
                    continue;
                }
                for (d, &(dx, dy)) in STEPS.iter().enumerate().take(4) {
                    let Some(b) = self.index(lx + dx, ly + dy) else {
                        continue;
                    };
                    if self.open(b)
                        && self.clear_line(self.centres[a], self.centres[b], self.min_clear, &[])
                    {
                        self.links[a] |= 1 << d;
                        self.links[b] |= 1 << (d + 4);
                    }
                }
            }
        }
    }

    /// Labels connected areas and keeps the largest as the shop floor.
    fn find_main_area(&mut self) {
        let n = self.lw * self.lh;
        let mut label = vec![u32::MAX; n];
        let mut sizes: Vec<usize> = Vec::new();
        let mut stack = Vec::new();
        for seed in 0..n {
            if label[seed] != u32::MAX || !self.open(seed) {
                continue;
            }
            let id = sizes.len() as u32;
            let mut size = 0;
            label[seed] = id;
            stack.push(seed);
            while let Some(c) = stack.pop() {
                size += 1;
                for d in 0..8 {
                    if let Some(nb) = self.neighbour(c, d) {
                        if label[nb] == u32::MAX {
                            label[nb] = id;
                            stack.push(nb);
                        }
                    }
                }
            }
            sizes.push(size);
        }
        let Some(main) = (0..sizes.len()).max_by_key(|&i| (sizes[i], Reverse(i))) else {
            return;
        };
        for (c, &l) in label.iter().enumerate() {
            if l == main as u32 {
                self.in_main[c] = true;
                self.spots.push(c as u32);
                if f64::from(self.clear[c]) < self.min_clear + SHELF_BAND_M {
                    self.shelf_spots.push(c as u32);
                }
            }
        }
    }

    fn index(&self, lx: i64, ly: i64) -> Option<usize> {
        (lx >= 0 && ly >= 0 && (lx as usize) < self.lw && (ly as usize) < self.lh)
            .then(|| ly as usize * self.lw + lx as usize)
    }

    /// The linked neighbour of `c` in direction `d`.
    fn neighbour(&self, c: usize, d: usize) -> Option<usize> {
        if self.links[c] & (1 << d) == 0 {
            return None;
        }
        let (dx, dy) = STEPS[d];
        self.index((c % self.lw) as i64 + dx, (c / self.lw) as i64 + dy)
    }

    fn clear_at(&self, p: Point2) -> f64 {
        let (cx, cy) = self.frame.cell(p);
        self.clearance.at_cell(cx, cy)
    }

    fn walkable(&self, p: Point2) -> bool {
        self.clear_at(p) >= self.min_clear
    }

    /// Whether the straight walk from `a` to `b` keeps `min_clear` and stays out of `discs`
    /// (other than those `a` is already inside).
    fn clear_line(&self, a: Point2, b: Point2, min_clear: f64, discs: &[Disc]) -> bool {
        for d in discs {
            if d.centre.dist(a) >= d.radius && segment_distance(a, b, d.centre) < d.radius {
                return false;
            }
        }
        let n = ((a.dist(b) / self.sample_m).ceil() as usize).max(1);
        (0..=n).all(|s| self.clear_at(a.lerp(b, s as f64 / n as f64)) >= min_clear)
    }

    /// The nearest main-area lattice cell a person at `p` can walk straight to.
    fn entry(&self, p: Point2, discs: &[Disc]) -> Option<usize> {
        let (fx, fy) = self.frame.cell(p);
        let (lx, ly) = (fx.div_euclid(self.k), fy.div_euclid(self.k));
        let mut best: Option<(f64, usize)> = None;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let Some(c) = self.index(lx + dx, ly + dy) else {
                    continue;
                };
                let d = p.dist(self.centres[c]);
                if self.in_main[c]
                    && best.is_none_or(|(bd, _)| d < bd)
                    && self.clear_line(p, self.centres[c], self.min_clear, discs)
                {
                    best = Some((d, c));
                }
            }
        }
        best.map(|(_, c)| c)
    }

    /// Extra route cost per metre for walking close to shelves.
    fn tightness(&self, c: usize) -> f64 {
        let slack = f64::from(self.clear[c]) - self.min_clear;
        TIGHT_COST * (1.0 - slack / TIGHT_M).max(0.0)
    }

    /// Admissible A* heuristic: octile distance on the lattice.
    fn heuristic(&self, a: usize, b: usize) -> f64 {
        let dx = ((a % self.lw) as i64 - (b % self.lw) as i64).unsigned_abs() as f64;
        let dy = ((a / self.lw) as i64 - (b / self.lw) as i64).unsigned_abs() as f64;
        self.lattice_m * (dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy))
    }

    /// Corner points from `from` along lattice `cells` (starting at the entry cell): each leg is
    /// the longest straight walk that keeps a comfortable clearance, or one lattice link.
    fn smooth(&self, from: Point2, cells: &[u32], discs: &[Disc], out: &mut Vec<Point2>) {
        out.clear();
        let Some(&last) = cells.last() else {
            return;
        };
        let mut anchor = from;
        let mut i = 0;
        let mut first = true;
        while i + 1 < cells.len() {
            let need = if first {
                self.min_clear
            } else {
                self.min_clear + COMFORT_M
            };
            let mut j = i;
            while j + 1 < cells.len()
                && self.clear_line(anchor, self.centres[cells[j + 1] as usize], need, discs)
            {
                j += 1;
            }
            if j == i {
                // The entry cell is in sight from `from`, and every link is walkable.
                j = i + usize::from(!first);
            }
            if j > i || first {
                out.push(self.centres[cells[j] as usize]);
            }
            anchor = self.centres[cells[j] as usize];
            i = j;
            first = false;
        }
        if out.last() != Some(&self.centres[last as usize]) {
            out.push(self.centres[last as usize]);
        }
    }
}

fn segment_distance(a: Point2, b: Point2, p: Point2) -> f64 {
    let ab = b - a;
    let len2 = ab.dot(ab);
    let t = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.dist(a + ab * t)
}

/// Reusable A*/Dijkstra scratch over the lattice.
#[derive(Debug, Clone)]
struct Search {
    g: Vec<f32>,
    parent: Vec<u32>,
    seen: Vec<u32>,
    done: Vec<u32>,
    generation: u32,
    heap: BinaryHeap<Reverse<(u32, u32)>>,
    cells: Vec<u32>,
}

impl Search {
    fn new(n: usize) -> Self {
        Self {
            g: vec![0.0; n],
            parent: vec![0; n],
            seen: vec![0; n],
            done: vec![0; n],
            generation: 0,
            heap: BinaryHeap::new(),
            cells: Vec::new(),
        }
    }

    /// Cheapest lattice routes from `start` avoiding `discs`: to `goal` (A*, stops there) or,
    /// without a goal, to everywhere reachable (Dijkstra). True when the goal was reached.
    fn run(&mut self, floor: &Floor, start: usize, goal: Option<usize>, discs: &[Disc]) -> bool {
        if self.generation == u32::MAX {
            self.seen.fill(0);
            self.done.fill(0);
            self.generation = 0;
        }
        self.generation += 1;
        let gen = self.generation;
        self.heap.clear();
        let h = |c: usize| goal.map_or(0.0, |g| floor.heuristic(c, g));
        self.g[start] = 0.0;
        self.parent[start] = start as u32;
        self.seen[start] = gen;
        // Non-negative f32 keys order like their bit patterns.
        self.heap
            .push(Reverse(((h(start) as f32).to_bits(), start as u32)));
        while let Some(Reverse((_, c))) = self.heap.pop() {
            let c = c as usize;
            if self.done[c] == gen {
                continue;
            }
            self.done[c] = gen;
            if Some(c) == goal {
                return true;
            }
            for d in 0..8 {
                let Some(nb) = floor.neighbour(c, d) else {
                    continue;
                };
                if self.done[nb] == gen
                    || discs
                        .iter()
                        .any(|b| b.bars(floor.centres[c], floor.centres[nb]))
                {
                    continue;
                }
                let len = if d % 2 == 0 {
                    floor.lattice_m
                } else {
                    floor.lattice_m * std::f64::consts::SQRT_2
                };
                let g = f64::from(self.g[c]) + len * (1.0 + floor.tightness(nb));
                if self.seen[nb] != gen || g < f64::from(self.g[nb]) {
                    self.seen[nb] = gen;
                    self.g[nb] = g as f32;
                    self.parent[nb] = c as u32;
                    self.heap
                        .push(Reverse((((g + h(nb)) as f32).to_bits(), nb as u32)));
                }
            }
        }
        goal.is_none()
    }

    fn reached(&self, c: usize) -> bool {
        self.seen[c] == self.generation
    }

    /// The cells from the last search's start to `goal` into `self.cells`.
    fn trace(&mut self, goal: usize) {
        self.cells.clear();
        let mut c = goal as u32;
        self.cells.push(c);
        while self.parent[c as usize] != c {
            c = self.parent[c as usize];
            self.cells.push(c);
        }
        self.cells.reverse();
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Activity {
    Walking,
    Pausing { left_s: f64 },
}

/// A person's intentions, hidden from the sensors.
#[derive(Debug, Clone)]
struct Mind {
    speed: f64,
    activity: Activity,
    goal: usize,
    route: Vec<Point2>,
    next: usize,
    /// The discs the route was planned to keep clear of; shortcuts keep clear of them too.
    avoid: Vec<Disc>,
    /// Give-ways since the person last got on; a second one in a row turns back at once.
    fails: u32,
    patience_s: f64,
    /// Time spent not getting on while walking, or with the robot close by while pausing.
    stuck_s: f64,
    think_in_s: f64,
    /// The velocity the person last chose to walk at.
    chosen: Point2,
}

/// The moving people of the simulated store.
#[derive(Debug, Clone)]
pub struct Crowd {
    params: CrowdParams,
    floor: Floor,
    search: Search,
    rng: ChaCha8Rng,
    /// Unit headings relative to the preferred one, as (cos, sin), and speed fractions.
    candidates: Vec<(f64, f64, f64)>,
    people: Vec<Person>,
    minds: Vec<Mind>,
    tallies: Vec<Tally>,
}

fn check_range(name: &'static str, (lo, hi): (f64, f64), positive: bool) -> Result<(), CrowdError> {
    let ok =
        lo.is_finite() && hi.is_finite() && lo <= hi && if positive { lo > 0.0 } else { lo >= 0.0 };
    if ok {
        Ok(())
    } else {
        Err(CrowdError::BadParameter {
            name,
            msg: format!(
                "({lo}, {hi}) is not an ordered range of finite numbers {}",
                if positive { "> 0" } else { "≥ 0" }
            ),
        })
    }
}

fn check_params(p: &CrowdParams) -> Result<(), CrowdError> {
    let bad = |name, v: f64| CrowdError::BadParameter {
        name,
        msg: format!("{v} is not a finite number of metres"),
    };
    if !(p.radius_m.is_finite() && p.radius_m > 0.0) {
        return Err(bad("radius_m", p.radius_m));
    }
    for (name, v) in [
        ("keep_away_m", p.keep_away_m),
        ("wall_margin_m", p.wall_margin_m),
        ("robot_gap_m", p.robot_gap_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(name, v));
        }
    }
    check_range("speed_range_mps", p.speed_range_mps, true)?;
    check_range("pause_range_s", p.pause_range_s, false)?;
    check_range("patience_range_s", p.patience_range_s, false)?;
    if p.turn_back_mean_s.is_nan() || p.turn_back_mean_s <= 0.0 {
        return Err(CrowdError::BadParameter {
            name: "turn_back_mean_s",
            msg: format!("{} is not a positive time", p.turn_back_mean_s),
        });
    }
    Ok(())
}

/// Time until two discs `d` apart with relative velocity `u` (of the first with respect to the
/// second, `d` pointing from the first to the second) come within `reach`; zero when already.
fn time_to_contact(d: Point2, u: Point2, reach: f64) -> Option<f64> {
    let c = d.dot(d) - reach * reach;
    if c <= 0.0 {
        return Some(0.0);
    }
    let b = d.dot(u);
    if b <= 0.0 {
        return None;
    }
    let a = u.dot(u);
    let disc = b * b - a * c;
    (disc > 0.0).then(|| (b - disc.sqrt()) / a)
}

/// Cost of walking at relative velocity `u` towards a disc at `d` within `reach`.
fn threat(d: Point2, u: Point2, reach: f64) -> f64 {
    let Some(t) = time_to_contact(d, u, reach) else {
        return 0.0;
    };
    if t <= 0.0 {
        // Already too close: only closing in further costs.
        if d.dot(u) > 0.0 {
            INSIDE_PENALTY
        } else {
            0.0
        }
    } else if t < HORIZON_S {
        1.0 / t.max(MIN_TTC_S) - 1.0 / HORIZON_S
    } else {
        0.0
    }
}

fn draw_in(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// A random goal spot at least a short trip from `from`, biased towards shelves, not in
/// direction `avoid` for the first half of the draws, and accepted by `ok`.
fn draw_goal(
    rng: &mut ChaCha8Rng,
    floor: &Floor,
    from: Point2,
    avoid: Option<Point2>,
    ok: impl Fn(usize) -> bool,
) -> Option<usize> {
    for draw in 0..GOAL_DRAWS {
        let pool = if !floor.shelf_spots.is_empty() && rng.random_bool(SHELF_BIAS) {
            &floor.shelf_spots
        } else {
            &floor.spots
        };
        let c = pool[rng.random_range(0..pool.len())] as usize;
        let to = floor.centres[c] - from;
        let wrong_way = draw < GOAL_DRAWS / 2 && avoid.is_some_and(|a| to.dot(a) >= 0.0);
        if to.norm() >= MIN_TRIP_M && !wrong_way && ok(c) {
            return Some(c);
        }
    }
    None
}

impl Crowd {
    /// Places people at seeded random free spots with clearance, at least `keep_away_m` from
    /// `robot_start`, each about to set off after a short random wait.
    pub fn new(
        map: &OccupancyGrid,
        params: CrowdParams,
        robot_start: Point2,
    ) -> Result<Self, CrowdError> {
        check_params(&params)?;
        if !(robot_start.x.is_finite() && robot_start.y.is_finite()) {
            return Err(CrowdError::BadParameter {
                name: "robot_start",
                msg: format!("({}, {}) is not a point", robot_start.x, robot_start.y),
            });
        }
        let floor = Floor::new(map, params.radius_m + params.wall_margin_m)?;
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let mut people: Vec<Person> = Vec::with_capacity(params.people);
        let mut minds = Vec::with_capacity(params.people);
        for placed in 0..params.people {
            let spot = (0..SPAWN_DRAWS).find_map(|_| {
                let c = floor.spots[rng.random_range(0..floor.spots.len())] as usize;
                let p = floor.centres[c];
                let free = p.dist(robot_start) >= params.keep_away_m
                    && people
                        .iter()
                        .all(|o| o.position.dist(p) >= 2.0 * params.radius_m + SPAWN_SPACING_M);
                free.then_some((c, p))
            });
            let Some((c, p)) = spot else {
                return Err(CrowdError::Crowded {
                    placed,
                    wanted: params.people,
                });
            };
            people.push(Person {
                position: p,
                velocity: Point2::default(),
                radius_m: params.radius_m,
            });
            minds.push(Mind {
                speed: draw_in(&mut rng, params.speed_range_mps),
                activity: Activity::Pausing {
                    left_s: rng.random_range(0.0..2.0),
                },
                goal: c,
                route: Vec::new(),
                next: 0,
                avoid: Vec::new(),
                fails: 0,
                patience_s: draw_in(&mut rng, params.patience_range_s),
                stuck_s: 0.0,
                think_in_s: rng.random_range(0.0..THINK_S),
                chosen: Point2::default(),
            });
        }
        let mut candidates = vec![(1.0, 0.0, 0.0)];
        for frac in [1.0, 0.5] {
            for deg in HEADINGS_DEG {
                let a = f64::to_radians(deg);
                candidates.push((a.cos(), a.sin(), frac));
            }
        }
        let n = floor.centres.len();
        Ok(Self {
            tallies: vec![Tally::default(); people.len()],
            params,
            floor,
            search: Search::new(n),
            rng,
            candidates,
            people,
            minds,
        })
    }

    pub fn people(&self) -> &[Person] {
        &self.people
    }

    /// What each person has done, in the order of [`Self::people`].
    pub fn tallies(&self) -> &[Tally] {
        &self.tallies
    }

    /// Advance by dt (≤ 0.01 s typical, called at 100–1000 Hz); the robot as a disc with its
    /// velocity. A robot with a non-finite position or radius is ignored; a `dt` that is not a
    /// positive number does nothing, and one over a minute advances a minute.
    pub fn step(
        &mut self,
        dt: f64,
        robot_position: Point2,
        robot_radius_m: f64,
        robot_velocity: Point2,
    ) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let finite = |p: Point2| p.x.is_finite() && p.y.is_finite();
        let robot = (finite(robot_position) && robot_radius_m.is_finite()).then(|| Robot {
            position: robot_position,
            radius: robot_radius_m.max(0.0),
            velocity: if finite(robot_velocity) {
                robot_velocity
            } else {
                Point2::default()
            },
        });
        let dt = dt.min(MAX_STEP_S);
        let n = (dt / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt / n;
        for _ in 0..n as u64 {
            for i in 0..self.people.len() {
                self.minds[i].think_in_s -= h;
                if self.minds[i].think_in_s <= 0.0 {
                    self.think(i, robot.as_ref());
                    let m = &mut self.minds[i];
                    m.think_in_s = (m.think_in_s + THINK_S).max(0.0);
                }
                self.advance(i, h, robot.as_ref());
            }
        }
    }

    /// Moves person `i` for `h` seconds within the hard constraints.
    fn advance(&mut self, i: usize, h: f64, robot: Option<&Robot>) {
        let m = &self.minds[i];
        let me = self.people[i];
        let mut v = me.velocity + (m.chosen - me.velocity) * (h / VELOCITY_TAU_S).min(1.0);
        let speed = v.norm();
        if speed > m.speed {
            v = v * (m.speed / speed);
        } else if m.chosen == Point2::default() && speed < STILL_MPS {
            v = Point2::default();
        }
        let moved = self.constrain(i, v * h, robot);
        let p = &mut self.people[i];
        p.position = p.position + moved;
        p.velocity = moved * (1.0 / h);
    }

    /// The part of `delta` person `i` may move: sliding along whatever blocks the full move.
    fn constrain(&self, i: usize, delta: Point2, robot: Option<&Robot>) -> Point2 {
        let p = self.people[i].position;
        let mut d = delta;
        for _ in 0..4 {
            if d == Point2::default() {
                return d;
            }
            match self.violation(i, p + d, robot) {
                None => return d,
                Some(Some(centre)) => {
                    let n = (p - centre).normalized();
                    d = d - n * d.dot(n).min(0.0);
                }
                Some(None) => {
                    // Map walls run along the grid's axes: slide along one of them.
                    let f = &self.floor.frame;
                    let (ex, ey) = (Point2::new(f.cos, f.sin), Point2::new(-f.sin, f.cos));
                    let (along_x, along_y) = (d.dot(ex), d.dot(ey));
                    let (a, b) = (ex * along_x, ey * along_y);
                    let (first, second) = if along_x.abs() >= along_y.abs() {
                        (a, b)
                    } else {
                        (b, a)
                    };
                    return [first, second]
                        .into_iter()
                        .find(|&s| self.violation(i, p + s, robot).is_none())
                        .unwrap_or_default();
                }
            }
        }
        Point2::default()
    }

    /// What stops person `i` standing at `q`: `Some(None)` for the floor's edge, `Some(Some(c))`
    /// for the disc centred at `c`. Moves that do not approach a disc are never stopped by it.
    fn violation(&self, i: usize, q: Point2, robot: Option<&Robot>) -> Option<Option<Point2>> {
        if !self.floor.walkable(q) {
            return Some(None);
        }
        let me = &self.people[i];
        let blocks = |c: Point2, reach: f64| {
            let (dq, dp) = (q - c, me.position - c);
            let dq2 = dq.dot(dq);
            dq2 < reach * reach && dq2 < dp.dot(dp)
        };
        for (j, o) in self.people.iter().enumerate() {
            if j != i && blocks(o.position, me.radius_m + o.radius_m) {
                return Some(Some(o.position));
            }
        }
        if let Some(r) = robot {
            if blocks(r.position, me.radius_m + r.radius + self.params.robot_gap_m) {
                return Some(Some(r.position));
            }
        }
        None
    }

    /// Person `i`'s 20 Hz decision: pause, set off, give way, or choose a velocity.
    fn think(&mut self, i: usize, robot: Option<&Robot>) {
        let p = self.people[i].position;
        match self.minds[i].activity {
            Activity::Pausing { left_s } => {
                let left_s = left_s - THINK_S;
                self.minds[i].activity = Activity::Pausing { left_s };
                self.minds[i].chosen = Point2::default();
                let crowded = robot.is_some_and(|r| {
                    p.dist(r.position) - r.radius - self.people[i].radius_m < CROWDED_GAP_M
                });
                let m = &mut self.minds[i];
                m.stuck_s = if crowded { m.stuck_s + THINK_S } else { 0.0 };
                if m.stuck_s > m.patience_s {
                    self.step_away(i, robot);
                } else if left_s <= 0.0 {
                    self.set_off(i);
                }
            }
            Activity::Walking => {
                if p.dist(self.floor.centres[self.minds[i].goal]) < ARRIVE_M {
                    self.arrive(i);
                    return;
                }
                let dir = self.heading(i);
                let m = &mut self.minds[i];
                let getting_on = self.people[i].velocity.dot(dir) >= PROGRESS_FRACTION * m.speed;
                m.stuck_s = if getting_on {
                    m.fails = 0;
                    (m.stuck_s - THINK_S).max(0.0)
                } else {
                    m.stuck_s + THINK_S
                };
                let turn_p = (THINK_S / self.params.turn_back_mean_s).clamp(0.0, 1.0);
                if m.stuck_s > m.patience_s {
                    self.give_way(i, dir, robot);
                } else if self.rng.random_bool(turn_p) && self.reroute(i, &[], Some(dir)) {
                    self.tallies[i].turn_backs += 1;
                }
                if self.minds[i].activity != Activity::Walking {
                    self.minds[i].chosen = Point2::default();
                    return;
                }
                let dir = self.heading(i);
                self.minds[i].chosen = self.choose_velocity(i, dir, robot);
            }
        }
    }

    /// Unit direction to the route's next corner, taking a shortcut to the one after when it
    /// is in sight.
    fn heading(&mut self, i: usize) -> Point2 {
        let p = self.people[i].position;
        let m = &mut self.minds[i];
        if m.next + 1 < m.route.len() {
            let after = m.route[m.next + 1];
            if p.dist(m.route[m.next]) < CORNER_M
                || (p.dist(after) < SHORTCUT_M
                    && self
                        .floor
                        .clear_line(p, after, self.floor.min_clear, &m.avoid))
            {
                m.next += 1;
            }
        }
        m.route
            .get(m.next)
            .map_or(Point2::default(), |&c| (c - p).normalized())
    }

    fn arrive(&mut self, i: usize) {
        let pause = draw_in(&mut self.rng, self.params.pause_range_s);
        let m = &mut self.minds[i];
        m.activity = Activity::Pausing { left_s: pause };
        m.chosen = Point2::default();
        m.stuck_s = 0.0;
        self.tallies[i].goals_reached += 1;
        self.tallies[i].pauses += 1;
    }

    /// After a pause: off to a new goal, or another second's wait when none can be reached.
    fn set_off(&mut self, i: usize) {
        let p = self.people[i].position;
        let goal = draw_goal(&mut self.rng, &self.floor, p, None, |_| true);
        if !goal.is_some_and(|g| self.route_to(i, g, &[])) {
            self.minds[i].activity = Activity::Pausing { left_s: 1.0 };
        }
    }

    /// Leaves a pause early because the robot has been close by for too long.
    fn step_away(&mut self, i: usize, robot: Option<&Robot>) {
        let p = self.people[i].position;
        let discs = self.blockers(i, robot, None);
        let away = robot.map(|r| (r.position - p).normalized());
        self.minds[i].stuck_s = 0.0;
        self.minds[i].patience_s = draw_in(&mut self.rng, self.params.patience_range_s);
        if self.reroute(i, &discs, away) {
            self.tallies[i].give_ways += 1;
        }
    }

    /// A blocked walker's way out: close enough to count as arrived, a detour around whoever
    /// blocks, or a new goal reachable without passing them; failing all that, a wait.
    fn give_way(&mut self, i: usize, dir: Point2, robot: Option<&Robot>) {
        let p = self.people[i].position;
        self.minds[i].stuck_s = 0.0;
        self.minds[i].patience_s = draw_in(&mut self.rng, self.params.patience_range_s);
        let goal = self.minds[i].goal;
        if p.dist(self.floor.centres[goal]) < CLOSE_ENOUGH_M {
            self.arrive(i);
            return;
        }
        let discs = self.blockers(i, robot, Some(dir));
        if !discs.is_empty() {
            self.tallies[i].give_ways += 1;
        }
        self.minds[i].fails += 1;
        if self.minds[i].fails == 1 && self.route_to(i, goal, &discs) {
            return;
        }
        if self.reroute(i, &discs, Some(dir)) {
            self.tallies[i].turn_backs += 1;
            return;
        }
        let wait = self.minds[i].patience_s;
        self.minds[i].activity = Activity::Pausing { left_s: wait };
    }

    /// The robot and people near person `i` (only those `ahead`, when given: whoever is behind
    /// does not stand in the way), grown so routes leave room to pass.
    fn blockers(&self, i: usize, robot: Option<&Robot>, ahead: Option<Point2>) -> Vec<Disc> {
        let me = &self.people[i];
        let mut discs = Vec::new();
        if let Some(r) = robot.filter(|r| r.position.dist(me.position) < BLOCKER_ROBOT_M) {
            discs.push(Disc {
                centre: r.position,
                radius: self.robot_reach(r) + BLOCKER_PAD_M,
            });
        }
        for (j, o) in self.people.iter().enumerate() {
            let d = o.position - me.position;
            if j != i && d.norm() < BLOCKER_PEOPLE_M && ahead.is_none_or(|a| d.dot(a) > 0.0) {
                discs.push(Disc {
                    centre: o.position,
                    radius: me.radius_m + o.radius_m + PERSON_COMFORT_M + BLOCKER_PAD_M,
                });
            }
        }
        discs
    }

    /// Centre distance a person keeps from the robot when steering.
    fn robot_reach(&self, r: &Robot) -> f64 {
        self.params.radius_m + r.radius + self.params.robot_gap_m + ROBOT_COMFORT_M
    }

    /// Plans person `i`'s route to lattice cell `goal` keeping out of `discs`; on success the
    /// person walks it.
    fn route_to(&mut self, i: usize, goal: usize, discs: &[Disc]) -> bool {
        let p = self.people[i].position;
        let Some(start) = self.floor.entry(p, discs) else {
            return false;
        };
        if !self.search.run(&self.floor, start, Some(goal), discs) {
            return false;
        }
        self.search.trace(goal);
        self.follow(i, goal, discs);
        true
    }

    /// Sends person `i` to a new goal reachable without entering `discs`, preferably not in
    /// direction `avoid`.
    fn reroute(&mut self, i: usize, discs: &[Disc], avoid: Option<Point2>) -> bool {
        let p = self.people[i].position;
        let Some(start) = self.floor.entry(p, discs) else {
            return false;
        };
        self.search.run(&self.floor, start, None, discs);
        let search = &self.search;
        let goal = draw_goal(&mut self.rng, &self.floor, p, avoid, |c| search.reached(c));
        let Some(g) = goal else {
            return false;
        };
        self.search.trace(g);
        self.follow(i, g, discs);
        true
    }

    /// Turns the last search's cells into person `i`'s route.
    fn follow(&mut self, i: usize, goal: usize, discs: &[Disc]) {
        let p = self.people[i].position;
        let m = &mut self.minds[i];
        self.floor
            .smooth(p, &self.search.cells, discs, &mut m.route);
        m.goal = goal;
        m.next = 0;
        m.avoid.clear();
        m.avoid.extend_from_slice(discs);
        m.activity = Activity::Walking;
        m.stuck_s = 0.0;
        self.tallies[i].plans += 1;
    }

    /// The candidate velocity closest to walking along `dir` at full speed, given how soon it
    /// would bring person `i` near others or the robot or into a shelf.
    fn choose_velocity(&self, i: usize, dir: Point2, robot: Option<&Robot>) -> Point2 {
        let me = &self.people[i];
        let speed = self.minds[i].speed;
        let preferred = dir * speed;
        let mut best = (f64::INFINITY, Point2::default());
        for &(c, s, frac) in &self.candidates {
            let v = Point2::new(dir.x * c - dir.y * s, dir.x * s + dir.y * c) * (speed * frac);
            let dev = v - preferred;
            let mut cost = dev.dot(dev) / (speed * speed);
            if frac > 0.0
                && !(self.floor.walkable(me.position + v * 0.2)
                    && self.floor.walkable(me.position + v * 0.45))
            {
                cost += WALL_PENALTY;
            }
            for (j, o) in self.people.iter().enumerate() {
                let d = o.position - me.position;
                if j != i && d.dot(d) < SEE_PEOPLE_M * SEE_PEOPLE_M {
                    let reach = me.radius_m + o.radius_m + PERSON_COMFORT_M;
                    cost += PERSON_WEIGHT * threat(d, v - o.velocity, reach);
                }
            }
            if let Some(r) = robot {
                let d = r.position - me.position;
                if d.dot(d) < SEE_ROBOT_M * SEE_ROBOT_M {
                    cost += ROBOT_WEIGHT * threat(d, v - r.velocity, self.robot_reach(r));
                }
            }
            if cost < best.0 {
                best = (cost, v);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;
    use shared::map::Cell;

    #[test]
    fn contact_times() {
        // Head-on at 2 m/s closing speed, 3 m apart, contact at 1 m: after 1 s.
        let t = time_to_contact(Point2::new(3.0, 0.0), Point2::new(2.0, 0.0), 1.0);
        assert!((t.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(
            time_to_contact(Point2::new(3.0, 0.0), Point2::new(-1.0, 0.0), 1.0),
            None
        );
        // Passing 2 m to the side never comes within 1 m.
        assert_eq!(
            time_to_contact(Point2::new(3.0, 2.0), Point2::new(1.0, 0.0), 1.0),
            None
        );
        assert_eq!(
            time_to_contact(Point2::new(0.5, 0.0), Point2::default(), 1.0),
            Some(0.0)
        );
    }

    #[test]
    fn frame_matches_the_grid_on_a_rotated_map() {
        let g = OccupancyGrid::new(40, 30, 0.05, Pose2::new(3.0, -1.0, 0.7), Cell::Free);
        let f = Frame::new(&g);
        for k in 0..200 {
            let p = Point2::new(k as f64 * 0.013 - 1.0, (k as f64 * 0.37).sin() * 2.0);
            assert_eq!(f.cell(p), g.world_to_cell(p), "{p:?}");
        }
    }

    #[test]
    fn lattice_routes_around_a_wall() {
        // 10 m × 6 m room with a wall from y = 0 to 4 m at x = 5 m: routes go round its end.
        let mut g = OccupancyGrid::new(200, 120, 0.05, Pose2::default(), Cell::Free);
        for cy in 0..80 {
            for cx in 98..102 {
                g.set(cx, cy, Cell::Occupied);
            }
        }
        let floor = Floor::new(&g, 0.35).unwrap();
        let mut search = Search::new(floor.centres.len());
        let from = Point2::new(2.0, 1.0);
        let start = floor.entry(from, &[]).unwrap();
        let goal = floor.entry(Point2::new(8.0, 1.0), &[]).unwrap();
        assert!(search.run(&floor, start, Some(goal), &[]));
        search.trace(goal);
        let mut route = Vec::new();
        floor.smooth(from, &search.cells, &[], &mut route);
        assert!(route.len() >= 2 && route.len() < 8, "{route:?}");
        assert!(route.iter().any(|c| c.y > 4.0));
        let mut prev = from;
        for &c in &route {
            assert!(floor.clear_line(prev, c, 0.35, &[]), "{prev:?} → {c:?}");
            prev = c;
        }
        // A disc over the gap at the wall's end cuts the room in two.
        let cut = [Disc {
            centre: Point2::new(5.0, 5.0),
            radius: 1.2,
        }];
        assert!(!search.run(&floor, start, Some(goal), &cut));
    }
}
