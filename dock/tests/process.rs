//! Processing without rendered frames: `store add` checks what it is given, and a run whose
//! frames cannot be decoded ends "failed" with the reason, its other rows intact.

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::*;
use dock::store::{add_store, StoreError, StoreSource};
use image::{GrayImage, Luma};
use shared::catalog::{
    save_catalog, Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION,
};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::runlog::{
    encode_frame, encode_segment_header, CameraFrame, End, EndReason, Header, LaserMount,
    PoseEstimate, Ranges, Record, ReplaySetup, Scan, SegmentHeader, WheelGeometry, FORMAT_VERSION,
};
use shared::stock::ShelfSide;
use vision::library::{BuildParams, Library};

const TOUR: &str = r#"{"version":1,"map":"store.yaml","mode":"line","dock":{"x":0,"y":0,"theta":0},
 "offset_m":0.61,"spacing_m":0.3,"robot_radius_m":0.25,
 "segments":[{"shelf":0,"side":0,"points":[{"x":1,"y":0.4},{"x":3,"y":0.4}],"length_m":2}],
 "connections":[],"waypoints":[],"shelf_length_m":2,"connection_length_m":0,"total_length_m":2}"#;

/// A textured template a dense-SIFT library can describe.
fn texture(seed: u32) -> GrayImage {
    GrayImage::from_fn(60, 80, |x, y| {
        let v = (x * 37 + y * 91 + seed * 53) ^ (x * y + seed);
        Luma([(v % 251) as u8])
    })
}

/// A catalog of `upcs` (one department) in `dir`.
fn catalog(dir: &Path, upcs: &[&str]) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let products = upcs
        .iter()
        .enumerate()
        .map(|(i, upc)| {
            let image = format!("{upc}.png");
            texture(i as u32 + 1).save(dir.join(&image)).unwrap();
            Product {
                upc: upc.to_string(),
                name: format!("product {upc}"),
                width_m: 0.1,
                height_m: 0.15,
                depth_m: 0.1,
                departments: vec!["d".into()],
                templates: vec![Template { image, mask: None }],
            }
        })
        .collect();
    let cat = Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: "t".into(),
        departments: vec![Department {
            id: "d".into(),
            name: "Dept".into(),
        }],
        products,
    };
    save_catalog(&cat, dir).unwrap();
    dir.to_path_buf()
}

/// A 4 m × 2 m map with a 2 m shelf, its plan folder and a two-product catalog.
fn inputs(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let mut grid = OccupancyGrid::new(80, 40, 0.05, Pose2::default(), Cell::Free);
    for cx in 20..60_i64 {
        for cy in 20..30_i64 {
            grid.set(cx, cy, Cell::Occupied);
        }
    }
    let map = shared::map_io::save_ros_map(&grid, dir, "store").unwrap();
    let plan = dir.join("plan");
    std::fs::create_dir_all(&plan).unwrap();
    std::fs::write(plan.join("tour.json"), TOUR).unwrap();
    let sides = [ShelfSide {
        shelf: 0,
        side: 0,
        start: Point2::new(1.0, 1.0),
        end: Point2::new(3.0, 1.0),
    }];
    std::fs::write(
        plan.join("sides.json"),
        serde_json::to_string(&sides).unwrap(),
    )
    .unwrap();
    (map, plan, catalog(&dir.join("catalog"), &["a1", "b2"]))
}

fn source<'a>(
    map: &'a Path,
    plan: &'a Path,
    cat: &'a Path,
    lib: Option<&'a Path>,
) -> StoreSource<'a> {
    StoreSource {
        map,
        plan,
        catalog: cat,
        library: lib,
    }
}

