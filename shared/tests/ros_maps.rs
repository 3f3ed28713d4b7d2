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

/// Splits a binary 8-bit PGM into (width, height, pixels) by hand, independently of the loader.
fn parse_pgm8(bytes: &[u8]) -> (usize, usize, &[u8]) {
    let mut fields = Vec::new();
    let mut i = 2; // after "P5"
    while fields.len() < 3 {
        match bytes[i] {
            b'#' => {
                while bytes[i] != b'\n' {
                    i += 1;
                }
            }
            c if c.is_ascii_whitespace() => i += 1,
            _ => {
                let start = i;
                while !bytes[i].is_ascii_whitespace() {
                    i += 1;
                }
                let text = std::str::from_utf8(&bytes[start..i]).expect("ascii header");
                fields.push(text.parse::<usize>().expect("header number"));
            }
        }
    }
    assert_eq!(&bytes[..2], b"P5");
    assert_eq!(fields[2], 255, "8-bit maps only");
    let data = &bytes[i + 1..];
    assert_eq!(data.len(), fields[0] * fields[1]);
    (fields[0], fields[1], data)
}

#[test]
fn every_pgm_map_matches_the_map_server_formula_pixel_by_pixel() {
    let mut checked = 0;
    for y in shared_map_yamls() {
        let m = load_ros_map(&y).unwrap_or_else(|e| panic!("{e}"));
        if m.image_path.extension().is_none_or(|e| e != "pgm") {
            continue;
        }
        let bytes = std::fs::read(&m.image_path).expect("image");
        let (w, h, px) = parse_pgm8(&bytes);
        assert_eq!((m.grid.width(), m.grid.height()), (w, h));
        for row in 0..h {
            for col in 0..w {
                let p = (255.0 - px[row * w + col] as f64) / 255.0;
                let want = if p > m.meta.occupied_thresh {
                    Cell::Occupied
                } else if p < m.meta.free_thresh {
                    Cell::Free
                } else {
                    Cell::Unknown
                };
                let got = m.grid.get(col as i64, (h - 1 - row) as i64);
                assert_eq!(got, want, "{} pixel ({col}, {row})", y.display());
            }
        }
        checked += 1;
    }
    assert_eq!(checked, 6, "six of the seven maps are PGMs");
}

#[test]
fn rgb_png_map_matches_the_channel_average_pixel_by_pixel() {
    let m = load_ros_map(&maps_dir().join("aws_small_warehouse_005/map.yaml")).expect("loads");
    let img = image::open(&m.image_path).expect("png").to_rgb8();
    let h = img.height() as i64;
    for (col, row, px) in img.enumerate_pixels() {
        let [r, g, b] = px.0;
        let avg = (r as f64 + g as f64 + b as f64) / 3.0;
        let p = (255.0 - avg) / 255.0;
        let want = if p > 0.65 {
            Cell::Occupied
        } else if p < 0.196 {
            Cell::Free
        } else {
            Cell::Unknown
        };
        assert_eq!(m.grid.get(col as i64, h - 1 - row as i64), want);
    }
}

#[test]
fn origins_come_from_the_yaml() {
    let m = load_ros_map(&maps_dir().join("aws_bookstore/map.yaml")).expect("loads");
    let c = m.grid.cell_center(0, 0);
    assert!((c.x + 10.0 - 0.025).abs() < 1e-9 && (c.y + 10.0 - 0.025).abs() < 1e-9);
    let m = load_ros_map(&maps_dir().join("nav2_warehouse/warehouse.yaml")).expect("loads");
    assert_eq!(
        m.grid.origin(),
        shared::geometry::Pose2::new(-15.1, -25.0, 0.0)
    );
    assert_eq!(m.grid.resolution(), 0.03);
}
