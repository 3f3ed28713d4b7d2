//! The simulated camera's renderer: one ray per pixel through the calibrated pinhole, against
//! the stocked shelf faces, the map's fixtures (walls and unstocked shelving, from the grid),
//! boxes (prisms) and people (cylinders), the floor and the ceiling. Then the camera's own
//! effects: motion blur along the image rows, exposure (gain) drift, sensor noise.
//!
//! Geometry that varies only along the ground (faces, fixtures, boxes, people) is intersected
//! once per image column when the camera is upright (no pitch or roll: every column's rays
//! share one azimuth), and once per quarter pixel of azimuth when it is tilted.

use super::assets::SceneAssets;
use crate::world::boxes::BoxObstacle;
use crate::world::lidar::{Circle, LidarScene};
use crate::world::scene::Scene;
use image::RgbImage;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::camera::CameraCalibration;
use shared::camera_link::FrameMsg;
use shared::geometry::{Point2, Pose2};
use std::sync::Arc;

/// Heights the laser world does not have (its boxes and people are 2-D).
pub const BOX_HEIGHT_M: f64 = 0.35;
pub const PERSON_HEIGHT_M: f64 = 1.7;
/// Walls and unstocked shelving from the grid.
pub const FIXTURE_HEIGHT_M: f64 = 1.9;
pub const CEILING_M: f64 = 3.0;
/// Level-board thickness below each facing row.
const BOARD_M: f64 = 0.03;
/// A grid hit this close in front of a stocked face is that shelf's own cells.
const SHELF_CELLS_M: f64 = 0.15;
/// Width of the metal frame at a glass door's edges.
const GLASS_FRAME_M: f64 = 0.015;
/// How much of the scene glass lets through (the rest is haze and reflection).
const GLASS_TRANSMISSION: f32 = 0.62;

const BACKBOARD: [f32; 3] = [66.0, 60.0, 55.0];
const BOARD: [f32; 3] = [196.0, 196.0, 190.0];
const BOARD_LIP: [f32; 3] = [120.0, 120.0, 118.0];
const FIXTURE: [f32; 3] = [168.0, 163.0, 150.0];
const FLOOR: [f32; 3] = [190.0, 186.0, 176.0];
const GROUT: [f32; 3] = [140.0, 138.0, 132.0];
const CEILING: [f32; 3] = [222.0, 222.0, 216.0];
const BEYOND: [f32; 3] = [92.0, 92.0, 98.0];
const CARDBOARD: [f32; 3] = [176.0, 136.0, 88.0];
const GLASS_HAZE: [f32; 3] = [150.0, 158.0, 165.0];
const GLASS_FRAME: [f32; 3] = [70.0, 72.0, 76.0];
const FLOOR_TILE_M: f64 = 0.5;

/// The camera's own behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    pub seed: u64,
    /// Shutter time: motion blur is the image motion during it.
    pub exposure_s: f64,
    /// Standard deviation of the per-channel sensor noise, in 8-bit levels.
    pub noise_sigma: f64,
    /// Peak relative gain change of the auto-exposure's slow drift.
    pub gain_drift: f64,
    pub jpeg_quality: u8,
}

impl Default for CameraParams {
    /// A machine-vision camera indoors: 8 ms shutter, a little noise, ±10 % exposure drift.
    fn default() -> Self {
        Self {
            seed: 0,
            exposure_s: 0.008,
            noise_sigma: 2.5,
            gain_drift: 0.1,
            jpeg_quality: 85,
        }
    }
}

impl CameraParams {
    /// No blur, noise or drift: the geometry alone (tests).
    pub fn ideal() -> Self {
        Self {
            exposure_s: 0.0,
            noise_sigma: 0.0,
            gain_drift: 0.0,
            ..Self::default()
        }
    }
}

