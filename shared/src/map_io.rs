//! ROS `map_server` maps: a YAML description plus a PGM/PNG image, read and written exactly as
//! map_server interprets them.
//!
//! Interpretation (ROS1 `map_server/image_loader.cpp`, mirrored by Nav2): the channels of a pixel
//! are averaged (alpha excluded), `p = (255 − v)/255` (or `v/255` when `negate`); `p >
//! occupied_thresh` is occupied, `p < free_thresh` free, anything else unknown in `trinary` mode.
//! In `scale` mode the in-between values are kept as 1‥99 in [`RosMap::values`] and become
//! [`Cell::Unknown`] in the tri-state grid, as do fully transparent pixels. In `raw` mode the pixel
//! value is the occupancy percentage itself (0‥100, anything else unknown). Image row 0 is the
//! top of the map (largest y).

use crate::geometry::Pose2;
use crate::map::{Cell, OccupancyGrid};
use alloc::string::{String, ToString};
use alloc::vec::Vec;
use std::fs;
use std::path::{Path, PathBuf};

/// Why a map could not be loaded or saved. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not valid YAML: {msg}")]
    Yaml { path: PathBuf, msg: String },
    #[error("{path}: missing required key `{key}`")]
    MissingKey { path: PathBuf, key: &'static str },
    #[error("{path}: bad value for `{key}`: {msg}")]
    BadValue {
        path: PathBuf,
        key: &'static str,
        msg: String,
    },
    #[error("{path}: bad map image: {msg}")]
    Image { path: PathBuf, msg: String },
}

/// How pixel values become occupancy, as map_server's `mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

/// The YAML part of a map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMeta {
    /// The image path as written in the YAML.
    pub image: String,
    pub resolution: f64,
    pub origin: Pose2,
    pub negate: bool,
    pub occupied_thresh: f64,
    pub free_thresh: f64,
    pub mode: MapMode,
}

/// A loaded map: the tri-state grid plus map_server's occupancy values.
#[derive(Debug, Clone)]
pub struct RosMap {
    pub grid: OccupancyGrid,
    /// `nav_msgs/OccupancyGrid` data, bottom row first: −1 unknown, 0 free, 100 occupied, 1‥99
    /// in scale mode, the raw value in raw mode.
    pub values: Vec<i8>,
    pub meta: MapMeta,
    /// The resolved image file.
    pub image_path: PathBuf,
}

/// Loads `yaml_path` and the image it names (relative to the YAML's folder).
pub fn load_ros_map(yaml_path: &Path) -> Result<RosMap, MapError> {
    let text = fs::read_to_string(yaml_path).map_err(|source| MapError::Io {
        path: yaml_path.to_path_buf(),
        source,
    })?;
    let meta = parse_meta(yaml_path, &text)?;
    let image_path = yaml_path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&meta.image);
    let (grid, values) = load_image(&image_path, &meta)?;
    Ok(RosMap {
        grid,
        values,
        meta,
        image_path,
    })
}

