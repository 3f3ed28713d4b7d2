//! The HL controller in closed loop: a perfect unicycle driven by its commands through simple
//! scenes, and the allocation count of one step.
//!
//! The "scan" is every obstacle point within the laser's ±135° and 30 m (no occlusion), which
//! is a superset of what the real laser returns and so never easier for the controller.

use robot::navigate::avoid::{AvoidOutput, Hl, HlParams, ShelfSide, Twist};
use shared::geometry::{Point2, Pose2};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts allocations per thread, so tests running in parallel do not disturb each other.
struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with the same layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const DT: f64 = 0.025;

fn segment(a: Point2, b: Point2, spacing: f64) -> Vec<Point2> {
    let n = (a.dist(b) / spacing).ceil().max(1.0) as usize;
    (0..=n).map(|i| a.lerp(b, i as f64 / n as f64)).collect()
}

/// The outline of an axis-aligned square box.
fn square(c: Point2, half: f64) -> Vec<Point2> {
    let k = [
        Point2::new(c.x - half, c.y - half),
        Point2::new(c.x + half, c.y - half),
        Point2::new(c.x + half, c.y + half),
        Point2::new(c.x - half, c.y + half),
    ];
    (0..4)
        .flat_map(|i| segment(k[i], k[(i + 1) % 4], 0.025))
        .collect()
}

/// Corridor walls at y = ±half_width from x = -2 to 16.
fn corridor(half_width: f64) -> Vec<Point2> {
    let mut w = segment(
        Point2::new(-2.0, half_width),
        Point2::new(16.0, half_width),
        0.025,
    );
    w.extend(segment(
        Point2::new(-2.0, -half_width),
        Point2::new(16.0, -half_width),
        0.025,
    ));
    w
}

struct Trace {
    poses: Vec<Pose2>,
    outs: Vec<AvoidOutput>,
    /// Smallest distance from the robot centre to any obstacle point over the run.
    min_clearance: f64,
}

/// Drives a unicycle that executes each command exactly for `DT`, checking the command limits
/// at every step.
fn run(
    hl: &mut Hl,
    world: &[Point2],
    start: Pose2,
    mut target: impl FnMut(Pose2) -> Point2,
    side: ShelfSide,
    seconds: f64,
) -> Trace {
    let p = *hl.params();
    let mut pose = start;
    let mut current = Twist::default();
    let mut scan = Vec::with_capacity(world.len());
    let mut trace = Trace {
        poses: vec![pose],
        outs: Vec::new(),
        min_clearance: f64::INFINITY,
    };
    for _ in 0..(seconds / DT).round() as usize {
        let to_robot = pose.inverse();
        scan.clear();
        scan.extend(
            world
                .iter()
                .map(|&q| to_robot.transform_point(q))
                .filter(|q| q.norm() < 30.0 && q.y.atan2(q.x).abs() <= 135f64.to_radians()),
        );
        let t = to_robot.transform_point(target(pose));
        let out = hl.step(&scan, t, current, DT, side);
        let c = out.cmd;
        assert!(
            c.v_mps >= 0.0 && c.v_mps <= p.max_speed_mps + 1e-12,
            "{c:?}"
        );
        assert!(c.w_radps.abs() <= p.max_angular_radps + 1e-12, "{c:?}");
        if !out.stop {
            assert!(
                (c.v_mps - current.v_mps).abs() <= p.max_accel_mps2 * DT + 1e-12,
                "{current:?} -> {c:?}"
            );
        }
        assert!(
            (c.w_radps - current.w_radps).abs() <= p.max_angular_accel_radps2 * DT + 1e-12,
            "{current:?} -> {c:?}"
        );
        let mid = pose.theta + 0.5 * c.w_radps * DT;
        pose = Pose2::new(
            pose.x + c.v_mps * DT * mid.cos(),
            pose.y + c.v_mps * DT * mid.sin(),
            shared::geometry::wrap_angle(pose.theta + c.w_radps * DT),
        );
        current = c;
        let here = pose.position();
        for q in world {
            trace.min_clearance = trace.min_clearance.min(q.dist(here));
        }
        if std::env::var("HL_DEBUG").is_ok() {
            eprintln!("{pose:?} {out:?}");
        }
        trace.poses.push(pose);
        trace.outs.push(out);
    }
    trace
}

/// A point on the line y = 0, `ahead` metres past the robot, stopping at `end_x`.
fn carrot(ahead: f64, end_x: f64) -> impl FnMut(Pose2) -> Point2 {
    move |pose| Point2::new((pose.x + ahead).min(end_x), 0.0)
}

