//! ROS `map_server` maps: a YAML description plus a PGM/PNG image, read and written exactly as
//! map_server interprets them.
//!
//! Interpretation (ROS1 `map_server/src/image_loader.cpp`; Nav2's `nav2_map_server/map_io.cpp`
//! agrees except where noted):
//! - The colour channels of a pixel are averaged. In `trinary` mode an alpha channel is averaged
//!   in with them (both implementations keep this "to preserve existing behavior"), so a
//!   grey+alpha pixel counts as `(3·grey + alpha)/4`; other modes ignore alpha.
//! - `negate` replaces the average `v` by `max − v`; then `p = (max − v)/max` (`max` is 255, or
//!   65535 for 16-bit images, which Nav2 reads at full depth).
//! - `p > occupied_thresh` is occupied, `p < free_thresh` free, anything else unknown. In `scale`
//!   mode the in-between values become `1 + 98·ratio` (ROS1; Nav2 rounds `100·ratio`) in
//!   [`RosMap::values`] and [`Cell::Unknown`] in the tri-state grid, as do in-between pixels
//!   that are fully transparent. (ROS1 takes an RGB image's blue channel for its alpha there;
//!   like Nav2, only a real alpha channel counts here.)
//! - In `raw` mode the (negated) average, truncated to an integer on the 0‥255 scale, is the
//!   occupancy percentage itself; values above 100 are unknown (Nav2's rule; ROS1 lets them wrap).
//!   The tri-state grid applies the thresholds to `value/100`.
//! - Image row 0 is the top of the map (largest y); `origin` is the pose of the lower-left cell.
//!
//! The YAML keys `image`, `resolution`, `origin`, `negate`, `occupied_thresh` and `free_thresh`
//! are required, as in both implementations; `mode` defaults to `trinary`. Beyond map_server,
//! the thresholds must lie in [0, 1] with `free_thresh ≤ occupied_thresh`.

use crate::geometry::Pose2;
use crate::map::{Cell, OccupancyGrid};
use alloc::string::{String, ToString};
use alloc::vec::Vec;
use std::fs;
use std::path::{Path, PathBuf};
use yaml_rust2::Yaml;

