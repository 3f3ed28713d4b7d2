//! Tour following: the tour's waypoints become goals one after another. A waypoint counts once
//! reached or passed; one the robot makes no progress toward is skipped after a timeout, and the
//! shelf length it stood for is recorded so a run reports what it could not see.
//!
//! The obstacle avoidance steers toward a carrot a fixed distance ahead along the nominal path
//! (from the robot's projection onto the current leg), so after any detour the robot returns to
//! the path it was planned to drive, which is what keeps the camera at the planned offset.

use serde::{Deserialize, Serialize};
use shared::geometry::{wrap_angle, Point2, Pose2};
use shared::tour::{Waypoint, WaypointKind};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FollowParams {
    /// A waypoint within this distance is reached.
    pub reach_m: f64,
    /// A waypoint is passed once the robot is beyond the line through it, perpendicular to the
    /// leg, and within this distance (a detour around a box passes waypoints it cannot touch).
    pub pass_m: f64,
    /// How far ahead along the path the steering target sits.
    pub lookahead_m: f64,
    /// The final waypoint (the dock) must be reached within this distance.
    pub finish_m: f64,
    /// A waypoint whose distance has not shrunk by `progress_m` for this long is skipped.
    pub skip_after_s: f64,
    pub progress_m: f64,
}

impl Default for FollowParams {
    fn default() -> Self {
        Self {
            reach_m: 0.15,
            pass_m: 1.0,
            lookahead_m: 0.35,
            finish_m: 0.25,
            skip_after_s: 25.0,
            progress_m: 0.05,
        }
    }
}

/// What changed in one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowEvent {
    Reached(usize),
    Skipped { index: usize, shelf_m: f64 },
    Finished,
}

/// Which side the shelf being photographed is on, for the avoidance's bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Leg {
    Transit,
    Capture,
}

#[derive(Debug, Clone)]
pub struct Follower {
    params: FollowParams,
    waypoints: Vec<Waypoint>,
    /// The waypoint being driven to; `waypoints.len()` once finished.
    next: usize,
    /// Closest distance to `next` so far, and when it last improved.
    best_m: f64,
    best_at_ns: u64,
    skipped_m: f64,
    skipped: usize,
}

impl Follower {
    /// The robot starts at the first waypoint (the dock), which therefore counts as reached.
    pub fn new(waypoints: Vec<Waypoint>, params: FollowParams, now_ns: u64) -> Self {
        let next = usize::from(!waypoints.is_empty());
        Self {
            params,
            waypoints,
            next,
            best_m: f64::INFINITY,
            best_at_ns: now_ns,
            skipped_m: 0.0,
            skipped: 0,
        }
    }

    pub fn finished(&self) -> bool {
        self.next >= self.waypoints.len()
    }

    /// Index of the waypoint being driven to.
    pub fn next_index(&self) -> usize {
        self.next
    }

    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// Shelf length (capture legs) given up so far, and how many waypoints were skipped.
    pub fn skipped(&self) -> (f64, usize) {
        (self.skipped_m, self.skipped)
    }

    /// The kind of leg being driven: capture when the leg ends on a capture waypoint.
    pub fn leg(&self) -> Leg {
        match self.waypoints.get(self.next) {
            Some(w) if w.kind == WaypointKind::Capture => Leg::Capture,
            _ => Leg::Transit,
        }
    }

    fn point(&self, i: usize) -> Point2 {
        let w = &self.waypoints[i];
        Point2::new(w.x, w.y)
    }

