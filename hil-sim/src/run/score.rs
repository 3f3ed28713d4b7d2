//! Scoring a run against the ground truth: localization error, shelf coverage, driven length.

use shared::geometry::{wrap_angle, Point2, Pose2};
use shared::tour::Tour;
use std::collections::HashMap;

/// A planned stretch counts as covered when the robot passed within this distance of it...
pub const COVER_DIST_M: f64 = 0.15;
/// ... heading along it within this angle.
pub const COVER_HEADING_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// Coverage is measured at points this far apart along each segment.
const COVER_STEP_M: f64 = 0.05;

/// True and estimated pose at one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub truth: Pose2,
    pub estimate: Pose2,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LocalizationError {
    pub rmse_m: f64,
    pub max_m: f64,
    pub heading_rmse_deg: f64,
}

pub fn localization_error(samples: &[Sample]) -> LocalizationError {
    if samples.is_empty() {
        return LocalizationError::default();
    }
    let (mut se, mut max, mut sh) = (0.0f64, 0.0f64, 0.0f64);
    for s in samples {
        let e = s.truth.position().dist(s.estimate.position());
        se += e * e;
        max = max.max(e);
        let h = wrap_angle(s.truth.theta - s.estimate.theta);
        sh += h * h;
    }
    let n = samples.len() as f64;
    LocalizationError {
        rmse_m: (se / n).sqrt(),
        max_m: max,
        heading_rmse_deg: (sh / n).sqrt().to_degrees(),
    }
}

/// Length of the true path.
pub fn driven_length(truth: &[Pose2]) -> f64 {
    truth
        .windows(2)
        .map(|w| w[0].position().dist(w[1].position()))
        .sum()
}

/// Fraction of the planned shelf-segment length that the true path drove along (within
/// [`COVER_DIST_M`], heading within [`COVER_HEADING_RAD`]), and the uncovered length.
pub fn coverage(tour: &Tour, truth: &[Pose2]) -> (f64, f64) {
    // Truth poses bucketed by cell so each check looks at a few neighbours only.
    let cell = COVER_DIST_M;
    let key = |p: Point2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut buckets: HashMap<(i64, i64), Vec<Pose2>> = HashMap::new();
    for &p in truth {
        buckets.entry(key(p.position())).or_default().push(p);
    }
    let covered = |q: Point2, heading: f64| {
        let (kx, ky) = key(q);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                buckets.get(&(kx + dx, ky + dy)).is_some_and(|v| {
                    v.iter().any(|p| {
                        p.position().dist(q) <= COVER_DIST_M
                            && wrap_angle(p.theta - heading).abs() <= COVER_HEADING_RAD
                    })
                })
            })
        })
    };
    let (mut total, mut missed) = (0.0, 0.0);
    for seg in &tour.segments {
        for w in seg.points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = a.dist(b);
            if len < 1e-9 {
                continue;
            }
            let heading = (b.y - a.y).atan2(b.x - a.x);
            let n = (len / COVER_STEP_M).ceil().max(1.0) as usize;
            let piece = len / n as f64;
            for i in 0..n {
                let q = a.lerp(b, (i as f64 + 0.5) / n as f64);
                total += piece;
                if !covered(q, heading) {
                    missed += piece;
                }
            }
        }
    }
    if total <= 0.0 {
        return (1.0, 0.0);
    }
    ((total - missed) / total, missed)
}

/// The true pose at time `t_s`, interpolated in a time-ordered track.
pub fn truth_at(track: &[(f64, Pose2)], t_s: f64) -> Option<Pose2> {
    let i = track.partition_point(|(t, _)| *t < t_s);
    match (i.checked_sub(1).and_then(|j| track.get(j)), track.get(i)) {
        (Some(&(t0, p0)), Some(&(t1, p1))) if t1 > t0 => {
            let k = (t_s - t0) / (t1 - t0);
            Some(Pose2::new(
                p0.x + k * (p1.x - p0.x),
                p0.y + k * (p1.y - p0.y),
                wrap_angle(p0.theta + k * wrap_angle(p1.theta - p0.theta)),
            ))
        }
        (_, Some(&(_, p))) | (Some(&(_, p)), None) => Some(p),
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::tour::{SegmentMode, TourSegment};

    fn tour(points: Vec<Point2>) -> Tour {
        Tour {
            version: shared::tour::TOUR_FORMAT_VERSION,
            map: "t".into(),
            mode: SegmentMode::Line,
            dock: Pose2::default(),
            offset_m: 0.61,
            spacing_m: 0.3,
            robot_radius_m: 0.3,
            segments: vec![TourSegment {
                shelf: 0,
                side: 0,
                length_m: 2.0,
                points,
            }],
            connections: vec![],
            waypoints: vec![],
            shelf_length_m: 2.0,
            connection_length_m: 0.0,
            total_length_m: 2.0,
        }
    }

    #[test]
    fn coverage_counts_distance_and_heading() {
        let t = tour(vec![Point2::new(0.0, 0.0), Point2::new(2.0, 0.0)]);
        let along = |y: f64, th: f64, upto: f64| -> Vec<Pose2> {
            (0..=200)
                .map(|i| Pose2::new(upto * i as f64 / 200.0, y, th))
                .collect()
        };
        assert!((coverage(&t, &along(0.1, 0.0, 2.0)).0 - 1.0).abs() < 1e-9);
        // Half the segment driven: covered up to 0.15 m beyond where the drive ended.
        let (c, missed) = coverage(&t, &along(0.0, 0.0, 1.0));
        assert!(
            (c - 0.575).abs() < 0.03 && (missed - 0.85).abs() < 0.06,
            "{c} {missed}"
        );
        // Too far off, or the wrong way round.
        assert!(coverage(&t, &along(0.2, 0.0, 2.0)).0 < 0.01);
        assert!(coverage(&t, &along(0.0, std::f64::consts::PI, 2.0)).0 < 0.01);
    }

    #[test]
    fn errors_and_interpolation() {
        let s = [
            Sample {
                t_s: 0.0,
                truth: Pose2::new(0.0, 0.0, 0.0),
                estimate: Pose2::new(0.03, 0.04, 0.01),
            },
            Sample {
                t_s: 1.0,
                truth: Pose2::new(1.0, 0.0, 0.0),
                estimate: Pose2::new(1.0, 0.0, -0.01),
            },
        ];
        let e = localization_error(&s);
        assert!((e.rmse_m - (0.0025f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((e.max_m - 0.05).abs() < 1e-12);
        assert!((e.heading_rmse_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        let track = [
            (0.0, Pose2::new(0.0, 0.0, 0.0)),
            (1.0, Pose2::new(1.0, 2.0, 0.5)),
        ];
        let p = truth_at(&track, 0.25).unwrap();
        assert!((p.x - 0.25).abs() < 1e-12 && (p.y - 0.5).abs() < 1e-12);
        assert_eq!(truth_at(&track, 5.0), Some(track[1].1));
        assert_eq!(truth_at(&[], 5.0), None);
        assert!((driven_length(&[track[0].1, track[1].1]) - 5f64.sqrt()).abs() < 1e-12);
    }
}
