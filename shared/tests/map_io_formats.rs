//! The loader reads every image kind map_server reads and classifies pixels exactly as it does.

mod common;

use common::{pgm16, pgm8, png, write_map, yaml_text};
use image::{DynamicImage, GrayAlphaImage, GrayImage, LumaA, Rgb, RgbImage, Rgba, RgbaImage};
use shared::map::Cell;
use shared::map_io::{load_ros_map, MapMode, RosMap};

const F: Cell = Cell::Free;
const O: Cell = Cell::Occupied;
const U: Cell = Cell::Unknown;

fn load(yaml: &str, image_name: &str, image: &[u8]) -> RosMap {
    let dir = tempfile::tempdir().expect("tempdir");
    let y = write_map(dir.path(), yaml, image_name, image);
    load_ros_map(&y).unwrap_or_else(|e| panic!("{e}"))
}

/// The cells of a one-row map, left to right.
fn row(m: &RosMap) -> Vec<Cell> {
    assert_eq!(m.grid.height(), 1);
    (0..m.grid.width() as i64)
        .map(|x| m.grid.get(x, 0))
        .collect()
}

fn one_row_pgm(px: &[u8], overrides: &[(&str, Option<&str>)]) -> RosMap {
    load(
        &yaml_text("m.pgm", overrides),
        "m.pgm",
        &pgm8(px.len(), 1, px),
    )
}

#[test]
fn pgm8_saver_values_and_threshold_boundaries() {
    // 205 is map_saver's unknown: p = 50/255 = 0.19608 is not below free_thresh 0.196.
    // 89 → p = 0.651 > 0.65 occupied; 90 → p = 0.647 unknown.
    let m = one_row_pgm(&[0, 205, 254, 206, 89, 90, 255], &[]);
    assert_eq!(row(&m), [O, U, F, F, O, U, F]);
    assert_eq!(m.values, [100, -1, 0, 0, 100, -1, 0]);
    assert_eq!(m.meta.mode, MapMode::Trinary);
}

#[test]
fn thresholds_are_strict_at_exactly_representable_boundaries() {
    // p = 51/255 is the double nearest 0.2 and 153/255 the one nearest 0.6: a pixel exactly at
    // a threshold is neither free nor occupied.
    let m = one_row_pgm(
        &[204, 205, 102, 101],
        &[
            ("free_thresh", Some("0.2")),
            ("occupied_thresh", Some("0.6")),
        ],
    );
    assert_eq!(row(&m), [U, F, U, O]);
}

#[test]
fn pgm16_is_read_at_full_depth() {
    // 52691/65535 → p = 0.195987 < 0.196: free, though it would round to the 8-bit 205 (unknown).
    let px = [0u16, 205 * 257, 52691, 65535, 30000];
    let y = yaml_text("m.pgm", &[]);
    let m = load(&y, "m.pgm", &pgm16(px.len(), 1, 65535, &px));
    assert_eq!(row(&m), [O, U, F, F, U]);
}

#[test]
fn pgm_with_small_maxval_is_scaled() {
    // maxval 1000 (16-bit samples): 700 → p = 0.3, unknown; 1000 is white.
    let px = [0u16, 700, 1000];
    let m = load(
        &yaml_text("m.pgm", &[]),
        "m.pgm",
        &pgm16(px.len(), 1, 1000, &px),
    );
    assert_eq!(row(&m), [O, U, F]);
}

#[test]
fn image_row_zero_is_the_top_of_the_map() {
    // 2 x 3 image: top row occupied, middle unknown, bottom free except one occupied pixel.
    let px = [0, 0, 205, 205, 254, 0];
    let m = load(&yaml_text("m.pgm", &[]), "m.pgm", &pgm8(2, 3, &px));
    assert_eq!((m.grid.width(), m.grid.height()), (2, 3));
    assert_eq!(m.grid.get(0, 2), O);
    assert_eq!(m.grid.get(1, 1), U);
    assert_eq!(m.grid.get(0, 0), F);
    assert_eq!(m.grid.get(1, 0), O);
    // values are bottom row first too.
    assert_eq!(m.values, [0, 100, -1, -1, 100, 100]);
}

