//! `hil-sim run` with the simulated camera, in process: frames rendered at the camera rate on
//! the simulated clock land in the run log as JPEGs of the configured size, in stamp order, and
//! the report counts them; the log's header carries the camera's calibration, tilt included.

use hil_sim::catalog::{generate as make_catalog, write, CatalogParams};
use hil_sim::run::{run, CameraConfig, RunConfig, Transport};
use hil_sim::stock::{photographed_sides, save_stocking, stock, StockParams};
use robot::plan::planner::PlanParams;
use robot::plan::shelves::extract_shelves;
use robot::runlog::RunReader;
use robot::synth::{generate, SynthParams};
use shared::runlog::Record;
use std::path::Path;

const DURATION_S: f64 = 20.0;
const RATE_HZ: f64 = 2.0;
const SIZE: (u32, u32) = (640, 480);
/// Tilted a little down, so the run also goes through the tilted renderer.
const PITCH_RAD: f64 = -0.2;

/// A 14 m × 10 m shop with two aisles, a 12-product catalog and its planned tour's sides
/// stocked: the config of a short camera run.
fn setup(dir: &Path) -> RunConfig {
    let store = generate(&SynthParams {
        seed: 3,
        aisles: 2,
        width_m: 14.0,
        height_m: 10.0,
        ..SynthParams::default()
    })
    .unwrap();
    let map = shared::map_io::save_ros_map(&store.grid, dir, "store").unwrap();
    let catalog_dir = dir.join("catalog");
    let g = make_catalog(&CatalogParams {
        products: 12,
        departments: 3,
        seed: 4,
        shared: 1,
    })
    .unwrap();
    write(&g, &catalog_dir).unwrap();
    let shelves = extract_shelves(&store.grid, &PlanParams::default().shelves);
    let tour = hil_sim::run::plan(&store.grid, &map).unwrap();
    let sides = photographed_sides(&tour, &shelves).unwrap();
    let name = map.file_name().unwrap().to_string_lossy().into_owned();
    let stocking = stock(&name, &shelves, &sides, &g.catalog, &StockParams::default()).unwrap();
    let stock_path = dir.join("stock.json");
    save_stocking(&stocking, &stock_path).unwrap();
    RunConfig {
        slip: Default::default(),
        map,
        tour: None,
        seed: 9,
        people: 2,
        boxes: 1,
        transport: Transport::Inproc,
        out: dir.join("run"),
        carmen: None,
        max_duration_s: Some(DURATION_S),
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: Some(CameraConfig {
            stock: stock_path,
            catalog: catalog_dir,
            width: SIZE.0,
            height: SIZE.1,
            rate_hz: RATE_HZ,
            pitch_rad: PITCH_RAD,
        }),
    }
}

#[test]
fn camera_frames_are_logged_at_the_rate_in_stamp_order() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = setup(dir.path());
    let started = std::time::Instant::now();
    let report = run(&cfg).unwrap();
    eprintln!(
        "{} frames over {:.2} s simulated in {:.1} s wall",
        report.camera_frames,
        report.duration_s,
        started.elapsed().as_secs_f64()
    );

    let log = cfg.out.join("log");
    let mut frames = Vec::new();
    let mut header_camera = None;
    for r in RunReader::open(&log).unwrap() {
        match r {
            Record::Header(h) => header_camera = Some(h.camera),
            Record::CameraFrame(f) => frames.push(f),
            _ => {}
        }
    }
    assert_eq!(frames.len() as u64, report.camera_frames);
    let expected = report.duration_s * RATE_HZ;
    assert!(
        (frames.len() as f64 - expected).abs() <= 1.0,
        "{} frames over {:.2} s at {RATE_HZ} Hz",
        frames.len(),
        report.duration_s
    );
    // The header describes the camera that took the frames, tilt included: the dock projects
    // with it.
    let camera = header_camera.unwrap();
    let k = camera.intrinsics;
    assert_eq!((k.width, k.height), SIZE);
    assert_eq!(camera.mount.pitch, PITCH_RAD);

    let duration_ns = (report.duration_s * 1e9) as u64 + 1_000_000;
    for w in frames.windows(2) {
        assert!(w[0].stamp_ns < w[1].stamp_ns, "frames out of stamp order");
        assert_eq!(w[1].seq, w[0].seq + 1);
        let gap_s = (w[1].stamp_ns - w[0].stamp_ns) as f64 * 1e-9;
        assert!((gap_s - 1.0 / RATE_HZ).abs() < 0.002, "frame gap {gap_s} s");
    }
    let mut distinct = std::collections::HashSet::new();
    for f in &frames {
        assert!(
            f.stamp_ns <= duration_ns,
            "stamp {} after the run",
            f.stamp_ns
        );
        assert_eq!((f.width, f.height), SIZE);
        let img = image::load_from_memory_with_format(&f.jpeg, image::ImageFormat::Jpeg)
            .unwrap()
            .to_rgb8();
        assert_eq!(img.dimensions(), SIZE);
        distinct.insert(f.jpeg.clone());
    }
    // The robot drives, so the view changes.
    assert!(distinct.len() > frames.len() / 2, "frames barely change");

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cfg.out.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(json["camera_frames"], report.camera_frames);
}

#[test]
fn a_bad_camera_rate_or_a_stocking_of_another_map_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = setup(dir.path());
    if let Some(c) = cfg.camera.as_mut() {
        c.rate_hz = 0.0;
    }
    let e = run(&cfg).unwrap_err().to_string();
    assert!(e.contains("camera rate"), "{e}");
    for pitch in [f64::NAN, -0.9] {
        let mut cfg = setup(dir.path());
        if let Some(c) = cfg.camera.as_mut() {
            c.pitch_rad = pitch;
        }
        let e = run(&cfg).unwrap_err().to_string();
        assert!(e.contains("camera pitch"), "{pitch}: {e}");
    }

    let mut cfg = setup(dir.path());
    let other = dir.path().join("other.yaml");
    std::fs::copy(&cfg.map, &other).unwrap();
    cfg.map = other;
    let e = format!("{:#}", run(&cfg).unwrap_err());
    assert!(e.contains("stocked for map"), "{e}");
}
