//! A detection's image position → a point on a shelf face in the map frame (paper IV-D): the
//! camera ray through the pixel meets the shelf face where the laser scan synced to the frame
//! saw it, and the robot pose takes the point to the map.

use crate::result::{Evidence, SoftLabel};
use crate::side::ShelfSide;
use shared::camera::CameraCalibration;
use shared::geometry::{Point2, Pose2};

/// What recognition hands over for one object candidate in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageDetection {
    /// Pixel of the object's centre.
    pub u: f64,
    pub v: f64,
    /// Top classes with their probabilities (eq. 6; renormalised here).
    pub labels: Vec<SoftLabel>,
    /// Heatmap peak: how much this sighting counts when merged with others.
    pub score: f64,
    /// The box's width and height in pixels, and the catalogue's width and height (metres) of
    /// the most likely product, when both are known: at the face's depth they must agree.
    pub size: Option<SizeEvidence>,
}

/// What a detection's box says of the product's size, and what the catalogue says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeEvidence {
    pub box_px: [f64; 2],
    pub product_m: [f64; 2],
}

/// A laser scan borrowed from wherever it is stored (run log, simulator): bearings in the
/// laser frame, counter-clockwise from its x axis.
#[derive(Debug, Clone, Copy)]
pub struct ScanView<'a> {
    pub angle_min_rad: f64,
    pub angle_increment_rad: f64,
    pub range_max_m: f64,
    /// Metres; non-finite or non-positive where there was no return.
    pub ranges: &'a [f32],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionConfig {
    /// Beams either side of the ray's bearing that the face's depth is first read from.
    pub beam_half_window: usize,
    /// Half the stretch of face (metres, at that depth) its direction is fitted to. The
    /// laser's 0.25° beams are 2.6 mm apart at the tour's 0.6 m, and its range noise is
    /// centimetres: fitted over the first nine beams, the face's direction was a noise blob's,
    /// often across the face, and the ray then met it behind the camera (18 % of all
    /// detections on the model store were lost so).
    pub face_half_width_m: f64,
    /// Beams farther than this from the window's median range are not the face (a price tag,
    /// a gap between products).
    pub outlier_m: f64,
    /// A point farther than this from every shelf side is not a product on a shelf.
    pub max_side_distance_m: f64,
    /// A product the camera ray meets farther than this from its side's normal is refused:
    /// the templates are its front, foreshortened there by cos 45° ≈ 0.7 and more. Such
    /// views happen only while the robot turns (the frame's edge is 32.5° off its axis), and
    /// on the model and 500-product stores' drives 25–50 % of the detections placed from
    /// them were of another department, against 1–3 % nearer square.
    pub max_off_normal_deg: f64,
    /// A face farther than this from the camera is another shelf, seen past a side's end or
    /// through a gap. On the tour the camera is 0.4–1.0 m from the face it photographs; the
    /// few detections placed 4–9 m out (model and 500-product drives) show a product at a
    /// tenth of the size the templates are matched at, and placed on the near side, two of
    /// them labelled 0.13 m of baby care as hair care.
    pub max_view_distance_m: f64,
    /// A box whose size at the face's depth is more than this factor off the most likely
    /// product's catalogue size (the geometric mean of width and height) is that template
    /// matching something else at a scale no product of its size is seen at: shelf edges,
    /// another package's print. Right detections lie within about 1.0–1.2 × (docs/recognition.md).
    pub max_size_ratio: f64,
}

impl Default for ProjectionConfig {
    fn default() -> Self {
        Self {
            beam_half_window: 4,
            face_half_width_m: 0.1,
            outlier_m: 0.05,
            max_side_distance_m: 0.25,
            max_off_normal_deg: 45.0,
            max_view_distance_m: 2.0,
            max_size_ratio: 1.5,
        }
    }
}

/// How far past a side's end a point may lie and still count as alongside it (the scatter of
/// a placed product's centre).
const CORNER_SLACK_M: f64 = 0.03;

/// A face the camera ray meets at more than 60° from its normal is seen edge-on.
const MIN_FACE_COS: f64 = 0.5;

