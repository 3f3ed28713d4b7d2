//! The control step in a closed loop with a minimal world: ideal wheels, scans ray-cast from
//! the map. Checks that it drives a tour to the end, stops safely on stale inputs and device
//! faults, and is a deterministic function of its inputs.

use robot::control::follow::FollowEvent;
use robot::control::step::{
    ControlConfig, Controller, CycleInput, CycleOutput, Event, Mode, StopReason,
};
use robot::devices::EncoderCounts;
use robot::laser::LaserScan;
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::raycast::{cast, occupied};
use shared::tour::{SegmentMode, Tour, Waypoint, WaypointKind, TOUR_FORMAT_VERSION};

const PERIOD: u64 = 25_000_000;

/// A 10 m × 6 m room with a 1 m × 2 m block in the middle-top, so the scans have structure.
fn room() -> OccupancyGrid {
    let (w, h) = (200i64, 120i64);
    let mut g = OccupancyGrid::new(w as usize, h as usize, 0.05, Pose2::default(), Cell::Free);
    for x in 0..w {
        for y in 0..h {
            let wall = x < 2 || y < 2 || x >= w - 2 || y >= h - 2;
            let block = (90..110).contains(&x) && (80..120).contains(&y);
            let post = (30..34).contains(&x) && (20..24).contains(&y);
            if wall || block || post {
                g.set(x, y, Cell::Occupied);
            }
        }
    }
    g
}

/// Out along y = 2.5 to x = 8, and back along y = 1.5 (capture waypoints on the way out).
fn tour() -> Tour {
    let mut waypoints = Vec::new();
    let mut push = |x: f64, y: f64, kind| {
        waypoints.push(Waypoint {
            x,
            y,
            theta: 0.0,
            kind,
            segment: None,
        })
    };
    for i in 0..=20 {
        push(
            1.5 + 0.3 * f64::from(i),
            2.5,
            if i == 0 {
                WaypointKind::Transit
            } else {
                WaypointKind::Capture
            },
        );
    }
    for i in 0..=20 {
        push(7.5 - 0.3 * f64::from(i), 1.5, WaypointKind::Transit);
    }
    push(1.5, 2.5, WaypointKind::Transit);
    Tour {
        version: TOUR_FORMAT_VERSION,
        map: "room".into(),
        mode: SegmentMode::Line,
        dock: Pose2::new(1.5, 2.5, 0.0),
        offset_m: 0.61,
        spacing_m: 0.3,
        robot_radius_m: 0.25,
        segments: vec![],
        connections: vec![],
        waypoints,
        shelf_length_m: 6.0,
        connection_length_m: 7.0,
        total_length_m: 13.0,
    }
}

/// Ideal differential drive with encoders, and a 1081-beam laser at (0.2, 0) on the base.
struct World {
    pose: Pose2,
    counts: [f64; 2],
    grid: OccupancyGrid,
}

impl World {
    fn step(&mut self, cfg: &ControlConfig, out: &CycleOutput, dt: f64) {
        let (l, r) = (out.wheels.left_mps * dt, out.wheels.right_mps * dt);
        let ds = 0.5 * (l + r);
        let dth = (r - l) / cfg.wheels.wheel_base_m;
        self.pose = self.pose.compose(Pose2::new(
            ds * (0.5 * dth).cos(),
            ds * (0.5 * dth).sin(),
            dth,
        ));
        let k = cfg.wheels.metres_per_count();
        self.counts[0] += l / k;
        self.counts[1] += r / k;
    }

    fn encoders(&self) -> EncoderCounts {
        EncoderCounts {
            left: self.counts[0].round() as i64 as u32,
            right: self.counts[1].round() as i64 as u32,
        }
    }

    fn scan(&self, cfg: &ControlConfig, stamp_ns: u64, out: &mut LaserScan) {
        let laser = self.pose.compose(cfg.laser_pose);
        out.stamp_ns = stamp_ns;
        out.angle_increment_rad = std::f64::consts::TAU / 1440.0;
        out.angle_min_rad = -540.0 * out.angle_increment_rad;
        out.range_max_m = 30.0;
        out.ranges.clear();
        for i in 0..1081 {
            let a = laser.theta + out.angle_min_rad + i as f64 * out.angle_increment_rad;
            let r = cast(&self.grid, laser.position(), a, 30.0, occupied);
            out.ranges.push(r.map_or(f32::NAN, |r| r as f32));
        }
    }
}

