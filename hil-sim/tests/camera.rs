//! The simulated camera: geometry against the calibration, occlusion, blur, glass, determinism,
//! and the camera link end to end (simulator server → robot client).

use hil_sim::camera::{
    calibration, CameraParams, CameraServer, CameraView, SceneAssets, ServerConfig, SimCamera,
};
use hil_sim::world::boxes::BoxObstacle;
use hil_sim::world::lidar::Circle;
use hil_sim::world::store::WallMap;
use image::{Rgb, RgbImage};
use robot::camera::sim::SimCamera as SimClient;
use robot::camera::Camera;
use robot::control::clock::{Clock, MonotonicClock};
use shared::camera::CameraCalibration;
use shared::catalog::{Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::stock::{Facing, Section, SideStock, Span, Stocking, STOCK_FORMAT_VERSION};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

/// The shelf face runs along y = 2 from x = 0 to 4 and looks to −y; the robot drives along
/// y = 1.39 (0.61 m off) heading −x, so its right-looking camera faces it from 0.46 m.
const FACE_Y: f64 = 2.0;

fn robot_at(x: f64) -> Pose2 {
    Pose2::new(x, FACE_Y - 0.61, std::f64::consts::PI)
}

fn catalog() -> Catalog {
    let product = |upc: &str| Product {
        upc: upc.into(),
        name: upc.into(),
        width_m: 0.1,
        height_m: 0.2,
        depth_m: 0.05,
        departments: vec!["d".into()],
        templates: vec![Template {
            image: format!("{upc}.png"),
            mask: None,
        }],
    };
    Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: "t".into(),
        departments: vec![Department {
            id: "d".into(),
            name: "D".into(),
        }],
        products: vec![product("white"), product("stripes")],
    }
}

fn images() -> HashMap<String, Vec<RgbImage>> {
    let white = RgbImage::from_pixel(50, 100, Rgb([255, 255, 255]));
    let stripes = RgbImage::from_fn(100, 200, |x, _| {
        if (x / 10) % 2 == 0 {
            Rgb([250, 250, 250])
        } else {
            Rgb([10, 10, 10])
        }
    });
    HashMap::from([
        ("white".to_string(), vec![white]),
        ("stripes".to_string(), vec![stripes]),
    ])
}

fn stocking(facings: Vec<Facing>, glass: Vec<Span>) -> Stocking {
    Stocking {
        version: STOCK_FORMAT_VERSION,
        map: "m.yaml".into(),
        catalog: "t".into(),
        sides: vec![SideStock {
            shelf: 0,
            side: 0,
            start: Point2::new(0.0, FACE_Y),
            end: Point2::new(4.0, FACE_Y),
            sections: vec![Section {
                department: "d".into(),
                start_m: 0.0,
                end_m: 4.0,
            }],
            facings,
            glass,
        }],
    }
}

fn facing(upc: &str, along: f64, bottom: f64) -> Facing {
    Facing {
        upc: upc.into(),
        along_m: along,
        bottom_m: bottom,
        width_m: 0.1,
        height_m: 0.2,
    }
}

fn camera(stock: &Stocking, calib: CameraCalibration, params: CameraParams) -> SimCamera {
    let grid = OccupancyGrid::new(120, 80, 0.05, Pose2::new(-1.0, -1.0, 0.0), Cell::Free);
    let walls = Arc::new(WallMap::new(Arc::new(grid)));
    let assets = SceneAssets::from_images(walls, stock, &catalog(), &images()).unwrap();
    SimCamera::new(calib, Arc::new(assets), params).unwrap()
}

fn view(x: f64) -> CameraView {
    CameraView {
        pose: robot_at(x),
        ..CameraView::default()
    }
}

/// Where the calibration puts the map point `(x, y, z)` seen from `pose`.
fn project(calib: &CameraCalibration, pose: Pose2, p: [f64; 3]) -> [f64; 2] {
    let b = pose.inverse().transform_point(Point2::new(p[0], p[1]));
    let c = calib.mount.to_camera([b.x, b.y, p[2]]);
    calib.intrinsics.project(c).unwrap()
}

