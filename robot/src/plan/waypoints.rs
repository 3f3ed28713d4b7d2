//! Waypoints: polylines resampled at a fixed spacing (the paper compares 0.03 m and 0.30 m).

use crate::control::follow::SHARP_TURN_RAD;
use shared::geometry::{wrap_angle, Point2};
use shared::tour::{Waypoint, WaypointKind};

/// A sample closer than this to a vertex waypoint after it is dropped: two waypoints that close
/// are one goal.
const MIN_GAP_M: f64 = 0.05;

/// Points every `spacing` metres along `line` by arc length, with both ends included. Each carries
/// the heading of the piece it lies on, so the follower knows which way to face there.
///
/// On a shelf side (`Capture`), a vertex where the line turns by [`SHARP_TURN_RAD`] or more is a
/// waypoint too, and the spacing restarts from it: the follower turns at such a waypoint, so a
/// short piece between two turns (a shelf's rounded corner, a bend round a speck) is driven as
/// planned instead of cut between samples either side of it (measured on aws_bookstore: 0.1–0.4 m
/// of a side's ends photographed askew, half the planned length a run missed).
pub fn resample(
    line: &[Point2],
    spacing: f64,
    kind: WaypointKind,
    segment: Option<usize>,
) -> Vec<Waypoint> {
    let mut out = Vec::new();
    let Some(&first) = line.first() else {
        return out;
    };
    let heading = |a: Point2, b: Point2| (b.y - a.y).atan2(b.x - a.x);
    let wp = |p: Point2, theta: f64| Waypoint {
        x: p.x,
        y: p.y,
        theta,
        kind,
        segment,
    };
    let pieces: Vec<(Point2, Point2)> = line
        .windows(2)
        .map(|w| (w[0], w[1]))
        .filter(|(a, b)| a.dist(*b) > 1e-9)
        .collect();
    let Some(&(a0, b0)) = pieces.first() else {
        out.push(wp(first, 0.0));
        return out;
    };
    out.push(wp(a0, heading(a0, b0)));
    let spacing = spacing.max(1e-3);
    // Arc length still to go before the next sample.
    let mut to_next = spacing;
    let mut previous: Option<f64> = None;
    for &(a, b) in &pieces {
        let len = a.dist(b);
        let th = heading(a, b);
        let turns = previous.is_some_and(|h| wrap_angle(th - h).abs() >= SHARP_TURN_RAD);
        previous = Some(th);
        if kind == WaypointKind::Capture && turns {
            // A sample just short of the vertex gives way to it (never the line's start).
            let near = |w: &Waypoint| Point2::new(w.x, w.y).dist(a) < MIN_GAP_M;
            if out.len() > 1 && out.last().is_some_and(near) {
                out.pop();
            }
            out.push(wp(a, th));
            to_next = spacing;
        }
        let mut s = to_next;
        while s < len - 1e-9 {
            out.push(wp(a.lerp(b, s / len), th));
            s += spacing;
        }
        to_next = s - len;
    }
    if let Some(&(a, b)) = pieces.last() {
        // The end itself, unless the last sample already sits on it.
        let last = out.last().map(|w| Point2::new(w.x, w.y));
        if last.is_none_or(|l| l.dist(b) > 1e-6) {
            out.push(wp(b, heading(a, b)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spacing_and_ends() {
        let line = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
        ];
        let w = resample(&line, 0.3, WaypointKind::Capture, Some(4));
        let first = w.first().expect("non-empty");
        let last = w.last().expect("non-empty");
        assert_eq!((first.x, first.y), (0.0, 0.0));
        assert!((last.x - 1.0).abs() < 1e-12 && (last.y - 1.0).abs() < 1e-12);
        // 2 m at 0.3 m: samples at 0, 0.3, 0.6, 0.9, the corner, 0.3 m on from it three times,
        // and the end.
        assert_eq!(w.len(), 9);
        let corner = &w[4];
        assert_eq!((corner.x, corner.y), (1.0, 0.0));
        assert!((corner.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        for pair in w.windows(2) {
            let d = Point2::new(pair[0].x, pair[0].y).dist(Point2::new(pair[1].x, pair[1].y));
            assert!(d <= 0.3 + 1e-9, "gap {d}");
        }
        assert!(w
            .iter()
            .all(|p| p.segment == Some(4) && p.kind == WaypointKind::Capture));
        // Heading follows the piece: east first, north on the second piece.
        assert!(first.theta.abs() < 1e-12);
        assert!((last.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn dense_spacing_gives_more_points() {
        let line = [Point2::new(0.0, 0.0), Point2::new(3.0, 4.0)];
        let dense = resample(&line, 0.03, WaypointKind::Transit, None);
        let sparse = resample(&line, 0.30, WaypointKind::Transit, None);
        assert_eq!(sparse.len(), 18);
        assert!(dense.len() > 160 && dense.len() < 170);
        assert!(resample(&[], 0.3, WaypointKind::Transit, None).is_empty());
    }
}
