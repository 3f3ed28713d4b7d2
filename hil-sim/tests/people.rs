//! The simulated shoppers: never in a shelf, in each other or in a stationary robot; walking at
//! shoppers' speeds, pausing and reaching goals; giving way so the robot is never held up for
//! good; and the same seed giving the same tracks.
//! `cargo test -p hil-sim --test people -- --nocapture` prints the figures.

use hil_sim::world::people::{Crowd, CrowdError, CrowdParams, Person};
use robot::plan::clearance::Clearance;
use robot::synth::{generate, SynthParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use std::path::PathBuf;
use std::time::Instant;

fn store28() -> OccupancyGrid {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/maps/vrai_store28/map.yaml");
    shared::map_io::load_ros_map(&p)
        .expect("store28 loads")
        .grid
}

/// Sets the cells whose centres lie in the rectangle free.
fn carve(g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64) {
    for cy in 0..g.height() as i64 {
        for cx in 0..g.width() as i64 {
            let c = g.cell_center(cx, cy);
            if c.x > x0 && c.x < x1 && c.y > y0 && c.y < y1 {
                g.set(cx, cy, Cell::Free);
            }
        }
    }
}

/// Two 6 m × 6 m rooms joined by a corridor along y = 4 m from x = 7 m to 7 m + `length`.
fn two_rooms(length: f64, width: f64) -> OccupancyGrid {
    let w = ((14.0 + length) / 0.05).round() as usize;
    let mut g = OccupancyGrid::new(w, 160, 0.05, Pose2::default(), Cell::Occupied);
    carve(&mut g, 1.0, 1.0, 7.0, 7.0);
    carve(&mut g, 7.0 + length, 1.0, 13.0 + length, 7.0);
    carve(
        &mut g,
        6.5,
        4.0 - width / 2.0,
        7.5 + length,
        4.0 + width / 2.0,
    );
    g
}

/// The robot's disc as a test drives it.
#[derive(Clone, Copy)]
struct RobotDisc {
    position: Point2,
    radius: f64,
    velocity: Point2,
}

fn gap(p: &Person, r: &RobotDisc) -> f64 {
    p.position.dist(r.position) - p.radius_m - r.radius
}

/// Steps the crowd at `hz` for `seconds`, driving the robot with `drive` (called before each
/// step with the time and the people), and checks at every step that nobody is in a shelf or
/// overlaps another person, and that nobody is closer than the gap to a robot that is standing
/// still. Returns every person's track.
fn run(
    map: &OccupancyGrid,
    crowd: &mut Crowd,
    params: &CrowdParams,
    hz: f64,
    seconds: f64,
    robot: &mut RobotDisc,
    mut drive: impl FnMut(f64, &[Person], &mut RobotDisc),
) -> Vec<Vec<Person>> {
    let clearance = Clearance::new(map);
    let dt = 1.0 / hz;
    let steps = (seconds * hz).round() as usize;
    let mut tracks = vec![Vec::with_capacity(steps); crowd.people().len()];
    for k in 0..steps {
        drive(k as f64 * dt, crowd.people(), robot);
        let stopped = robot.velocity == Point2::default();
        crowd.step(dt, robot.position, robot.radius, robot.velocity);
        robot.position = robot.position + robot.velocity * dt;
        let people = crowd.people();
        for (i, p) in people.iter().enumerate() {
            let c = clearance.at(map, p.position);
            assert!(
                c >= p.radius_m + params.wall_margin_m,
                "t = {:.2} s: person {i} at {:?} has clearance {c:.3} m",
                k as f64 * dt,
                p.position
            );
            for (j, o) in people.iter().enumerate().skip(i + 1) {
                let d = p.position.dist(o.position);
                assert!(
                    d >= p.radius_m + o.radius_m - 1e-9,
                    "t = {:.2} s: people {i} and {j} overlap ({d:.3} m apart)",
                    k as f64 * dt
                );
            }
            if stopped {
                assert!(
                    gap(p, robot) >= params.robot_gap_m - 1e-9,
                    "t = {:.2} s: person {i} is {:.3} m from the stopped robot",
                    k as f64 * dt,
                    gap(p, robot)
                );
            }
            tracks[i].push(*p);
        }
    }
    tracks
}

fn distance_walked(track: &[Person]) -> f64 {
    track
        .windows(2)
        .map(|w| w[0].position.dist(w[1].position))
        .sum()
}

/// Spans of standing exactly still for at least `min_s`.
fn stops(track: &[Person], dt: f64, min_s: f64) -> usize {
    let mut count = 0;
    let mut still = 0;
    for p in track.iter().chain([&Person {
        position: Point2::default(),
        velocity: Point2::new(1.0, 0.0),
        radius_m: 0.0,
    }]) {
        if p.velocity == Point2::default() {
            still += 1;
        } else {
            if still as f64 * dt >= min_s {
                count += 1;
            }
            still = 0;
        }
    }
    count
}

/// Checks that everyone walks at shoppers' speeds, covers ground, and pauses at goals.
fn check_roaming(crowd: &Crowd, params: &CrowdParams, tracks: &[Vec<Person>], dt: f64) {
    let (lo, hi) = params.speed_range_mps;
    for (i, track) in tracks.iter().enumerate() {
        let mut walking: Vec<f64> = track
            .iter()
            .map(|p| p.velocity.norm())
            .filter(|&s| s > 0.05)
            .collect();
        walking.sort_by(f64::total_cmp);
        let top = walking.last().copied().unwrap_or(0.0);
        let cruise = walking[walking.len() * 9 / 10];
        let brisk = walking.iter().filter(|&&s| s >= lo).count() as f64 / walking.len() as f64;
        let walked = distance_walked(track);
        let t = crowd.tallies()[i];
        let long_stops = stops(track, dt, params.pause_range_s.0 - 0.1);
        println!(
            "person {i}: {walked:.0} m, cruise {cruise:.2} m/s, top {top:.2} m/s, \
             {:.0} % of walking ≥ {lo} m/s, {long_stops} stops ≥ 1 s, {t:?}",
            brisk * 100.0
        );
        assert!(top <= hi + 1e-9, "person {i} reached {top} m/s");
        assert!(
            cruise >= lo - 1e-9 && cruise <= hi + 1e-9,
            "cruise {cruise}"
        );
        assert!(brisk > 0.5, "person {i} walks slowly most of the time");
        let seconds = track.len() as f64 * dt;
        assert!(
            walked > 0.25 * seconds,
            "person {i} walked only {walked:.1} m"
        );
        assert!(t.goals_reached >= 3, "person {i}: {t:?}");
        assert!(long_stops >= 3, "person {i} stopped {long_stops} times");
    }
}

#[test]
fn shoppers_roam_store28_for_ten_minutes() {
    let map = store28();
    let params = CrowdParams {
        people: 8,
        seed: 7,
        ..CrowdParams::default()
    };
    // Parked at the store's dock (pixel 810, 410 of the map image).
    let mut robot = RobotDisc {
        position: Point2::new(40.5, 1.05),
        radius: 0.3,
        velocity: Point2::default(),
    };
    let mut crowd = Crowd::new(&map, params.clone(), robot.position).unwrap();
    for p in crowd.people() {
        assert!(p.position.dist(robot.position) >= params.keep_away_m);
    }
    let tracks = run(
        &map,
        &mut crowd,
        &params,
        100.0,
        600.0,
        &mut robot,
        |_, _, _| {},
    );
    check_roaming(&crowd, &params, &tracks, 0.01);
    let turn_backs: u32 = crowd.tallies().iter().map(|t| t.turn_backs).sum();
    assert!(turn_backs > 0, "nobody ever turned back");
}

#[test]
fn shoppers_roam_a_synthetic_store() {
    let store = generate(&SynthParams::default()).unwrap();
    let params = CrowdParams {
        people: 6,
        seed: 3,
        ..CrowdParams::default()
    };
    let dock = store.truth.dock;
    let mut robot = RobotDisc {
        position: Point2::new(dock.x, dock.y),
        radius: 0.3,
        velocity: Point2::default(),
    };
    let mut crowd = Crowd::new(&store.grid, params.clone(), robot.position).unwrap();
    let tracks = run(
        &store.grid,
        &mut crowd,
        &params,
        200.0,
        300.0,
        &mut robot,
        |_, _, _| {},
    );
    check_roaming(&crowd, &params, &tracks, 0.005);
}

#[test]
fn a_rotated_map_works_alike() {
    // The two rooms again, with the map frame's origin moved and turned.
    let plain = two_rooms(6.0, 2.0);
    let map = OccupancyGrid::from_cells(
        plain.width(),
        plain.height(),
        plain.resolution(),
        Pose2::new(-4.0, 7.0, 0.6),
        plain.cells().to_vec(),
    )
    .unwrap();
    let params = CrowdParams {
        people: 4,
        seed: 2,
        ..CrowdParams::default()
    };
    let mut robot = RobotDisc {
        position: map.grid_to_world(Point2::new(10.0 / 0.05, 4.0 / 0.05)),
        radius: 0.3,
        velocity: Point2::default(),
    };
    let mut crowd = Crowd::new(&map, params.clone(), robot.position).unwrap();
    let tracks = run(
        &map,
        &mut crowd,
        &params,
        100.0,
        180.0,
        &mut robot,
        |_, _, _| {},
    );
    for (i, track) in tracks.iter().enumerate() {
        let walked = distance_walked(track);
        let t = crowd.tallies()[i];
        assert!(
            walked > 50.0 && t.goals_reached >= 3,
            "person {i}: {walked:.0} m, {t:?}"
        );
    }
}

/// Runs four people for ten minutes around a robot parked in the middle of the corridor
/// between two rooms; returns the tracks and the robot.
fn parked_in_corridor(width: f64, seed: u64) -> (Crowd, Vec<Vec<Person>>, RobotDisc) {
    let map = two_rooms(8.0, width);
    let params = CrowdParams {
        people: 4,
        seed,
        ..CrowdParams::default()
    };
    let mut robot = RobotDisc {
        position: Point2::new(11.0, 4.0),
        radius: 0.3,
        velocity: Point2::default(),
    };
    let mut crowd = Crowd::new(&map, params.clone(), robot.position).unwrap();
    let tracks = run(
        &map,
        &mut crowd,
        &params,
        100.0,
        600.0,
        &mut robot,
        |_, _, _| {},
    );
    (crowd, tracks, robot)
}

/// Longest stretch, in seconds, that someone spends within 1 m of the robot.
fn longest_linger(tracks: &[Vec<Person>], robot: &RobotDisc, dt: f64) -> f64 {
    let mut worst = 0usize;
    for track in tracks {
        let mut run = 0;
        for p in track {
            run = if gap(p, robot) < 1.0 { run + 1 } else { 0 };
            worst = worst.max(run);
        }
    }
    worst as f64 * dt
}

#[test]
fn people_turn_back_at_a_robot_blocking_a_narrow_corridor() {
    // 1.5 m wide: a 0.3 m robot in the middle leaves no room for a 0.25 m person and the gaps.
    let (crowd, tracks, robot) = parked_in_corridor(1.5, 11);
    let closest = tracks
        .iter()
        .flatten()
        .map(|p| gap(p, &robot))
        .fold(f64::INFINITY, f64::min);
    let linger = longest_linger(&tracks, &robot, 0.01);
    let give_ways: u32 = crowd.tallies().iter().map(|t| t.give_ways).sum();
    let turn_backs: u32 = crowd.tallies().iter().map(|t| t.turn_backs).sum();
    println!(
        "closest gap {closest:.3} m, longest within 1 m {linger:.1} s, give-ways {give_ways}, \
         turn-backs {turn_backs}"
    );
    assert!(
        closest < 0.5,
        "nobody came up to the robot ({closest:.2} m)"
    );
    assert!(give_ways > 0 && turn_backs > 0);
    assert!(
        linger < 20.0,
        "someone stayed by the robot for {linger:.1} s"
    );
    for (i, track) in tracks.iter().enumerate() {
        let side = track[0].position.x < robot.position.x;
        assert!(
            track
                .iter()
                .all(|p| (p.position.x < robot.position.x) == side),
            "person {i} went through the robot"
        );
        assert!(crowd.tallies()[i].goals_reached >= 3);
    }
}

#[test]
fn people_get_round_a_robot_in_a_wide_corridor() {
    let (crowd, tracks, robot) = parked_in_corridor(2.6, 5);
    let passes = tracks
        .iter()
        .map(|t| {
            t.windows(2)
                .filter(|w| {
                    (w[0].position.x < robot.position.x) != (w[1].position.x < robot.position.x)
                })
                .count()
        })
        .sum::<usize>();
    let linger = longest_linger(&tracks, &robot, 0.01);
    println!(
        "{passes} passes, longest within 1 m {linger:.1} s, {:?}",
        crowd.tallies()
    );
    assert!(passes >= 3, "only {passes} passes by the robot");
    assert!(linger < 20.0);
}

#[test]
fn people_make_way_for_a_robot_driving_down_a_corridor() {
    // A 14 m corridor, 1.5 m wide: nobody can pass the robot in it.
    let length = 14.0;
    let map = two_rooms(length, 1.5);
    let corridor = 7.0..7.0 + length;
    let end_x = corridor.end + 1.0;
    let mut encounters = 0;
    for seed in 0..6 {
        let params = CrowdParams {
            people: 3,
            seed,
            ..CrowdParams::default()
        };
        let mut robot = RobotDisc {
            position: Point2::new(5.0, 4.0),
            radius: 0.3,
            velocity: Point2::default(),
        };
        let mut crowd = Crowd::new(&map, params.clone(), robot.position).unwrap();
        let mut arrived = None;
        let mut waited = 0.0;
        // Time someone spent in the corridor ahead of the robot while it was in there too:
        // they cannot get past it, so they had to leave by the far end.
        let mut ahead = 0.0;
        // A cautious robot: 0.3 m/s along the corridor, waiting whenever someone is within
        // 0.25 m, until everyone is 0.4 m clear.
        run(
            &map,
            &mut crowd,
            &params,
            100.0,
            240.0,
            &mut robot,
            |t, people, r| {
                if corridor.contains(&r.position.x)
                    && people
                        .iter()
                        .any(|p| p.position.x > r.position.x && corridor.contains(&p.position.x))
                {
                    ahead += 0.01;
                }
                let near = people
                    .iter()
                    .map(|p| gap(p, r))
                    .fold(f64::INFINITY, f64::min);
                let moving = r.velocity != Point2::default();
                let go = if moving { near >= 0.25 } else { near > 0.4 };
                if r.position.x >= end_x {
                    arrived.get_or_insert(t);
                    r.velocity = Point2::default();
                } else if go {
                    r.velocity = Point2::new(0.3, 0.0);
                } else {
                    r.velocity = Point2::default();
                    waited += 0.01;
                }
            },
        );
        let arrived = arrived.unwrap_or(f64::INFINITY);
        println!(
            "seed {seed}: robot through after {arrived:.1} s, waited {waited:.1} s, \
             someone ahead of it for {ahead:.1} s, {:?}",
            crowd.tallies()
        );
        if ahead > 1.0 {
            encounters += 1;
        }
        // Driving non-stop takes (end_x − 5) / 0.3 ≈ 57 s.
        assert!(arrived < 120.0, "seed {seed}: the robot was held up");
    }
    assert!(encounters >= 3, "only {encounters} runs met anyone");
}

#[test]
fn same_seed_same_tracks() {
    let store = generate(&SynthParams::default()).unwrap();
    let dock = store.truth.dock;
    let start = Point2::new(dock.x, dock.y);
    let tracks = |seed| {
        let params = CrowdParams {
            people: 5,
            seed,
            ..CrowdParams::default()
        };
        let mut crowd = Crowd::new(&store.grid, params, start).unwrap();
        let mut out = Vec::new();
        for k in 0..6000 {
            // The robot drives a slow circle near the dock.
            let a = k as f64 * 0.001;
            let robot = start + Point2::new(a.cos(), a.sin()) * 1.0;
            crowd.step(0.01, robot, 0.3, Point2::new(-a.sin(), a.cos()) * 0.1);
            out.extend(crowd.people().iter().map(|p| (p.position.x, p.position.y)));
        }
        out
    };
    let a = tracks(42);
    assert_eq!(a, tracks(42));
    assert_ne!(a, tracks(43));
}

/// Mean cost of one 1 kHz step with `people` on store28, and of building the crowd.
fn step_cost(people: usize) -> (f64, f64, u32) {
    let map = store28();
    let params = CrowdParams {
        people,
        ..CrowdParams::default()
    };
    let robot = Point2::new(40.5, 1.05);
    let started = Instant::now();
    let mut crowd = Crowd::new(&map, params, robot).unwrap();
    let build_ms = started.elapsed().as_secs_f64() * 1e3;
    let steps = 120_000;
    let started = Instant::now();
    for _ in 0..steps {
        crowd.step(0.001, robot, 0.3, Point2::default());
    }
    let per_step_us = started.elapsed().as_secs_f64() * 1e6 / steps as f64;
    let plans = crowd.tallies().iter().map(|t| t.plans).sum();
    println!(
        "store28, {people} people at 1 kHz for 120 s: {per_step_us:.2} µs per step, \
         {plans} routes; Crowd::new {build_ms:.1} ms"
    );
    (per_step_us, build_ms, plans)
}

#[test]
fn step_cost_at_one_kilohertz() {
    let (four_us, _, plans) = step_cost(4);
    assert!(plans >= 8, "people hardly moved: {plans} routes");
    // The target is ≲ 20 µs; the bound leaves room for a busy machine.
    assert!(four_us < 100.0, "{four_us:.1} µs per step");
    let (eight_us, _, _) = step_cost(8);
    assert!(eight_us < 200.0, "{eight_us:.1} µs per step");
}

#[test]
fn bad_parameters_and_maps_are_errors() {
    let map = two_rooms(4.0, 1.5);
    let start = Point2::new(2.0, 2.0);
    let bad = |p: CrowdParams| match Crowd::new(&map, p, start) {
        Err(CrowdError::BadParameter { name, .. }) => name,
        other => panic!("expected a bad parameter, got {other:?}"),
    };
    let base = CrowdParams::default();
    assert_eq!(
        bad(CrowdParams {
            radius_m: 0.0,
            ..base.clone()
        }),
        "radius_m"
    );
    assert_eq!(
        bad(CrowdParams {
            speed_range_mps: (1.4, 0.8),
            ..base.clone()
        }),
        "speed_range_mps"
    );
    assert_eq!(
        bad(CrowdParams {
            pause_range_s: (f64::NAN, 8.0),
            ..base.clone()
        }),
        "pause_range_s"
    );
    assert_eq!(
        bad(CrowdParams {
            turn_back_mean_s: 0.0,
            ..base.clone()
        }),
        "turn_back_mean_s"
    );
    assert!(matches!(
        Crowd::new(&map, base.clone(), Point2::new(f64::NAN, 0.0)),
        Err(CrowdError::BadParameter {
            name: "robot_start",
            ..
        })
    ));
    let solid = OccupancyGrid::new(50, 50, 0.05, Pose2::default(), Cell::Occupied);
    assert_eq!(
        Crowd::new(&solid, base.clone(), start).unwrap_err(),
        CrowdError::NoFloor
    );
    let packed = CrowdParams {
        people: 500,
        ..base
    };
    assert!(matches!(
        Crowd::new(&map, packed, start),
        Err(CrowdError::Crowded { wanted: 500, .. })
    ));
}

#[test]
fn nonsense_steps_change_nothing() {
    let map = two_rooms(4.0, 1.5);
    let mut crowd = Crowd::new(&map, CrowdParams::default(), Point2::new(2.0, 2.0)).unwrap();
    let before = crowd.people().to_vec();
    for dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        crowd.step(dt, Point2::new(2.0, 2.0), 0.3, Point2::default());
    }
    assert_eq!(crowd.people(), &before[..]);
    // A robot nowhere does not stop people walking, and long steps are split safely.
    for _ in 0..50 {
        crowd.step(0.1, Point2::new(f64::NAN, 0.0), 0.3, Point2::default());
    }
    crowd.step(1e300, Point2::new(2.0, 2.0), 0.3, Point2::default());
    assert!(crowd
        .people()
        .iter()
        .zip(&before)
        .any(|(a, b)| a.position.dist(b.position) > 1.0));
}
