//! The localizer against simulated drives: tracking on a real store map with drifting
//! odometry, global localization, kidnapping, gating, KLD-sampling and determinism.

use robot::localize::drive::{connect, pixel_waypoints, Drive, DriveParams, Errors, Frame};
use robot::localize::{Amcl, AmclParams, ScanMatchParams};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::map_io::load_ros_map;
use std::path::PathBuf;

fn store28() -> (OccupancyGrid, Vec<Point2>) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps/vrai_store28");
    let grid = load_ros_map(&dir.join("map.yaml")).expect("map").grid;
    let text = std::fs::read_to_string(dir.join("final_path.txt")).expect("tour");
    let waypoints = pixel_waypoints(&text, &grid);
    (grid, waypoints)
}

/// A 12 m × 8 m room (0.05 m cells) with boxes placed without symmetry, so every pose looks
/// different.
fn distinctive_room() -> OccupancyGrid {
    let (w, h) = (240, 160);
    let mut g = OccupancyGrid::new(w, h, 0.05, Pose2::new(-1.0, -1.0, 0.0), Cell::Free);
    let mut block = |x0: i64, y0: i64, x1: i64, y1: i64| {
        for y in y0..=y1 {
            for x in x0..=x1 {
                g.set(x, y, Cell::Occupied);
            }
        }
    };
    block(0, 0, w as i64 - 1, 1);
    block(0, h as i64 - 2, w as i64 - 1, h as i64 - 1);
    block(0, 0, 1, h as i64 - 1);
    block(w as i64 - 2, 0, w as i64 - 1, h as i64 - 1);
    block(40, 30, 70, 45);
    block(150, 20, 160, 70);
    block(100, 110, 130, 118);
    block(190, 120, 225, 150);
    block(20, 100, 28, 108);
    block(80, 60, 84, 64);
    g
}

fn room_loop() -> Vec<Point2> {
    [
        (1.0, 1.0),
        (9.0, 1.0),
        (9.0, 5.5),
        (4.0, 5.5),
        (4.0, 3.2),
        (1.0, 3.2),
        (1.0, 1.0),
    ]
    .iter()
    .map(|&(x, y)| Point2::new(x, y))
    .collect()
}

fn near_cov(xy: f64, yaw: f64) -> [[f64; 3]; 3] {
    [
        [xy * xy, 0.0, 0.0],
        [0.0, xy * xy, 0.0],
        [0.0, 0.0, yaw * yaw],
    ]
}

/// Runs the filter over the frames; returns (estimate carried to each frame, truth) pairs.
fn run(amcl: &mut Amcl, frames: &[Frame]) -> Vec<(Pose2, Pose2)> {
    frames
        .iter()
        .map(|f| {
            amcl.update(f.odom, &f.scan);
            (amcl.predict(f.odom), f.truth)
        })
        .collect()
}

#[test]
fn tracks_a_store_tour_with_drifting_odometry() {
    let (grid, waypoints) = store28();
    let path = connect(&grid, &waypoints[..14]);
    // Worse odometry than the default drive: 2 % long, 0.6°/m heading drift.
    let drive = DriveParams {
        odom_scale_err: 0.02,
        odom_yaw_drift_per_m: 0.01,
        ..DriveParams::default()
    };
    let frames: Vec<Frame> = Drive::new(&grid, &path, drive, 5).collect();
    assert!(frames.len() > 2000, "{} scans", frames.len());
    let t0 = frames[0].truth;
    let mut amcl = Amcl::new(&grid, AmclParams::default(), 1).expect("filter");
    amcl.init_pose(
        Pose2::new(t0.x + 0.1, t0.y - 0.05, t0.theta + 0.04),
        near_cov(0.1, 0.05),
    );
    let pairs = run(&mut amcl, &frames);
    let e = Errors::of(pairs.into_iter().skip(80));
    let last = frames.last().expect("frames");
    let odom_drift = last.odom.position().dist(last.truth.position());
    println!(
        "{} scans: rmse {:.4} m, {:.3} deg, max {:.3} m; odometry off by {odom_drift:.2} m",
        e.samples,
        e.rmse_m,
        e.rmse_yaw_rad.to_degrees(),
        e.max_m
    );
    assert!(
        odom_drift > 0.1,
        "odometry must drift for this to mean anything"
    );
    assert!(e.rmse_m < 0.03, "{e:?}");
    assert!(e.rmse_yaw_rad.to_degrees() < 1.5, "{e:?}");
    assert!(e.max_m < 0.12, "{e:?}");
}