    /// Advances past reached, passed and hopeless waypoints; at most one event per waypoint,
    /// appended to `events` (which the caller bounds).
    pub fn update(&mut self, pose: Pose2, now_ns: u64, mut emit: impl FnMut(FollowEvent)) {
        let here = pose.position();
        while !self.finished() {
            let i = self.next;
            let p = self.point(i);
            let d = here.dist(p);
            let last = i + 1 == self.waypoints.len();
            let reached = if last {
                d <= self.params.finish_m
            } else {
                d <= self.params.reach_m
                    || (d <= self.params.pass_m
                        && (self.beyond(i, here) || self.onto_next(i, here)))
            };
            if reached {
                emit(FollowEvent::Reached(i));
                self.advance(now_ns);
                if self.finished() {
                    emit(FollowEvent::Finished);
                }
                continue;
            }
            if d < self.best_m - self.params.progress_m || self.best_m.is_infinite() {
                self.best_m = d;
                self.best_at_ns = now_ns;
            }
            let stalled_s = now_ns.saturating_sub(self.best_at_ns) as f64 * 1e-9;
            if stalled_s >= self.params.skip_after_s && !last {
                // Whatever blocks this waypoint blocks its close neighbours too: give them up
                // together rather than one timeout each.
                let mut k = i;
                while k == i
                    || (k + 1 < self.waypoints.len() && self.point(k).dist(p) <= self.params.pass_m)
                {
                    self.skip_next(now_ns, &mut emit);
                    k += 1;
                }
                continue;
            }
            break;
        }
    }

    /// Counts as progress toward the next waypoint: the robot is getting somewhere by another
    /// way (a detour), so the stall timer must not give the waypoint up meanwhile.
    pub fn progressing(&mut self, now_ns: u64) {
        self.best_at_ns = now_ns;
    }

    /// Gives up every waypoint before `index` not reached yet (a detour drove past them), so
    /// that `index` is the next one; the last waypoint is never given up.
    pub fn skip_to(&mut self, index: usize, now_ns: u64, mut emit: impl FnMut(FollowEvent)) {
        let end = index.min(self.waypoints.len().saturating_sub(1));
        while self.next < end {
            self.skip_next(now_ns, &mut emit);
        }
    }

    fn skip_next(&mut self, now_ns: u64, emit: &mut impl FnMut(FollowEvent)) {
        let k = self.next;
        let shelf_m = if k > 0 && self.waypoints[k].kind == WaypointKind::Capture {
            self.point(k - 1).dist(self.point(k))
        } else {
            0.0
        };
        self.skipped_m += shelf_m;
        self.skipped += 1;
        emit(FollowEvent::Skipped { index: k, shelf_m });
        self.advance(now_ns);
    }

    fn advance(&mut self, now_ns: u64) {
        self.next += 1;
        self.best_m = f64::INFINITY;
        self.best_at_ns = now_ns;
    }

    /// Whether `here` lies beyond the line through waypoint `i` perpendicular to its leg.
    fn beyond(&self, i: usize, here: Point2) -> bool {
        let (a, b) = (self.point(i - 1), self.point(i));
        let dir = b - a;
        dir.norm() > 1e-9 && (here - b).dot(dir) >= 0.0
    }

    /// Whether waypoint `k` is where a shelf segment starts (the leg after it is the segment's
    /// first) or ends (the leg after it leaves the segment).
    fn is_segment_end(&self, k: usize) -> bool {
        let (Some(w0), Some(w1)) = (self.waypoints.get(k), self.waypoints.get(k + 1)) else {
            return false;
        };
        let capture = |w: &Waypoint| w.kind == WaypointKind::Capture;
        (capture(w0) || capture(w1)) && !(capture(w0) && capture(w1) && w0.segment == w1.segment)
    }

    /// Whether capture waypoint `k` is a vertex of its shelf side's path that the resampler kept
    /// (see `plan::waypoints::resample`): the legs either side run along their waypoints' own
    /// headings, which samples on a curve do not, and turn by [`SHARP_TURN_RAD`] or more.
    fn is_vertex(&self, k: usize) -> bool {
        let (Some(prev), Some(w), Some(_)) = (
            k.checked_sub(1).and_then(|j| self.waypoints.get(j)),
            self.waypoints.get(k),
            self.waypoints.get(k + 1),
        ) else {
            return false;
        };
        if prev.kind != WaypointKind::Capture || prev.segment != w.segment {
            return false;
        }
        let (before, after) = (
            self.point(k) - self.point(k - 1),
            self.point(k + 1) - self.point(k),
        );
        if before.norm() < 1e-9 || after.norm() < 1e-9 {
            return false;
        }
        let (h0, h1) = (before.y.atan2(before.x), after.y.atan2(after.x));
        let along = |h: f64, theta: f64| wrap_angle(h - theta).abs() < VERTEX_TOLERANCE_RAD;
        along(h0, prev.theta) && along(h1, w.theta) && wrap_angle(h1 - h0).abs() >= SHARP_TURN_RAD
    }