#[test]
fn free_space_heads_straight_at_the_target_at_max_speed() {
    let mut hl = Hl::new(HlParams::default());
    let p = *hl.params();
    let goal = Point2::new(20.0, 0.0);
    let tr = run(
        &mut hl,
        &[],
        Pose2::default(),
        |_| goal,
        ShelfSide::Right,
        3.0,
    );
    let accel_steps = (p.max_speed_mps / (p.max_accel_mps2 * DT)).round() as usize;
    for (k, o) in tr.outs.iter().enumerate() {
        assert_eq!(o.heading_rad, 0.0);
        assert_eq!(o.cmd.w_radps, 0.0);
        let expect = (p.max_accel_mps2 * DT * (k + 1) as f64).min(p.max_speed_mps);
        assert!((o.cmd.v_mps - expect).abs() < 1e-9, "step {k}: {o:?}");
        assert!(!o.blocked && !o.stop);
    }
    assert_eq!(tr.outs[accel_steps + 5].cmd.v_mps, p.max_speed_mps);
    assert!(tr.poses.iter().all(|q| q.y == 0.0 && q.theta == 0.0));

    // An oblique target: every step heads exactly at it, so the path is the straight line.
    let goal = Point2::new(8.0, 3.0);
    let tr = run(
        &mut hl,
        &[],
        Pose2::default(),
        |_| goal,
        ShelfSide::Left,
        8.0,
    );
    let last = tr.poses.last().copied().unwrap_or_default();
    let bearing = (goal - last.position()).y.atan2((goal - last.position()).x);
    assert!((bearing - last.theta).abs() < 1e-3, "{last:?}");
    assert!(tr
        .outs
        .last()
        .is_some_and(|o| (o.cmd.v_mps - p.max_speed_mps).abs() < 1e-12));
}

#[test]
fn target_behind_turns_in_place_first() {
    let mut hl = Hl::new(HlParams::default());
    let goal = Point2::new(-3.0, 0.5);
    let tr = run(
        &mut hl,
        &[],
        Pose2::default(),
        |_| goal,
        ShelfSide::None,
        8.0,
    );
    // Until the target first comes within 90° of the heading, the robot must not translate.
    let mut turning = 0;
    for (o, q) in tr.outs.iter().zip(&tr.poses) {
        let to = goal - q.position();
        let err = shared::geometry::wrap_angle(to.y.atan2(to.x) - q.theta);
        if err.abs() <= 90f64.to_radians() {
            break;
        }
        assert_eq!(o.cmd.v_mps, 0.0, "{q:?}");
        turning += 1;
    }
    assert!(turning > 40, "{turning}");
    assert!(tr.outs[10].cmd.w_radps > 0.0, "turns left, the short way");
    assert!(tr.poses[40].position().norm() < 1e-9);
    assert!(tr.poses.iter().any(|q| q.position().dist(goal) < 0.05));
}

#[test]
fn wall_across_the_path_stops_before_contact() {
    let mut hl = Hl::new(HlParams::default());
    let p = *hl.params();
    let wall = segment(Point2::new(2.0, -10.0), Point2::new(2.0, 10.0), 0.025);
    let goal = Point2::new(6.0, 0.0);
    let tr = run(
        &mut hl,
        &wall,
        Pose2::default(),
        |_| goal,
        ShelfSide::None,
        12.0,
    );
    assert!(tr.min_clearance >= p.robot_radius_m, "{}", tr.min_clearance);
    let last = tr.poses.last().copied().unwrap_or_default();
    let out = tr.outs.last().copied();
    assert!(last.x > 1.4, "approached the wall: {last:?}");
    assert!(last.y.abs() < 1e-6, "no wandering sideways: {last:?}");
    assert!(
        last.theta.abs() < 1e-6,
        "no swinging round at the wall: {last:?}"
    );
    assert!(
        out.is_some_and(|o| o.cmd.v_mps == 0.0 && o.blocked && !o.stop),
        "{out:?}"
    );
}

#[test]
fn starting_inside_the_margin_it_edges_away_and_carries_on() {
    let mut hl = Hl::new(HlParams::default());
    // A wall 0.35 m to the right: inside the 0.4 m inflation, so only headings that open the gap
    // are free.
    let wall = segment(Point2::new(-2.0, -0.35), Point2::new(12.0, -0.35), 0.025);
    let tr = run(
        &mut hl,
        &wall,
        Pose2::default(),
        carrot(2.0, 10.0),
        ShelfSide::Right,
        20.0,
    );
    assert!(tr.min_clearance > 0.35 - 1e-3, "{}", tr.min_clearance);
    let last = tr.poses.last().copied().unwrap_or_default();
    assert!(last.x > 5.0, "{last:?}");
    assert!(last.y > 0.04, "{last:?}");
}

