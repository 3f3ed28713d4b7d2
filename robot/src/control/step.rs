//! One control cycle as a deterministic function of (state, inputs, clock reading, seeded RNG):
//! odometry in, localization, tour following, obstacle avoidance, wheel speeds out. The live loop,
//! the in-process simulation and log replay all call [`Controller::step`], so a run can be
//! reproduced exactly from its inputs.
//!
//! After construction a cycle allocates nothing: the scan points, the odometry history and the
//! event list live in buffers sized once.

use super::follow::{FollowEvent, FollowParams, Follower, Leg};
use crate::devices::odometry::{Odometry, WheelGeometry};
use crate::devices::{EncoderCounts, WheelSpeeds};
use crate::laser::LaserScan;
use crate::localize::{Amcl, AmclError, AmclParams};
use crate::navigate::avoid::{Hl, HlParams, ShelfSide, Twist};
use crate::navigate::detour::{Detour, DetourParams};
use shared::geometry::{wrap_angle, Point2, Pose2};
use shared::map::OccupancyGrid;
use shared::tour::Tour;

/// Every cycle's knobs; the defaults are the robot's.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ControlConfig {
    /// Loop period: 25 ms, the UTM-30LX's scan period.
    pub period_ns: u64,
    /// Older scan or odometry than this stops the robot: it would be driving blind.
    pub scan_stale_ns: u64,
    pub odom_stale_ns: u64,
    /// Nominal wheel geometry (configuration), for odometry and wheel commands.
    pub wheels: WheelGeometry,
    /// The laser in the base frame.
    pub laser_pose: Pose2,
    pub follow: FollowParams,
    pub hl: HlParams,
    pub amcl: AmclParams,
    pub detour: DetourParams,
    /// Standard deviations of the initial pose at the dock (x, y in metres, yaw in radians).
    pub init_sigma: [f64; 3],
    /// Localization counts as lost beyond these standard deviations.
    pub lost_sigma_m: f64,
    pub lost_sigma_rad: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        let laser_pose = Pose2::new(0.20, 0.0, 0.0);
        Self {
            period_ns: 25_000_000,
            scan_stale_ns: 200_000_000,
            odom_stale_ns: 150_000_000,
            wheels: NOMINAL_WHEELS,
            laser_pose,
            follow: FollowParams::default(),
            hl: HlParams {
                robot_radius_m: ROBOT_RADIUS_M,
                safety_margin_m: AVOID_MARGIN_M,
                // Inside the inflation, so passing an obstacle at the kept distance never trips it.
                stop_distance_m: ROBOT_RADIUS_M + 0.6 * AVOID_MARGIN_M,
                ..HlParams::default()
            },
            amcl: AmclParams {
                laser_pose,
                ..AmclParams::default()
            },
            detour: DetourParams::default(),
            init_sigma: [0.05, 0.05, 2f64.to_radians()],
            lost_sigma_m: 0.5,
            lost_sigma_rad: 20f64.to_radians(),
        }
    }
}

/// The platform's footprint: a disc of this radius (the planner's default robot radius).
pub const ROBOT_RADIUS_M: f64 = 0.25;
/// What the avoidance keeps on top of the radius. Tours must be planned with at least
/// `ROBOT_RADIUS_M + AVOID_MARGIN_M` of clearance, or the avoidance refuses the planned path
/// where it hugs a shelf.
pub const AVOID_MARGIN_M: f64 = 0.05;

/// The platform's wheels as configured: 6" wheels, 0.42 m track, 4096-count encoders after the
/// gearbox (our assumption for the reference robot; a real unit calibrates its own).
pub const NOMINAL_WHEELS: WheelGeometry = WheelGeometry {
    wheel_radius_m: 0.0762,
    wheel_base_m: 0.42,
    counts_per_rev: 4096.0,
};

/// What one cycle sees. `scan` is present only in the cycle after a new scan arrived.
#[derive(Debug, Clone, Copy)]
pub struct CycleInput<'a> {
    pub now_ns: u64,
    pub scan: Option<&'a LaserScan>,
    /// The encoders, read this cycle, with the time of the reading.
    pub encoders: Option<(u64, EncoderCounts)>,
    /// A device reported a failure it could not recover from within its own retries.
    pub device_fault: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    StaleScan,
    StaleOdometry,
    DeviceFault,
    LocalizationLost,
    Obstacle,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Driving,
    Stopped(StopReason),
    Finished,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Waypoint(FollowEvent),
    Stopped(StopReason),
    Resumed,
    /// Blocked, the robot set off on a planned detour to waypoint `goal`.
    Detour {
        goal: usize,
        length_m: f64,
    },
}