    /// Whether `here` has started along the leg after waypoint `i`, on a connection: cutting a
    /// corner between connections costs no photographs. Where a segment starts or ends the
    /// waypoint has to be reached or passed.
    fn onto_next(&self, i: usize, here: Point2) -> bool {
        let (w, v) = (&self.waypoints[i], &self.waypoints[i + 1]);
        if w.kind == WaypointKind::Capture || v.kind == WaypointKind::Capture {
            return false;
        }
        let (p, q) = (self.point(i), self.point(i + 1));
        let dir = q - p;
        dir.norm() > 1e-9 && (here - p).dot(dir) > 0.0
    }

    /// The steering target: `lookahead_m` along the path from the robot's projection onto the
    /// current leg. `None` once finished.
    pub fn carrot(&self, pose: Pose2) -> Option<Steer> {
        self.steer(pose, self.params.lookahead_m)
    }

    /// The corner of the shelf segment between capture waypoints `k` and `k + 1`, when the
    /// path turns there by more than [`SHARP_TURN_RAD`]: where the lines through both waypoints
    /// along their headings meet. Waypoints are samples every spacing; the corner is usually
    /// between two of them, and cutting it would turn the camera away from the shelf.
    /// Where a shelf segment starts or ends (waypoint `k`), the path turning there by more than
    /// [`SHARP_TURN_RAD`] turns at `k` itself: cutting onto a segment or off it leaves the ends
    /// of the shelf side unphotographed (measured: most of the planned length missed).
    fn corner(&self, k: usize) -> Option<Point2> {
        let (w0, w1) = (self.waypoints.get(k)?, self.waypoints.get(k + 1)?);
        if self.is_segment_end(k) {
            let before = self.point(k) - self.point(k.checked_sub(1)?);
            let after = self.point(k + 1) - self.point(k);
            let turn = wrap_angle(after.y.atan2(after.x) - before.y.atan2(before.x));
            let real = before.norm() > 1e-9 && after.norm() > 1e-9;
            return (real && turn.abs() >= SHARP_TURN_RAD).then(|| self.point(k));
        }
        if w0.kind != WaypointKind::Capture
            || w1.kind != WaypointKind::Capture
            || w0.segment != w1.segment
        {
            return None;
        }
        if self.is_vertex(k) {
            return Some(self.point(k));
        }
        if wrap_angle(w1.theta - w0.theta).abs() < SHARP_TURN_RAD {
            return None;
        }
        let (p0, p1) = (self.point(k), self.point(k + 1));
        let d0 = Point2::new(w0.theta.cos(), w0.theta.sin());
        let d1 = Point2::new(w1.theta.cos(), w1.theta.sin());
        let det = d0.cross(d1);
        if det.abs() < 1e-6 {
            return None;
        }
        let r = p1 - p0;
        let (s, u) = (r.cross(d1) / det, d0.cross(r) / det);
        let reach = p0.dist(p1) + 0.05;
        (s > 1e-6 && u > 1e-6 && s < reach && u < reach).then(|| p0 + d0 * s)
    }

    /// The point `lookahead` metres along the path from the robot's projection onto the current
    /// leg (the path's end if it is shorter). On a shelf segment the carrot stops at a sharp
    /// corner ahead, so the robot drives into the corner and turns there rather than cutting it.
    pub fn steer(&self, pose: Pose2, lookahead: f64) -> Option<Steer> {
        self.steer_past(pose, lookahead, false)
    }