/// Why a map could not be loaded or saved. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a valid map description: {msg}")]
    Yaml { path: PathBuf, msg: String },
    #[error("{path}: missing required key `{key}`")]
    MissingKey { path: PathBuf, key: &'static str },
    #[error("{path}: bad value for `{key}`: {msg}")]
    BadValue {
        path: PathBuf,
        key: &'static str,
        msg: String,
    },
    #[error("{path}: cannot read the map image named in {yaml}: {source}")]
    ImageIo {
        path: PathBuf,
        yaml: PathBuf,
        source: std::io::Error,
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

/// Loads `yaml_path` and the image it names (relative to the YAML's folder unless absolute).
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
    let bytes = fs::read(&image_path).map_err(|source| MapError::ImageIo {
        path: image_path.clone(),
        yaml: yaml_path.to_path_buf(),
        source,
    })?;
    let (grid, values) = decode_map_image(&image_path, &bytes, &meta)?;
    Ok(RosMap {
        grid,
        values,
        meta,
        image_path,
    })
}

/// The keys map_server insists on, listed in errors about an empty description.
const REQUIRED_KEYS: &str = "image, resolution, origin, negate, occupied_thresh, free_thresh";

/// Parses the YAML description (exposed for tests and tools that only need the metadata).
pub fn parse_meta(path: &Path, text: &str) -> Result<MapMeta, MapError> {
    let keys = MetaKeys::parse(path, text)?;

    let image = match keys.required("image")? {
        Yaml::String(s) if !s.is_empty() => s.clone(),
        v => return Err(keys.bad("image", "expected a file name", v)),
    };
    let resolution = keys.number("resolution", keys.required("resolution")?)?;
    if resolution <= 0.0 {
        return Err(keys.bad_msg(
            "resolution",
            std::format!("must be positive (metres per cell), found {resolution}"),
        ));
    }
    let origin = match keys.required("origin")? {
        Yaml::Array(a) if a.len() == 3 => Pose2::new(
            keys.number("origin", &a[0])?,
            keys.number("origin", &a[1])?,
            keys.number("origin", &a[2])?,
        ),
        v => return Err(keys.bad("origin", "expected [x, y, yaw] (three numbers)", v)),
    };
    // map_server reads `negate` as an integer (non-zero is true); Nav2 also takes a boolean.
    let negate = match keys.required("negate")? {
        Yaml::Integer(i) => *i != 0,
        Yaml::Boolean(b) => *b,
        Yaml::String(s) if s.trim().parse::<i64>().is_ok() => s.trim() != "0",
        v => return Err(keys.bad("negate", "expected 0 or 1", v)),
    };
    let occupied_thresh = keys.number("occupied_thresh", keys.required("occupied_thresh")?)?;
    let free_thresh = keys.number("free_thresh", keys.required("free_thresh")?)?;
    for (key, v) in [
        ("occupied_thresh", occupied_thresh),
        ("free_thresh", free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(keys.bad_msg(key, std::format!("must be within [0, 1], found {v}")));
        }
    }
    if free_thresh > occupied_thresh {
        return Err(keys.bad_msg(
            "free_thresh",
            std::format!("free_thresh {free_thresh} is above occupied_thresh {occupied_thresh}"),
        ));
    }
    let mode_msg = "expected trinary, scale or raw";
    let mode = match keys.optional("mode")? {
        None => MapMode::Trinary,
        Some(Yaml::String(s)) => match s.as_str() {
            "trinary" => MapMode::Trinary,
            "scale" => MapMode::Scale,
            "raw" => MapMode::Raw,
            _ => return Err(keys.bad_msg("mode", std::format!("{mode_msg}, found `{s}`"))),
        },
        Some(v) => return Err(keys.bad("mode", mode_msg, v)),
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

/// The top-level mapping of a map description, with error helpers that name the file.
struct MetaKeys<'a> {
    path: &'a Path,
    hash: yaml_rust2::yaml::Hash,
}

impl<'a> MetaKeys<'a> {
    fn parse(path: &'a Path, text: &str) -> Result<Self, MapError> {
        let yaml_err = |msg: String| MapError::Yaml {
            path: path.to_path_buf(),
            msg,
        };
        let docs =
            yaml_rust2::YamlLoader::load_from_str(text).map_err(|e| yaml_err(e.to_string()))?;
        match docs.into_iter().next() {
            Some(Yaml::Hash(hash)) => Ok(Self { path, hash }),
            None | Some(Yaml::Null) => Err(yaml_err(std::format!(
                "the file is empty; expected a mapping with the keys {REQUIRED_KEYS}"
            ))),
            Some(other) => Err(yaml_err(std::format!(
                "expected a mapping with the keys {REQUIRED_KEYS}, found {}",
                describe(&other)
            ))),
        }
    }

    /// `None` when the key is absent; a key written without a value is an error.
    fn optional(&self, key: &'static str) -> Result<Option<&Yaml>, MapError> {
        match self.hash.get(&Yaml::String(key.into())) {
            None => Ok(None),
            Some(Yaml::Null) => Err(self.bad_msg(key, "the key has no value".into())),
            Some(v) => Ok(Some(v)),
        }
    }

    fn required(&self, key: &'static str) -> Result<&Yaml, MapError> {
        self.optional(key)?.ok_or(MapError::MissingKey {
            path: self.path.to_path_buf(),
            key,
        })
    }

    /// A finite number; quoted numbers are accepted as yaml-cpp (map_server's parser) does.
    fn number(&self, key: &'static str, v: &Yaml) -> Result<f64, MapError> {
        let x = match v {
            Yaml::Real(_) => v.as_f64(),
            Yaml::Integer(i) => Some(*i as f64),
            Yaml::String(s) => s.trim().parse::<f64>().ok(),
            _ => None,
        };
        match x {
            Some(x) if x.is_finite() => Ok(x),
            Some(_) => Err(self.bad(key, "expected a finite number", v)),
            None => Err(self.bad(key, "expected a number", v)),
        }
    }

    fn bad(&self, key: &'static str, expected: &str, found: &Yaml) -> MapError {
        self.bad_msg(key, std::format!("{expected}, found {}", describe(found)))
    }

    fn bad_msg(&self, key: &'static str, msg: String) -> MapError {
        MapError::BadValue {
            path: self.path.to_path_buf(),
            key,
            msg,
        }
    }
}

fn describe(v: &Yaml) -> String {
    match v {
        Yaml::String(s) if s.is_empty() => "an empty string".into(),
        Yaml::Real(s) | Yaml::String(s) => std::format!("`{s}`"),
        Yaml::Integer(i) => std::format!("`{i}`"),
        Yaml::Boolean(b) => std::format!("`{b}`"),
        Yaml::Array(a) => std::format!("a list of {}", a.len()),
        Yaml::Hash(_) => "a mapping".into(),
        _ => "nothing".into(),
    }
}

/// Decodes the image bytes read from `path` and classifies every pixel per `meta`.
fn decode_map_image(
    path: &Path,
    bytes: &[u8],
    meta: &MapMeta,
) -> Result<(OccupancyGrid, Vec<i8>), MapError> {
    let err = |msg: String| MapError::Image {
        path: path.to_path_buf(),
        msg,
    };
    if bytes.is_empty() {
        return Err(err("the file is empty".into()));
    }
    let format = match image::guess_format(bytes) {
        Ok(f @ (image::ImageFormat::Png | image::ImageFormat::Pnm)) => f,
        Ok(other) => {
            return Err(err(std::format!(
                "is a {other:?} image; only PGM/PNM and PNG maps are supported"
            )))
        }
        Err(_) => {
            return Err(err(
                "not a PGM or PNG image (unrecognised file signature)".into()
            ))
        }
    };
    let img = image::ImageReader::with_format(std::io::Cursor::new(bytes), format)
        .decode()
        .map_err(|e| match e {
            image::ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
                err("cannot decode: the file is truncated (it ends before the last pixel)".into())
            }
            e => err(std::format!("cannot decode (corrupt?): {e}")),
        })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(err("the image has no pixels".into()));
    }
    let has_alpha = img.color().has_alpha();
    // Keep 8-bit images on the 0‥255 scale so the arithmetic is map_server's to the last bit.
    let eight_bit = img.color().bytes_per_pixel() == img.color().channel_count();
    let (pixels, max): (Vec<[u32; 4]>, f64) = if eight_bit {
        let rgba = img.to_rgba8();
        (rgba.pixels().map(|p| p.0.map(u32::from)).collect(), 255.0)
    } else {
        let rgba = img.to_rgba16();
        (rgba.pixels().map(|p| p.0.map(u32::from)).collect(), 65535.0)
    };
    let mut cells = Vec::with_capacity(w * h);
    let mut values = Vec::with_capacity(w * h);
    // Bottom image row (largest row index) first.
    for row in pixels.chunks_exact(w).rev() {
        for &[r, g, b, a] in row {
            let with_alpha = has_alpha && meta.mode == MapMode::Trinary;
            let (sum, n) = if with_alpha {
                (r + g + b + a, 4.0)
            } else {
                (r + g + b, 3.0)
            };
            let mut avg = sum as f64 / n;
            if meta.negate {
                avg = max - avg;
            }
            let (cell, value) = classify(avg, max, has_alpha && a == 0, meta);
            cells.push(cell);
            values.push(value);
        }
    }
    let grid = OccupancyGrid::from_cells(w, h, meta.resolution, meta.origin, cells)
        .ok_or_else(|| err("pixel count does not match the image size".into()))?;
    Ok((grid, values))
}

