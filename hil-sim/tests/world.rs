//! The simulated store on a real planned tour: body dynamics, boxes, the laser's scene,
//! clearance and collision bookkeeping, determinism, and trajectory.png.

use hil_sim::render::{
    render_trajectory, TrajectoryDrawing, BOX, COLLISION, ESTIMATE, PEOPLE, TOUR, TRUTH,
};
use hil_sim::world::body::{Body, SlipParams, TrueWheels, NOMINAL};
use hil_sim::world::boxes::BoxParams;
use hil_sim::world::lidar::LidarScene;
use hil_sim::world::scene::Scene;
use hil_sim::world::store::{Obstacle, World, WorldParams};
use robot::plan::clearance::Clearance;
use robot::plan::planner::{Maps, PlanParams, Planner};
use robot::synth::{generate, SynthParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::raycast::{cast, cast_to_surface, occupied};
use shared::tour::{SegmentMode, Tour};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// The default synthetic drugstore and its line-mode tour, planned for the simulator's 0.30 m
/// footprint; built once for all tests.
fn store() -> &'static (Arc<OccupancyGrid>, Tour) {
    static STORE: OnceLock<(Arc<OccupancyGrid>, Tour)> = OnceLock::new();
    STORE.get_or_init(|| {
        let synth = generate(&SynthParams::default()).unwrap();
        let mut params = PlanParams::default();
        params.segments.robot_radius_m = 0.30;
        params.costs.robot_radius_m = 0.30;
        params.solver.time_limit = Duration::from_secs(2);
        let maps = Maps::new(synth.grid.clone(), &params);
        let planner = Planner::new(&maps, "store.yaml", params).unwrap();
        let dock = planner
            .dock(&planner.segments(SegmentMode::Line).segments)
            .unwrap();
        let plan = planner.plan_mode(SegmentMode::Line, dock.pose).unwrap();
        (Arc::new(synth.grid), plan.tour)
    })
}

fn route(tour: &Tour) -> Vec<Point2> {
    tour.waypoints
        .iter()
        .map(|w| Point2::new(w.x, w.y))
        .collect()
}