#[test]
fn store_add_refuses_a_library_without_a_catalog_product_and_a_tour_side_without_a_face() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    let conn = dock::db::open(&dock::server::db_path(&data)).unwrap();
    let (map, plan, cat) = inputs(dir.path());

    // A library built from a catalog with only one of the two products.
    let partial = catalog(&dir.path().join("partial"), &["a1"]);
    let lib_path = dir.path().join("partial.bin");
    Library::from_catalog(&partial, &BuildParams::default())
        .unwrap()
        .save(&lib_path)
        .unwrap();
    let e = add_store(
        &conn,
        &data,
        "shop",
        &source(&map, &plan, &cat, Some(&lib_path)),
    )
    .unwrap_err();
    assert!(
        matches!(&e, StoreError::LibraryLacks(u) if u == &["b2".to_string()]),
        "{e}"
    );
    assert!(!data.join("stores/shop").exists(), "nothing is left behind");

    // A tour side sides.json does not have.
    let bad_plan = dir.path().join("bad-plan");
    std::fs::create_dir_all(&bad_plan).unwrap();
    std::fs::write(
        bad_plan.join("tour.json"),
        TOUR.replace("\"side\":0", "\"side\":2"),
    )
    .unwrap();
    std::fs::copy(plan.join("sides.json"), bad_plan.join("sides.json")).unwrap();
    let e = add_store(&conn, &data, "shop", &source(&map, &bad_plan, &cat, None)).unwrap_err();
    assert!(
        matches!(e, StoreError::MissingSide { shelf: 0, side: 2 }),
        "{e}"
    );
    let e = add_store(&conn, &data, "../x", &source(&map, &plan, &cat, None)).unwrap_err();
    assert!(matches!(e, StoreError::BadName(_)), "{e}");

    // The good profile: the library is built from the catalog, everything copied.
    let info = add_store(&conn, &data, "shop", &source(&map, &plan, &cat, None)).unwrap();
    assert_eq!((info.products, info.sides), (2, 1));
    let profile = dock::store::StoreProfile::load(&data, "shop").unwrap();
    assert_eq!(profile.library.products.len(), 2);
    assert!(shared::map_io::load_ros_map(&profile.map_yaml()).is_ok());
    assert_eq!(dock::store::list_stores(&conn).unwrap(), vec![info]);
    let e = add_store(&conn, &data, "shop", &source(&map, &plan, &cat, None)).unwrap_err();
    assert!(matches!(e, StoreError::Exists(_)), "{e}");

    // A library an older build wrote (format version 2) is rebuilt from the store's catalog
    // on load; a damaged one is an error, not rebuilt over.
    let lib_path = profile.dir.join("library.bin");
    let mut old = std::fs::read(&lib_path).unwrap();
    old[8..12].copy_from_slice(&2u32.to_le_bytes());
    std::fs::write(&lib_path, &old).unwrap();
    let rebuilt = dock::store::StoreProfile::load(&data, "shop").unwrap();
    assert_eq!(rebuilt.library, profile.library);
    assert_eq!(
        std::fs::read(&lib_path).unwrap(),
        profile.library.to_bytes(),
        "the file is replaced"
    );
    std::fs::write(&lib_path, {
        let mut cut = profile.library.to_bytes();
        cut.truncate(cut.len() / 2);
        cut
    })
    .unwrap();
    assert!(dock::store::StoreProfile::load(&data, "shop").is_err());
}

fn header(run: &str, store: &str) -> Header {
    Header {
        format_version: FORMAT_VERSION,
        robot_id: "r1".into(),
        run_id: run.into(),
        store_id: store.into(),
        map_hash: "ab".into(),
        software_version: "test".into(),
        camera: robot::runlog::header::default_camera(),
        laser: LaserMount {
            x: 0.2,
            y: 0.0,
            z: 0.3,
            yaw: 0.0,
        },
        wheels: WheelGeometry {
            radius_m: 0.0762,
            track_m: 0.42,
            ticks_per_rev: 4096.0,
        },
        start_wall_clock: "2026-01-01T00:00:00Z".into(),
        start_monotonic_ns: 0,
        replay: ReplaySetup {
            map_path: "store.yaml".into(),
            tour: serde_json::from_str(TOUR).unwrap(),
            seed: 1,
            controller_start_ns: 0,
            control_config: vec![],
        },
    }
}

