//! `hil-sim render`: a frame from files on disk (map, stocking, catalog with templates), and a
//! clear error for a bad pose.

use image::{Rgb, RgbImage};
use shared::catalog::{
    save_catalog, Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION,
};
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};
use shared::stock::{Facing, Section, SideStock, Stocking, STOCK_FORMAT_VERSION};
use std::process::Command;

#[test]
fn render_writes_the_frame_and_refuses_a_bad_pose() {
    let dir = tempfile::tempdir().unwrap();
    // A 4 m × 4 m room with a shelf block whose lower face is y = 2, x ∈ [1, 3].
    let mut grid = OccupancyGrid::new(80, 80, 0.05, Pose2::new(0.0, 0.0, 0.0), Cell::Free);
    for cx in 20..60 {
        for cy in 40..60 {
            grid.set(cx, cy, Cell::Occupied);
        }
    }
    let map = shared::map_io::save_ros_map(&grid, dir.path(), "store").unwrap();
    let cat_dir = dir.path().join("catalog");
    std::fs::create_dir_all(&cat_dir).unwrap();
    RgbImage::from_pixel(40, 80, Rgb([250, 30, 30]))
        .save(cat_dir.join("red.png"))
        .unwrap();
    let catalog = Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: "cli".into(),
        departments: vec![Department {
            id: "d".into(),
            name: "D".into(),
        }],
        products: vec![Product {
            upc: "000000000017".into(),
            name: "Red".into(),
            width_m: 0.08,
            height_m: 0.16,
            depth_m: 0.05,
            departments: vec!["d".into()],
            templates: vec![Template {
                image: "red.png".into(),
                mask: None,
            }],
        }],
    };
    save_catalog(&catalog, &cat_dir).unwrap();
    let facings = (0..20)
        .map(|i| Facing {
            upc: "000000000017".into(),
            along_m: 0.1 * f64::from(i),
            bottom_m: 0.35,
            width_m: 0.08,
            height_m: 0.16,
        })
        .collect();
    let stock = Stocking {
        version: STOCK_FORMAT_VERSION,
        map: "store.yaml".into(),
        catalog: "cli".into(),
        sides: vec![SideStock {
            shelf: 0,
            side: 0,
            start: Point2::new(1.0, 2.0),
            end: Point2::new(3.0, 2.0),
            sections: vec![Section {
                department: "d".into(),
                start_m: 0.0,
                end_m: 2.0,
            }],
            facings,
            glass: vec![],
        }],
    };
    let stock_path = dir.path().join("stock.json");
    std::fs::write(&stock_path, serde_json::to_string(&stock).unwrap()).unwrap();
    let out = dir.path().join("frame.png");
    let run = |pose: &str| {
        Command::new(env!("CARGO_BIN_EXE_hil-sim"))
            .arg("render")
            .args(["--map".as_ref(), map.as_os_str()])
            .args(["--stock".as_ref(), stock_path.as_os_str()])
            .args(["--catalog".as_ref(), cat_dir.as_os_str()])
            .args(["--pose", pose, "--size", "320x240", "--speed", "0.5"])
            .args(["--out".as_ref(), out.as_os_str()])
            .output()
            .unwrap()
    };
    let ok = run("2.0,1.39,3.14159");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let img = image::open(&out).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (320, 240));
    let red = img
        .pixels()
        .filter(|p| p.0[0] > 180 && p.0[1] < 90 && p.0[2] < 90)
        .count();
    assert!(red > 320 * 240 / 10, "red facings fill the view: {red}");
    let bad = run("2.0,1.39");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("X,Y,YAW"));
}