/// Mean along-track error of the estimates (positive: ahead of the truth), over moving pairs.
fn along_track_bias(pairs: &[(Pose2, Pose2)]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for w in pairs.windows(2) {
        let ((est, truth), (_, next)) = (w[0], w[1]);
        let step = next.position() - truth.position();
        let len = step.norm();
        if len < 1e-3 {
            continue;
        }
        let d = est.position() - truth.position();
        sum += d.dot(step) / len;
        n += 1;
    }
    sum / n.max(1) as f64
}

#[test]
fn the_odometry_scale_is_learnt_from_the_corrections() {
    let (grid, waypoints) = store28();
    let path = connect(&grid, &waypoints[..14]);
    // Odometry reads distances 2 % long.
    let drive = DriveParams {
        odom_scale_err: 0.02,
        ..DriveParams::default()
    };
    let frames: Vec<Frame> = Drive::new(&grid, &path, drive, 7).collect();
    let t0 = frames[0].truth;
    let tracked = |params: AmclParams| {
        let mut amcl = Amcl::new(&grid, params, 1).expect("filter");
        amcl.init_pose(t0, near_cov(0.05, 0.02));
        let pairs = run(&mut amcl, &frames);
        (
            amcl.odom_scale(),
            along_track_bias(&pairs[pairs.len() / 2..]),
        )
    };
    // Without the scan matcher, which corrects part of each step's length itself and so
    // leaves the scale less to explain (with it: the bias falls 1.94 → 1.70 cm, scale 0.992).
    let loop_params = AmclParams {
        scan_match: ScanMatchParams::off(),
        ..AmclParams::default()
    };
    let (fixed_scale, fixed_bias) = tracked(AmclParams {
        odom_scale_gain: 0.0,
        ..loop_params.clone()
    });
    let (scale, bias) = tracked(loop_params);
    println!("scale {scale:.4}, along-track bias {bias:.4} m (uncalibrated {fixed_bias:.4} m)");
    assert_eq!(fixed_scale, 1.0);
    // Measured: 0.991 after the 25 m, the bias 1.85 → 1.31 cm; the corrections AMCL makes
    // between updates are small, so the scale learns about half of the 2 % within the drive.
    assert!(scale < 0.995 && scale > 0.97, "{scale}");
    assert!(
        bias.abs() < 0.8 * fixed_bias.abs(),
        "{bias} vs {fixed_bias}"
    );
}

#[test]
fn global_localization_converges_in_a_distinctive_room() {
    let grid = distinctive_room();
    let frames: Vec<Frame> = Drive::new(&grid, &room_loop(), DriveParams::default(), 2).collect();
    let params = AmclParams {
        max_particles: 6000,
        ..AmclParams::global()
    };
    let mut amcl = Amcl::new(&grid, params, 4).expect("filter");
    amcl.init_global();
    let spread = amcl.estimate().cov[0][0].sqrt();
    assert!(spread > 1.5, "starts spread over the room: {spread}");
    let pairs = run(&mut amcl, &frames);
    // Converged after the first 20 s (8 m of driving), and stays so.
    let e = Errors::of(pairs.into_iter().skip(800));
    println!("after 20 s: {e:?}");
    assert!(e.max_m < 0.1, "{e:?}");
    assert!(e.rmse_yaw_rad.to_degrees() < 1.5, "{e:?}");
    assert!(amcl.estimate().cov[0][0].sqrt() < 0.05);
}

/// The robot is carried 5 m across the room while its odometry sees nothing: with recovery
/// the filter finds it again, without it stays lost.
#[test]
fn recovers_from_kidnapping() {
    let grid = distinctive_room();
    let first: Vec<Frame> = Drive::new(
        &grid,
        &[Point2::new(1.0, 1.0), Point2::new(8.0, 1.0)],
        DriveParams::default(),
        6,
    )
    .collect();
    let second_path = [
        Point2::new(3.0, 5.5),
        Point2::new(9.0, 5.5),
        Point2::new(9.0, 2.0),
    ];
    let second: Vec<Frame> = Drive::new(&grid, &second_path, DriveParams::default(), 7).collect();
    // The second drive's odometry continues the first's, unaware of the jump.
    let (end, start) = (first.last().expect("frames").odom, second[0].odom);
    let carried: Vec<Frame> = second
        .iter()
        .map(|f| Frame {
            odom: end.compose(start.inverse().compose(f.odom)),
            ..f.clone()
        })
        .collect();
    let mut errors = Vec::new();
    for recovery in [true, false] {
        let params = if recovery {
            AmclParams::global()
        } else {
            AmclParams::default()
        };
        let mut amcl = Amcl::new(&grid, params, 8).expect("filter");
        amcl.init_pose(first[0].truth, near_cov(0.05, 0.02));
        let tracked = Errors::of(run(&mut amcl, &first).into_iter().skip(40));
        assert!(tracked.max_m < 0.1, "{tracked:?}");
        let after = run(&mut amcl, &carried);
        // Judged over the last 5 s of the second drive (it lasts about 22 s).
        let tail = Errors::of(after.iter().rev().take(200).copied());
        println!("recovery {recovery}: {tail:?}");
        errors.push(tail);
    }
    assert!(errors[0].max_m < 0.1, "with recovery: {:?}", errors[0]);
    assert!(errors[1].rmse_m > 1.0, "without recovery: {:?}", errors[1]);
}