/// A controller on [`room`] for `tour` (seed 1) and an ideal world whose laser sees `world`,
/// the robot at the tour's dock.
fn start(tour: &Tour, cfg: &ControlConfig, world: OccupancyGrid) -> (Controller, World) {
    let c = Controller::new(&room(), tour, cfg.clone(), 1, 0).unwrap();
    let w = World {
        pose: tour.dock,
        counts: [0.0; 2],
        grid: world,
    };
    (c, w)
}

/// Runs up to `cycles`; `feed_scans` false starves the laser input; cycles in `fault` report a
/// device fault.
fn drive(
    cycles: u64,
    feed_scans: bool,
    fault: Option<std::ops::Range<u64>>,
) -> (Vec<CycleOutput>, World) {
    drive_in(
        room(),
        ControlConfig::default(),
        cycles,
        feed_scans,
        fault,
        |_| {},
    )
}

/// [`drive`] in a world whose laser sees `world` (the controller's map is always [`room`]);
/// `watch` sees the true pose every cycle.
fn drive_in(
    world: OccupancyGrid,
    cfg: ControlConfig,
    cycles: u64,
    feed_scans: bool,
    fault: Option<std::ops::Range<u64>>,
    mut watch: impl FnMut(Pose2),
) -> (Vec<CycleOutput>, World) {
    let tour = tour();
    let (mut c, mut w) = start(&tour, &cfg, world);
    let mut scan = LaserScan::default();
    let mut outs = Vec::new();
    for k in 1..=cycles {
        let t = k * PERIOD;
        if feed_scans {
            w.scan(&cfg, t, &mut scan);
        }
        let out = c.step(&CycleInput {
            now_ns: t,
            scan: feed_scans.then_some(&scan),
            encoders: Some((t, w.encoders())),
            device_fault: fault.as_ref().is_some_and(|f| f.contains(&k)),
        });
        w.step(&cfg, &out, PERIOD as f64 * 1e-9);
        watch(w.pose);
        let done = out.mode == Mode::Finished;
        outs.push(out);
        if done {
            break;
        }
    }
    (outs, w)
}

#[test]
fn drives_the_tour_to_the_end_and_back_to_the_dock() {
    let (outs, w) = drive(40 * 120, true, None);
    let last = outs.last().unwrap();
    assert_eq!(last.mode, Mode::Finished, "not finished in 120 s");
    assert!(
        w.pose.position().dist(Point2::new(1.5, 2.5)) < 0.3,
        "{:?}",
        w.pose
    );
    let reached = outs
        .iter()
        .flat_map(|o| o.events.iter())
        .filter(|e| matches!(e, Event::Waypoint(FollowEvent::Reached(_))))
        .count();
    assert!(reached >= 40, "{reached} waypoints reached");
    // The estimate tracked the truth (ideal odometry: only the filter's own error).
    let err = last.pose.position().dist(w.pose.position());
    assert!(err < 0.05, "final estimate off by {err} m");
    // Speed stayed within the tour speed, and it took about as long as the path at that speed.
    assert!(outs.iter().all(|o| o.twist.v_mps <= 0.5 + 1e-9));
    let secs = outs.len() as f64 / 40.0;
    assert!(secs > 13.0 / 0.5 && secs < 3.0 * 13.0 / 0.5, "{secs} s");
}

#[test]
fn no_scans_means_no_motion() {
    let (outs, _) = drive(40, false, None);
    assert!(outs
        .iter()
        .all(|o| o.mode == Mode::Stopped(StopReason::StaleScan) && o.twist.v_mps == 0.0));
    let stops = outs
        .iter()
        .flat_map(|o| o.events.iter())
        .filter(|e| matches!(e, Event::Stopped(StopReason::StaleScan)))
        .count();
    assert_eq!(stops, 1, "one stop event, not one per cycle");
}

#[test]
fn a_device_fault_stops_the_robot_and_clearing_it_resumes() {
    let (outs, _) = drive(300, true, Some(101..161));
    assert!(outs[50].twist.v_mps > 0.0, "was driving before the fault");
    assert!(outs[100..160]
        .iter()
        .all(|o| o.mode == Mode::Stopped(StopReason::DeviceFault) && o.wheels.left_mps == 0.0));
    assert!(outs[160].events.contains(&Event::Resumed));
    assert!(outs[250].twist.v_mps > 0.0, "drives again");
}