/// A detection placed on a shelf side.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedDetection {
    /// Map frame, metres (z above the floor).
    pub point: [f64; 3],
    /// Index into the side list given to [`project_detection`].
    pub side: usize,
    pub along_m: f64,
    pub height_m: f64,
    pub labels: Vec<SoftLabel>,
    pub score: f64,
    /// Where the sighting came from; the caller knows the frame, the projection does not.
    pub evidence: Option<Evidence>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProjectError {
    #[error("pixel ({u}, {v}) is too far outside the {width}×{height} image")]
    OutsideImage {
        u: f64,
        v: f64,
        width: u32,
        height: u32,
    },
    #[error("detection has no usable class probabilities")]
    NoLabels,
    #[error("detection score {0} is not a finite non-negative number")]
    BadScore(f64),
    #[error(
        "the scan has too few returns near bearing {bearing_rad:.3} rad to place the shelf face"
    )]
    NoDepth { bearing_rad: f64 },
    #[error("the camera ray does not meet the shelf face in front of the camera")]
    RayMissesFace,
    #[error("the point is {distance_m:.2} m from the nearest shelf side it could be seen on")]
    NoSide { distance_m: f64 },
    #[error("the shelf face is seen {off_normal_deg:.0}° off square, too oblique to trust")]
    Oblique { off_normal_deg: f64 },
    #[error("the face the ray meets is {distance_m:.1} m from the camera, too far to be the one photographed")]
    TooFar { distance_m: f64 },
    #[error("the box is {ratio:.2} × the product's catalogue size at the face's depth")]
    WrongSize { ratio: f64 },
}

/// Places one detection on the shelf side it stands on. `laser` is the scanner's pose on the
/// robot base, `robot` the base's pose in the map when the frame was taken.
pub fn project_detection(
    det: &ImageDetection,
    camera: &CameraCalibration,
    laser: Pose2,
    scan: &ScanView<'_>,
    robot: Pose2,
    sides: &[ShelfSide],
    cfg: &ProjectionConfig,
) -> Result<ProjectedDetection, ProjectError> {
    let k = &camera.intrinsics;
    // A product the frame cuts has its centre outside it (recognition's heatmaps reach past
    // the edges); the ray through such a pixel is as good as any. Farther than half the
    // image out, the pixel is not from a product seen in this frame.
    let inside = |x: f64, max: u32| {
        let m = f64::from(max);
        x.is_finite() && (-0.5 * m..=1.5 * m).contains(&x)
    };
    if !inside(det.u, k.width) || !inside(det.v, k.height) {
        return Err(ProjectError::OutsideImage {
            u: det.u,
            v: det.v,
            width: k.width,
            height: k.height,
        });
    }
    if !(det.score.is_finite() && det.score >= 0.0) {
        return Err(ProjectError::BadScore(det.score));
    }
    let labels = normalise_labels(&det.labels).ok_or(ProjectError::NoLabels)?;

    let m = &camera.mount;
    let origin = [m.x, m.y, m.z];
    let tip = m.to_base(k.ray(det.u, det.v));
    let dir = [tip[0] - m.x, tip[1] - m.y, tip[2] - m.z];
    let o2 = Point2::new(origin[0], origin[1]);
    let d2 = Point2::new(dir[0], dir[1]);
    if d2.norm() < 1e-9 {
        return Err(ProjectError::RayMissesFace);
    }
    // The face is found at the bearing (from the laser) of where the ray meets it, which depends
    // on that depth: start 1 m out along the ray and refine.
    let mut hit = o2 + d2.normalized();
    let mut t = 0.0;
    let laser_inv = laser.inverse();
    let mut off_face = f64::INFINITY;
    for _ in 0..4 {
        let q = laser_inv.transform_point(hit);
        let bearing = libm::atan2(q.y, q.x);
        let (centre, normal) = fit_face(scan, bearing, cfg)?;
        let face = laser.transform_point(centre);
        let n = laser_rotate(laser, normal);
        let denom = n.dot(d2);
        if denom.abs() < 1e-9 {
            return Err(ProjectError::RayMissesFace);
        }
        t = n.dot(face - o2) / denom;
        if !(t.is_finite() && t > 0.0) {
            return Err(ProjectError::RayMissesFace);
        }
        let next = o2 + d2 * t;
        let moved = next.dist(hit);
        hit = next;
        off_face = hit.dist(face);
        if moved < 1e-4 {
            break;
        }
    }

    // The ray must meet the face near the stretch the laser saw: a fit across the face (noise,
    // or the laser and the camera seeing a corner from different places) puts it far along
    // the fitted line.
    if off_face > cfg.face_half_width_m + CORNER_SLACK_M {
        return Err(ProjectError::RayMissesFace);
    }
    let distance_m = hit.dist(o2);
    if distance_m > cfg.max_view_distance_m {
        return Err(ProjectError::TooFar { distance_m });
    }
    // `t` is the depth along the optical axis (the ray's z is 1 in the camera frame).
    if let Some(size) = &det.size {
        let seen = [
            size.box_px[0] * t / k.fx / size.product_m[0],
            size.box_px[1] * t / k.fy / size.product_m[1],
        ];
        let ratio = (seen[0] * seen[1]).sqrt();
        if ratio.is_finite() && !(1.0 / cfg.max_size_ratio..=cfg.max_size_ratio).contains(&ratio) {
            return Err(ProjectError::WrongSize { ratio });
        }
    }
    let z = origin[2] + dir[2] * t;
    let p = robot.transform_point(hit);
    let cam_map = robot.transform_point(o2);

    let ray = laser_rotate(robot, d2.normalized());
    let best = nearest_face(p, cam_map, ray, sides);
    match best {
        Some((i, d)) if d <= cfg.max_side_distance_m => {
            let off_normal_deg =
                libm::acos(ray.dot(sides[i].outward_normal()).abs().min(1.0)).to_degrees();
            if off_normal_deg > cfg.max_off_normal_deg {
                return Err(ProjectError::Oblique { off_normal_deg });
            }
            Ok(ProjectedDetection {
                point: [p.x, p.y, z],
                side: i,
                along_m: sides[i].locate(p).0.clamp(0.0, sides[i].length_m()),
                height_m: z,
                labels,
                score: det.score,
                evidence: None,
            })
        }
        Some((_, d)) => Err(ProjectError::NoSide { distance_m: d }),
        None => Err(ProjectError::NoSide {
            distance_m: f64::INFINITY,
        }),
    }
}