#[test]
fn no_update_while_standing_still() {
    let grid = distinctive_room();
    let frames: Vec<Frame> = Drive::new(
        &grid,
        &[Point2::new(2.0, 2.0), Point2::new(3.0, 2.0)],
        DriveParams::default(),
        1,
    )
    .take(3)
    .collect();
    let p = AmclParams::default();
    let mut amcl = Amcl::new(&grid, p.clone(), 1).expect("filter");
    amcl.init_pose(frames[0].truth, near_cov(0.05, 0.02));
    let odom = frames[0].odom;
    let scan = &frames[0].scan;
    assert!(amcl.update(odom, scan), "the first scan after init updates");
    let before: Vec<(Pose2, f64)> = amcl.particles().collect();
    for _ in 0..20 {
        assert!(!amcl.update(odom, scan), "standing still");
    }
    // Creeping below the thresholds, in distance and in angle, does not update either.
    let creep = odom.compose(Pose2::new(0.6 * p.update_min_d, 0.0, 0.6 * p.update_min_a));
    assert!(!amcl.update(creep, scan));
    let after: Vec<(Pose2, f64)> = amcl.particles().collect();
    assert_eq!(before, after, "gated updates leave the particles alone");
    // The prediction still follows odometry between updates.
    let predicted = amcl.predict(creep);
    let want =
        amcl.estimate()
            .pose
            .compose(Pose2::new(0.6 * p.update_min_d, 0.0, 0.6 * p.update_min_a));
    assert!(predicted.position().dist(want.position()) < 1e-9);
    // Past the distance threshold (from the last update, not the last call) it updates.
    let moved = odom.compose(Pose2::new(1.1 * p.update_min_d, 0.0, 0.0));
    assert!(amcl.update(moved, &frames[2].scan));
    let turned = moved.compose(Pose2::new(0.0, 0.0, 1.1 * p.update_min_a));
    assert!(amcl.update(turned, &frames[2].scan));
}

/// A 40 m corridor seen by an 8 m laser: while the ends are out of sight the position along
/// it is unknown, the particles cover many KLD bins and the filter keeps many; once an end (with
/// a box that breaks the symmetry) comes into view it converges and needs only the minimum.
#[test]
fn kld_sampling_keeps_particles_while_uncertain_and_sheds_them_once_converged() {
    let (w, h) = (810, 50);
    let mut grid = OccupancyGrid::new(w, h, 0.05, Pose2::default(), Cell::Free);
    for x in 0..w as i64 {
        for y in [4, 5, 44, 45] {
            grid.set(x, y, Cell::Occupied);
        }
    }
    for y in 4..46 {
        for x in [4, 5, 804, 805] {
            grid.set(x, y, Cell::Occupied);
        }
    }
    for x in 790..800 {
        for y in 6..14 {
            grid.set(x, y, Cell::Occupied);
        }
    }
    let drive = DriveParams {
        range_max_m: 8.0,
        ..DriveParams::default()
    };
    let path = [Point2::new(20.0, 1.25), Point2::new(37.0, 1.25)];
    let frames: Vec<Frame> = Drive::new(&grid, &path, drive, 3).collect();
    let p = AmclParams {
        laser_max_range: 8.0,
        ..AmclParams::default()
    };
    let mut amcl = Amcl::new(&grid, p.clone(), 2).expect("filter");
    // Somewhere in the middle stretch, heading roughly along the corridor.
    amcl.init_pose(
        Pose2::new(20.0, 1.25, 0.0),
        [[36.0, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.01]],
    );
    let mut counts = Vec::new();
    for f in &frames {
        if amcl.update(f.odom, &f.scan) {
            counts.push((f.truth.x, amcl.particles().count()));
        }
    }
    let blind: Vec<usize> = counts.iter().filter(|c| c.0 < 26.0).map(|c| c.1).collect();
    let seeing: Vec<usize> = counts.iter().filter(|c| c.0 > 34.0).map(|c| c.1).collect();
    println!("ends out of sight: {blind:?}\nend in sight: {seeing:?}");
    let mut sorted = blind.clone();
    sorted.sort_unstable();
    assert!(
        blind.iter().all(|&n| n > p.min_particles)
            && 2 * sorted[sorted.len() / 2] > 3 * p.min_particles,
        "uncertain along the corridor: {blind:?}"
    );
    assert!(
        seeing[seeing.len() - 10..]
            .iter()
            .all(|&n| n == p.min_particles),
        "converged: {seeing:?}"
    );
    let truth = frames.last().expect("frames").truth;
    let e = amcl.estimate();
    assert_eq!(e.particles, p.min_particles);
    // Along the corridor only the far end and the box pin it down.
    assert!(e.pose.position().dist(truth.position()) < 0.1, "{e:?}");
}