#[test]
fn same_inputs_same_outputs() {
    let (a, _) = drive(400, true, None);
    let (b, _) = drive(400, true, None);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.pose, y.pose);
        assert_eq!(x.wheels, y.wheels);
        assert_eq!(x.cov, y.cov);
    }
}

/// A U-shaped display, not on the map, standing across the outbound leg with its open side
/// toward the robot: the reactive avoidance drives into it and finds no heading forward. The
/// robot must plan a detour around it, give up only the waypoints the display covers, and
/// finish the tour without touching it.
#[test]
fn a_trap_across_the_path_is_left_by_a_planned_detour() {
    let mut world = room();
    let mut cells = Vec::new();
    // Back wall at x = 4.8 m, y 1.9..3.1; arms along y = 1.9 and y = 3.1 from x = 4.0.
    for cy in 38..62 {
        cells.push((96, cy));
        cells.push((97, cy));
    }
    for cx in 80..98 {
        for cy in [38, 39, 60, 61] {
            cells.push((cx, cy));
        }
    }
    for &(x, y) in &cells {
        world.set(x, y, Cell::Occupied);
    }
    let display: Vec<Point2> = cells
        .iter()
        .map(|&(x, y)| world.cell_center(x, y))
        .collect();
    let mut nearest = f64::INFINITY;
    let mut no_detour = ControlConfig::default();
    no_detour.detour.max_lookahead_waypoints = 0;
    let (outs, _) = drive_in(world.clone(), no_detour, 40 * 150, true, None, |_| {});
    let skipped = |outs: &[CycleOutput]| {
        outs.iter()
            .flat_map(|o| o.events.iter())
            .filter(|e| matches!(e, Event::Waypoint(FollowEvent::Skipped { .. })))
            .count()
    };
    let (without_cycles, without_skipped) = (outs.len(), skipped(&outs));
    let (outs, w) = drive_in(world, ControlConfig::default(), 40 * 150, true, None, |p| {
        let d = display
            .iter()
            .map(|c| c.dist(p.position()))
            .fold(f64::INFINITY, f64::min);
        nearest = nearest.min(d);
    });
    let events: Vec<&Event> = outs.iter().flat_map(|o| o.events.iter()).collect();
    assert!(
        events.iter().any(|e| matches!(e, Event::Detour { .. })),
        "no detour was planned"
    );
    assert_eq!(
        outs.last().unwrap().mode,
        Mode::Finished,
        "not finished in 150 s"
    );
    assert!(w.pose.position().dist(Point2::new(1.5, 2.5)) < 0.3);
    // The footprint (0.25 m) never touched the display (cell centres: half a cell of slack).
    assert!(
        nearest > 0.25 - 0.025,
        "came within {nearest:.3} m of the display"
    );
    // Only the waypoints in and just around the display (x 4.0..4.8 at 0.3 m spacing, and
    // those within the clearance of it) are given up.
    assert!(skipped(&outs) <= 7, "{} waypoints skipped", skipped(&outs));
    // Without detours the same trap costs far more: waypoints skipped one timeout after another
    // (measured: not finished in 150 s, 18 skipped; with detours 42 s, none).
    assert!(
        without_skipped > skipped(&outs) && without_cycles > outs.len(),
        "without detours: {without_cycles} cycles, {without_skipped} skipped"
    );
}

/// Counts allocations per thread: the loop thread's own, not the writer thread's.
struct Counting;