/// The world at one instant as the camera needs it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CameraView {
    /// The robot's true pose (map frame).
    pub pose: Pose2,
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
    pub boxes: Vec<BoxObstacle>,
    pub people: Vec<Circle>,
}

#[derive(Debug, thiserror::Error)]
pub enum CameraSetupError {
    #[error(
        "camera intrinsics {0}: need a size within 1..=8192 and positive finite focal lengths"
    )]
    Intrinsics(String),
    #[error("camera parameters: exposure, noise and drift must be finite and not negative")]
    Params,
}

/// Renders frames for one calibrated camera in one stocked store.
pub struct SimCamera {
    calib: CameraCalibration,
    assets: Arc<SceneAssets>,
    params: CameraParams,
    /// Phases of the two drift sinusoids, from the seed.
    phases: [f64; 2],
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    /// A stocked face; `first..first + count` index the column's facing list.
    Face {
        face: u32,
        along: f64,
        first: u32,
        count: u32,
    },
    Fixture,
    Box {
        exit_s: f64,
        shade: f32,
    },
    Person {
        index: u32,
        shade: f32,
    },
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    /// Horizontal distance from the camera.
    s: f64,
    kind: Kind,
}

/// The vertical surfaces along one horizontal direction, nearest first.
#[derive(Debug, Default)]
struct Column {
    hits: Vec<Hit>,
    facings: Vec<u32>,
}

/// Where a pixel finds its column of surfaces.
enum Columns {
    /// Upright camera: one column per image column, exact.
    PerImageColumn(Vec<Column>),
    /// Tilted camera: columns at fixed steps of azimuth, each pixel using its nearest.
    ByAzimuth(AzimuthColumns),
    /// Every pixel on its own: the exact reference, and a tilt the binning does not cover (the
    /// view nearly straight down or up).
    PerPixel,
}

/// Columns every `step` radians of azimuth from `first`, measured from the optical axis's
/// horizontal direction `axis` (unit).
struct AzimuthColumns {
    axis: [f64; 2],
    first: f64,
    step: f64,
    columns: Vec<Column>,
}

impl AzimuthColumns {
    /// Azimuth of the horizontal direction `d` from the axis, in (−π, π].
    fn azimuth(axis: [f64; 2], d: [f64; 2]) -> f64 {
        let cross = axis[0] * d[1] - axis[1] * d[0];
        let dot = axis[0] * d[0] + axis[1] * d[1];
        cross.atan2(dot)
    }

    fn nearest(&self, d: [f64; 2]) -> &Column {
        let i = ((Self::azimuth(self.axis, d) - self.first) / self.step).round();
        let last = self.columns.len() - 1;
        &self.columns[(i.max(0.0) as usize).min(last)]
    }
}

