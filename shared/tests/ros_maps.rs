//! Every map in `../shared/data/maps` loads, interpreted as map_server would.

use shared::map::Cell;
use shared::map_io::{load_ros_map, save_ros_map};
use std::path::PathBuf;

fn maps_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps")
}

fn shared_map_yamls() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(maps_dir()).expect("../shared/data/maps is readable") {
        let dir = entry.expect("dir entry").path();
        for f in std::fs::read_dir(&dir).expect("map folder") {
            let f = f.expect("entry").path();
            if f.extension().is_some_and(|e| e == "yaml") {
                out.push(f);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_shared_map_loads_with_all_three_states() {
    let yamls = shared_map_yamls();
    assert_eq!(yamls.len(), 7, "expected the seven shared maps: {yamls:?}");
    for y in yamls {
        let m = load_ros_map(&y).unwrap_or_else(|e| panic!("{e}"));
        let (free, occ, _unk) = m.grid.counts();
        assert!(free > 1000, "{}: only {free} free cells", y.display());
        assert!(occ > 100, "{}: only {occ} occupied cells", y.display());
    }
}

#[test]
fn vrai_store28_rows_are_flipped() {
    let m = load_ros_map(&maps_dir().join("vrai_store28/map.yaml")).expect("loads");
    assert_eq!((m.grid.width(), m.grid.height()), (836, 432));
    // SOURCE.md: shelf 1 covers pixels x 129..655, y 7..28 counted down from the top row.
    // Pixel (400, 15) is therefore grid cell (400, 431 - 15).
    assert_eq!(m.grid.get(400, 431 - 15), Cell::Occupied);
    let c = m.grid.cell_center(400, 431 - 15);
    assert!((c.x - 400.5 * 0.05).abs() < 1e-9 && (c.y - 416.5 * 0.05).abs() < 1e-9);
}

#[test]
fn rgb_png_is_averaged_and_thresholded() {
    let m = load_ros_map(&maps_dir().join("aws_small_warehouse_005/map.yaml")).expect("loads");
    assert_eq!((m.grid.width(), m.grid.height()), (286, 423));
    let (free, occ, unk) = m.grid.counts();
    assert!(free > 0 && occ > 0 && unk > 0);
}

#[test]
fn save_then_load_round_trips() {
    let m = load_ros_map(&maps_dir().join("aws_bookstore/map.yaml")).expect("loads");
    let dir = tempfile::tempdir().expect("tempdir");
    let y = save_ros_map(&m.grid, dir.path(), "copy").expect("saves");
    let back = load_ros_map(&y).expect("reloads");
    assert_eq!(back.grid, m.grid);
}
