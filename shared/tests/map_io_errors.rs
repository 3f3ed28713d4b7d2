//! Malformed maps give an error naming the file and the problem, never a panic.

mod common;

use common::{pgm16, pgm8, png, write_map, yaml_text};
use image::{DynamicImage, GrayImage};
use shared::map_io::{load_ros_map, MapError};

/// Loads a map made of `yaml` and a valid 4 x 3 PGM; returns the error message.
fn yaml_error(yaml: &str) -> String {
    image_error(yaml, "m.pgm", &pgm8(4, 3, &[254; 12]))
}

fn image_error(yaml: &str, image_name: &str, image: &[u8]) -> String {
    let dir = tempfile::tempdir().expect("tempdir");
    let y = write_map(dir.path(), yaml, image_name, image);
    match load_ros_map(&y) {
        Ok(m) => panic!(
            "loaded {}x{} from {yaml:?}",
            m.grid.width(),
            m.grid.height()
        ),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} does not mention {p:?}");
    }
}

#[test]
fn each_required_key_is_reported_when_missing() {
    for key in [
        "image",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
    ] {
        let msg = yaml_error(&yaml_text("m.pgm", &[(key, None)]));
        assert_mentions(
            &msg,
            &["map.yaml", &format!("missing required key `{key}`")],
        );
    }
}

#[test]
fn a_key_without_a_value_is_reported() {
    let msg = yaml_error(&yaml_text("m.pgm", &[("resolution", Some(""))]));
    assert_mentions(&msg, &["map.yaml", "`resolution`", "has no value"]);
}

#[test]
fn bad_numbers_are_reported() {
    let cases = [
        ("resolution", "abc", "expected a number, found `abc`"),
        (
            "resolution",
            ".nan",
            "expected a finite number, found `.nan`",
        ),
        ("resolution", "nan", "expected a finite number, found `nan`"),
        ("resolution", ".inf", "expected a finite number"),
        ("resolution", "-0.05", "must be positive"),
        ("resolution", "0", "must be positive"),
        (
            "resolution",
            "[0.05]",
            "expected a number, found a list of 1",
        ),
        ("occupied_thresh", "high", "expected a number, found `high`"),
        ("free_thresh", "true", "expected a number, found `true`"),
        (
            "origin",
            "[0.0, abc, 0.0]",
            "expected a number, found `abc`",
        ),
        ("origin", "[0.0, 0.0, .nan]", "expected a finite number"),
        ("negate", "yes", "expected 0 or 1, found `yes`"),
        ("negate", "0.5", "expected 0 or 1, found `0.5`"),
        (
            "image",
            "\"\"",
            "expected a file name, found an empty string",
        ),
        (
            "image",
            "[a.pgm]",
            "expected a file name, found a list of 1",
        ),
    ];
    for (key, value, problem) in cases {
        let msg = yaml_error(&yaml_text("m.pgm", &[(key, Some(value))]));
        assert_mentions(
            &msg,
            &["map.yaml", &format!("bad value for `{key}`"), problem],
        );
    }
}

#[test]
fn origin_needs_three_numbers() {
    for (value, found) in [
        ("[0.0, 0.0]", "a list of 2"),
        ("[0.0, 0.0, 0.0, 0.0]", "a list of 4"),
        ("[]", "a list of 0"),
        ("5", "`5`"),
        ("{x: 0, y: 0, yaw: 0}", "a mapping"),
    ] {
        let msg = yaml_error(&yaml_text("m.pgm", &[("origin", Some(value))]));
        assert_mentions(
            &msg,
            &[
                "map.yaml",
                "bad value for `origin`",
                "expected [x, y, yaw]",
                found,
            ],
        );
    }
}

#[test]
fn thresholds_must_be_ordered_and_within_unit_interval() {
    let msg = yaml_error(&yaml_text(
        "m.pgm",
        &[
            ("free_thresh", Some("0.7")),
            ("occupied_thresh", Some("0.65")),
        ],
    ));
    assert_mentions(
        &msg,
        &["map.yaml", "free_thresh 0.7 is above occupied_thresh 0.65"],
    );
    for (key, value) in [
        ("occupied_thresh", "1.5"),
        ("free_thresh", "-0.1"),
        ("occupied_thresh", "-1"),
    ] {
        let msg = yaml_error(&yaml_text("m.pgm", &[(key, Some(value))]));
        assert_mentions(
            &msg,
            &[
                "map.yaml",
                &format!("bad value for `{key}`"),
                "must be within [0, 1]",
            ],
        );
    }
}