#[test]
fn same_inputs_same_outputs() {
    let grid = distinctive_room();
    let frames: Vec<Frame> = Drive::new(&grid, &room_loop(), DriveParams::default(), 9)
        .take(600)
        .collect();
    let trace = |seed: u64| {
        let mut amcl = Amcl::new(&grid, AmclParams::default(), seed).expect("filter");
        amcl.init_pose(frames[0].truth, near_cov(0.3, 0.1));
        frames
            .iter()
            .map(|f| {
                amcl.update(f.odom, &f.scan);
                (amcl.estimate(), amcl.last_quality())
            })
            .collect::<Vec<_>>()
    };
    let a = trace(11);
    assert_eq!(a, trace(11), "same seed, same inputs: identical to the bit");
    assert_ne!(a, trace(12), "another seed draws other particles");
}

/// A wheel slip: from frame `at` on, odometry believes the robot turned `yaw` more than it did
/// (as the real logs' worst steps do).
fn slip(frames: &mut [Frame], at: usize, yaw: f64) {
    let pivot = frames[at].odom;
    for f in &mut frames[at..] {
        let rest = pivot.inverse().compose(f.odom);
        f.odom = pivot.compose(Pose2::new(0.0, 0.0, yaw)).compose(rest);
    }
}

#[test]
fn a_heading_slip_is_caught_by_scan_matching() {
    let grid = distinctive_room();
    let path = room_loop();
    let mut frames: Vec<Frame> = Drive::new(&grid, &path, DriveParams::default(), 3).collect();
    let at = frames.len() / 3;
    // 20°: the worst real steps' size; the filter alone drifts off and finds its way back.
    slip(&mut frames, at, 20f64.to_radians());
    let t0 = frames[0].truth;
    let after_slip = |params: AmclParams| {
        let mut amcl = Amcl::new(&grid, params, 1).expect("filter");
        amcl.init_pose(t0, near_cov(0.05, 0.02));
        let pairs = run(&mut amcl, &frames);
        Errors::of(pairs.into_iter().skip(at))
    };
    let matched = after_slip(AmclParams::default());
    let unmatched = after_slip(AmclParams {
        scan_match: ScanMatchParams::off(),
        ..AmclParams::default()
    });
    println!("after a 20° slip: matching {matched:?}, without {unmatched:?}");
    assert!(matched.max_m < 0.15, "{matched:?}");
    assert!(matched.rmse_yaw_rad.to_degrees() < 1.0, "{matched:?}");
    assert!(
        unmatched.max_m > 1.5 * matched.max_m,
        "the slip must matter: {unmatched:?} vs {matched:?}"
    );
}

#[test]
fn a_slip_beyond_the_window_is_found_by_the_slip_search() {
    let grid = distinctive_room();
    let path = room_loop();
    let mut frames: Vec<Frame> = Drive::new(&grid, &path, DriveParams::default(), 4).collect();
    let at = frames.len() / 2;
    // One step 25° off, five times the first search's heading window at rest. Here the
    // odometry reports the slip as a turn, which widens the window by a quarter of it; the
    // wheel that slips in a burst reports none, so the window is kept from growing with turns.
    slip(&mut frames, at, -25f64.to_radians());
    let t0 = frames[0].truth;
    let after_slip = |slip_window_yaw_rad: f64| {
        let scan_match = ScanMatchParams {
            window_yaw_per_rad: 0.0,
            slip_window_yaw_rad,
            ..ScanMatchParams::default()
        };
        let params = AmclParams {
            scan_match,
            ..AmclParams::default()
        };
        let mut amcl = Amcl::new(&grid, params, 2).expect("filter");
        amcl.init_pose(t0, near_cov(0.05, 0.02));
        let pairs = run(&mut amcl, &frames);
        Errors::of(pairs.into_iter().skip(at))
    };
    let searched = after_slip(ScanMatchParams::default().slip_window_yaw_rad);
    let windowed = after_slip(0.0);
    println!("after a 25° slip: slip search {searched:?}, window only {windowed:?}");
    assert!(searched.max_m < 0.1, "{searched:?}");
    assert!(searched.rmse_yaw_rad.to_degrees() < 1.0, "{searched:?}");
    assert!(
        windowed.rmse_yaw_rad > 1.5 * searched.rmse_yaw_rad,
        "the window alone must miss it: {windowed:?} vs {searched:?}"
    );
}