/// Bounding box (x0, y0, x1, y1), inclusive pixel indices, of the pixels `pick` accepts.
fn bbox(img: &RgbImage, pick: impl Fn(&Rgb<u8>) -> bool) -> Option<(u32, u32, u32, u32)> {
    let mut b: Option<(u32, u32, u32, u32)> = None;
    for (x, y, p) in img.enumerate_pixels() {
        if pick(p) {
            b = Some(match b {
                None => (x, y, x, y),
                Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
            });
        }
    }
    b
}

fn white(p: &Rgb<u8>) -> bool {
    p.0.iter().all(|c| *c > 228)
}

fn expect_bbox(calib: &CameraCalibration, pose: Pose2, along: f64, bottom: f64) -> [f64; 4] {
    let corners = [
        [along, FACE_Y, bottom],
        [along + 0.1, FACE_Y, bottom],
        [along, FACE_Y, bottom + 0.2],
        [along + 0.1, FACE_Y, bottom + 0.2],
    ]
    .map(|p| project(calib, pose, p));
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for [u, v] in corners {
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    [u0, v0, u1, v1]
}

fn assert_box_matches(got: (u32, u32, u32, u32), want: [f64; 4], tol: f64) {
    // Pixel i covers [i, i + 1): the box's edges are the first and one past the last pixel.
    let got = [
        f64::from(got.0),
        f64::from(got.1),
        f64::from(got.2) + 1.0,
        f64::from(got.3) + 1.0,
    ];
    for k in 0..4 {
        assert!(
            (got[k] - want[k]).abs() <= tol,
            "edge {k}: got {got:?}, projected {want:?}"
        );
    }
}

#[test]
fn a_facing_appears_where_the_calibration_projects_it() {
    let calib = calibration(640, 480);
    let cam = camera(
        &stocking(vec![facing("white", 1.8, 0.35)], vec![]),
        calib,
        CameraParams::ideal(),
    );
    for x in [1.85, 1.7, 2.0] {
        let img = cam.render(&view(x), 0.0);
        let got = bbox(&img, white).expect("the facing is in view");
        assert_box_matches(got, expect_bbox(&calib, robot_at(x), 1.8, 0.35), 1.5);
    }
    // It is where the paper's camera puts it: ~0.46 m away, 0.1 m ≈ 109 px wide at 640 px.
    let got = bbox(&cam.render(&view(1.85), 0.0), white).unwrap();
    assert!((100..=118).contains(&(got.2 - got.0 + 1)), "{got:?}");
}

#[test]
fn a_tilted_camera_renders_where_the_calibration_projects() {
    let mut calib = calibration(160, 120);
    calib.mount.pitch = 0.15;
    calib.mount.roll = 0.05;
    let cam = camera(
        &stocking(vec![facing("white", 1.8, 0.5)], vec![]),
        calib,
        CameraParams::ideal(),
    );
    let img = cam.render(&view(1.85), 0.0);
    let got = bbox(&img, white).expect("in view");
    // Rolled, the projected quadrilateral's box is what the pixels fill.
    assert_box_matches(got, expect_bbox(&calib, robot_at(1.85), 1.8, 0.5), 1.5);
}

#[test]
fn a_tilted_cameras_azimuth_bins_render_what_casting_every_pixel_renders() {
    let mut calib = calibration(320, 240);
    calib.mount.pitch = -0.26;
    calib.mount.roll = 0.03;
    let facings = (0..12)
        .flat_map(|i| {
            let upc = if i % 2 == 0 { "white" } else { "stripes" };
            let along = 1.0 + 0.11 * f64::from(i);
            [facing(upc, along, 0.05), facing(upc, along, 0.3)]
        })
        .collect();
    let cam = camera(&stocking(facings, vec![]), calib, CameraParams::ideal());
    let mut v = view(1.85);
    v.boxes = vec![BoxObstacle {
        center: Point2::new(1.6, FACE_Y - 0.3),
        yaw: 0.4,
        size: [0.3, 0.3],
    }];
    v.people = vec![Circle {
        center: Point2::new(2.2, FACE_Y - 0.35),
        radius: 0.2,
    }];
    let binned = cam.render(&v, 0.0);
    let exact = cam.render_per_pixel(&v, 0.0);
    // The stripes are 1 cm wide, about 5 px here. A bin is at most an eighth of a pixel off the
    // pixel's own azimuth, so where the two differ an edge has moved onto the pixel: its colour
    // is a neighbour's in the exact frame.
    let close = |a: &Rgb<u8>, b: &Rgb<u8>| a.0.iter().zip(b.0).all(|(x, y)| x.abs_diff(y) <= 8);
    let (w, h) = binned.dimensions();
    let mut differ = 0;
    for (x, y, p) in binned.enumerate_pixels() {
        if close(p, exact.get_pixel(x, y)) {
            continue;
        }
        differ += 1;
        let neighbour = (x.saturating_sub(1)..=(x + 1).min(w - 1))
            .flat_map(|nx| (y.saturating_sub(1)..=(y + 1).min(h - 1)).map(move |ny| (nx, ny)))
            .any(|(nx, ny)| close(p, exact.get_pixel(nx, ny)));
        assert!(neighbour, "({x}, {y}): {p:?} is no neighbour's colour");
    }
    let total = (w * h) as usize;
    assert!(differ * 50 < total, "{differ} of {total} pixels differ");
    // Not an empty frame: the white facings fill a good part of it.
    let whites = exact.pixels().filter(|p| white(p)).count();
    assert!(whites * 20 > total, "{whites} white pixels of {total}");
}

#[test]
fn a_box_and_a_person_in_front_hide_the_facing() {
    let calib = calibration(640, 480);
    let cam = camera(
        &stocking(
            vec![facing("white", 1.8, 0.25), facing("white", 2.4, 0.35)],
            vec![],
        ),
        calib,
        CameraParams::ideal(),
    );
    let count = |img: &RgbImage| img.pixels().filter(|p| white(p)).count();
    let clear = cam.render(&view(1.85), 0.0);
    assert!(count(&clear) > 2000);
    // A 0.3 m × 0.1 m box on the floor just in front of the face: seen from 0.46 m up, its
    // 0.35 m top hides the face up to about 0.31 m.
    let mut v = view(1.85);
    v.boxes = vec![BoxObstacle {
        center: Point2::new(1.85, FACE_Y - 0.07),
        yaw: 0.0,
        size: [0.3, 0.1],
    }];
    let boxed = cam.render(&v, 0.0);
    let (n_clear, n_boxed) = (count(&clear), count(&boxed));
    assert!(
        n_boxed > 0 && (n_boxed as f64) < 0.8 * n_clear as f64,
        "{n_clear} → {n_boxed}"
    );
    let [u, v0] = project(&calib, robot_at(1.85), [1.85, FACE_Y, 0.27]);
    let c = boxed.get_pixel(u as u32, v0 as u32);
    assert!(c.0[0] as i32 > c.0[2] as i32 + 40, "cardboard, got {c:?}");
    assert!(white(clear.get_pixel(u as u32, v0 as u32)));
    // A person between the camera and a facing hides a strip of it, not all of it.
    let mut v = view(2.45);
    let before = count(&cam.render(&v, 0.0));
    v.people = vec![Circle {
        center: Point2::new(2.45, 1.9),
        radius: 0.02,
    }];
    let after = count(&cam.render(&v, 0.0));
    assert!(
        after > 0 && (after as f64) < 0.7 * before as f64,
        "{before} → {after}"
    );
}

/// Pixels in a transition between the dark backboard and the white facing.
fn ramp(values: impl Iterator<Item = u8>) -> usize {
    values.filter(|v| (90..=200).contains(v)).count()
}

#[test]
fn motion_blur_widens_edges_along_the_rows_only() {
    let calib = calibration(640, 480);
    let params = CameraParams {
        exposure_s: 0.01,
        ..CameraParams::ideal()
    };
    let cam = camera(
        &stocking(vec![facing("white", 1.8, 0.35)], vec![]),
        calib,
        params,
    );
    let still = cam.render(&view(1.85), 0.0);
    let mut v = view(1.85);
    v.speed_mps = 1.0;
    let moving = cam.render(&v, 0.0);
    let (x0, y0, x1, y1) = bbox(&still, white).unwrap();
    let (xm, ym) = ((x0 + x1) / 2, (y0 + y1) / 2);
    let row = |img: &RgbImage| ramp((0..640).map(|x| img.get_pixel(x, ym).0[1]));
    let col = |img: &RgbImage| ramp((0..480).map(|y| img.get_pixel(xm, y).0[1]));
    // 1 m/s × 10 ms at 0.46 m with fx ≈ 502: about 11 px of smear per edge, of which the
    // middle 60 % of the ramp is counted.
    assert!(row(&still) <= 2, "{}", row(&still));
    assert!(row(&moving) >= 10, "{}", row(&moving));
    assert_eq!(col(&moving), col(&still));
}

fn contrast(img: &RgbImage, b: (u32, u32, u32, u32)) -> f64 {
    let (x0, y0, x1, y1) = b;
    let vals: Vec<f64> = (y0 + 3..y1 - 3)
        .flat_map(|y| (x0 + 3..x1 - 3).map(move |x| (x, y)))
        .map(|(x, y)| f64::from(img.get_pixel(x, y).0[1]))
        .collect();
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt()
}

#[test]
fn glass_lowers_contrast() {
    let calib = calibration(640, 480);
    let f = vec![facing("stripes", 1.8, 0.35)];
    let open = camera(&stocking(f.clone(), vec![]), calib, CameraParams::ideal());
    let glazed = camera(
        &stocking(
            f,
            vec![Span {
                start_m: 1.0,
                end_m: 3.0,
            }],
        ),
        calib,
        CameraParams::ideal(),
    );
    let e = expect_bbox(&calib, robot_at(1.85), 1.8, 0.35);
    let b = (e[0] as u32, e[1] as u32, e[2] as u32, e[3] as u32);
    let (c_open, c_glass) = (
        contrast(&open.render(&view(1.85), 0.0), b),
        contrast(&glazed.render(&view(1.85), 0.0), b),
    );
    assert!(c_open > 80.0, "{c_open}");
    assert!(c_glass < 0.8 * c_open, "{c_open} → {c_glass}");
}

#[test]
fn frames_are_deterministic_for_a_seed_and_noise_and_exposure_vary() {
    let calib = calibration(320, 240);
    let s = stocking(vec![facing("stripes", 1.8, 0.35)], vec![]);
    let a = camera(&s, calib, CameraParams::default());
    let b = camera(&s, calib, CameraParams::default());
    let other = camera(
        &s,
        calib,
        CameraParams {
            seed: 9,
            ..CameraParams::default()
        },
    );
    let mut v = view(1.85);
    v.speed_mps = 0.5;
    let f = a.render(&v, 12.5);
    assert_eq!(f, b.render(&v, 12.5));
    assert_ne!(f, other.render(&v, 12.5));
    assert_ne!(f, a.render(&v, 12.6));
    // The exposure drifts: mean brightness differs over tens of seconds, within ±15 %.
    let mean =
        |img: &RgbImage| img.as_raw().iter().map(|v| f64::from(*v)).sum::<f64>() / img.len() as f64;
    let means: Vec<f64> = (0..8)
        .map(|k| mean(&a.render(&v, f64::from(k) * 5.0)))
        .collect();
    let (lo, hi) = means
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), m| (l.min(*m), h.max(*m)));
    assert!(hi / lo > 1.03 && hi / lo < 1.35, "{means:?}");
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let grid = OccupancyGrid::new(10, 10, 0.05, Pose2::new(0.0, 0.0, 0.0), Cell::Free);
    let walls = Arc::new(WallMap::new(Arc::new(grid)));
    let unknown = stocking(vec![facing("nope", 1.0, 0.0)], vec![]);
    let e = SceneAssets::from_images(Arc::clone(&walls), &unknown, &catalog(), &images())
        .err()
        .unwrap();
    assert!(e.to_string().contains("\"nope\""), "{e}");
    let mut bad = facing("white", 1.0, 0.0);
    bad.width_m = -1.0;
    let e = SceneAssets::from_images(
        Arc::clone(&walls),
        &stocking(vec![bad], vec![]),
        &catalog(),
        &images(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("size"), "{e}");
    let assets = Arc::new(
        SceneAssets::from_images(walls, &stocking(vec![], vec![]), &catalog(), &images()).unwrap(),
    );
    let mut calib = calibration(64, 48);
    calib.intrinsics.fx = f64::NAN;
    assert!(SimCamera::new(calib, Arc::clone(&assets), CameraParams::default()).is_err());
    let params = CameraParams {
        exposure_s: -1.0,
        ..CameraParams::default()
    };
    assert!(SimCamera::new(calibration(64, 48), Arc::clone(&assets), params).is_err());
    // A pose that is not a number renders something, never panics.
    let cam = SimCamera::new(calibration(64, 48), assets, CameraParams::default()).unwrap();
    let mut v = view(f64::NAN);
    v.speed_mps = f64::INFINITY;
    v.people = vec![Circle {
        center: Point2::new(f64::NAN, 0.0),
        radius: 0.2,
    }];
    assert_eq!(cam.render(&v, f64::NAN).dimensions(), (64, 48));
}

