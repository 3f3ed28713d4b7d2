//! Helpers shared by the map-loader tests: tiny maps written into temporary folders.

use std::path::{Path, PathBuf};

/// The standard description, with `overrides` replacing keys (a `None` value drops the key).
pub fn yaml_text(image: &str, overrides: &[(&str, Option<&str>)]) -> String {
    let mut keys: Vec<(String, String)> = [
        ("image", image),
        ("mode", "trinary"),
        ("resolution", "0.1"),
        ("origin", "[0.0, 0.0, 0.0]"),
        ("negate", "0"),
        ("occupied_thresh", "0.65"),
        ("free_thresh", "0.196"),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    for (k, v) in overrides {
        keys.retain(|(key, _)| key != k);
        if let Some(v) = v {
            keys.push((k.to_string(), v.to_string()));
        }
    }
    keys.iter().map(|(k, v)| format!("{k}: {v}\n")).collect()
}

/// An 8-bit binary PGM, rows top first.
pub fn pgm8(w: usize, h: usize, px: &[u8]) -> Vec<u8> {
    assert_eq!(px.len(), w * h);
    let mut b = format!("P5\n# test map\n{w} {h}\n255\n").into_bytes();
    b.extend_from_slice(px);
    b
}

/// A 16-bit binary PGM (big-endian samples), rows top first.
pub fn pgm16(w: usize, h: usize, maxval: u16, px: &[u16]) -> Vec<u8> {
    assert_eq!(px.len(), w * h);
    let mut b = format!("P5\n{w} {h}\n{maxval}\n").into_bytes();
    for v in px {
        b.extend_from_slice(&v.to_be_bytes());
    }
    b
}

/// Encodes an image as PNG bytes.
pub fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encode png");
    out.into_inner()
}

/// Writes `yaml` as `dir/map.yaml` and `image` as `dir/<image_name>`; returns the YAML path.
pub fn write_map(dir: &Path, yaml: &str, image_name: &str, image: &[u8]) -> PathBuf {
    let img_path = dir.join(image_name);
    if let Some(parent) = img_path.parent() {
        std::fs::create_dir_all(parent).expect("image folder");
    }
    std::fs::write(&img_path, image).expect("write image");
    let y = dir.join("map.yaml");
    std::fs::write(&y, yaml).expect("write yaml");
    y
}