impl SimCamera {
    pub fn new(
        calib: CameraCalibration,
        assets: Arc<SceneAssets>,
        params: CameraParams,
    ) -> Result<Self, CameraSetupError> {
        let k = calib.intrinsics;
        let ok_f = |f: f64| f.is_finite() && f > 0.0;
        if !(1..=8192).contains(&k.width)
            || !(1..=8192).contains(&k.height)
            || !ok_f(k.fx)
            || !ok_f(k.fy)
            || !k.cx.is_finite()
            || !k.cy.is_finite()
        {
            return Err(CameraSetupError::Intrinsics(format!("{k:?}")));
        }
        let ok_p = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok_p(params.exposure_s) && ok_p(params.noise_sigma) && ok_p(params.gain_drift)) {
            return Err(CameraSetupError::Params);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ 0x6361_6d65_7261);
        let tau = std::f64::consts::TAU;
        let phases = [rng.random::<f64>() * tau, rng.random::<f64>() * tau];
        Ok(Self {
            calib,
            assets,
            params,
            phases,
        })
    }

    pub fn calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    pub fn params(&self) -> &CameraParams {
        &self.params
    }

    /// Relative exposure at time `t_s`: two slow incommensurate sinusoids (auto-exposure
    /// hunting as the scene's brightness changes).
    pub fn gain(&self, t_s: f64) -> f64 {
        let tau = std::f64::consts::TAU;
        1.0 + self.params.gain_drift
            * (0.6 * (tau * t_s / 41.0 + self.phases[0]).sin()
                + 0.4 * (tau * t_s / 13.0 + self.phases[1]).sin())
    }

    /// The camera's optical centre (map frame, z up) and its camera-to-map rotation.
    fn camera_pose(&self, robot: Pose2) -> ([f64; 3], [[f64; 3]; 3]) {
        let m = &self.calib.mount;
        let (s, c) = robot.theta.sin_cos();
        let origin = [
            robot.x + c * m.x - s * m.y,
            robot.y + s * m.x + c * m.y,
            m.z,
        ];
        let r = m.rotation();
        let mut rot = [[0.0; 3]; 3];
        for j in 0..3 {
            rot[0][j] = c * r[0][j] - s * r[1][j];
            rot[1][j] = s * r[0][j] + c * r[1][j];
            rot[2][j] = r[2][j];
        }
        (origin, rot)
    }

    /// The frame seen from `view` at time `t_s` (drift and noise depend on it; the same seed,
    /// view and time give the same image).
    pub fn render(&self, view: &CameraView, t_s: f64) -> RgbImage {
        self.render_with(view, t_s, false)
    }

    /// [`Self::render`] with every pixel's surfaces found along its own azimuth: exact, and six
    /// times slower for a tilted camera; the reference its azimuth bins are checked against.
    pub fn render_per_pixel(&self, view: &CameraView, t_s: f64) -> RgbImage {
        self.render_with(view, t_s, true)
    }

    fn render_with(&self, view: &CameraView, t_s: f64, per_pixel: bool) -> RgbImage {
        let k = self.calib.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let (o, rot) = self.camera_pose(view.pose);
        let scene = LidarScene::new(
            Arc::clone(&self.assets.walls),
            Pose2::new(o[0], o[1], 0.0),
            Arc::from([]),
            Vec::new(),
        );
        let ray_map = |u: f64, v: f64| {
            let r = k.ray(u, v);
            [
                rot[0][0] * r[0] + rot[0][1] * r[1] + rot[0][2] * r[2],
                rot[1][0] * r[0] + rot[1][1] * r[1] + rot[1][2] * r[2],
                rot[2][0] * r[0] + rot[2][1] * r[1] + rot[2][2] * r[2],
            ]
        };
        // Camera "down" straight down: the mount has no pitch or roll, and a column's rays share
        // one azimuth.
        let upright = rot[0][1].abs() < 1e-9 && rot[1][1].abs() < 1e-9;
        let columns = if per_pixel {
            Columns::PerPixel
        } else if upright {
            Columns::PerImageColumn(
                (0..w)
                    .map(|x| {
                        let d = ray_map(x as f64 + 0.5, k.cy);
                        self.column(&scene, view, [o[0], o[1]], [d[0], d[1]])
                    })
                    .collect(),
            )
        } else {
            self.azimuth_columns(&scene, view, o, &ray_map)
                .unwrap_or(Columns::PerPixel)
        };
        let mut color = vec![[0f32; 3]; w * h];
        let mut depth = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let d = ray_map(x as f64 + 0.5, y as f64 + 0.5);
                let own;
                let col = match &columns {
                    Columns::PerImageColumn(c) => &c[x],
                    Columns::ByAzimuth(b) => b.nearest([d[0], d[1]]),
                    Columns::PerPixel => {
                        own = self.column(&scene, view, [o[0], o[1]], [d[0], d[1]]);
                        &own
                    }
                };
                let (c, t) = self.shade(o, d, col);
                color[y * w + x] = c;
                depth[y * w + x] = t as f32;
            }
        }
        self.blur(&mut color, &depth, w, view);
        self.finish(&color, w, h, t_s)
    }

    /// Renders and JPEG-encodes one frame stamped `stamp_ns` (the in-process transport passes
    /// simulated time, the socket server CLOCK_MONOTONIC).
    pub fn frame(
        &self,
        view: &CameraView,
        stamp_ns: u64,
        seq: u64,
    ) -> Result<FrameMsg, image::ImageError> {
        let img = self.render(view, stamp_ns as f64 * 1e-9);
        Ok(FrameMsg {
            seq,
            stamp_ns,
            width: img.width(),
            height: img.height(),
            jpeg: self.encode(&img)?,
        })
    }

    pub fn encode(&self, img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
        let mut out = Vec::with_capacity(img.len() / 8);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, self.params.jpeg_quality)
            .encode_image(img)?;
        Ok(out)
    }

    /// Columns for a tilted camera, a quarter pixel of azimuth apart: the surfaces along a
    /// horizontal direction do not depend on elevation, and a pixel then lands at most an eighth
    /// of a pixel from its own azimuth — the per-pixel cast costs six times more. `None` when
    /// the optical axis is nearly vertical or the frame spans too wide an azimuth to bin.
    fn azimuth_columns(
        &self,
        scene: &LidarScene,
        view: &CameraView,
        o: [f64; 3],
        ray_map: &impl Fn(f64, f64) -> [f64; 3],
    ) -> Option<Columns> {
        let k = self.calib.intrinsics;
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let c = ray_map(k.cx, k.cy);
        let n = c[0].hypot(c[1]);
        if n < 0.2 * c[2].abs() {
            return None;
        }
        let axis = [c[0] / n, c[1] / n];
        // The azimuth is monotonic along image rows and columns, so the border holds its range.
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..=64 {
            let f = f64::from(i) / 64.0;
            for (u, v) in [(f * w, 0.0), (f * w, h), (0.0, f * h), (w, f * h)] {
                let d = ray_map(u, v);
                if d[0].hypot(d[1]) < 1e-9 {
                    return None;
                }
                let a = AzimuthColumns::azimuth(axis, [d[0], d[1]]);
                lo = lo.min(a);
                hi = hi.max(a);
            }
        }
        let step = 0.25 / k.fx;
        let count = ((hi - lo) / step).ceil() as usize + 1;
        if hi - lo >= std::f64::consts::PI || count > 16 * k.width as usize {
            return None;
        }
        let columns = (0..count)
            .map(|i| {
                let (s, c) = (lo + i as f64 * step).sin_cos();
                let d = [axis[0] * c - axis[1] * s, axis[0] * s + axis[1] * c];
                self.column(scene, view, [o[0], o[1]], d)
            })
            .collect();
        Some(Columns::ByAzimuth(AzimuthColumns {
            axis,
            first: lo,
            step,
            columns,
        }))
    }

    /// Every vertical surface the horizontal ray from `o` along `d` (not unit) crosses.
    fn column(&self, scene: &LidarScene, view: &CameraView, o: [f64; 2], d: [f64; 2]) -> Column {
        let mut col = Column::default();
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if n < 1e-12 {
            return col;
        }
        let u = Point2::new(d[0] / n, d[1] / n);
        let from = Point2::new(o[0], o[1]);
        let mut nearest_face = f64::INFINITY;
        for (i, f) in self.assets.faces.iter().enumerate() {
            // Only the aisle side of a face is stocked.
            let facing = u.dot(f.normal);
            if facing >= -1e-9 {
                continue;
            }
            let s = (f.start - from).dot(f.normal) / facing;
            if s <= 0.0 {
                continue;
            }
            let along = (from + u * s - f.start).dot(f.dir);
            if !(0.0..=f.length).contains(&along) {
                continue;
            }
            let first = col.facings.len() as u32;
            f.covering(along, &mut col.facings);
            let count = col.facings.len() as u32 - first;
            nearest_face = nearest_face.min(s);
            col.hits.push(Hit {
                s,
                kind: Kind::Face {
                    face: i as u32,
                    along,
                    first,
                    count,
                },
            });
        }
        if let Some(s) = scene.range(u.y.atan2(u.x)) {
            if s < nearest_face - SHELF_CELLS_M {
                col.hits.push(Hit {
                    s,
                    kind: Kind::Fixture,
                });
            }
        }
        for b in &view.boxes {
            if let Some((s0, s1, shade)) = box_span(b, from, u) {
                col.hits.push(Hit {
                    s: s0,
                    kind: Kind::Box { exit_s: s1, shade },
                });
            }
        }
        for (i, p) in view.people.iter().enumerate() {
            let Some(s) = p.ray(from, u.y.atan2(u.x)) else {
                continue;
            };
            let at = from + u * s;
            let normal = (at - p.center).normalized();
            let shade = (0.45 + 0.55 * (-normal.dot(u)).max(0.0)) as f32;
            col.hits.push(Hit {
                s,
                kind: Kind::Person {
                    index: i as u32,
                    shade,
                },
            });
        }
        col.hits.sort_by(|a, b| a.s.total_cmp(&b.s));
        col
    }

    /// Colour and optical-axis depth of the ray `o + t·d` (`d` has camera-frame z = 1).
    fn shade(&self, o: [f64; 3], d: [f64; 3], col: &Column) -> ([f32; 3], f64) {
        let hlen = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let t_plane = if d[2] < -1e-12 {
            -o[2] / d[2]
        } else if d[2] > 1e-12 {
            (CEILING_M - o[2]) / d[2]
        } else {
            f64::INFINITY
        };
        if hlen > 1e-12 {
            for hit in &col.hits {
                let t = hit.s / hlen;
                if t >= t_plane {
                    break;
                }
                let z = o[2] + t * d[2];
                if z < 0.0 {
                    continue;
                }
                match hit.kind {
                    Kind::Face {
                        face,
                        along,
                        first,
                        count,
                    } => {
                        let f = &self.assets.faces[face as usize];
                        if z <= f.top {
                            let ids = &col.facings[first as usize..(first + count) as usize];
                            return (self.face_color(face as usize, along, z, t, ids, o), t);
                        }
                    }
                    Kind::Fixture => {
                        if z <= FIXTURE_HEIGHT_M {
                            let light = (0.85 + 0.1 * z / FIXTURE_HEIGHT_M) as f32;
                            return (scale(FIXTURE, light), t);
                        }
                    }
                    Kind::Box { exit_s, shade } => {
                        if z <= BOX_HEIGHT_M {
                            return (scale(CARDBOARD, shade), t);
                        }
                        // Over the near edge: the top if the ray comes down onto it.
                        if d[2] < 0.0 {
                            let t_top = (BOX_HEIGHT_M - o[2]) / d[2];
                            if t_top * hlen <= exit_s {
                                return (scale(CARDBOARD, 1.08), t_top);
                            }
                        }
                    }
                    Kind::Person { index, shade } => {
                        if z <= PERSON_HEIGHT_M {
                            let c = person_color(index as usize, z);
                            return (scale(c, shade), t);
                        }
                    }
                }
            }
        }
        if t_plane.is_finite() {
            let p = [o[0] + t_plane * d[0], o[1] + t_plane * d[1]];
            if d[2] < 0.0 {
                (floor_color(p), t_plane)
            } else {
                (CEILING, t_plane)
            }
        } else {
            (BEYOND, 1e3)
        }
    }

    fn face_color(
        &self,
        face: usize,
        along: f64,
        z: f64,
        t: f64,
        ids: &[u32],
        o: [f64; 3],
    ) -> [f32; 3] {
        let f = &self.assets.faces[face];
        let mut c = BACKBOARD;
        let mut found = false;
        for &i in ids {
            let p = &f.facings[i as usize];
            if z >= p.bottom && z <= p.top {
                let fu = (along - p.along0) / (p.along1 - p.along0);
                let fv = (p.top - z) / (p.top - p.bottom);
                let px_across = (p.along1 - p.along0) * self.calib.intrinsics.fx / t.max(1e-3);
                let tex = self.assets.textures[p.texture].sample(fu, fv, px_across);
                c = [f32::from(tex[0]), f32::from(tex[1]), f32::from(tex[2])];
                found = true;
                break;
            }
        }
        if !found {
            for &b in &f.boards {
                if z < b && z >= b - BOARD_M {
                    c = if z < b - 0.75 * BOARD_M {
                        BOARD_LIP
                    } else {
                        BOARD
                    };
                    break;
                }
            }
        }
        // Ceiling lights: the upper shelves are a little brighter.
        let light = (0.92 + 0.08 * (z / 2.0).min(1.0)) as f32;
        c = scale(c, light);
        if let Some(span) = f.in_glass(along) {
            if along - span.start_m < GLASS_FRAME_M || span.end_m - along < GLASS_FRAME_M {
                return GLASS_FRAME;
            }
            // The camera's own position along the face moves the reflection as it drives by.
            let cam_along = (Point2::new(o[0], o[1]) - f.start).dot(f.dir);
            let phase = (along * 0.8 + z * 0.9 - cam_along * 0.45) / 1.1;
            let streak = (0.5 + 0.5 * (std::f64::consts::TAU * phase).sin()).powi(6) as f32;
            let tr = GLASS_TRANSMISSION;
            for ch in 0..3 {
                c[ch] = c[ch] * tr + GLASS_HAZE[ch] * (1.0 - tr) + 55.0 * streak;
            }
        }
        c
    }

    /// Horizontal box blur of each pixel over the distance its scene point moves across the
    /// image during the exposure (translation: `v·T·fx / depth`; rotation: `ω·T·fx`).
    fn blur(&self, color: &mut [[f32; 3]], depth: &[f32], w: usize, view: &CameraView) {
        let k = self.calib.intrinsics;
        let tr = view.speed_mps.abs() * self.params.exposure_s * k.fx;
        let rot = view.yaw_rate_radps.abs() * self.params.exposure_s * k.fx;
        if !(tr.is_finite() && rot.is_finite()) || tr + rot < 0.05 {
            return;
        }
        let mut prefix = vec![[0f64; 3]; w + 1];
        for (row, drow) in color.chunks_mut(w).zip(depth.chunks(w)) {
            for x in 0..w {
                for ch in 0..3 {
                    prefix[x + 1][ch] = prefix[x][ch] + f64::from(row[x][ch]);
                }
            }
            // The integral of the row (piecewise constant) up to `p` ∈ [0, w].
            let at = |p: f64| {
                let i = (p.floor() as usize).min(w - 1);
                let (lo, hi, f) = (prefix[i], prefix[i + 1], p - i as f64);
                [
                    lo[0] + f * (hi[0] - lo[0]),
                    lo[1] + f * (hi[1] - lo[1]),
                    lo[2] + f * (hi[2] - lo[2]),
                ]
            };
            for x in 0..w {
                let len = (tr / f64::from(drow[x]).max(0.05) + rot).min(w as f64);
                if len < 0.05 {
                    continue;
                }
                let c = x as f64 + 0.5;
                let (a, b) = ((c - len / 2.0).max(0.0), (c + len / 2.0).min(w as f64));
                let (ia, ib) = (at(a), at(b));
                let inv = 1.0 / (b - a);
                for (ch, v) in row[x].iter_mut().enumerate() {
                    *v = ((ib[ch] - ia[ch]) * inv) as f32;
                }
            }
        }
    }

    /// Gain, noise and quantisation. The noise is seeded by the seed and the frame's time.
    fn finish(&self, color: &[[f32; 3]], w: usize, h: usize, t_s: f64) -> RgbImage {
        let gain = self.gain(t_s) as f32;
        let sigma = self.params.noise_sigma as f32;
        let frame_seed = self.params.seed
            ^ (t_s * 1e6)
                .round()
                .to_bits()
                .wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let mut rng = ChaCha8Rng::seed_from_u64(frame_seed);
        // The sum of two uniform bytes, centred: triangular, variance 2·(256² − 1)/12.
        let per_unit = sigma / (2.0f32 * (65535.0 / 12.0)).sqrt();
        let mut out = RgbImage::new(w as u32, h as u32);
        for (px, c) in out.pixels_mut().zip(color) {
            let bits = if sigma > 0.0 { rng.next_u64() } else { 0 };
            for (ch, (out, value)) in px.0.iter_mut().zip(c).enumerate() {
                let noise = if sigma > 0.0 {
                    let a = ((bits >> (16 * ch)) & 0xff) as f32;
                    let b = ((bits >> (16 * ch + 8)) & 0xff) as f32;
                    (a + b - 255.0) * per_unit
                } else {
                    0.0
                };
                *out = (value * gain + noise).round().clamp(0.0, 255.0) as u8;
            }
        }
        out
    }
}