/// One segment holding a whole run: header, poses, scans, `frames` frames whose JPEG is
/// garbage, and the end.
fn corrupt_run(dir: &Path, run: &str, frames: u64) -> PathBuf {
    const MS: u64 = 1_000_000;
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: 0,
        run_id: run.into(),
    })
    .unwrap();
    let mut put = |r: Record| encode_frame(&r, &mut bytes).unwrap();
    put(Record::Header(Box::new(header(run, "shop"))));
    for k in 0..=10u64 {
        put(Record::PoseEstimate(PoseEstimate {
            stamp_ns: k * 100 * MS,
            pose: Pose2::new(1.0 + k as f64 * 0.1, 0.4, 0.0),
            cov: [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]],
            filter_updated: true,
        }));
        put(Record::Scan(Scan {
            stamp_ns: k * 100 * MS,
            seq: k,
            angle_min: -1.5,
            angle_increment: 0.01,
            range_max: 10.0,
            ranges: Ranges::from_metres(&[0.6; 301]),
        }));
    }
    for k in 0..frames {
        put(Record::CameraFrame(CameraFrame {
            stamp_ns: k * 200 * MS + 50 * MS,
            seq: k,
            width: 640,
            height: 480,
            jpeg: vec![0xFF, 0xD8, 0xFF, k as u8, 1, 2, 3],
        }));
    }
    put(Record::End(End {
        stamp_ns: 1000 * MS,
        reason: EndReason::Finished,
        frames_dropped: 0,
        records_dropped: 0,
    }));
    let run_dir = dir.join("upload-folder");
    std::fs::create_dir_all(&run_dir).unwrap();
    let path = run_dir.join("000000.rlog");
    std::fs::write(&path, bytes).unwrap();
    path
}

fn get_json(url: &str) -> serde_json::Value {
    let mut resp = agent().get(url).call().unwrap();
    serde_json::from_str(&resp.body_mut().read_to_string().unwrap()).unwrap()
}

#[test]
fn corrupt_frames_go_dead_and_fail_the_run_with_the_reason_and_nothing_else_is_lost() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let token = add_robot(&data, "r1");
    {
        let conn = dock::db::open(&dock::server::db_path(&data)).unwrap();
        let (map, plan, cat) = inputs(dir.path());
        add_store(&conn, &data, "shop", &source(&map, &plan, &cat, None)).unwrap();
    }
    let mut cfg = config(&data);
    cfg.pool.retry = dock::jobs::RetryPolicy {
        max_attempts: 2,
        base_delay_ms: 10,
        max_delay_ms: 20,
    };
    let registry = dock::server::processing_registry(&data, 2);
    let dock = TestDock::start(cfg, registry);
    let seg = corrupt_run(dir.path(), "run-2026-01-01", 3);
    let mut up = uploader(&dock.url(), &token, 1 << 16);
    let receipt = up
        .upload(
            &robot::upload::Segment::describe(&seg).unwrap(),
            &mut |_| {},
        )
        .unwrap();
    assert_eq!(receipt.run_id, "run-2026-01-01", "named by the log header");

    let end = Instant::now() + Duration::from_secs(15);
    let run = loop {
        let runs = get_json(&format!("{}/api/v1/runs", dock.url()));
        let run = runs[0].clone();
        if run["status"] == "failed" || Instant::now() > end {
            break run;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(run["status"], "failed", "{run}");
    assert_eq!(run["store"], "shop");
    assert_eq!(run["name"], "run-2026-01-01");
    let failure = run["failure"].as_str().unwrap_or_default();
    assert!(failure.contains("corrupt JPEG"), "{failure}");
    // Wait for every recognition job to settle, then check what is kept.
    let end = Instant::now() + Duration::from_secs(15);
    while count(
        &data,
        "SELECT COUNT(*) FROM jobs WHERE state IN ('pending', 'running')",
    ) > 0
    {
        assert!(Instant::now() < end, "jobs never settled");
        std::thread::sleep(Duration::from_millis(50));
    }
    let id = run["id"].as_i64().unwrap();
    let one = get_json(&format!("{}/api/v1/runs/{id}", dock.url()));
    assert_eq!(one["jobs"]["recognize"]["dead"], 3, "{one}");
    assert_eq!(one["jobs"]["ingest"]["done"], 1, "{one}");
    assert!(
        one["jobs"].get("semantic").is_none(),
        "a failed run is not mapped"
    );
    assert_eq!(
        count(
            &data,
            "SELECT COUNT(*) FROM jobs WHERE kind = 'recognize' AND attempts = 2"
        ),
        3
    );
    assert_eq!(count(&data, "SELECT COUNT(*) FROM frames"), 3);
    assert_eq!(count(&data, "SELECT COUNT(*) FROM detections"), 0);
    assert_eq!(count(&data, "SELECT COUNT(*) FROM segments"), 1);
    let resp = agent()
        .get(&format!("{}/api/v1/runs/{id}/semantic", dock.url()))
        .call()
        .unwrap();
    assert_eq!(resp.status().as_u16(), 404);
    dock.stop();
}