/// At most this many events per cycle (a cycle passes a handful of waypoints at most).
/// Room for a detour's end giving up every waypoint it drove past in one cycle.
pub const MAX_EVENTS: usize = 64;

#[derive(Debug, Clone)]
pub struct CycleOutput {
    pub wheels: WheelSpeeds,
    pub twist: Twist,
    /// Base pose in the map frame, propagated by odometry since the last filter update.
    pub pose: Pose2,
    pub cov: [[f64; 3]; 3],
    pub mode: Mode,
    pub localization_updated: bool,
    pub events: heapless::Vec<Event, MAX_EVENTS>,
}

#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("localization: {0}")]
    Localization(#[from] AmclError),
    #[error("the tour has no waypoints")]
    EmptyTour,
}

/// Blocked this long, the robot manoeuvres out (people usually move on sooner).
const UNSTICK_AFTER_NS: u64 = 2_000_000_000;
/// The manoeuvre's length: time to turn away and creep a few decimetres.
const UNSTICK_FOR_NS: u64 = 4_000_000_000;
/// It creeps out at this speed along a heading free for at least this distance.
const UNSTICK_SPEED_MPS: f64 = 0.15;
const UNSTICK_FREE_M: f64 = 0.5;
/// How far behind the footprint the map must be free for backing off a contact.
const UNSTICK_BACK_M: f64 = 0.15;

/// Approaching a shelf corner the speed is at most distance / this (a constant-time approach).
const CORNER_APPROACH_S: f64 = 0.8;
const CORNER_CREEP_MPS: f64 = 0.05;
/// Along a shelf, a heading change larger than this is turned on the spot.
const TURN_FIRST_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// How far the carrot may move past an obstacle: up to 3 m beyond the lookahead, in 0.25 m steps.
const CARROT_STEPS: usize = 13;
const CARROT_STRIDE_M: f64 = 0.25;

/// Blocked this long, the robot plans a detour (before trying the manoeuvre), at most this often.
const REPLAN_EVERY_NS: u64 = 3_000_000_000;
/// Not 10 cm from where it was this long ago, the robot counts as stuck even when the avoidance
/// still finds a heading (it creeps toward an obstacle at a time-to-collision speed near zero).
const STALL_NS: u64 = 6_000_000_000;
const STALL_M: f64 = 0.1;
/// A detour is given up after this long, and ends within this distance of its goal.
const DETOUR_FOR_NS: u64 = 30_000_000_000;
const DETOUR_ARRIVE_M: f64 = 0.3;
/// The pure-pursuit lookahead along a detour.
const DETOUR_LOOKAHEAD_M: f64 = 0.5;

/// Odometry poses of the last cycles, to read the pose at a scan's time.
const ODOM_HISTORY: usize = 16;

pub struct Controller {
    config: ControlConfig,
    amcl: Amcl,
    hl: Hl,
    follower: Follower,
    odometry: Odometry,
    history: heapless::Deque<(u64, Pose2), ODOM_HISTORY>,
    last_scan_ns: Option<u64>,
    last_odom_ns: Option<u64>,
    last_step_ns: u64,
    twist: Twist,
    mode: Mode,
    /// Since when the avoidance has found no way forward (for the unsticking manoeuvre).
    blocked_since: Option<u64>,
    unsticking_until: Option<u64>,
    laser_points: Vec<Point2>,
    obstacles: Vec<Point2>,
    /// The static map, for detours.
    map: OccupancyGrid,
    detour: Detour,
    /// The waypoint an active detour leads to, and when it is given up.
    detour_goal: Option<(usize, u64)>,
    /// The closest the robot has come to the detour's end so far.
    detour_best_m: f64,
    /// Where and when the robot last was 10 cm from here, for the stall check.
    stall_ref: (Point2, u64),
    last_replan_ns: Option<u64>,
    /// The tour's next waypoints, handed to the detour planner.
    ahead: Vec<Point2>,
}