#[test]
fn sudden_obstacle_in_front_stops_at_once() {
    let mut hl = Hl::new(HlParams::default());
    let moving = Twist {
        v_mps: 0.5,
        w_radps: 0.0,
    };
    let left = Point2::new(0.0, 2.0);
    // A person steps in 0.32 m ahead: stop now, but turning in place is still safe.
    let out = hl.step(&[Point2::new(0.32, 0.0)], left, moving, DT, ShelfSide::None);
    assert!(out.stop && out.blocked);
    assert_eq!(out.cmd.v_mps, 0.0);
    assert!(out.cmd.w_radps > 0.0, "{out:?}");
    // Something already inside the footprint: freeze.
    let out = hl.step(&[Point2::new(0.25, 0.0)], left, moving, DT, ShelfSide::None);
    assert!(out.stop);
    assert_eq!(out.cmd, Twist::default());
    // The same point beside the robot, outside the front band, does not stop it.
    let out = hl.step(
        &[Point2::new(0.0, 0.34)],
        Point2::new(3.0, 0.0),
        moving,
        DT,
        ShelfSide::None,
    );
    assert!(!out.stop && out.cmd.v_mps > 0.0, "{out:?}");
}

#[test]
fn passes_an_obstacle_in_a_corridor_and_returns_to_the_line() {
    let mut hl = Hl::new(HlParams::default());
    let p = *hl.params();
    let mut world = corridor(1.25);
    world.extend(square(Point2::new(4.0, 0.0), 0.15));
    let tr = run(
        &mut hl,
        &world,
        Pose2::default(),
        carrot(2.0, 12.0),
        ShelfSide::None,
        30.0,
    );
    assert!(tr.min_clearance >= p.robot_radius_m, "{}", tr.min_clearance);
    let max_dev = tr.poses.iter().map(|q| q.y.abs()).fold(0.0, f64::max);
    assert!(max_dev > 0.5, "went around the box: {max_dev}");
    let past = tr.poses.iter().find(|q| q.x > 9.0);
    assert!(past.is_some_and(|q| q.y.abs() < 0.05), "{past:?}");
    // The controller does not slow down for its target (arrival is the caller's business), so
    // only check that the end point is reached.
    let end = Point2::new(12.0, 0.0);
    assert!(tr.poses.iter().any(|q| q.position().dist(end) < 0.05));
}

#[test]
fn shelf_bias_picks_the_requested_side_of_a_symmetric_obstacle() {
    let mut world = corridor(1.6);
    world.extend(square(Point2::new(3.0, 0.0), 0.2));
    for (side, sign) in [(ShelfSide::Right, -1.0), (ShelfSide::Left, 1.0)] {
        let mut hl = Hl::new(HlParams::default());
        let tr = run(
            &mut hl,
            &world,
            Pose2::default(),
            carrot(2.0, 8.0),
            side,
            20.0,
        );
        let toward = tr.poses.iter().map(|q| sign * q.y).fold(f64::MIN, f64::max);
        let away = tr
            .poses
            .iter()
            .map(|q| -sign * q.y)
            .fold(f64::MIN, f64::max);
        assert!(
            toward > 0.4,
            "{side:?}: deviation toward the shelf {toward}"
        );
        assert!(
            away < 0.05,
            "{side:?}: deviation away from the shelf {away}"
        );
        assert!(tr.poses.last().is_some_and(|q| q.x > 7.5));
    }
}

#[test]
fn shelf_bias_yields_when_the_shelf_side_has_no_room() {
    let p = HlParams::default();
    // The photographed shelf 0.6 m to the right, a box just right of the path: too narrow on
    // the shelf side, so the robot must pass on the left even though it prefers the right.
    let mut world = segment(Point2::new(-2.0, -0.6), Point2::new(12.0, -0.6), 0.025);
    world.extend(segment(
        Point2::new(-2.0, 2.0),
        Point2::new(12.0, 2.0),
        0.025,
    ));
    world.extend(square(Point2::new(3.0, -0.1), 0.2));
    let mut hl = Hl::new(p);
    let tr = run(
        &mut hl,
        &world,
        Pose2::default(),
        carrot(2.0, 8.0),
        ShelfSide::Right,
        25.0,
    );
    assert!(tr.min_clearance >= p.robot_radius_m, "{}", tr.min_clearance);
    let left = tr.poses.iter().map(|q| q.y).fold(f64::MIN, f64::max);
    assert!(left > 0.4, "{left}");
    assert!(tr.poses.iter().any(|q| q.x > 7.0));
}