/// The side a point seen along `ray` (map frame, unit) from `camera` stands on, with its
/// distance. Near a shelf's corner a point a little off one face is as near the other face
/// round the corner. A face the ray meets edge-on shows no product the templates would match,
/// so a face seen squarely wins over one seen edge-on; after that, a side the point lies
/// alongside wins over one whose end it is past; then the nearest.
fn nearest_face(
    p: Point2,
    camera: Point2,
    ray: Point2,
    sides: &[ShelfSide],
) -> Option<(usize, f64)> {
    let mut best: Option<((bool, bool, f64), usize)> = None;
    for (i, s) in sides.iter().enumerate() {
        // Only a face the camera is in front of can be the one it saw.
        if s.locate(camera).1 <= 0.0 {
            continue;
        }
        let edge_on = ray.dot(s.outward_normal()).abs() < MIN_FACE_COS;
        let along = s.locate(p).0;
        let past_end = along < -CORNER_SLACK_M || along > s.length_m() + CORNER_SLACK_M;
        let key = (edge_on, past_end, s.distance(p));
        if best.is_none_or(|(b, _)| key < b) {
            best = Some((key, i));
        }
    }
    best.map(|((_, _, d), i)| (i, d))
}

/// Probabilities that sum to one (eq. 6), most likely first; `None` if nothing usable is left.
pub fn normalise_labels(labels: &[SoftLabel]) -> Option<Vec<SoftLabel>> {
    let mut out: Vec<SoftLabel> = labels
        .iter()
        .filter(|l| l.prob.is_finite() && l.prob > 0.0)
        .cloned()
        .collect();
    let total: f64 = out.iter().map(|l| l.prob).sum();
    if out.is_empty() || !(total.is_finite() && total > 0.0) {
        return None;
    }
    for l in &mut out {
        l.prob /= total;
    }
    out.sort_by(|a, b| b.prob.total_cmp(&a.prob).then_with(|| a.upc.cmp(&b.upc)));
    Some(out)
}