impl Controller {
    /// A controller at the tour's dock, localization initialised there.
    pub fn new(
        map: &OccupancyGrid,
        tour: &Tour,
        config: ControlConfig,
        seed: u64,
        now_ns: u64,
    ) -> Result<Self, ControlError> {
        if tour.waypoints.is_empty() {
            return Err(ControlError::EmptyTour);
        }
        let mut amcl = Amcl::new(map, config.amcl.clone(), seed)?;
        let [sx, sy, st] = config.init_sigma;
        amcl.init_pose(
            tour.dock,
            [
                [sx * sx, 0.0, 0.0],
                [0.0, sy * sy, 0.0],
                [0.0, 0.0, st * st],
            ],
        );
        // A UTM-30LX scan has 1081 beams; room for a longer one too.
        let capacity = 1441;
        Ok(Self {
            hl: Hl::new(config.hl),
            detour: Detour::new(config.detour),
            detour_goal: None,
            detour_best_m: f64::INFINITY,
            stall_ref: (tour.dock.position(), now_ns),
            last_replan_ns: None,
            ahead: Vec::with_capacity(config.detour.max_lookahead_waypoints),
            map: map.clone(),
            follower: Follower::new(tour.waypoints.clone(), config.follow, now_ns),
            odometry: Odometry::new(config.wheels),
            config,
            amcl,
            history: heapless::Deque::new(),
            last_scan_ns: None,
            last_odom_ns: None,
            last_step_ns: now_ns,
            blocked_since: None,
            unsticking_until: None,
            twist: Twist::default(),
            mode: Mode::Driving,
            laser_points: Vec::with_capacity(capacity),
            obstacles: Vec::with_capacity(capacity),
        })
    }