/// `avg` is the pixel's channel average after `negate`, on the scale `0‥max`.
fn classify(avg: f64, max: f64, transparent: bool, meta: &MapMeta) -> (Cell, i8) {
    let thresholds = |p: f64| {
        if p > meta.occupied_thresh {
            Some(Cell::Occupied)
        } else if p < meta.free_thresh {
            Some(Cell::Free)
        } else {
            None
        }
    };
    if meta.mode == MapMode::Raw {
        let v = libm::trunc(avg * 255.0 / max) as i64;
        return match v {
            0..=100 => (
                thresholds(v as f64 / 100.0).unwrap_or(Cell::Unknown),
                v as i8,
            ),
            _ => (Cell::Unknown, -1),
        };
    }
    let p = (max - avg) / max;
    match thresholds(p) {
        Some(Cell::Occupied) => (Cell::Occupied, 100),
        Some(_) => (Cell::Free, 0),
        None if meta.mode == MapMode::Trinary || transparent => (Cell::Unknown, -1),
        None => {
            let span = meta.occupied_thresh - meta.free_thresh;
            let ratio = if span > 0.0 {
                (p - meta.free_thresh) / span
            } else {
                0.0
            };
            (Cell::Unknown, (1.0 + 98.0 * ratio) as i8)
        }
    }
}

/// Writes `grid` as `dir/stem.pgm` (8-bit P5: free 254, occupied 0, unknown 205, as map_saver
/// does) and `dir/stem.yaml`, and returns the YAML's path.
pub fn save_ros_map(grid: &OccupancyGrid, dir: &Path, stem: &str) -> Result<PathBuf, MapError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| MapError::Write { path, source }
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