#[test]
fn the_socket_link_round_trips_frames_and_survives_a_simulator_restart() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.sock");
    let s = stocking(vec![facing("white", 1.8, 0.35)], vec![]);
    let config = ServerConfig {
        path: path.clone(),
        rate_hz: 20.0,
    };
    let serve = || {
        let cam = camera(&s, calibration(160, 120), CameraParams::default());
        CameraServer::spawn(&config, cam, || view(1.85)).unwrap()
    };
    let server = serve();
    let clock = MonotonicClock;
    let mut client = SimClient::new(path.clone());
    let t0 = clock.now_ns();
    let mut seqs = Vec::new();
    let mut last_stamp = 0;
    while seqs.len() < 4 {
        match client.next_frame() {
            Ok(f) => {
                assert!(f.stamp_ns >= t0 && f.stamp_ns <= clock.now_ns());
                assert!(f.stamp_ns > last_stamp);
                last_stamp = f.stamp_ns;
                let img = image::load_from_memory(&f.jpeg).unwrap();
                assert_eq!(
                    (img.width(), img.height(), f.width, f.height),
                    (160, 120, 160, 120)
                );
                seqs.push(f.seq);
            }
            Err(e) => assert!(seqs.is_empty(), "{e}"),
        }
    }
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    // About 20 Hz.
    let span_s = (last_stamp - t0) as f64 * 1e-9;
    assert!(span_s > 0.1 && span_s < 1.5, "{span_s}");
    server.stop();

    // The simulator is gone: clear errors, no panic; then it comes back on the same path.
    let mut saw_disconnect = false;
    for _ in 0..20 {
        match client.next_frame() {
            Err(e) if e.is_disconnect() => {
                saw_disconnect = true;
                break;
            }
            _ => {}
        }
    }
    assert!(saw_disconnect);
    let server = serve();
    let mut again = None;
    for _ in 0..50 {
        match client.next_frame() {
            Ok(f) => {
                again = Some(f);
                break;
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    let f = again.expect("frames again after the restart");
    assert!(f.stamp_ns > last_stamp);
    assert_eq!(server.connections(), 1);
    server.stop();
}

#[test]
fn a_robot_that_stops_reading_does_not_stall_the_server() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.sock");
    let s = stocking(vec![facing("stripes", 1.8, 0.35)], vec![]);
    let cam = camera(&s, calibration(640, 480), CameraParams::default());
    let config = ServerConfig {
        path: path.clone(),
        rate_hz: 100.0,
    };
    let server = CameraServer::spawn(&config, cam, || view(1.85)).unwrap();
    // Connected, never reading: the socket's buffer fills within a few dozen frames.
    let _silent = std::os::unix::net::UnixStream::connect(&path).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let t = std::time::Instant::now();
    // A stalled writer would block stop() for good; the bound only tells that apart from slow.
    server.stop();
    assert!(t.elapsed() < Duration::from_secs(30), "{:?}", t.elapsed());
    assert!(!path.exists(), "the socket file is removed");
}