/// Parses the YAML description (exposed for tests and tools that only need the metadata).
pub fn parse_meta(path: &Path, text: &str) -> Result<MapMeta, MapError> {
    use yaml_rust2::{Yaml, YamlLoader};
    let p = || path.to_path_buf();
    let docs = YamlLoader::load_from_str(text).map_err(|e| MapError::Yaml {
        path: p(),
        msg: e.to_string(),
    })?;
    let doc = match docs.into_iter().next() {
        Some(d @ Yaml::Hash(_)) => d,
        _ => {
            return Err(MapError::Yaml {
                path: p(),
                msg: "expected a mapping of keys".into(),
            })
        }
    };
    let get = |key: &'static str| -> Option<&Yaml> {
        match &doc[key] {
            Yaml::BadValue | Yaml::Null => None,
            v => Some(v),
        }
    };
    let number = |key: &'static str, v: &Yaml| -> Result<f64, MapError> {
        let x = match v {
            Yaml::Real(s) => s.parse::<f64>().ok(),
            Yaml::Integer(i) => Some(*i as f64),
            _ => None,
        };
        match x {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(MapError::BadValue {
                path: p(),
                key,
                msg: std::format!("expected a number, found {}", describe(v)),
            }),
        }
    };
    let required = |key: &'static str| get(key).ok_or(MapError::MissingKey { path: p(), key });

    let image = match required("image")? {
        Yaml::String(s) if !s.is_empty() => s.clone(),
        v => {
            return Err(MapError::BadValue {
                path: p(),
                key: "image",
                msg: std::format!("expected a file name, found {}", describe(v)),
            })
        }
    };
    let resolution = number("resolution", required("resolution")?)?;
    if resolution <= 0.0 {
        return Err(MapError::BadValue {
            path: p(),
            key: "resolution",
            msg: std::format!("must be positive, found {resolution}"),
        });
    }
    let origin = match required("origin")? {
        Yaml::Array(a) if a.len() == 3 => Pose2::new(
            number("origin", &a[0])?,
            number("origin", &a[1])?,
            number("origin", &a[2])?,
        ),
        v => {
            return Err(MapError::BadValue {
                path: p(),
                key: "origin",
                msg: std::format!("expected [x, y, yaw], found {}", describe(v)),
            })
        }
    };
    let negate = match get("negate") {
        None => false,
        Some(Yaml::Integer(0)) | Some(Yaml::Boolean(false)) => false,
        Some(Yaml::Integer(1)) | Some(Yaml::Boolean(true)) => true,
        Some(v) => {
            return Err(MapError::BadValue {
                path: p(),
                key: "negate",
                msg: std::format!("expected 0 or 1, found {}", describe(v)),
            })
        }
    };
    let occupied_thresh = number("occupied_thresh", required("occupied_thresh")?)?;
    let free_thresh = number("free_thresh", required("free_thresh")?)?;
    for (key, v) in [
        ("occupied_thresh", occupied_thresh),
        ("free_thresh", free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(MapError::BadValue {
                path: p(),
                key,
                msg: std::format!("must be within [0, 1], found {v}"),
            });
        }
    }
    if free_thresh > occupied_thresh {
        return Err(MapError::BadValue {
            path: p(),
            key: "free_thresh",
            msg: std::format!(
                "free_thresh {free_thresh} is above occupied_thresh {occupied_thresh}"
            ),
        });
    }
    let mode = match get("mode") {
        None => MapMode::Trinary,
        Some(Yaml::String(s)) => match s.as_str() {
            "trinary" => MapMode::Trinary,
            "scale" => MapMode::Scale,
            "raw" => MapMode::Raw,
            other => {
                return Err(MapError::BadValue {
                    path: p(),
                    key: "mode",
                    msg: std::format!("expected trinary, scale or raw, found `{other}`"),
                })
            }
        },
        Some(v) => {
            return Err(MapError::BadValue {
                path: p(),
                key: "mode",
                msg: std::format!("expected trinary, scale or raw, found {}", describe(v)),
            })
        }
    };
    Ok(MapMeta {
        image,
        resolution,
        origin,
        negate,
        occupied_thresh,
        free_thresh,
        mode,
    })
}

fn describe(v: &yaml_rust2::Yaml) -> String {
    use yaml_rust2::Yaml;
    match v {
        Yaml::Real(s) | Yaml::String(s) => std::format!("`{s}`"),
        Yaml::Integer(i) => std::format!("`{i}`"),
        Yaml::Boolean(b) => std::format!("`{b}`"),
        Yaml::Array(a) => std::format!("a list of {}", a.len()),
        Yaml::Hash(_) => "a mapping".into(),
        _ => "nothing".into(),
    }
}