#[test]
fn acceleration_limits_hold_when_the_target_jumps_behind() {
    let mut hl = Hl::new(HlParams::default());
    let p = *hl.params();
    let moving = Twist {
        v_mps: 0.5,
        w_radps: -0.4,
    };
    let out = hl.step(&[], Point2::new(-2.0, 0.3), moving, DT, ShelfSide::None);
    assert!(
        (out.cmd.v_mps - (0.5 - p.max_accel_mps2 * DT)).abs() < 1e-12,
        "{out:?}"
    );
    assert!(
        (out.cmd.w_radps - (-0.4 + p.max_angular_accel_radps2 * DT)).abs() < 1e-12,
        "{out:?}"
    );
    // With no time elapsed nothing can change.
    let out = hl.step(&[], Point2::new(-2.0, 0.3), moving, 0.0, ShelfSide::None);
    assert_eq!(out.cmd, moving);
}

#[test]
fn shelf_bias_has_no_effect_in_free_space() {
    let world = corridor(1.6);
    let goal = |_| Point2::new(9.0, 0.4);
    let runs: Vec<Vec<Pose2>> = [ShelfSide::None, ShelfSide::Left, ShelfSide::Right]
        .into_iter()
        .map(|side| {
            let mut hl = Hl::new(HlParams::default());
            run(&mut hl, &world, Pose2::default(), goal, side, 10.0).poses
        })
        .collect();
    assert_eq!(runs[0], runs[1]);
    assert_eq!(runs[0], runs[2]);
    assert!(runs[0].last().is_some_and(|q| q.x > 4.0));
}

#[test]
fn deterministic_across_instances_and_reuse() {
    let mut world = corridor(1.25);
    world.extend(square(Point2::new(3.0, 0.3), 0.2));
    let mut a = Hl::new(HlParams::default());
    let first = run(
        &mut a,
        &world,
        Pose2::default(),
        carrot(2.0, 8.0),
        ShelfSide::Right,
        6.0,
    );
    let again = run(
        &mut a,
        &world,
        Pose2::default(),
        carrot(2.0, 8.0),
        ShelfSide::Right,
        6.0,
    );
    let mut b = Hl::new(HlParams::default());
    let fresh = run(
        &mut b,
        &world,
        Pose2::default(),
        carrot(2.0, 8.0),
        ShelfSide::Right,
        6.0,
    );
    assert_eq!(first.outs, again.outs);
    assert_eq!(first.outs, fresh.outs);
    assert!(
        first.poses.iter().any(|q| q.y < -0.2),
        "the box deflects the path"
    );
}

#[test]
fn step_allocates_nothing() {
    // A full UTM-30LX-sized scan: 1081 points over 270°, an aisle with a person ahead.
    let scan: Vec<Point2> = (0..1081)
        .map(|i| {
            let a = (-135.0 + 0.25 * i as f64).to_radians();
            let (s, c) = a.sin_cos();
            let wall = if s > 0.0 {
                0.9 / s
            } else if s < 0.0 {
                -0.6 / s
            } else {
                30.0
            };
            let r = if a.abs() < 0.1 {
                wall.min(2.0)
            } else {
                wall.min(30.0)
            };
            Point2::new(r * c, r * s)
        })
        .collect();
    let mut hl = Hl::new(HlParams::default());
    let before = ALLOCS.with(|c| c.get());
    let out = hl.step(
        &scan,
        Point2::new(3.0, 0.0),
        Twist {
            v_mps: 0.4,
            w_radps: 0.0,
        },
        DT,
        ShelfSide::Right,
    );
    let after = ALLOCS.with(|c| c.get());
    assert_eq!(after - before, 0);
    // A scan larger than anything the laser sends is handled in place too.
    let big: Vec<Point2> = scan.iter().cycle().take(10_000).copied().collect();
    let before = ALLOCS.with(|c| c.get());
    hl.step(
        &big,
        Point2::new(3.0, 0.0),
        Twist::default(),
        DT,
        ShelfSide::Left,
    );
    let after = ALLOCS.with(|c| c.get());
    assert_eq!(after - before, 0);
    let probe = std::hint::black_box(vec![0u8; 16]);
    assert!(
        ALLOCS.with(|c| c.get()) > after,
        "the counter sees allocations"
    );
    drop(probe);
    assert!(out.free_m < 2.0, "the person ahead is seen: {out:?}");
}