    /// [`Follower::steer`], passing corners instead of holding at them when `past_corners`
    /// (one is blocked: a box left where the path turns).
    pub fn steer_past(&self, pose: Pose2, lookahead: f64, past_corners: bool) -> Option<Steer> {
        if self.finished() {
            return None;
        }
        let here = pose.position();
        let (a, b) = (self.point(self.next - 1), self.point(self.next));
        let (mut at, mut pending) = match self.corner(self.next - 1) {
            Some(v) => {
                let (p1, d1) = project(here, a, v);
                let (p2, d2) = project(here, v, b);
                if d1 <= d2 {
                    (p1, Some(v))
                } else {
                    (p2, None)
                }
            }
            None => (project(here, a, b).0, None),
        };
        let mut walked = 0.0;
        let mut k = self.next;
        loop {
            let (target, is_corner) = match pending.take() {
                Some(v) => (v, true),
                None => (self.point(k), false),
            };
            let d = at.dist(target);
            if is_corner && !past_corners && walked + d >= CORNER_NEAR_M && walked + d <= lookahead
            {
                return Some(Steer {
                    point: target,
                    corner_m: Some(here.dist(target)),
                });
            }
            if walked + d >= lookahead && d > 1e-12 {
                return Some(Steer {
                    point: at.lerp(target, (lookahead - walked) / d),
                    corner_m: None,
                });
            }
            walked += d;
            at = target;
            if !is_corner {
                if k + 1 >= self.waypoints.len() {
                    return Some(Steer {
                        point: at,
                        corner_m: None,
                    });
                }
                pending = self.corner(k);
                k += 1;
            }
        }
    }
}

/// Where the avoidance should head, and how far the robot is from the corner it is held at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steer {
    pub point: Point2,
    pub corner_m: Option<f64>,
}

/// A shelf segment turning by more than this is driven into and turned at, not cut.
pub const SHARP_TURN_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// How closely a leg must run along its waypoint's heading for the waypoint to be a vertex the
/// resampler kept (both come from the same two points, up to rounding).
const VERTEX_TOLERANCE_RAD: f64 = 1e-6;
/// A corner closer than this counts as reached: the carrot moves on along the next side.
const CORNER_NEAR_M: f64 = 0.05;