fn load_image(path: &Path, meta: &MapMeta) -> Result<(OccupancyGrid, Vec<i8>), MapError> {
    let err = |msg: String| MapError::Image {
        path: path.to_path_buf(),
        msg,
    };
    let bytes = fs::read(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| err(e.to_string()))?
        .decode()
        .map_err(|e| err(e.to_string()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(err("image has no pixels".into()));
    }
    // Work in 16 bits so 16-bit PGMs keep their precision; `to_luma_alpha16` averages channels
    // by luminance weights, which is not what map_server does, so average by hand.
    let color = img.color();
    let has_alpha = color.has_alpha();
    let channels = color.channel_count() as usize;
    let colour_channels = if has_alpha { channels - 1 } else { channels };
    let raw = img.to_rgba16();
    let mut cells = Vec::with_capacity(w * h);
    let mut values = Vec::with_capacity(w * h);
    // Bottom row (largest image row) first.
    for row in (0..h).rev() {
        for col in 0..w {
            let px = raw.get_pixel(col as u32, row as u32).0;
            let sum: f64 = px[..colour_channels.min(3)]
                .iter()
                .map(|&c| c as f64 / 65535.0)
                .sum();
            let mut f = sum / colour_channels.min(3) as f64;
            if meta.negate {
                f = 1.0 - f;
            }
            let transparent = has_alpha && px[3] == 0;
            let (cell, value) = classify(f, transparent, meta);
            cells.push(cell);
            values.push(value);
        }
    }
    let grid = OccupancyGrid::from_cells(w, h, meta.resolution, meta.origin, cells)
        .ok_or_else(|| err("pixel count does not match the size".into()))?;
    Ok((grid, values))
}

/// `f` is the pixel's brightness in [0, 1] after `negate`.
fn classify(f: f64, transparent: bool, meta: &MapMeta) -> (Cell, i8) {
    if meta.mode == MapMode::Raw {
        let v = libm::round(f * 255.0) as i64;
        return match v {
            0..=100 => {
                let p = v as f64 / 100.0;
                let cell = if p > meta.occupied_thresh {
                    Cell::Occupied
                } else if p < meta.free_thresh {
                    Cell::Free
                } else {
                    Cell::Unknown
                };
                (cell, v as i8)
            }
            _ => (Cell::Unknown, -1),
        };
    }
    // Quantise to map_server's 8-bit scale so thresholds fall exactly where its do.
    let v8 = libm::round(f * 255.0);
    let p = (255.0 - v8) / 255.0;
    if p > meta.occupied_thresh {
        (Cell::Occupied, 100)
    } else if p < meta.free_thresh {
        (Cell::Free, 0)
    } else if meta.mode == MapMode::Trinary || transparent {
        (Cell::Unknown, -1)
    } else {
        let ratio = (p - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh);
        (Cell::Unknown, (1.0 + 98.0 * ratio) as i8)
    }
}

/// Writes `grid` as `dir/stem.pgm` (8-bit P5: free 254, occupied 0, unknown 205, as map_saver
/// does) and `dir/stem.yaml`, and returns the YAML's path.
pub fn save_ros_map(grid: &OccupancyGrid, dir: &Path, stem: &str) -> Result<PathBuf, MapError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| MapError::Io { path, source }
    };
    fs::create_dir_all(dir).map_err(io(dir))?;
    let pgm_path = dir.join(std::format!("{stem}.pgm"));
    let yaml_path = dir.join(std::format!("{stem}.yaml"));
    let (w, h) = (grid.width(), grid.height());
    let mut pgm = std::format!(
        "P5\n# CREATOR: shelf-mapper {:.3} m/pix\n{w} {h}\n255\n",
        grid.resolution()
    )
    .into_bytes();
    pgm.reserve(w * h);
    for cy in (0..h as i64).rev() {
        for cx in 0..w as i64 {
            pgm.push(match grid.get(cx, cy) {
                Cell::Free => 254,
                Cell::Occupied => 0,
                Cell::Unknown => 205,
            });
        }
    }
    fs::write(&pgm_path, pgm).map_err(io(&pgm_path))?;
    let o = grid.origin();
    let yaml = std::format!(
        "image: {stem}.pgm\nmode: trinary\nresolution: {}\norigin: [{}, {}, {}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        fmt_f64(grid.resolution()),
        fmt_f64(o.x),
        fmt_f64(o.y),
        fmt_f64(o.theta)
    );
    fs::write(&yaml_path, yaml).map_err(io(&yaml_path))?;
    Ok(yaml_path)
}

/// Always with a decimal point, so YAML reads it back as a float.
fn fmt_f64(v: f64) -> String {
    let s = std::format!("{v}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        s + ".0"
    }
}