#[test]
fn bad_mode_is_reported() {
    for (value, found) in [
        ("binary", "`binary`"),
        ("Trinary", "`Trinary`"),
        ("3", "`3`"),
    ] {
        let msg = yaml_error(&yaml_text("m.pgm", &[("mode", Some(value))]));
        assert_mentions(
            &msg,
            &[
                "map.yaml",
                "bad value for `mode`",
                "expected trinary, scale or raw",
                found,
            ],
        );
    }
}

#[test]
fn empty_list_and_broken_yaml_are_reported() {
    for (text, problem) in [
        ("", "the file is empty"),
        ("# only a comment\n", "the file is empty"),
        ("- image: m.pgm\n- resolution: 0.05\n", "found a list of 2"),
        ("just text\n", "found `just text`"),
        ("image: [unclosed\n", "not a valid map description"),
    ] {
        let msg = yaml_error(text);
        assert_mentions(&msg, &["map.yaml", problem]);
    }
}

#[test]
fn missing_yaml_and_missing_image_name_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let nowhere = dir.path().join("nowhere.yaml");
    let e = load_ros_map(&nowhere).expect_err("no such file");
    assert!(matches!(e, MapError::Io { .. }));
    assert_mentions(&e.to_string(), &["nowhere.yaml", "cannot read"]);

    let y = dir.path().join("map.yaml");
    std::fs::write(&y, yaml_text("gone.pgm", &[])).expect("write");
    let msg = load_ros_map(&y).expect_err("no image").to_string();
    assert_mentions(
        &msg,
        &["gone.pgm", "cannot read the map image named in", "map.yaml"],
    );
}

#[test]
fn truncated_images_are_reported() {
    let px: Vec<u8> = (0..64).map(|i| (i * 4) as u8).collect();
    let pgm = pgm8(8, 8, &px);
    let half = &pgm[..pgm.len() / 2];
    let msg = image_error(&yaml_text("m.pgm", &[]), "m.pgm", half);
    assert_mentions(&msg, &["m.pgm", "bad map image", "the file is truncated"]);

    let pgm = pgm16(8, 8, 65535, &[30000; 64]);
    let half = &pgm[..pgm.len() / 2];
    let msg = image_error(&yaml_text("m.pgm", &[]), "m.pgm", half);
    assert_mentions(&msg, &["m.pgm", "bad map image", "the file is truncated"]);

    let img = GrayImage::from_raw(8, 8, px).expect("size");
    let png_bytes = png(DynamicImage::ImageLuma8(img));
    let half = &png_bytes[..png_bytes.len() / 2];
    let msg = image_error(&yaml_text("m.png", &[]), "m.png", half);
    assert_mentions(&msg, &["m.png", "bad map image", "cannot decode"]);
}

#[test]
fn every_cut_of_an_image_fails_cleanly() {
    // No prefix of a PGM holds all its pixels; a PNG may survive losing only its end marker, so
    // for PNGs only the absence of panics is checked past the pixel data.
    let px: Vec<u8> = (0..30).map(|i| (i * 8) as u8).collect();
    let pgm = pgm8(6, 5, &px);
    for cut in 0..pgm.len() {
        let msg = image_error(&yaml_text("m.pgm", &[]), "m.pgm", &pgm[..cut]);
        assert_mentions(&msg, &["m.pgm", "bad map image"]);
    }
    let png_bytes = png(DynamicImage::ImageLuma8(
        GrayImage::from_raw(6, 5, px).expect("size"),
    ));
    let dir = tempfile::tempdir().expect("tempdir");
    for cut in 0..png_bytes.len() {
        let y = write_map(
            dir.path(),
            &yaml_text("m.png", &[]),
            "m.png",
            &png_bytes[..cut],
        );
        if let Err(e) = load_ros_map(&y) {
            assert_mentions(&e.to_string(), &["m.png", "bad map image"]);
        } else {
            assert!(cut > png_bytes.len() - 16, "a {cut}-byte prefix decoded");
        }
    }
}

#[test]
fn non_images_are_reported() {
    for (name, bytes, problem) in [
        (
            "m.pgm",
            b"hello, I am not a map\n".as_slice(),
            "not a PGM or PNG image",
        ),
        ("m.pgm", b"".as_slice(), "the file is empty"),
        (
            "m.jpg",
            b"\xff\xd8\xff\xe0\x00\x10JFIF\x00".as_slice(),
            "Jpeg",
        ),
        ("m.pgm", b"P5\n0 0\n255\n".as_slice(), "bad map image"),
        ("m.pgm", b"P5\n4 3\n0\n".as_slice(), "bad map image"),
        ("m.pgm", b"P5\n4 x\n255\n".as_slice(), "bad map image"),
    ] {
        let msg = image_error(&yaml_text(name, &[]), name, bytes);
        assert_mentions(&msg, &[name, problem]);
    }
}