/// Entry and exit distances of the horizontal ray through a box, and the entry face's shading
/// (Lambert on the face normal).
fn box_span(b: &BoxObstacle, from: Point2, u: Point2) -> Option<(f64, f64, f32)> {
    let (s, c) = b.yaw.sin_cos();
    let rel = from - b.center;
    let o = [c * rel.x + s * rel.y, -s * rel.x + c * rel.y];
    let dir = [c * u.x + s * u.y, -s * u.x + c * u.y];
    let half = [0.5 * b.size[0], 0.5 * b.size[1]];
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut axis = 0;
    for k in 0..2 {
        if dir[k].abs() < 1e-15 {
            if o[k].abs() > half[k] {
                return None;
            }
            continue;
        }
        let (a, bb) = ((-half[k] - o[k]) / dir[k], (half[k] - o[k]) / dir[k]);
        let (lo, hi) = (a.min(bb), a.max(bb));
        if lo > t0 {
            t0 = lo;
            axis = k;
        }
        t1 = t1.min(hi);
    }
    if t0 > t1 || t1 <= 0.0 {
        return None;
    }
    let shade = (0.5 + 0.5 * dir[axis].abs()) as f32;
    Some((t0.max(0.0), t1, shade))
}

fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

fn floor_color(p: [f64; 2]) -> [f32; 3] {
    let gx = p[0] / FLOOR_TILE_M;
    let gy = p[1] / FLOOR_TILE_M;
    let (fx, fy) = (gx - gx.floor(), gy - gy.floor());
    let grout = 0.012 / FLOOR_TILE_M;
    if fx < grout || fy < grout {
        return GROUT;
    }
    // Tiles differ a little in shade.
    let hsh =
        (gx.floor() as i64).wrapping_mul(73_856_093) ^ (gy.floor() as i64).wrapping_mul(19_349_663);
    let k = 0.96 + 0.06 * ((hsh.rem_euclid(97)) as f32 / 97.0);
    scale(FLOOR, k)
}

/// Clothes per person (from their index), skin above the shoulders, darker trousers.
fn person_color(index: usize, z: f64) -> [f32; 3] {
    const SHIRTS: [[f32; 3]; 5] = [
        [40.0, 70.0, 140.0],
        [150.0, 40.0, 45.0],
        [60.0, 120.0, 70.0],
        [200.0, 190.0, 170.0],
        [90.0, 60.0, 110.0],
    ];
    if z > 1.48 {
        [205.0, 160.0, 130.0]
    } else if z < 0.85 {
        [45.0, 48.0, 60.0]
    } else {
        SHIRTS[index % SHIRTS.len()]
    }
}