#[test]
fn origin_is_the_lower_left_cell_pose_including_yaw() {
    let y = yaml_text(
        "m.pgm",
        &[
            ("origin", Some("[1.0, 2.0, 1.5707963267948966]")),
            ("resolution", Some("0.5")),
        ],
    );
    let m = load(&y, "m.pgm", &pgm8(2, 2, &[0, 254, 254, 254]));
    assert!((m.meta.origin.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // Cell (0, 0) is the lower-left; its centre is (0.25, 0.25) in the map's own frame,
    // rotated by 90°: (1 − 0.25, 2 + 0.25).
    let c = m.grid.cell_center(0, 0);
    assert!(
        (c.x - 0.75).abs() < 1e-9 && (c.y - 2.25).abs() < 1e-9,
        "{c:?}"
    );
    // One cell along the image's x runs along map +y.
    let c = m.grid.cell_center(1, 0);
    assert!(
        (c.x - 0.75).abs() < 1e-9 && (c.y - 2.75).abs() < 1e-9,
        "{c:?}"
    );
    // The top-left pixel (occupied) is cell (0, 1), at local y 0.75 → map x 1 − 0.75.
    assert_eq!(m.grid.get(0, 1), O);
    let c = m.grid.cell_center(0, 1);
    assert!(
        (c.x - 0.25).abs() < 1e-9 && (c.y - 2.25).abs() < 1e-9,
        "{c:?}"
    );
}

#[test]
fn png_grey() {
    let img = GrayImage::from_raw(4, 2, vec![0, 205, 254, 206, 255, 100, 89, 90]).expect("size");
    let m = load(
        &yaml_text("m.png", &[]),
        "m.png",
        &png(DynamicImage::ImageLuma8(img)),
    );
    assert_eq!(m.grid.height(), 2);
    let top: Vec<Cell> = (0..4).map(|x| m.grid.get(x, 1)).collect();
    let bottom: Vec<Cell> = (0..4).map(|x| m.grid.get(x, 0)).collect();
    assert_eq!(top, [O, U, F, F]);
    assert_eq!(bottom, [F, U, O, U]);
}

#[test]
fn png_grey16() {
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(3, 1, vec![0, 52691, 52685])
            .expect("size");
    let m = load(
        &yaml_text("m.png", &[]),
        "m.png",
        &png(DynamicImage::ImageLuma16(img)),
    );
    assert_eq!(row(&m), [O, F, U]);
}

fn grey_alpha_png() -> Vec<u8> {
    let px = [(254, 255), (254, 0), (0, 0), (230, 0), (128, 0), (128, 255)];
    let mut img = GrayAlphaImage::new(px.len() as u32, 1);
    for (i, (g, a)) in px.into_iter().enumerate() {
        img.put_pixel(i as u32, 0, LumaA([g, a]));
    }
    png(DynamicImage::ImageLumaA8(img))
}

#[test]
fn png_grey_alpha_trinary_averages_alpha_in() {
    // map_server averages alpha with the colour channels in trinary mode: (3·254 + 0)/4 = 190.5
    // → p = 0.253 unknown; (3·230 + 0)/4 = 172.5 → p = 0.324 unknown; (3·128 + 0)/4 = 96 →
    // p = 0.624 unknown, though grey 128 alone would be p = 0.498.
    let m = load(&yaml_text("m.png", &[]), "m.png", &grey_alpha_png());
    assert_eq!(row(&m), [F, U, O, U, U, U]);
}

#[test]
fn png_grey_alpha_scale_ignores_alpha_but_transparent_in_between_is_unknown() {
    let y = yaml_text("m.png", &[("mode", Some("scale"))]);
    let m = load(&y, "m.png", &grey_alpha_png());
    assert_eq!(row(&m), [F, F, O, F, U, U]);
    // 230 → p = 0.098 free; 128 transparent → −1; 128 opaque → p = 0.498, ratio 0.6656 → 66.
    assert_eq!(m.values, [0, 0, 100, 0, -1, 66]);
}

#[test]
fn png_rgb_channels_are_averaged_without_rounding() {
    // (101, 102, 102) averages to 101.67: p = 0.6013 > 0.6 occupied (rounding to 102 would make
    // it exactly 0.6, unknown). (255, 0, 0) averages to 85: p = 0.667 occupied. (0, 255, 255) →
    // 170: p = 0.333 unknown.
    let px = [
        [101, 102, 102],
        [102, 102, 102],
        [255, 0, 0],
        [0, 255, 255],
        [254, 254, 254],
    ];
    let mut img = RgbImage::new(px.len() as u32, 1);
    for (i, p) in px.into_iter().enumerate() {
        img.put_pixel(i as u32, 0, Rgb(p));
    }
    let y = yaml_text("m.png", &[("occupied_thresh", Some("0.6"))]);
    let m = load(&y, "m.png", &png(DynamicImage::ImageRgb8(img)));
    assert_eq!(row(&m), [O, U, O, U, F]);
}

#[test]
fn png_rgba() {
    let px = [
        [254, 254, 254, 255],
        [254, 254, 254, 0],
        [0, 0, 0, 255],
        [128, 128, 128, 0],
    ];
    let mut img = RgbaImage::new(px.len() as u32, 1);
    for (i, p) in px.into_iter().enumerate() {
        img.put_pixel(i as u32, 0, Rgba(p));
    }
    let bytes = png(DynamicImage::ImageRgba8(img));
    let trinary = load(&yaml_text("m.png", &[]), "m.png", &bytes);
    // (3·254 + 0)/4 = 190.5 → unknown; (3·0 + 255)/4 = 63.75 → p = 0.75 occupied.
    assert_eq!(row(&trinary), [F, U, O, U]);
    let scale = load(
        &yaml_text("m.png", &[("mode", Some("scale"))]),
        "m.png",
        &bytes,
    );
    assert_eq!(row(&scale), [F, F, O, U]);
    assert_eq!(scale.values, [0, 0, 100, -1]);
}

#[test]
fn negate_swaps_black_and_white() {
    for negate in ["1", "true"] {
        let m = one_row_pgm(&[0, 255, 205, 50, 254], &[("negate", Some(negate))]);
        // Negated 205 is 50: p = 205/255 occupied; negated 50 is 205: unknown; 254 → 1: occupied.
        assert_eq!(row(&m), [F, O, O, U, O], "negate: {negate}");
        assert!(m.meta.negate);
    }
    let m = one_row_pgm(&[0, 255], &[("negate", Some("false"))]);
    assert_eq!(row(&m), [O, F]);
}

#[test]
fn scale_mode_keeps_in_between_values() {
    // free 0.2, occupied 0.6: v = 153 → p = 0.4, ratio 0.5 → 1 + 49 = 50; v = 204 → p = 0.2
    // exactly, ratio 0 → 1; v = 103 → p = 0.596, ratio 0.99 → 98.
    let m = one_row_pgm(
        &[0, 254, 153, 204, 103],
        &[
            ("mode", Some("scale")),
            ("free_thresh", Some("0.2")),
            ("occupied_thresh", Some("0.6")),
        ],
    );
    assert_eq!(m.meta.mode, MapMode::Scale);
    assert_eq!(row(&m), [O, F, U, U, U]);
    assert_eq!(m.values, [100, 0, 50, 1, 98]);
}

#[test]
fn raw_mode_reads_percentages() {
    let m = one_row_pgm(&[0, 37, 100, 101, 255, 80], &[("mode", Some("raw"))]);
    assert_eq!(m.meta.mode, MapMode::Raw);
    assert_eq!(m.values, [0, 37, 100, -1, -1, 80]);
    // Tri-state: 0.37 is between the thresholds; 0.8 > 0.65.
    assert_eq!(row(&m), [F, U, O, U, U, O]);
    // negate applies before the raw value is taken (ROS1 image_loader).
    let n = one_row_pgm(&[255, 218], &[("mode", Some("raw")), ("negate", Some("1"))]);
    assert_eq!(n.values, [0, 37]);
}

#[test]
fn mode_defaults_to_trinary() {
    let m = one_row_pgm(&[0, 205, 254], &[("mode", None)]);
    assert_eq!(m.meta.mode, MapMode::Trinary);
    assert_eq!(m.values, [100, -1, 0]);
}

#[test]
fn comments_quoted_numbers_and_key_order_are_tolerated() {
    let y = "# a map\nfree_thresh: 0.196 # trailing\nimage: \"m.pgm\"\n\nresolution: '0.05'\n\
             origin: [-1, -2.5, 0]  # integers too\nnegate: 0\noccupied_thresh: 0.65\n# end\n";
    let m = load(y, "m.pgm", &pgm8(1, 1, &[0]));
    assert_eq!(m.meta.resolution, 0.05);
    assert_eq!(
        (m.meta.origin.x, m.meta.origin.y, m.meta.origin.theta),
        (-1.0, -2.5, 0.0)
    );
}

#[test]
fn image_path_is_relative_to_the_yaml_or_absolute() {
    let m = load(
        &yaml_text("sub/dir/m.pgm", &[]),
        "sub/dir/m.pgm",
        &pgm8(1, 1, &[0]),
    );
    assert!(m.image_path.ends_with("sub/dir/m.pgm"));
    assert_eq!(m.grid.get(0, 0), O);

    let elsewhere = tempfile::tempdir().expect("tempdir");
    let abs = elsewhere.path().join("abs.pgm");
    std::fs::write(&abs, pgm8(1, 1, &[254])).expect("write");
    let dir = tempfile::tempdir().expect("tempdir");
    let y = dir.path().join("map.yaml");
    std::fs::write(&y, yaml_text(&abs.display().to_string(), &[])).expect("write");
    let m = load_ros_map(&y).expect("loads");
    assert_eq!(m.image_path, abs);
    assert_eq!(m.grid.get(0, 0), F);
}