    pub fn config(&self) -> &ControlConfig {
        &self.config
    }

    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    pub fn amcl(&self) -> &Amcl {
        &self.amcl
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The wheel-odometry pose (odometry frame), for logs that record raw odometry.
    pub fn odometry_pose(&self) -> Pose2 {
        self.odometry.pose()
    }

    /// One cycle.
    pub fn step(&mut self, input: &CycleInput) -> CycleOutput {
        let now = input.now_ns;
        let dt = (now.saturating_sub(self.last_step_ns) as f64 * 1e-9).max(1e-4);
        self.last_step_ns = now;
        let mut events = heapless::Vec::new();

        if let Some((stamp, counts)) = input.encoders {
            self.odometry.update(counts);
            if self.history.is_full() {
                self.history.pop_front();
            }
            // Cannot fail: one slot was just freed.
            let _ = self.history.push_back((stamp, self.odometry.pose()));
            self.last_odom_ns = Some(stamp);
        }
        let odom_now = self.odometry.pose();

        let mut localization_updated = false;
        if let Some(scan) = input.scan {
            self.last_scan_ns = Some(scan.stamp_ns);
            let odom_at_scan = self.odom_at(scan.stamp_ns).unwrap_or(odom_now);
            localization_updated = self.amcl.update(odom_at_scan, scan);
            scan.points_into(&mut self.laser_points);
            self.obstacles.clear();
            let mount = self.config.laser_pose;
            self.obstacles
                .extend(self.laser_points.iter().map(|&p| mount.transform_point(p)));
        }
        let estimate = self.amcl.estimate();
        let pose = self.amcl.predict(odom_now);

        if self.mode != Mode::Finished {
            self.follower.update(pose, now, |e| {
                let _ = events.push(Event::Waypoint(e));
            });
            self.end_detour(pose, now, &mut events);
        }

        let (mode, twist) = if self.follower.finished() {
            (Mode::Finished, Twist::default())
        } else if let Some(reason) = self.safety_stop(input, &estimate.cov) {
            (Mode::Stopped(reason), Twist::default())
        } else {
            self.avoid(pose, dt, now, &mut events)
        };
        if mode != self.mode {
            match (self.mode, mode) {
                (_, Mode::Stopped(r)) => {
                    let _ = events.push(Event::Stopped(r));
                }
                (Mode::Stopped(_), Mode::Driving) => {
                    let _ = events.push(Event::Resumed);
                }
                _ => {}
            }
            self.mode = mode;
        }
        self.twist = twist;
        CycleOutput {
            wheels: self.wheel_speeds(twist),
            twist,
            pose,
            cov: estimate.cov,
            mode,
            localization_updated,
            events,
        }
    }

    fn safety_stop(&self, input: &CycleInput, cov: &[[f64; 3]; 3]) -> Option<StopReason> {
        let now = input.now_ns;
        let stale =
            |last: Option<u64>, bound: u64| last.is_none_or(|t| now.saturating_sub(t) > bound);
        if input.device_fault {
            Some(StopReason::DeviceFault)
        } else if stale(self.last_odom_ns, self.config.odom_stale_ns) {
            Some(StopReason::StaleOdometry)
        } else if stale(self.last_scan_ns, self.config.scan_stale_ns) {
            Some(StopReason::StaleScan)
        } else if cov[0][0].max(cov[1][1]).sqrt() > self.config.lost_sigma_m
            || cov[2][2].sqrt() > self.config.lost_sigma_rad
        {
            Some(StopReason::LocalizationLost)
        } else {
            None
        }
    }

    /// A detour ends when the follower has got past its goal, when the robot arrives (the
    /// waypoints it drove past are given up, with their shelf length), or when it times out.
    fn end_detour(&mut self, pose: Pose2, now: u64, events: &mut heapless::Vec<Event, MAX_EVENTS>) {
        let Some((goal, until)) = self.detour_goal else {
            return;
        };
        let to_end = self
            .detour
            .path()
            .last()
            .map_or(0.0, |end| end.dist(pose.position()));
        if self.follower.next_index() >= goal || self.follower.finished() || now >= until {
            self.detour_goal = None;
        } else if to_end <= DETOUR_ARRIVE_M {
            self.follower.skip_to(goal, now, |e| {
                let _ = events.push(Event::Waypoint(e));
            });
            self.detour_goal = None;
        } else if to_end < self.detour_best_m - self.config.follow.progress_m {
            // Driving the detour is progress: the waypoints it leads past are given up when it
            // arrives, not one stall timeout at a time on the way.
            self.detour_best_m = to_end;
            self.follower.progressing(now);
        }
    }

    /// Plans a detour past whatever blocks the tour ahead; `true` when one was found.
    fn try_detour(
        &mut self,
        pose: Pose2,
        now: u64,
        events: &mut heapless::Vec<Event, MAX_EVENTS>,
    ) -> bool {
        if self
            .last_replan_ns
            .is_some_and(|t| now.saturating_sub(t) < REPLAN_EVERY_NS)
        {
            return false;
        }
        self.last_replan_ns = Some(now);
        let next = self.follower.next_index();
        self.ahead.clear();
        self.ahead.extend(
            self.follower.waypoints()[next..]
                .iter()
                .take(self.config.detour.max_lookahead_waypoints)
                .map(|w| Point2::new(w.x, w.y)),
        );
        let Some(plan) = self
            .detour
            .plan(&self.map, pose, &self.obstacles, &self.ahead)
        else {
            return false;
        };
        let goal = next + plan.goal;
        self.detour_goal = Some((goal, now + DETOUR_FOR_NS));
        self.detour_best_m = f64::INFINITY;
        let _ = events.push(Event::Detour {
            goal,
            length_m: plan.length_m,
        });
        true
    }

    fn avoid(
        &mut self,
        pose: Pose2,
        dt: f64,
        now: u64,
        events: &mut heapless::Vec<Event, MAX_EVENTS>,
    ) -> (Mode, Twist) {
        let detour_target = self.detour_goal.and_then(|_| {
            self.detour
                .carrot(pose.position(), DETOUR_LOOKAHEAD_M)
                .map(|p| (pose.inverse().transform_point(p), None))
        });
        let Some((target, corner_m)) = detour_target.or_else(|| self.steering_target(pose)) else {
            return (Mode::Finished, Twist::default());
        };
        let side = match self.follower.leg() {
            _ if detour_target.is_some() => ShelfSide::None,
            Leg::Capture => ShelfSide::Right,
            Leg::Transit => ShelfSide::None,
        };
        let out = self.hl.step(&self.obstacles, target, self.twist, dt, side);
        // Once started, the manoeuvre runs its course: handing back to the avoidance as soon as
        // the obstacle leaves the front would only turn the robot back into it.
        if let Some(until) = self.unsticking_until {
            if now < until {
                return (Mode::Driving, self.unstick(pose, target, dt, out.stop));
            }
            self.unsticking_until = None;
            self.blocked_since = None;
        }
        if pose.position().dist(self.stall_ref.0) > STALL_M {
            self.stall_ref = (pose.position(), now);
        }
        let stalled = now.saturating_sub(self.stall_ref.1) >= STALL_NS;
        if stalled && !(out.blocked || out.stop) && self.try_detour(pose, now, events) {
            self.stall_ref = (pose.position(), now);
            return (Mode::Driving, out.cmd);
        }
        if !(out.blocked || out.stop) {
            self.blocked_since = None;
            let mut cmd = out.cmd;
            if let Some(d) = corner_m {
                // Arrive at a shelf corner slowly enough to stop and turn there.
                cmd.v_mps = cmd.v_mps.min((d / CORNER_APPROACH_S).max(CORNER_CREEP_MPS));
            }
            if side == ShelfSide::Right && out.heading_rad.abs() > TURN_FIRST_RAD {
                // Along a shelf, turn before driving on: moving while still turning sweeps the
                // camera off the shelf.
                cmd.v_mps = cmd.v_mps.min(CORNER_CREEP_MPS);
            }
            return (Mode::Driving, cmd);
        }
        let since = *self.blocked_since.get_or_insert(now);
        if now.saturating_sub(since) >= UNSTICK_AFTER_NS {
            if self.try_detour(pose, now, events) {
                self.blocked_since = None;
                return (Mode::Driving, out.cmd);
            }
            self.unsticking_until = Some(now + UNSTICK_FOR_NS);
            return (Mode::Driving, self.unstick(pose, target, dt, out.stop));
        }
        let mode = if out.stop {
            Mode::Stopped(StopReason::Obstacle)
        } else {
            Mode::Driving
        };
        (mode, out.cmd)
    }

    /// Stuck in front of something that does not move (a box, a shelf corner the path hugs):
    /// turn toward the most open heading on the target's side and creep out along it, so the
    /// avoidance gets a fresh start outside the obstacle's safety zone. Turning in place is safe
    /// for a round footprint; creeping only happens along a heading free for a body length, and
    /// not while the emergency stop holds. Touching something, it backs off what is ahead, or
    /// turns its back to what touches it from the side and creeps away.
    fn unstick(&self, pose: Pose2, target: Point2, dt: f64, stop: bool) -> Twist {
        let p = self.hl.params();
        let r = p.robot_radius_m;
        let touching = |o: &&Point2| o.x * o.x + o.y * o.y < r * r;
        let (dv, dw) = (p.max_accel_mps2 * dt, p.max_angular_accel_radps2 * dt);
        let limited = |v: f64, w: f64| Twist {
            v_mps: v.clamp(self.twist.v_mps - dv, self.twist.v_mps + dv),
            w_radps: w.clamp(self.twist.w_radps - dw, self.twist.w_radps + dw),
        };
        if self.obstacles.iter().any(|o| touching(&o)) {
            // Pressed against something within 45° of straight ahead: back straight off it
            // when the map is free behind (the laser does not see there).
            let ahead = self
                .obstacles
                .iter()
                .filter(touching)
                .all(|o| o.x > o.y.abs());
            if ahead && self.free_behind(pose) {
                return limited(-UNSTICK_SPEED_MPS, 0.0);
            }
            // Otherwise (touched from the side or behind, or no room to back): turn on the
            // spot until what touches is behind (a round body turning in place pushes no
            // further into it), then creep away from it while nothing stands in the way ahead.
            let (sx, sy) = self
                .obstacles
                .iter()
                .filter(touching)
                .fold((0.0, 0.0), |(x, y), o| {
                    let n = o.x.hypot(o.y).max(1e-9);
                    (x + o.x / n, y + o.y / n)
                });
            let away = wrap_angle(sy.atan2(sx) + std::f64::consts::PI);
            let w_des = (away / p.eta_s).clamp(-p.max_angular_radps, p.max_angular_radps);
            let behind = self.obstacles.iter().filter(touching).all(|o| o.x < 0.0);
            let clear_ahead = self
                .obstacles
                .iter()
                .all(|o| !(o.x > 0.0 && o.x < r + UNSTICK_BACK_M && o.y.abs() < r));
            let v_des = if behind && away.abs() < 0.25 && clear_ahead {
                UNSTICK_SPEED_MPS
            } else {
                0.0
            };
            return limited(v_des, w_des);
        }
        let bearing = target.y.atan2(target.x);
        // The open heading (free for a body length) nearest the target's bearing; failing any,
        // the most open one.
        let mut open: Option<(f64, f64, f64)> = None;
        let mut widest = (f64::NEG_INFINITY, 0.0);
        for (&a, &free) in self.hl.headings().iter().zip(self.hl.free_distances()) {
            if free >= UNSTICK_FREE_M {
                let score = (a - bearing).cos();
                if open.is_none_or(|(s, _, _)| score > s) {
                    open = Some((score, a, free));
                }
            }
            if free > widest.0 {
                widest = (free, a);
            }
        }
        let best = open.unwrap_or((0.0, widest.1, widest.0));
        let (_, heading, free) = best;
        let w_des = (heading / p.eta_s).clamp(-p.max_angular_radps, p.max_angular_radps);
        let v_des = if !stop && heading.abs() < 0.25 && free >= UNSTICK_FREE_M {
            UNSTICK_SPEED_MPS
        } else {
            0.0
        };
        limited(v_des, w_des)
    }

    /// Whether the static map is free where backing off a body length would take the robot.
    fn free_behind(&self, pose: Pose2) -> bool {
        let r = self.config.hl.robot_radius_m;
        let back = r + UNSTICK_BACK_M;
        [
            (-back, 0.0),
            (-back + 0.5 * r, 0.9 * r),
            (-back + 0.5 * r, -0.9 * r),
        ]
        .iter()
        .all(|&(x, y)| {
            let q = pose.transform_point(Point2::new(x, y));
            let (cx, cy) = self.map.world_to_cell(q);
            self.map.get(cx, cy) == shared::map::Cell::Free
        })
    }

    /// The carrot in the robot frame, with the distance to a shelf corner it is held at. When
    /// an obstacle (a box, a person) stands on it, the carrot moves further along the path until
    /// it is clear, so the avoidance steers around the obstacle toward the path beyond instead
    /// of waiting in front of it.
    fn steering_target(&self, pose: Pose2) -> Option<(Point2, Option<f64>)> {
        let to_robot = pose.inverse();
        let base = self.config.follow.lookahead_m;
        let clear = self.config.hl.robot_radius_m + self.config.hl.safety_margin_m;
        let mut first = None;
        // A corner something stands on is not held: the carrot moves on past it.
        let mut past_corners = false;
        for k in 0..CARROT_STEPS {
            let steer =
                self.follower
                    .steer_past(pose, base + k as f64 * CARROT_STRIDE_M, past_corners)?;
            let carrot = to_robot.transform_point(steer.point);
            first.get_or_insert((carrot, steer.corner_m));
            if self.obstacles.iter().all(|o| o.dist(carrot) > clear) {
                return Some((carrot, steer.corner_m));
            }
            past_corners |= steer.corner_m.is_some();
        }
        first
    }

    fn wheel_speeds(&self, t: Twist) -> WheelSpeeds {
        let half = 0.5 * self.config.wheels.wheel_base_m * t.w_radps;
        WheelSpeeds {
            left_mps: t.v_mps - half,
            right_mps: t.v_mps + half,
        }
    }

    /// The odometry pose at `t_ns`, interpolated between the readings around it.
    fn odom_at(&self, t_ns: u64) -> Option<Pose2> {
        let mut before: Option<(u64, Pose2)> = None;
        for &(t, p) in self.history.iter() {
            if t >= t_ns {
                return Some(match before {
                    Some((t0, p0)) if t > t0 => {
                        let k = (t_ns - t0) as f64 / (t - t0) as f64;
                        Pose2::new(
                            p0.x + k * (p.x - p0.x),
                            p0.y + k * (p.y - p0.y),
                            wrap_angle(p0.theta + k * wrap_angle(p.theta - p0.theta)),
                        )
                    }
                    _ => p,
                });
            }
            before = Some((t, p));
        }
        before.map(|(_, p)| p)
    }
}