/// The nearest point of segment `a`–`b` to `p`, and its distance.
fn project(p: Point2, a: Point2, b: Point2) -> (Point2, f64) {
    let ab = b - a;
    let len2 = ab.dot(ab);
    let t = if len2 > 1e-12 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let q = a.lerp(b, t);
    (q, q.dist(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, kind: WaypointKind) -> Vec<Waypoint> {
        (0..n)
            .map(|i| Waypoint {
                x: 0.3 * i as f64,
                y: 0.0,
                theta: 0.0,
                kind: if i == 0 { WaypointKind::Transit } else { kind },
                segment: None,
            })
            .collect()
    }

    const SEC: u64 = 1_000_000_000;

    #[test]
    fn reaches_in_order_and_finishes() {
        let mut f = Follower::new(line(5, WaypointKind::Capture), FollowParams::default(), 0);
        let mut events = Vec::new();
        for k in 0..=120 {
            let x = 0.01 * k as f64;
            f.update(Pose2::new(x, 0.0, 0.0), k * SEC / 10, |e| events.push(e));
        }
        let reached: Vec<usize> = events
            .iter()
            .filter_map(|e| match e {
                FollowEvent::Reached(i) => Some(*i),
                _ => None,
            })
            .collect();
        assert_eq!(reached, vec![1, 2, 3, 4]);
        assert_eq!(events.last(), Some(&FollowEvent::Finished));
        assert!(f.finished());
        assert_eq!(f.carrot(Pose2::new(1.2, 0.0, 0.0)), None);
    }

    #[test]
    fn passing_beside_a_waypoint_counts() {
        let mut f = Follower::new(line(4, WaypointKind::Capture), FollowParams::default(), 0);
        let mut events = Vec::new();
        // A detour 0.5 m to the side, past waypoint 1 and 2.
        f.update(Pose2::new(0.65, 0.5, 0.0), SEC, |e| events.push(e));
        assert_eq!(
            events,
            vec![FollowEvent::Reached(1), FollowEvent::Reached(2)]
        );
        assert_eq!(f.next_index(), 3);
    }

    #[test]
    fn a_waypoint_without_progress_is_skipped_with_its_shelf_length() {
        let params = FollowParams::default();
        // Waypoints 0.3 m apart to x = 2.7; waypoint 1 blocked, its neighbours within 1 m with it.
        let mut f = Follower::new(line(10, WaypointKind::Capture), params, 0);
        let mut events = Vec::new();
        let stuck = Pose2::new(-1.0, 0.0, 0.0);
        let mut t = 0;
        while t <= (params.skip_after_s as u64 + 1) * SEC {
            f.update(stuck, t, |e| events.push(e));
            t += SEC / 4;
        }
        let skipped: Vec<usize> = events
            .iter()
            .filter_map(|e| match e {
                FollowEvent::Skipped { index, shelf_m } => {
                    assert!((shelf_m - 0.3).abs() < 1e-9);
                    Some(*index)
                }
                _ => None,
            })
            .collect();
        assert_eq!(skipped, vec![1, 2, 3, 4]);
        let (m, n) = f.skipped();
        assert!((m - 1.2).abs() < 1e-9 && n == 4, "{m} {n}");
        // Progress resets the timer: moving toward the next waypoint keeps it.
        let before = f.next_index();
        for k in 0..100 {
            let x = -1.0 + 0.01 * k as f64;
            f.update(Pose2::new(x, 0.0, 0.0), t + k * SEC / 2, |_| {});
        }
        assert_eq!(f.next_index(), before);
    }

    #[test]
    fn skip_to_gives_up_the_waypoints_a_detour_drove_past_but_never_the_last() {
        let mut f = Follower::new(line(6, WaypointKind::Capture), FollowParams::default(), 0);
        let mut events = Vec::new();
        f.skip_to(4, 0, |e| events.push(e));
        assert_eq!(f.next_index(), 4);
        assert_eq!(events.len(), 3);
        assert!((f.skipped().0 - 0.9).abs() < 1e-9);
        // Backwards is a no-op; past the end stops before the last waypoint.
        f.skip_to(2, 0, |e| events.push(e));
        assert_eq!(f.next_index(), 4);
        f.skip_to(99, 0, |e| events.push(e));
        assert_eq!(f.next_index(), 5);
        assert!(!f.finished());
    }

    /// A connection along +x to (1, 0), a shelf segment down to (1, −0.9), a connection on to
    /// +x: both ends of the segment turn by 90°.
    fn segment_between_connections() -> Vec<Waypoint> {
        let wp = |x: f64, y: f64, kind, segment| Waypoint {
            x,
            y,
            theta: 0.0,
            kind,
            segment,
        };
        let (t, c) = (WaypointKind::Transit, WaypointKind::Capture);
        vec![
            wp(0.0, 0.0, t, None),
            wp(0.5, 0.0, t, None),
            wp(1.0, 0.0, t, None),
            wp(1.0, -0.3, c, Some(0)),
            wp(1.0, -0.6, c, Some(0)),
            wp(1.0, -0.9, c, Some(0)),
            wp(1.5, -0.9, t, None),
            wp(2.0, -0.9, t, None),
        ]
    }

    #[test]
    fn the_ends_of_a_segment_are_driven_into_not_cut() {
        let mut f = Follower::new(segment_between_connections(), FollowParams::default(), 0);
        let mut events = Vec::new();
        f.update(Pose2::new(0.8, 0.0, 0.0), SEC, |e| events.push(e));
        assert_eq!(f.next_index(), 2);
        // Held at the segment's start rather than cutting toward (1, −0.15).
        let steer = f.carrot(Pose2::new(0.8, 0.0, 0.0)).unwrap();
        assert!(steer.point.dist(Point2::new(1.0, 0.0)) < 1e-9, "{steer:?}");
        assert!(steer.corner_m.is_some_and(|d| (d - 0.2).abs() < 1e-9));
        // Along the segment to its last leg: held at its end, not cut onto the connection.
        for y in [-0.1, -0.35, -0.65] {
            f.update(
                Pose2::new(1.0, y, -std::f64::consts::FRAC_PI_2),
                2 * SEC,
                |e| events.push(e),
            );
        }
        assert_eq!(f.next_index(), 5);
        let steer = f
            .carrot(Pose2::new(1.0, -0.75, -std::f64::consts::FRAC_PI_2))
            .unwrap();
        assert!(steer.point.dist(Point2::new(1.0, -0.9)) < 1e-9, "{steer:?}");
        // Something standing on the corner: passed, not held, when asked.
        let past = f
            .steer_past(Pose2::new(1.0, -0.75, 0.0), 0.35, true)
            .unwrap();
        assert!(
            past.corner_m.is_none() && past.point.x > 1.0 + 1e-9,
            "{past:?}"
        );
        // Already heading off along the connection but short of the segment's end: not reached.
        f.update(Pose2::new(1.2, -0.7, 0.0), 3 * SEC, |e| events.push(e));
        assert_eq!(f.next_index(), 5);
        f.update(Pose2::new(1.0, -0.88, 0.0), 4 * SEC, |e| events.push(e));
        assert_eq!(f.next_index(), 6);
    }

    #[test]
    fn carrot_runs_ahead_along_the_path_and_around_corners() {
        let mut wps = line(3, WaypointKind::Capture);
        wps.push(Waypoint {
            x: 0.6,
            y: 0.3,
            theta: 0.0,
            kind: WaypointKind::Capture,
            segment: None,
        });
        let params = FollowParams {
            lookahead_m: 0.5,
            ..FollowParams::default()
        };
        let f = Follower::new(wps, params, 0);
        // On the first leg, 0.1 m off to the side: carrot 0.5 m ahead of the projection.
        let c = f.carrot(Pose2::new(0.1, 0.1, 0.0)).unwrap().point;
        assert!((c.x - 0.6).abs() < 1e-9 && c.y.abs() < 1e-9, "{c:?}");
        // Near the corner the carrot turns it.
        let c = f.carrot(Pose2::new(0.25, 0.0, 0.0)).unwrap().point;
        assert!(
            (c.x - 0.6).abs() < 1e-9 && (c.y - 0.15).abs() < 1e-9,
            "{c:?}"
        );
    }

    #[test]
    fn a_sharp_shelf_corner_holds_the_carrot_until_reached() {
        // Along x to the corner at (1, 0), then up; samples every 0.3 m miss the corner itself.
        let mut wps = Vec::new();
        for (x, y, theta) in [
            (0.0, 0.0, 0.0),
            (0.3, 0.0, 0.0),
            (0.6, 0.0, 0.0),
            (0.9, 0.0, 0.0),
            (1.0, 0.2, std::f64::consts::FRAC_PI_2),
            (1.0, 0.5, std::f64::consts::FRAC_PI_2),
            (1.0, 0.8, std::f64::consts::FRAC_PI_2),
        ] {
            wps.push(Waypoint {
                x,
                y,
                theta,
                kind: WaypointKind::Capture,
                segment: Some(0),
            });
        }
        let mut f = Follower::new(wps, FollowParams::default(), 0);
        // Far from the corner: an ordinary carrot on the first side.
        let s = f.steer(Pose2::new(0.1, 0.0, 0.0), 0.35).unwrap();
        f.update(Pose2::new(0.8, 0.0, 0.0), 1, |_| {});
        assert!(
            (s.point.x - 0.45).abs() < 1e-9 && s.corner_m.is_none(),
            "{s:?}"
        );
        // Within the lookahead of the corner: held exactly at it.
        let s = f.steer(Pose2::new(0.8, 0.0, 0.0), 0.35).unwrap();
        assert!(s.point.dist(Point2::new(1.0, 0.0)) < 1e-9, "{s:?}");
        assert!((s.corner_m.unwrap() - 0.2).abs() < 1e-9);
        // At the corner: the carrot runs up the next side.
        let mut g = f.clone();
        g.update(Pose2::new(0.98, 0.0, 0.0), 2, |_| {});
        let s = g.steer(Pose2::new(0.98, 0.0, 0.0), 0.35).unwrap();
        assert!(
            s.corner_m.is_none() && (s.point.x - 1.0).abs() < 1e-9 && s.point.y > 0.3,
            "{s:?}"
        );
        // A gentle bend is not a corner.
        let mut soft = f.waypoints().to_vec();
        for w in &mut soft[4..] {
            w.theta = 0.2;
        }
        let h = Follower::new(soft, FollowParams::default(), 0);
        assert!(h
            .steer(Pose2::new(0.8, 0.0, 0.0), 0.35)
            .unwrap()
            .corner_m
            .is_none());
    }
}
