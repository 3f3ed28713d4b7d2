//! A processed store for the viewer tests, built through the dock's own code: a robot, two runs
//! uploaded as real run-log segments (poses and JPEG frames) and ingested into frame rows, the
//! store profile (ROS map, catalog) and each run's `semantic.json` with evidence on those frames.
//! The second run's sections differ from the first's in every way `changes` knows.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use dock::auth;
use dock::ingest::IngestConfig;
use dock::jobs::ingest::IngestInput;
use dock::upload::store;
use image::{Rgb, RgbImage};
use semantic::result::{Evidence, RESULT_FORMAT_VERSION};
use semantic::{DepartmentSection, MapObject, SemanticMap, ShelfSide, SoftLabel};
use shared::catalog::{Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::runlog::{
    encode_frame, encode_segment_header, CameraFrame, PoseEstimate, Record, SegmentHeader,
    FORMAT_VERSION,
};
use shared::upload::CreateUpload;

pub const STORE: &str = "corner-shop";
pub const FRAME_W: u32 = 64;
pub const FRAME_H: u32 = 48;
const MS: u64 = 1_000_000;

pub struct Fixture {
    pub dir: tempfile::TempDir,
    /// Run ids: the earlier and the later processed run.
    pub runs: [i64; 2],
    pub maps: [SemanticMap; 2],
    /// Per run, its `ok` frames' ids in time order.
    pub frames: [Vec<i64>; 2],
}

impl Fixture {
    pub fn data(&self) -> &Path {
        self.dir.path()
    }
}

pub const DEPARTMENTS: [(&str, &str); 5] = [
    ("soda", "Soda & Water"),
    ("snacks", "Snacks"),
    ("medicine", "Medicine"),
    ("pets", "Pet Supplies"),
    ("cleaning", "Cleaning"),
];

/// Two 6 m shelves, each photographed on its two long faces (counter-clockwise boxes).
pub fn sides() -> Vec<ShelfSide> {
    let side = |shelf, side, a: (f64, f64), b: (f64, f64)| ShelfSide {
        shelf,
        side,
        start: Point2::new(a.0, a.1),
        end: Point2::new(b.0, b.1),
    };
    vec![
        side(0, 0, (2.0, 2.0), (8.0, 2.0)),
        side(0, 2, (8.0, 2.6), (2.0, 2.6)),
        side(1, 0, (2.0, 4.0), (8.0, 4.0)),
        side(1, 2, (8.0, 4.6), (2.0, 4.6)),
    ]
}

fn grid() -> OccupancyGrid {
    let origin = Pose2 {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };
    let mut g = OccupancyGrid::new(200, 140, 0.05, origin, Cell::Free);
    for cy in 0..140i64 {
        for cx in 0..200i64 {
            let p = g.cell_center(cx, cy);
            let wall = cx == 0 || cy == 0 || cx == 199 || cy == 139;
            let shelf = (2.0..8.0).contains(&p.x)
                && ((2.0..2.6).contains(&p.y) || (4.0..4.6).contains(&p.y));
            if wall || shelf {
                g.set(cx, cy, Cell::Occupied);
            }
        }
    }
    g
}

/// A JPEG the crop route can decode: a gradient tinted by `k`.
pub fn jpeg(k: u64) -> Vec<u8> {
    let img = RgbImage::from_fn(FRAME_W, FRAME_H, |x, y| {
        Rgb([(x * 4) as u8, (y * 5) as u8, (k * 37 % 256) as u8])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(&img)
        .unwrap();
    out
}

/// A segment of one run: the robot drives the aisle below shelf 0 and the one between the
/// shelves, poses every 100 ms, a frame 50 ms after each pose.
fn segment_bytes(run: &str, frames: u64) -> Vec<u8> {
    let mut bytes = encode_segment_header(&SegmentHeader {
        format_version: FORMAT_VERSION,
        segment_index: 0,
        run_id: run.to_string(),
    })
    .unwrap();
    let pose_at = |k: u64| {
        let t = k as f64 / frames as f64;
        if t < 0.5 {
            Pose2 {
                x: 1.5 + 13.0 * t,
                y: 1.4,
                theta: 0.0,
            }
        } else {
            Pose2 {
                x: 8.0 - 13.0 * (t - 0.5),
                y: 3.3,
                theta: std::f64::consts::PI,
            }
        }
    };
    for k in 0..=frames {
        let r = Record::PoseEstimate(PoseEstimate {
            stamp_ns: k * 100 * MS,
            pose: pose_at(k),
            cov: [[0.0004, 0.0, 0.0], [0.0, 0.0004, 0.0], [0.0, 0.0, 0.001]],
            filter_updated: true,
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    for k in 0..frames {
        let r = Record::CameraFrame(CameraFrame {
            stamp_ns: k * 100 * MS + 50 * MS,
            seq: k,
            width: FRAME_W,
            height: FRAME_H,
            jpeg: jpeg(k),
        });
        encode_frame(&r, &mut bytes).unwrap();
    }
    bytes
}

/// Uploads and ingests one run through the dock's upload store and ingestion; returns its id
/// and its usable frames' ids.
fn ingest_run(
    dir: &Path,
    conn: &mut rusqlite::Connection,
    robot: &auth::Robot,
    run: &str,
) -> (i64, Vec<i64>) {
    let bytes = segment_bytes(run, 24);
    let staging = dir.join(format!("{run}.rlog"));
    std::fs::write(&staging, &bytes).unwrap();
    let req = CreateUpload {
        run_id: run.to_string(),
        segment_id: "seg-0000".into(),
        name: "seg-0000.rlog".into(),
        size: bytes.len() as u64,
        sha256: store::file_sha256(&staging).unwrap(),
    };
    let (upload, _) = store::create(conn, robot, &req, u64::MAX).unwrap();
    let stored = dir.join(upload.relative_path(&robot.name));
    std::fs::create_dir_all(stored.parent().unwrap()).unwrap();
    std::fs::rename(&staging, &stored).unwrap();
    store::finish(conn, robot, &upload, 3).unwrap();
    let (run_id, segment_id): (i64, i64) = conn
        .query_row(
            "SELECT run_id, id FROM segments WHERE upload_id = ?1",
            [upload.id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    let input = IngestInput {
        segment_id,
        robot: robot.name.clone(),
        run: run.to_string(),
        path: stored,
        attempt: 1,
    };
    let write = dock::ingest::ingest_segment(&input, dir, &IngestConfig::default()).unwrap();
    let tx = conn.transaction().unwrap();
    write(&tx).unwrap();
    tx.commit().unwrap();
    let mut st = conn
        .prepare(
            "SELECT f.id FROM frames f JOIN segments s ON s.id = f.segment_id
             WHERE s.run_id = ?1 AND f.flag = 'ok' ORDER BY f.stamp_ns",
        )
        .unwrap();
    let frames = st
        .query_map([run_id], |r| r.get(0))
        .unwrap()
        .collect::<Result<Vec<i64>, _>>()
        .unwrap();
    (run_id, frames)
}

fn catalog() -> Catalog {
    let products = DEPARTMENTS
        .iter()
        .flat_map(|(d, name)| {
            (0..3).map(move |k| Product {
                upc: format!("{d}-{k}"),
                name: format!("{name} item {k}"),
                width_m: 0.2,
                height_m: 0.25,
                depth_m: 0.1,
                departments: vec![(*d).to_string()],
                templates: vec![Template {
                    image: "t.png".into(),
                    mask: None,
                }],
            })
        })
        .collect();
    Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: STORE.into(),
        departments: departments(),
        products,
    }
}

fn departments() -> Vec<Department> {
    DEPARTMENTS
        .iter()
        .map(|(id, name)| Department {
            id: (*id).into(),
            name: (*name).into(),
        })
        .collect()
}

/// Sections per side (shelf, side, [(department, start, end)]) of the two runs.
type Layout = Vec<(usize, usize, Vec<(&'static str, f64, f64)>)>;

fn layouts() -> [Layout; 2] {
    let first = vec![
        (0, 0, vec![("soda", 0.0, 3.0), ("snacks", 3.0, 6.0)]),
        (0, 2, vec![("medicine", 0.0, 4.0), ("pets", 4.0, 6.0)]),
        (1, 0, vec![("pets", 0.0, 2.0), ("cleaning", 2.0, 6.0)]),
        (1, 2, vec![("snacks", 0.0, 6.0)]),
    ];
    // soda grows into snacks on 0/0; medicine moves along 0/2; cleaning leaves 1/0 for 1/2.
    let second = vec![
        (0, 0, vec![("soda", 0.0, 4.0), ("snacks", 4.0, 6.0)]),
        (0, 2, vec![("pets", 0.0, 2.0), ("medicine", 2.0, 6.0)]),
        (1, 0, vec![("pets", 0.0, 6.0)]),
        (1, 2, vec![("snacks", 0.0, 2.0), ("cleaning", 2.0, 6.0)]),
    ];
    [first, second]
}

/// The semantic map of a run: its layout's sections, two products per metre, each with a soft
/// label and evidence on the run's frames.
fn semantic_map(run: &str, layout: &Layout, frames: &[i64]) -> SemanticMap {
    let mut sections = Vec::new();
    let mut objects = Vec::new();
    let mut n = 0usize;
    for (shelf, side, parts) in layout {
        for &(dept, start_m, end_m) in parts {
            sections.push(DepartmentSection {
                shelf: *shelf,
                side: *side,
                department: dept.into(),
                start_m,
                end_m,
            });
            let count = ((end_m - start_m) * 2.0).round() as usize;
            for k in 0..count {
                let upc = format!("{dept}-{}", k % 3);
                let alt = format!("{dept}-{}", (k + 1) % 3);
                let fid = frames[n % frames.len()];
                n += 1;
                objects.push(MapObject {
                    shelf: *shelf,
                    side: *side,
                    along_m: start_m + 0.25 + 0.5 * k as f64,
                    height_m: 0.8,
                    width_m: 0.2,
                    object_height_m: 0.25,
                    labels: vec![
                        SoftLabel {
                            upc: upc.clone(),
                            prob: 0.7,
                        },
                        SoftLabel {
                            upc: alt.clone(),
                            prob: 0.3,
                        },
                    ],
                    sightings: 2,
                    initial_upc: upc.clone(),
                    upc: Some(upc.clone()),
                    confidence: 0.7,
                    department: dept.into(),
                    evidence: vec![Evidence {
                        frame_id: fid,
                        bbox_px: [8.0, 6.0, 30.0, 28.0],
                        upc,
                        score: 0.8,
                    }],
                });
            }
        }
    }
    SemanticMap {
        version: RESULT_FORMAT_VERSION,
        store: STORE.into(),
        run: run.into(),
        departments: departments(),
        sides: sides(),
        sections,
        objects,
    }
}

pub fn semantic_json_path(dir: &Path, run_id: i64) -> PathBuf {
    dir.join("runs")
        .join(run_id.to_string())
        .join("semantic.json")
}

/// The whole processed store.
/// What the processing leaves in the queue once a run is mapped: its frame jobs done and its
/// `semantic` job done (the runs view derives "processed" from that).
fn mark_processed(conn: &rusqlite::Connection, run: i64) {
    conn.execute(
        "UPDATE jobs SET state = 'done', finished_ms = 1 WHERE run_id = ?1",
        [run],
    )
    .unwrap();
    conn.execute(
        "INSERT INTO jobs (kind, payload, unique_key, state, max_attempts, run_after_ms,
                           created_ms, finished_ms)
         VALUES ('semantic', json_object('run_id', ?1), 'semantic:run:' || ?1, 'done', 1, 0, 0, 1)",
        [run],
    )
    .unwrap();
}

/// Takes a run back to "processing": its semantic job and result are gone.
pub fn unprocess(dir: &Path, run: i64) {
    let conn = dock::db::open(&dock::server::db_path(dir)).unwrap();
    conn.execute(
        "DELETE FROM jobs WHERE kind = 'semantic' AND run_id = ?1",
        [run],
    )
    .unwrap();
    std::fs::remove_file(semantic_json_path(dir, run)).unwrap();
}

pub fn build() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    let mut conn = dock::db::open(&dock::server::db_path(data)).unwrap();
    let token = auth::add_robot(&conn, "robot-1").unwrap();
    let robot = auth::authenticate(&conn, &token).unwrap().unwrap();
    let (r1, f1) = ingest_run(data, &mut conn, &robot, "day-1");
    // The later run must be created later: created times are in milliseconds.
    std::thread::sleep(std::time::Duration::from_millis(5));
    let (r2, f2) = ingest_run(data, &mut conn, &robot, "day-2");
    assert!(
        !f1.is_empty() && !f2.is_empty(),
        "no usable frames ingested"
    );

    let store_dir = data.join("stores").join(STORE);
    shared::map_io::save_ros_map(&grid(), &store_dir, "map").unwrap();
    let cat_dir = store_dir.join("catalog");
    std::fs::create_dir_all(&cat_dir).unwrap();
    RgbImage::from_pixel(4, 4, Rgb([200, 10, 10]))
        .save(cat_dir.join("t.png"))
        .unwrap();
    shared::catalog::save_catalog(&catalog(), &cat_dir).unwrap();

    let [l1, l2] = layouts();
    let m1 = semantic_map("day-1", &l1, &f1);
    let m2 = semantic_map("day-2", &l2, &f2);
    for (id, m) in [(r1, &m1), (r2, &m2)] {
        let p = semantic_json_path(data, id);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        m.save(&p).unwrap();
        mark_processed(&conn, id);
    }
    Fixture {
        dir,
        runs: [r1, r2],
        maps: [m1, m2],
        frames: [f1, f2],
    }
}

/// Each department's total length on a map.
pub fn lengths(map: &SemanticMap) -> Vec<(String, f64)> {
    DEPARTMENTS
        .iter()
        .filter_map(|(id, _)| {
            let len: f64 = map
                .sections
                .iter()
                .filter(|s| s.department == *id)
                .map(|s| s.length_m())
                .sum();
            (len > 0.0).then(|| ((*id).to_string(), len))
        })
        .collect()
}