fn laser_rotate(pose: Pose2, v: Point2) -> Point2 {
    let (s, c) = libm::sincos(pose.theta);
    Point2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// The shelf face near `bearing` (laser frame): a point on it and its unit normal, from a
/// total-least-squares line through the window's beams that agree with their median range, so
/// an oblique view (the robot turning at an end cap) still gives the right depth off-centre.
fn fit_face(
    scan: &ScanView<'_>,
    bearing: f64,
    cfg: &ProjectionConfig,
) -> Result<(Point2, Point2), ProjectError> {
    let no_depth = ProjectError::NoDepth {
        bearing_rad: bearing,
    };
    if !(scan.angle_increment_rad.is_finite() && scan.angle_increment_rad.abs() > 1e-12) {
        return Err(no_depth);
    }
    let idx = libm::round((bearing - scan.angle_min_rad) / scan.angle_increment_rad);
    let n = scan.ranges.len() as f64;
    if !(idx.is_finite() && idx >= 0.0 && idx < n) {
        return Err(no_depth);
    }
    let centre = idx as usize;
    let valid = |r: f32| r.is_finite() && r > 0.0 && f64::from(r) < scan.range_max_m;
    let window = |half: usize| -> Vec<(f64, f64)> {
        let lo = centre.saturating_sub(half);
        let hi = (centre + half + 1).min(scan.ranges.len());
        (lo..hi)
            .filter(|&i| valid(scan.ranges[i]))
            .map(|i| {
                (
                    f64::from(scan.ranges[i]),
                    scan.angle_min_rad + i as f64 * scan.angle_increment_rad,
                )
            })
            .collect()
    };
    let median = |beams: &[(f64, f64)]| {
        let mut rs: Vec<f64> = beams.iter().map(|b| b.0).collect();
        rs.sort_by(f64::total_cmp);
        rs[rs.len() / 2]
    };
    let near = window(cfg.beam_half_window);
    if near.len() < 2 {
        return Err(no_depth);
    }
    // The depth from the beams at the bearing; the direction from a stretch of face around it.
    let depth = median(&near);
    let half =
        libm::ceil(libm::atan2(cfg.face_half_width_m, depth) / scan.angle_increment_rad.abs());
    let half = if half.is_finite() { half as usize } else { 0 };
    let mut beams = window(half.max(cfg.beam_half_window));
    beams.retain(|b| (b.0 - depth).abs() <= cfg.outlier_m);
    if beams.len() < 2 {
        return Err(no_depth);
    }
    Ok(fit_line(&beams))
}

/// Total least squares through the beams' points (range, bearing): centre and normal.
fn fit_line(beams: &[(f64, f64)]) -> (Point2, Point2) {
    let pts: Vec<Point2> = beams
        .iter()
        .map(|&(r, a)| {
            let (s, c) = libm::sincos(a);
            Point2::new(r * c, r * s)
        })
        .collect();
    let k = pts.len() as f64;
    let mean = pts.iter().fold(Point2::default(), |acc, &p| acc + p) * (1.0 / k);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let d = *p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Principal axis of the scatter is the face's direction; its normal is the face normal.
    let angle = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
    let (s, c) = libm::sincos(angle);
    (mean, Point2::new(-s, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::camera::{Intrinsics, Mount};

    /// A straight shelf face on the map line y = 0 (x from 0 to 10) facing +y, and a robot
    /// driving along it at y = 0.8, shelf on its right.
    fn scene(robot: Pose2, laser: Pose2, noise: bool) -> (Vec<f32>, ScanView<'static>) {
        let n = 720;
        let inc = 2.0 * core::f64::consts::PI / n as f64;
        let origin = robot.compose(laser);
        let mut ranges = vec![f32::NAN; n];
        for (i, r) in ranges.iter_mut().enumerate() {
            let a = origin.theta - core::f64::consts::PI + i as f64 * inc;
            let dy = libm::sin(a);
            if dy < -1e-6 {
                let t = -origin.y / dy;
                let x = origin.x + t * libm::cos(a);
                if (0.0..=10.0).contains(&x) && t < 20.0 {
                    // A few millimetres of deterministic noise and one stray return.
                    let jitter = if noise {
                        0.004 * libm::sin(i as f64 * 1.7)
                    } else {
                        0.0
                    };
                    *r = (t + jitter) as f32;
                    if noise && i % 37 == 0 {
                        *r = (t * 0.6) as f32;
                    }
                }
            }
        }
        let view = ScanView {
            angle_min_rad: -core::f64::consts::PI,
            angle_increment_rad: inc,
            range_max_m: 30.0,
            ranges: &[],
        };
        (ranges, view)
    }

    fn side() -> ShelfSide {
        ShelfSide {
            shelf: 0,
            side: 2,
            start: Point2::new(10.0, 0.0),
            end: Point2::new(0.0, 0.0),
        }
    }

    fn labels() -> Vec<SoftLabel> {
        vec![
            SoftLabel {
                upc: "a".into(),
                prob: 1.0,
            },
            SoftLabel {
                upc: "b".into(),
                prob: 3.0,
            },
        ]
    }

    #[test]
    fn a_point_at_a_corner_goes_to_the_face_the_camera_sees_squarely() {
        // A shelf's face along y = 0 (x from 0 to 10, facing +y) and its end cap along x = 10
        // (facing +x). A product 1 cm from the corner, placed 1.5 cm into the shelf: nearer
        // the end cap's end than the face, but the camera looks at the face.
        let face = side();
        let cap = ShelfSide {
            shelf: 0,
            side: 3,
            start: Point2::new(10.0, -0.5),
            end: Point2::new(10.0, 0.0),
        };
        let sides = [cap, face];
        let p = Point2::new(9.99, -0.015);
        let camera = Point2::new(10.2, 0.6);
        let ray = (p - camera).normalized();
        assert!(sides[0].distance(p) < sides[1].distance(p));
        assert_eq!(nearest_face(p, camera, ray, &sides).map(|b| b.0), Some(1));
        // Seen from beside the end cap, the same point is the end cap's.
        let camera = Point2::new(10.6, -0.1);
        let ray = (p - camera).normalized();
        assert_eq!(nearest_face(p, camera, ray, &sides).map(|b| b.0), Some(0));
    }

    /// The UTM-30LX's 0.25° beams and 1 cm (σ) range noise, at the tour's 0.6 m: over nine
    /// beams (2.4 cm of face) the noise is as wide as the face is long and their direction is
    /// anyone's; fitted over ±10 cm every detection is placed.
    #[test]
    fn the_face_is_fitted_over_a_stretch_wide_enough_for_the_lasers_noise() {
        let camera = CameraCalibration {
            intrinsics: Intrinsics::from_hfov(640, 480, 1.0),
            mount: Mount::PAPER,
        };
        let laser = Pose2::new(0.2, 0.0, 0.0);
        let robot = Pose2::new(4.0, 0.6, 0.0);
        let origin = robot.compose(laser);
        let n = 1081;
        let inc = (270.0f64).to_radians() / (n - 1) as f64;
        let min = -(135.0f64).to_radians();
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let ranges: Vec<f32> = (0..n)
            .map(|i| {
                let a = origin.theta + min + i as f64 * inc;
                let dy = libm::sin(a);
                if dy > -1e-6 {
                    return f32::NAN;
                }
                let t = -origin.y / dy;
                // Uniform with σ = 1 cm.
                (t + 0.01 * 3f64.sqrt() * (2.0 * uniform() - 1.0)) as f32
            })
            .collect();
        let view = ScanView {
            angle_min_rad: min,
            angle_increment_rad: inc,
            range_max_m: 30.0,
            ranges: &ranges,
        };
        let placed = |cfg: &ProjectionConfig| {
            let mut ok = 0;
            for k in 0..40 {
                let truth = [3.6 + 0.02 * k as f64, 0.0, 0.45];
                let base = robot
                    .inverse()
                    .transform_point(Point2::new(truth[0], truth[1]));
                let cam = camera.mount.to_camera([base.x, base.y, truth[2]]);
                let Some(px) = camera.intrinsics.project(cam) else {
                    continue;
                };
                let det = ImageDetection {
                    u: px[0],
                    v: px[1],
                    labels: labels(),
                    score: 2.0,
                    size: None,
                };
                if let Ok(p) = project_detection(&det, &camera, laser, &view, robot, &[side()], cfg)
                {
                    assert!(
                        (p.along_m - (10.0 - truth[0])).abs() < 0.03,
                        "{truth:?}: {p:?}"
                    );
                    ok += 1;
                }
            }
            ok
        };
        assert_eq!(placed(&ProjectionConfig::default()), 40);
        let narrow = ProjectionConfig {
            face_half_width_m: 0.0,
            ..ProjectionConfig::default()
        };
        // Nine beams: a fit across the face puts the point far along it, which is refused
        // (unrefused, one lands 20 cm deep in the shelf).
        assert!(placed(&narrow) < 36, "nine beams lose some to noise");
    }

    #[test]
    fn a_pixel_lands_on_the_face_point_it_was_rendered_from() {
        let camera = CameraCalibration {
            intrinsics: Intrinsics::from_hfov(1280, 1024, 1.2),
            mount: Mount {
                pitch: 0.15,
                roll: 0.02,
                ..Mount::PAPER
            },
        };
        let laser = Pose2::new(0.2, 0.0, 0.0);
        let cfg = ProjectionConfig::default();
        // Straight along the shelf, and turned by 0.25 rad so the face is seen obliquely.
        for robot in [Pose2::new(3.0, 0.8, 0.0), Pose2::new(3.0, 0.9, 0.25)] {
            let (ranges, view) = scene(robot, laser, true);
            let view = ScanView {
                ranges: &ranges,
                ..view
            };
            for truth in [[2.8, 0.0, 0.9], [3.3, 0.0, 0.3], [3.0, 0.0, 0.75]] {
                let base = robot
                    .inverse()
                    .transform_point(Point2::new(truth[0], truth[1]));
                let cam = camera.mount.to_camera([base.x, base.y, truth[2]]);
                let px = camera.intrinsics.project(cam).unwrap();
                let det = ImageDetection {
                    u: px[0],
                    v: px[1],
                    labels: labels(),
                    score: 2.0,
                    size: None,
                };
                let p =
                    project_detection(&det, &camera, laser, &view, robot, &[side()], &cfg).unwrap();
                let err = ((p.point[0] - truth[0]).powi(2)
                    + (p.point[1] - truth[1]).powi(2)
                    + (p.point[2] - truth[2]).powi(2))
                .sqrt();
                assert!(err < 0.01, "{robot:?} {truth:?} → {:?} ({err} m)", p.point);
                assert!((p.along_m - (10.0 - truth[0])).abs() < 0.01);
                assert!((p.height_m - truth[2]).abs() < 0.01);
                assert_eq!(p.labels[0].upc, "b");
                assert!((p.labels[0].prob - 0.75).abs() < 1e-12);
            }
        }
    }

    /// A 640 × 480 camera at the paper's mounting and a detection at its frame's centre.
    fn frame_centre() -> (CameraCalibration, ImageDetection) {
        let camera = CameraCalibration {
            intrinsics: Intrinsics::from_hfov(640, 480, 1.0),
            mount: Mount::PAPER,
        };
        let det = ImageDetection {
            u: 320.0,
            v: 240.0,
            labels: labels(),
            score: 1.0,
            size: None,
        };
        (camera, det)
    }

    #[test]
    fn a_face_seen_more_than_45_degrees_off_square_is_refused() {
        let (camera, det) = frame_centre();
        let laser = Pose2::default();
        let cfg = ProjectionConfig::default();
        // The frame's centre looks square at the face when the robot drives along it; the
        // robot turning by `yaw` turns that ray as far off the face's normal.
        let run = |yaw: f64, cfg: &ProjectionConfig| {
            let robot = Pose2::new(3.0, 0.8, yaw);
            let (ranges, view) = scene(robot, laser, false);
            let view = ScanView {
                ranges: &ranges,
                ..view
            };
            project_detection(&det, &camera, laser, &view, robot, &[side()], cfg)
        };
        for yaw in [0.0, 0.3, 0.7] {
            assert!(run(yaw, &cfg).is_ok(), "{yaw}: {:?}", run(yaw, &cfg));
        }
        match run(0.9, &cfg) {
            Err(ProjectError::Oblique { off_normal_deg }) => {
                assert!(
                    (off_normal_deg - 0.9f64.to_degrees()).abs() < 0.5,
                    "{off_normal_deg}"
                )
            }
            other => panic!("{other:?}"),
        }
        let lenient = ProjectionConfig {
            max_off_normal_deg: 60.0,
            ..cfg
        };
        assert!(run(0.9, &lenient).is_ok());
    }

    #[test]
    fn bad_input_faraway_faces_and_wrong_sizes_are_errors() {
        let (camera, det) = frame_centre();
        let laser = Pose2::default();
        let robot = Pose2::new(3.0, 0.8, 0.0);
        let (ranges, view) = scene(robot, laser, false);
        let view = ScanView {
            ranges: &ranges,
            ..view
        };
        let cfg = ProjectionConfig::default();
        let run = |d: &ImageDetection, sides: &[ShelfSide], v: &ScanView<'_>| {
            project_detection(d, &camera, laser, v, robot, sides, &cfg)
        };
        assert!(run(&det, &[side()], &view).is_ok());
        // A box the wrong size for its product at the face's depth.
        let first = project_detection(&det, &camera, laser, &view, robot, &[side()], &cfg).unwrap();
        // The face's depth along the optical axis, from the placed point and the mount.
        let cam = robot.transform_point(Point2::new(camera.mount.x, camera.mount.y));
        let depth = cam.dist(Point2::new(first.point[0], first.point[1]));
        let k = &camera.intrinsics;
        // A 0.2 × 0.3 m product fills 0.2·fx/depth × 0.3·fy/depth pixels there.
        let with_box = |factor: f64| ImageDetection {
            size: Some(SizeEvidence {
                box_px: [factor * 0.2 * k.fx / depth, factor * 0.3 * k.fy / depth],
                product_m: [0.2, 0.3],
            }),
            ..det.clone()
        };
        for ok in [1.0, 1.4, 0.7] {
            assert!(run(&with_box(ok), &[side()], &view).is_ok(), "{ok}");
        }
        for bad in [1.6, 0.6, 3.0] {
            match run(&with_box(bad), &[side()], &view) {
                Err(ProjectError::WrongSize { ratio }) => {
                    assert!((ratio - bad).abs() < 0.02, "{bad}: {ratio}")
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
        // A cut product's centre just below the frame still projects, lower than the edge.
        let at = |v: f64| {
            let d = ImageDetection { v, ..det.clone() };
            run(&d, &[side()], &view).map(|p| p.height_m)
        };
        let (edge, below) = (at(480.0).unwrap(), at(600.0).unwrap());
        assert!(below < edge - 0.05, "{below} vs {edge}");
        // The same face 2.65 m from the camera is not the one the tour photographs.
        let afar = Pose2::new(3.0, 2.8, 0.0);
        let (far_ranges, far_view) = scene(afar, laser, false);
        let far_view = ScanView {
            ranges: &far_ranges,
            ..far_view
        };
        let seen_from = |cfg: &ProjectionConfig| {
            project_detection(&det, &camera, laser, &far_view, afar, &[side()], cfg)
        };
        assert!(matches!(
            seen_from(&cfg),
            Err(ProjectError::TooFar { distance_m }) if (distance_m - 2.65).abs() < 0.01
        ));
        let long_sighted = ProjectionConfig {
            max_view_distance_m: 3.0,
            ..cfg
        };
        assert!(seen_from(&long_sighted).is_ok());
        let off = ImageDetection {
            u: 1000.0,
            ..det.clone()
        };
        assert!(matches!(
            run(&off, &[side()], &view),
            Err(ProjectError::OutsideImage { .. })
        ));
        let empty = ImageDetection {
            labels: vec![SoftLabel {
                upc: "x".into(),
                prob: f64::NAN,
            }],
            ..det.clone()
        };
        assert_eq!(run(&empty, &[side()], &view), Err(ProjectError::NoLabels));
        // The only side is a metre behind the face the laser saw.
        let far = ShelfSide {
            start: Point2::new(10.0, -1.0),
            end: Point2::new(0.0, -1.0),
            ..side()
        };
        assert!(matches!(
            run(&det, &[far], &view),
            Err(ProjectError::NoSide { .. })
        ));
        // A side seen from behind is never chosen.
        let behind = ShelfSide {
            start: Point2::new(0.0, 0.0),
            end: Point2::new(10.0, 0.0),
            ..side()
        };
        assert!(matches!(
            run(&det, &[behind], &view),
            Err(ProjectError::NoSide { .. })
        ));
        let blind = vec![f32::NAN; ranges.len()];
        let blind = ScanView {
            ranges: &blind,
            ..view
        };
        assert!(matches!(
            run(&det, &[side()], &blind),
            Err(ProjectError::NoDepth { .. })
        ));
    }
}