/// Distance from `p` to the polyline.
fn distance_to_route(route: &[Point2], p: Point2) -> f64 {
    route
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let len2 = d.dot(d);
            let t = if len2 > 0.0 {
                ((p - w[0]).dot(d) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            w[0].lerp(w[1], t).dist(p)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Wheel speed in pulses per second for a rim speed, as the robot's nominal geometry sees it.
fn pps(mps: f64) -> f64 {
    NOMINAL.pulses_per_second(mps)
}

/// The UTM-30LX's 1081 beam angles (SCIP steps 0..=1080, front at 540, 1440 steps a turn).
fn beam_angles() -> Vec<f64> {
    (0..=1080)
        .map(|k| (f64::from(k) - 540.0) * TAU / 1440.0)
        .collect()
}

fn no_boxes() -> WorldParams {
    WorldParams {
        boxes: BoxParams {
            count: 0,
            ..BoxParams::default()
        },
        ..WorldParams::default()
    }
}

#[test]
fn straight_drive_covers_the_distance_less_slip_and_curves_right() {
    let wheels = TrueWheels::default();
    let mut body = Body::new(Pose2::default(), wheels, SlipParams::default(), 7).unwrap();
    let dt = 0.01;
    let mut rim_distance = 0.0;
    // Ramp to 0.5 m/s over a second (the motor fake limits acceleration), cruise 19 s.
    for k in 0..2000 {
        let v = 0.5 * (f64::from(k + 1) / 100.0).min(1.0);
        let rim = wheels.rim_speeds([pps(v); 2]);
        rim_distance += 0.5 * (rim[0] + rim[1]) * dt;
        body.step(dt, [pps(v); 2]).unwrap();
    }
    let d = body.distance_m();
    let ratio = d / rim_distance;
    // Ground = rim × (1 − s), s between 0.5 % and 1 % plus a little for the ramp.
    assert!(ratio > 0.985 && ratio < 0.995, "slip ratio {ratio}");
    // The left wheel is 0.5 % larger than the right: the robot veers right by
    // 0.005 · distance / base (less a little for slip).
    let p = body.pose();
    let expected = -(wheels.radius_left_m - wheels.radius_right_m) / NOMINAL.wheel_radius_m * d
        / wheels.wheel_base_m;
    assert!(
        p.theta < 0.0 && (p.theta - expected).abs() < 0.25 * expected.abs(),
        "{p:?} vs {expected}"
    );
    assert!(p.y < -0.1, "drifted right: {p:?}");
    assert!(
        (p.position().norm() - d).abs() < 0.01,
        "nearly straight: {p:?}, {d}"
    );
}

#[test]
fn turning_in_place() {
    let wheels = TrueWheels::default();
    let start = Pose2::new(2.0, 3.0, 0.5);
    let mut body = Body::new(start, wheels, SlipParams::default(), 3).unwrap();
    let dt = 0.01;
    let mut rim_turn = 0.0;
    let mut k = 0;
    // A quarter turn by the rims' measure, counter-clockwise at 0.3 m/s rim speed.
    while rim_turn < FRAC_PI_2 {
        let v = 0.3 * (f64::from(k + 1) / 50.0).min(1.0);
        let cmd = [-pps(v), pps(v)];
        let rim = wheels.rim_speeds(cmd);
        rim_turn += (rim[1] - rim[0]) / wheels.wheel_base_m * dt;
        body.step(dt, cmd).unwrap();
        k += 1;
    }
    let p = body.pose();
    let turned = p.theta - start.theta;
    let ratio = turned / rim_turn;
    // Turning slip on top of the floor's: more lost than driving straight, still a few %.
    assert!(ratio > 0.97 && ratio < 0.995, "{ratio}");
    // The radius mismatch moves the centre only along a tiny circle.
    assert!(p.position().dist(start.position()) < 0.005, "{p:?}");
}

#[test]
fn scene_matches_raycast_on_the_bare_map() {
    let (grid, tour) = store();
    let mut world = World::new(Arc::clone(grid), tour, tour.dock, no_boxes()).unwrap();
    // A few poses along a curvy drive away from the dock.
    for _ in 0..3 {
        for _ in 0..100 {
            world.step(0.01, [pps(0.3), pps(0.35)]).unwrap();
        }
        let scene = world.scene();
        let laser = world.laser_pose();
        assert_eq!(scene.laser_pose(), laser);
        for a in beam_angles() {
            let want = cast_to_surface(grid, laser.position(), laser.theta + a, 30.0, occupied);
            let got = scene.range(a);
            match (got, want) {
                (Some(g), Some(w)) => assert!((g - w).abs() < 1e-9, "beam {a}: {g} vs {w}"),
                _ => assert_eq!(got, want, "beam {a}"),
            }
        }
    }
    // The laser sits 0.2 m ahead of the base.
    let (r, l) = (world.robot_pose(), world.laser_pose());
    assert!((l.position().dist(r.position()) - 0.2).abs() < 1e-12 && l.theta == r.theta);
}

#[test]
fn scene_sees_boxes_and_people_where_they_are() {
    let (grid, tour) = store();
    let world = World::new(Arc::clone(grid), tour, tour.dock, WorldParams::default()).unwrap();
    let b = world.boxes()[0];
    // A spot 1.5 m from the box with a clear view of it.
    let (from, to_box) = (0..16)
        .map(|k| f64::from(k) * TAU / 16.0)
        .map(|a| (b.center + Point2::new(a.cos(), a.sin()) * 1.5, a + PI))
        .find(|&(p, a)| {
            let free = grid.get(grid.world_to_cell(p).0, grid.world_to_cell(p).1) == Cell::Free;
            free && cast(grid, p, a, 30.0, occupied).is_none_or(|d| d > 1.6)
        })
        .unwrap();
    let laser = Pose2::new(from.x, from.y, to_box - 0.3);
    let boxes: Arc<[_]> = world.boxes().into();
    let walls = world.walls();
    let bare = LidarScene::new(Arc::clone(walls), laser, Arc::from([]), Vec::new());
    let with_box = LidarScene::new(Arc::clone(walls), laser, Arc::clone(&boxes), Vec::new());
    let hit = with_box.range(0.3).unwrap();
    let at = from + Point2::new(to_box.cos(), to_box.sin()) * hit;
    assert!(b.distance(at).0.abs() < 1e-9, "on the box outline: {at:?}");
    assert!(hit > 1.5 - 0.29 && hit < 1.5 - 0.124, "{hit}");
    assert!(bare.range(0.3).is_none_or(|d| d > hit + 0.1));
    // A person 1.2 m to the laser's left: seen at 1.2 − 0.25, and hiding the box nowhere else.
    let left = laser.theta + FRAC_PI_2;
    let person = hil_sim::world::lidar::Circle {
        center: from + Point2::new(left.cos(), left.sin()) * 1.2,
        radius: 0.25,
    };
    let with_both = LidarScene::new(Arc::clone(walls), laser, boxes, vec![person]);
    let seen = with_both.range(FRAC_PI_2).unwrap();
    assert!((seen - 0.95).abs() < 1e-9, "{seen}");
    assert_eq!(with_both.range(0.3), Some(hit));
    // What the laser fake holds.
    let boxed: Box<dyn Scene> = Box::new(with_both.clone());
    assert_eq!(boxed.range(FRAC_PI_2), Some(seen));
    let mut differs = 0;
    for a in beam_angles() {
        let (x, y) = (with_both.range(a), bare.range(a));
        if x != y {
            differs += 1;
            assert!(
                x.unwrap() < y.unwrap_or(f64::INFINITY),
                "objects only shorten beams"
            );
        }
    }
    // The person (0.25 m at 1.2 m) spans about 24°, the box some 12°: tens of beams.
    assert!(differs > 60 && differs < 250, "{differs}");
}

#[test]
fn boxes_lie_on_the_route_on_free_floor_and_leave_a_way_past() {
    let (grid, tour) = store();
    let params = WorldParams {
        seed: 11,
        boxes: BoxParams {
            count: 6,
            ..BoxParams::default()
        },
        ..WorldParams::default()
    };
    let world = World::new(Arc::clone(grid), tour, tour.dock, params).unwrap();
    let boxes = world.boxes();
    assert_eq!((boxes.len(), world.boxes_requested()), (6, 6));
    let route = route(tour);
    // The map with the boxes drawn in, for the planner's clearance field.
    let mut with_boxes = (**grid).clone();
    for b in boxes {
        assert!(
            distance_to_route(&route, b.center) < 1e-9,
            "{b:?} on the route"
        );
        assert!(b.size.iter().all(|s| (0.25..=0.40).contains(s)), "{b:?}");
        assert!(b.center.dist(tour.dock.position()) >= 2.0);
        for c in b.corners().iter().chain([&b.center]) {
            let (cx, cy) = grid.world_to_cell(*c);
            assert_eq!(grid.get(cx, cy), Cell::Free, "{b:?} clear of walls");
        }
        for cy in 0..grid.height() as i64 {
            for cx in 0..grid.width() as i64 {
                if b.distance(grid.cell_center(cx, cy)).0 <= 0.0 {
                    with_boxes.set(cx, cy, Cell::Occupied);
                }
            }
        }
    }
    for (i, a) in boxes.iter().enumerate() {
        for b in &boxes[i + 1..] {
            assert!(a.center.dist(b.center) >= 2.0);
        }
    }
    // Way past: cells where the robot plus margin fits (less one cell for the field's
    // cell-centre rounding) connect a route point 1.5 m before each box to one 1.5 m after it,
    // within 2.5 m of the box.
    let clear = Clearance::new(&with_boxes);
    for b in boxes {
        let (before, after) = around(&route, b.center, 1.5);
        let reach = |p: Point2| clear.at(&with_boxes, p) >= 0.35;
        assert!(reach(before) && reach(after), "{b:?}: route ends clear");
        let start = with_boxes.world_to_cell(before);
        let goal = with_boxes.world_to_cell(after);
        let mut seen = std::collections::HashSet::from([start]);
        let mut queue = std::collections::VecDeque::from([start]);
        let mut found = false;
        while let Some((x, y)) = queue.pop_front() {
            if (x, y) == goal {
                found = true;
                break;
            }
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let n = (x + dx, y + dy);
                let p = with_boxes.cell_center(n.0, n.1);
                if p.dist(b.center) < 2.5 && clear.at_cell(n.0, n.1) >= 0.35 && seen.insert(n) {
                    queue.push_back(n);
                }
            }
        }
        assert!(found, "{b:?}: no way past");
    }
}

/// The route points `d` metres before and after the route point nearest to `p`.
fn around(route: &[Point2], p: Point2, d: f64) -> (Point2, Point2) {
    let mut s = Vec::with_capacity(route.len());
    let mut acc = 0.0;
    for (k, q) in route.iter().enumerate() {
        if k > 0 {
            acc += route[k - 1].dist(*q);
        }
        s.push(acc);
    }
    let at = |target: f64| {
        let k = s.partition_point(|v| *v < target).clamp(1, route.len() - 1);
        let (a, b) = (route[k - 1], route[k]);
        let len = s[k] - s[k - 1];
        a.lerp(
            b,
            if len > 0.0 {
                ((target - s[k - 1]) / len).clamp(0.0, 1.0)
            } else {
                0.0
            },
        )
    };
    let here = (1..route.len())
        .map(|k| {
            let (a, b) = (route[k - 1], route[k]);
            let d2 = b - a;
            let t = if d2.dot(d2) > 0.0 {
                ((p - a).dot(d2) / d2.dot(d2)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a.lerp(b, t).dist(p), s[k - 1] + t * (s[k] - s[k - 1]))
        })
        .fold((f64::INFINITY, 0.0), |x, y| if y.0 < x.0 { y } else { x })
        .1;
    (at(here - d), at(here + d))
}

#[test]
fn asking_for_more_boxes_than_fit_places_what_fits() {
    let (grid, tour) = store();
    let params = WorldParams {
        boxes: BoxParams {
            count: 1000,
            ..BoxParams::default()
        },
        ..WorldParams::default()
    };
    let world = World::new(Arc::clone(grid), tour, tour.dock, params).unwrap();
    let placed = world.boxes().len();
    // 2 m apart along a ~260 m route: fewer than 1000, but dozens.
    assert!(placed > 20 && placed < 200, "{placed}");
    assert_eq!(world.boxes_requested(), 1000);
    println!(
        "{placed} of 1000 boxes fit on the {:.0} m route",
        tour.total_length_m
    );
}

/// A route waypoint with a wall 0.9–2 m away straight ahead and room on the other three sides,
/// facing that wall, and the distance of the wall's surface (the middle of its cells).
fn facing_a_wall(grid: &OccupancyGrid, tour: &Tour) -> (Pose2, f64) {
    let dirs = [0.0, FRAC_PI_2, PI, -FRAC_PI_2];
    tour.waypoints
        .iter()
        .find_map(|w| {
            let p = Point2::new(w.x, w.y);
            let d: Vec<f64> = dirs
                .iter()
                .map(|&a| cast_to_surface(grid, p, a, 30.0, occupied).unwrap_or(30.0))
                .collect();
            (0..4).find_map(|k| {
                let ok = (0.9..2.0).contains(&d[k])
                    && d[(k + 1) % 4] > 0.9
                    && d[(k + 3) % 4] > 0.9
                    && d[(k + 2) % 4] > 1.5;
                ok.then_some((Pose2::new(p.x, p.y, dirs[k]), d[k]))
            })
        })
        .unwrap()
}

#[test]
fn driving_into_a_wall_is_one_collision_and_stops_the_robot() {
    let (grid, tour) = store();
    let (start, wall) = facing_a_wall(grid, tour);
    let mut world = World::new(Arc::clone(grid), tour, start, no_boxes()).unwrap();
    // Nearest wall straight ahead: the clearance is the gap to it (or less, to another wall).
    assert!(world.clearance_m() <= wall - 0.30 + 1e-9 && world.clearance_m() > 0.0);
    assert_eq!(world.nearest_obstacle(), Some(Obstacle::Map));
    let dt = 0.01;
    let secs = (wall - 0.30 + 0.5) / 0.3;
    for _ in 0..(secs / dt) as usize {
        world.step(dt, [pps(0.3); 2]).unwrap();
    }
    assert_eq!(world.collisions(), 1);
    assert!(
        world.min_clearance_m() <= 0.0 && world.min_clearance_m() > -1e-4,
        "{}",
        world.min_clearance_m()
    );
    assert_eq!(world.contact(), Some(Obstacle::Map));
    let hit = *world.last_collision().unwrap();
    assert_eq!(hit.with, Obstacle::Map);
    // Stopped at the wall: moved the gap, not the half metre beyond it.
    let moved = world.robot_pose().position().dist(start.position());
    assert!((moved - (wall - 0.30)).abs() < 0.02, "{moved} vs {wall}");
    assert!((hit.point.dist(hit.robot.position()) - 0.30).abs() < 1e-3);
    // Pushing on neither moves it nor counts again; the wheels still turn (the encoders run)
    // and the one wheel's larger radius turns it a little on the spot.
    let pose = world.robot_pose();
    for _ in 0..100 {
        world.step(dt, [pps(0.3); 2]).unwrap();
    }
    let after = world.robot_pose();
    assert_eq!(after.position(), pose.position());
    assert!(
        (after.theta - pose.theta).abs() < 0.01,
        "{after:?} vs {pose:?}"
    );
    assert_eq!(world.collisions(), 1);
    // Back off and drive in again: a second collision.
    for _ in 0..100 {
        world.step(dt, [pps(-0.3); 2]).unwrap();
    }
    assert!(
        world.clearance_m() > 0.2 && world.contact().is_none(),
        "{} {:?} {:?} {start:?} {wall}",
        world.clearance_m(),
        world.robot_pose(),
        world.nearest_obstacle()
    );
    for _ in 0..200 {
        world.step(dt, [pps(0.3); 2]).unwrap();
    }
    assert_eq!(world.collisions(), 2);
    assert!(world.body().distance_m() < 2.0 * (wall - 0.30) + 0.7);
}

#[test]
fn a_person_walking_into_a_standing_robot_is_no_collision() {
    let (grid, tour) = store();
    let (start, wall) = facing_a_wall(grid, tour);
    // Face away from the wall, with room ahead.
    let start = Pose2::new(start.x, start.y, start.theta + PI);
    let mut world = World::new(Arc::clone(grid), tour, start, no_boxes()).unwrap();
    let ahead = Point2::new(start.theta.cos(), start.theta.sin());
    let at = |d: f64| start.position() + ahead * d;
    // Someone walks up and bumps into the standing robot.
    for k in 0..=20 {
        world.set_people(&[(at(1.5 - 0.05 * f64::from(k)), 0.25)]);
        world.step(0.01, [0.0; 2]).unwrap();
    }
    assert!(world.clearance_m() < 0.0, "{}", world.clearance_m());
    assert_eq!(world.contact(), Some(Obstacle::Person(0)));
    assert_eq!(world.collisions(), 0);
    assert!(world.min_clearance_m() < 0.0);
    // The robot backs away (towards the wall, `wall` behind it) and nothing counts.
    for _ in 0..50 {
        world.step(0.01, [pps(-0.2); 2]).unwrap();
    }
    assert!(world.contact().is_none() && world.clearance_m() > 0.0);
    assert_eq!(world.collisions(), 0);
    assert!(wall > 0.6);
    // Driving into someone standing is a collision, with that person.
    world.set_people(&[(at(1.0), 0.25)]);
    for _ in 0..400 {
        world.step(0.01, [pps(0.3); 2]).unwrap();
    }
    assert_eq!(world.collisions(), 1);
    assert_eq!(world.last_collision().unwrap().with, Obstacle::Person(0));
    // Someone stepping into the side of a driving robot: a collision too.
    let mut world = World::new(Arc::clone(grid), tour, start, no_boxes()).unwrap();
    world.step(0.01, [pps(0.3); 2]).unwrap();
    let side = world
        .robot_pose()
        .compose(Pose2::new(0.0, 0.5, 0.0))
        .position();
    world.set_people(&[(side, 0.25)]);
    assert_eq!(world.collisions(), 1);
    assert_eq!(world.contact(), Some(Obstacle::Person(0)));
}

#[test]
fn same_seed_same_world() {
    let (grid, tour) = store();
    let run = |seed: u64| {
        let params = WorldParams {
            seed,
            ..WorldParams::default()
        };
        let mut w = World::new(Arc::clone(grid), tour, tour.dock, params).unwrap();
        let mut poses = Vec::new();
        for k in 0..500 {
            let turn = (f64::from(k) * 0.02).sin() * 0.1;
            w.step(0.01, [pps(0.3 - turn), pps(0.3 + turn)]).unwrap();
            poses.push(w.robot_pose());
        }
        (w.boxes().to_vec(), poses)
    };
    let (a, b, c) = (run(5), run(5), run(6));
    assert_eq!(a, b);
    assert_ne!(a.0, c.0, "another seed, other boxes");
    assert_ne!(a.1.last(), c.1.last(), "another seed, other slip");
}

#[test]
fn trajectory_png_has_every_layer() {
    let (grid, tour) = store();
    let mut world = World::new(Arc::clone(grid), tour, tour.dock, WorldParams::default()).unwrap();
    let mut truth = Vec::new();
    let mut estimate = Vec::new();
    for k in 0..600 {
        let turn = (f64::from(k) * 0.01).sin() * 0.1;
        world
            .step(0.01, [pps(0.4 - turn), pps(0.4 + turn)])
            .unwrap();
        let p = world.robot_pose();
        truth.push(p);
        estimate.push(Pose2::new(
            p.x + 0.002 * f64::from(k) * 0.01,
            p.y + 0.3,
            p.theta,
        ));
    }
    let track: Vec<Point2> = (0..50)
        .map(|k| Point2::new(10.0 + 0.1 * f64::from(k), 10.0))
        .collect();
    let img = render_trajectory(&TrajectoryDrawing {
        grid,
        tour,
        truth: &truth,
        estimate: &estimate,
        people_tracks: &[track],
        boxes: world.boxes(),
        collisions: &[Point2::new(5.0, 5.0)],
    });
    let k = img.width() / grid.width() as u32;
    assert!(
        k >= 1
            && img.width() == k * grid.width() as u32
            && img.height() == k * grid.height() as u32
    );
    let count = |c| img.pixels().filter(|p| **p == c).count();
    for (name, colour, at_least) in [
        ("tour", TOUR, 500),
        ("truth", TRUTH, 100),
        ("estimate", ESTIMATE, 100),
        ("people", PEOPLE, 20),
        ("boxes", BOX, 10),
        ("collision", COLLISION, 20),
    ] {
        assert!(
            count(colour) >= at_least,
            "{name}: {} pixels",
            count(colour)
        );
    }
    // Map: free white and walls dark grey remain.
    assert!(count(image::Rgb([255, 255, 255])) > img.pixels().len() / 4);
    assert!(count(image::Rgb([60, 60, 60])) > 1000);
}

#[test]
fn a_full_scan_is_cheap() {
    let (grid, tour) = store();
    let world = World::new(Arc::clone(grid), tour, tour.dock, WorldParams::default()).unwrap();
    let boxes: Arc<[_]> = world.boxes().into();
    let angles = beam_angles();
    let people: Vec<_> = (0..5)
        .map(|k| hil_sim::world::lidar::Circle {
            center: Point2::new(5.0 + 4.0 * f64::from(k), 9.0),
            radius: 0.25,
        })
        .collect();
    // Laser poses along the route, facing along it.
    let poses: Vec<Pose2> = tour
        .waypoints
        .iter()
        .step_by(9)
        .map(|w| Pose2::new(w.x, w.y, w.theta))
        .collect();
    let t = Instant::now();
    let cpu = thread_cpu_ns();
    let mut returns = 0usize;
    for &p in &poses {
        let scene = LidarScene::new(
            Arc::clone(world.walls()),
            p,
            Arc::clone(&boxes),
            people.clone(),
        );
        returns += angles.iter().filter(|&&a| scene.range(a).is_some()).count();
    }
    let per_scan = t.elapsed().as_secs_f64() / poses.len() as f64;
    let cpu_per_scan = cpu
        .zip(thread_cpu_ns())
        .map(|(a, b)| (b - a) as f64 * 1e-9 / poses.len() as f64);
    println!(
        "full 1081-beam scan: {:.3} ms wall, {} ms on the CPU, on average over {} poses \
         ({} x {} map, {} boxes, {} people)",
        per_scan * 1e3,
        cpu_per_scan.map_or("?".into(), |c| format!("{:.3}", c * 1e3)),
        poses.len(),
        grid.width(),
        grid.height(),
        boxes.len(),
        people.len()
    );
    // Inside a closed store nearly every beam returns.
    assert!(returns as f64 > 0.95 * (poses.len() * angles.len()) as f64);
    // The target is 1 ms; the bound leaves room for a machine busy with other builds.
    assert!(per_scan < 0.010, "{per_scan} s per scan");
}

/// This thread's time on the CPU (Linux schedstat), so a machine busy with other builds does
/// not inflate the figure.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

#[test]
fn a_robot_pressed_against_a_wall_can_still_turn_on_the_spot() {
    let (grid, tour) = store();
    let (start, wall) = facing_a_wall(grid, tour);
    let mut world = World::new(Arc::clone(grid), tour, start, no_boxes()).unwrap();
    let dt = 0.01;
    for _ in 0..((wall - 0.30 + 0.5) / 0.3 / dt) as usize {
        world.step(dt, [pps(0.3); 2]).unwrap();
    }
    assert_eq!(world.collisions(), 1);
    let pressed = world.robot_pose();
    // A turn with a trace of forward speed in it, as a controller's turn on the spot has: it
    // turns, and goes no deeper into the wall.
    for _ in 0..50 {
        world.step(dt, [pps(-0.2), pps(0.21)]).unwrap();
    }
    let turned = world.robot_pose();
    assert!(
        shared::geometry::wrap_angle(turned.theta - pressed.theta) > 0.3,
        "{turned:?} vs {pressed:?}"
    );
    assert!(world.clearance_m() >= -1e-6, "{}", world.clearance_m());
    assert_eq!(world.collisions(), 1);
}