thread_local! {
    static ALLOCS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: `ptr` came from `alloc` above with the same layout.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

/// After start-up a whole cycle — the control step and logging it (the scan, the cycle, its
/// outputs, its timing) — allocates nothing on the loop's thread; the only exception is a
/// scan buffer the writer thread had not handed back yet, which the writer counts.
#[test]
fn a_logged_cycle_allocates_nothing_after_start_up() {
    use robot::control::live::{CycleRecord, CycleSink};
    use robot::runlog::sink::RunLogSink;
    use robot::runlog::writer::{RunLogWriter, WriterConfig};
    let cfg = ControlConfig::default();
    let tour = tour();
    let dir = tempfile::tempdir().unwrap();
    let id = robot::runlog::header::RunIdentity {
        robot_id: "r1".into(),
        run_id: "alloc".into(),
        store_id: "room".into(),
        map_hash: "00".into(),
        map_path: "room.yaml".into(),
        start_wall_clock: "2026-01-01T00:00:00Z".into(),
        start_monotonic_ns: 0,
    };
    let header = robot::runlog::header::build(
        id,
        &cfg,
        &tour,
        1,
        0,
        robot::runlog::header::default_camera(),
    )
    .unwrap();
    let writer = RunLogWriter::create(dir.path(), header, WriterConfig::default()).unwrap();
    let mut sink = RunLogSink::new(writer);
    let (mut c, mut w) = start(&tour, &cfg, room());
    let mut scan = LaserScan::default();
    let (warm_up, measured) = (100u64, 300u64);
    let mut loop_allocs = 0;
    let mut new_buffers = 0;
    for k in 1..=warm_up + measured {
        let t = k * PERIOD;
        // The world's ray casting is not the loop's; the laser driver fills `scan` in place.
        w.scan(&cfg, t, &mut scan);
        let before = (allocs(), sink.writer().scan_buffers_new());
        let input = CycleInput {
            now_ns: t,
            scan: Some(&scan),
            encoders: Some((t, w.encoders())),
            device_fault: false,
        };
        let out = c.step(&input);
        sink.cycle(&CycleRecord {
            input: &input,
            out: &out,
            odometry: c.odometry_pose(),
            cycle_start_ns: t,
            cycle_ns: 1_000_000,
            missed: false,
        });
        if k > warm_up {
            loop_allocs += allocs() - before.0;
            new_buffers += sink.writer().scan_buffers_new() - before.1;
        }
        w.step(&cfg, &out, PERIOD as f64 * 1e-9);
        // Paced so the writer thread keeps up, as it does at the loop's 40 Hz.
        std::thread::sleep(std::time::Duration::from_millis(3));
    }
    assert!(
        w.pose.position().dist(tour.dock.position()) > 1.0,
        "the robot drove: {:?}",
        w.pose
    );
    assert_eq!(
        loop_allocs, new_buffers,
        "allocations beyond the scan buffers not back yet"
    );
    assert!(
        new_buffers <= measured / 4,
        "{new_buffers} of {measured} scans needed a new buffer"
    );
    let report = sink.finish(shared::runlog::EndReason::Finished).unwrap();
    assert!(report.records >= 5 * (warm_up + measured));
    let counted = allocs();
    let probe = std::hint::black_box(vec![0u8; 16]);
    assert!(allocs() > counted, "the counter sees allocations");
    drop(probe);
}

/// Pressed sideways against a wall (as a corner taken too fast can leave it), the robot turns
/// its back to the wall, creeps off and drives on, instead of stopping in front of it for ever.
#[test]
fn a_robot_pressed_sideways_against_a_wall_gets_off_it_and_drives_on() {
    let cfg = ControlConfig::default();
    let mut tour = tour();
    // Heading −y at x = 0.33 m: the west wall's face (x = 0.10 m) is 0.23 m to the right,
    // inside the 0.25 m body.
    tour.dock = Pose2::new(0.33, 4.0, -std::f64::consts::FRAC_PI_2);
    tour.waypoints = [(0.6, 3.0), (0.6, 2.2), (2.5, 2.2), (3.5, 2.5)]
        .iter()
        .map(|&(x, y)| Waypoint {
            x,
            y,
            theta: 0.0,
            kind: WaypointKind::Transit,
            segment: None,
        })
        .collect();
    let (mut c, mut w) = start(&tour, &cfg, room());
    let mut scan = LaserScan::default();
    let mut reached = Vec::new();
    for k in 1..=40 * 30 {
        let t = k * PERIOD;
        w.scan(&cfg, t, &mut scan);
        let out = c.step(&CycleInput {
            now_ns: t,
            scan: Some(&scan),
            encoders: Some((t, w.encoders())),
            device_fault: false,
        });
        w.step(&cfg, &out, PERIOD as f64 * 1e-9);
        for e in &out.events {
            if let Event::Waypoint(FollowEvent::Reached(i)) = e {
                reached.push(*i);
            }
        }
        // The ideal world lets it drive through walls: it must not try.
        assert!(w.pose.x > 0.3, "into the wall at {:?}", w.pose);
        if reached.contains(&2) {
            break;
        }
    }
    assert!(
        reached.contains(&2),
        "stuck at {:?}; reached {reached:?}",
        w.pose
    );
}
