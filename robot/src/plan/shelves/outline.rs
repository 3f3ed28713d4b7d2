//! Closed polygons: simplifying traced edges, growing them by part of a cell, and clipping them
//! to a shelf's rectangle.

use super::rects::Rect;
use image::{GrayImage, Luma};
use imageproc::contours::{find_contours, BorderType};
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point;
use shared::geometry::Point2;

/// The edge of the solid cells inside `r` (the shelf's outline with its true corners, which
/// the opening that isolated the shelf rounded off), as pixel centres in cell coordinates.
pub(super) fn trace_within(r: &Rect, solid: impl Fn(Point2) -> bool) -> Option<Vec<Point2>> {
    let c = r.corners();
    let lo = c
        .iter()
        .fold(c[0], |m, p| Point2::new(m.x.min(p.x), m.y.min(p.y)));
    let hi = c
        .iter()
        .fold(c[0], |m, p| Point2::new(m.x.max(p.x), m.y.max(p.y)));
    let (x0, y0) = (lo.x.floor() - 1.0, lo.y.floor() - 1.0);
    let (w, h) = (hi.x.ceil() - x0 + 2.0, hi.y.ceil() - y0 + 2.0);
    if !(w.is_finite() && h.is_finite()) || w * h > 64e6 {
        return None;
    }
    let mask = GrayImage::from_fn(w as u32, h as u32, |x, y| {
        let q = Point2::new(x0 + f64::from(x) + 0.5, y0 + f64::from(y) + 0.5);
        let inside = (0..4).all(|k| r.beyond(k, q) <= 0.0);
        Luma([if inside && solid(q) { 255 } else { 0 }])
    });
    let edge = find_contours::<i32>(&mask)
        .into_iter()
        .filter(|e| e.border_type == BorderType::Outer)
        .max_by_key(|e| e.points.len())?;
    Some(
        edge.points
            .iter()
            .map(|p| Point2::new(x0 + f64::from(p.x) + 0.5, y0 + f64::from(p.y) + 0.5))
            .collect(),
    )
}

/// Twice the signed area; positive for counter-clockwise polygons.
pub(super) fn signed_area2(poly: &[Point2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].cross(poly[(i + 1) % n]))
        .sum::<f64>()
}

/// Counter-clockwise copy of `poly`.
pub(super) fn ccw(mut poly: Vec<Point2>) -> Vec<Point2> {
    if signed_area2(&poly) < 0.0 {
        poly.reverse();
    }
    poly
}

/// Douglas–Peucker on a closed curve: split at the point farthest from the first, so neither
/// half has coinciding ends.
pub(super) fn simplify_closed(curve: &[Point2], eps: f64) -> Vec<Point2> {
    if curve.len() < 4 || eps <= 0.0 {
        return curve.to_vec();
    }
    let first = curve[0];
    let far = (1..curve.len())
        .max_by(|&i, &j| first.dist(curve[i]).total_cmp(&first.dist(curve[j])))
        .unwrap_or(1);
    let to_pt = |p: &Point2| Point::new(p.x, p.y);
    let a: Vec<Point<f64>> = curve[..=far].iter().map(to_pt).collect();
    let b: Vec<Point<f64>> = curve[far..]
        .iter()
        .chain(std::iter::once(&first))
        .map(to_pt)
        .collect();
    let mut out: Vec<Point2> = approximate_polygon_dp(&a, eps, false)
        .into_iter()
        .map(|p| Point2::new(p.x, p.y))
        .collect();
    out.pop();
    out.extend(
        approximate_polygon_dp(&b, eps, false)
            .into_iter()
            .map(|p| Point2::new(p.x, p.y)),
    );
    out.pop();
    out
}

/// Moves every edge of a counter-clockwise polygon outwards by `dist` (mitred corners, the
/// mitre capped at twice `dist` so spikes do not shoot off).
pub(super) fn grow(poly: &[Point2], dist: f64) -> Vec<Point2> {
    let n = poly.len();
    if n < 3 {
        return poly.to_vec();
    }
    let normal = |i: usize| {
        let d = (poly[(i + 1) % n] - poly[i]).normalized();
        Point2::new(d.y, -d.x)
    };
    (0..n)
        .map(|i| {
            let (n0, n1) = (normal((i + n - 1) % n), normal(i));
            let bis = (n0 + n1).normalized();
            let cos = bis.dot(n1);
            let len = if cos > 0.5 { dist / cos } else { 2.0 * dist };
            poly[i] + bis * len
        })
        .collect()
}

/// The part of `poly` inside `r` (Sutherland–Hodgman; `r` is convex).
pub(super) fn clip(poly: &[Point2], r: &Rect) -> Vec<Point2> {
    let mut out = poly.to_vec();
    for k in 0..4 {
        let input = std::mem::take(&mut out);
        let n = input.len();
        for i in 0..n {
            let (p, q) = (input[i], input[(i + 1) % n]);
            let (bp, bq) = (r.beyond(k, p), r.beyond(k, q));
            if bp <= 0.0 {
                out.push(p);
            }
            if (bp <= 0.0) != (bq <= 0.0) {
                out.push(p.lerp(q, bp / (bp - bq)));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(n: f64) -> Vec<Point2> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(n, 0.0),
            Point2::new(n, n),
            Point2::new(0.0, n),
        ]
    }

    #[test]
    fn orientation_and_growth() {
        let sq = square(4.0);
        assert!((signed_area2(&sq) - 32.0).abs() < 1e-9);
        let cw: Vec<Point2> = sq.iter().rev().copied().collect();
        assert!(signed_area2(&ccw(cw)) > 0.0);
        let g = grow(&sq, 0.5);
        assert!((signed_area2(&g) - 2.0 * 25.0).abs() < 1e-9, "{g:?}");
    }

    #[test]
    fn simplify_keeps_corners_of_a_staircase_free_square() {
        let mut curve = Vec::new();
        for i in 0..10 {
            curve.push(Point2::new(i as f64, 0.0));
        }
        for i in 0..10 {
            curve.push(Point2::new(10.0, i as f64));
        }
        for i in 0..10 {
            curve.push(Point2::new(10.0 - i as f64, 10.0));
        }
        for i in 0..10 {
            curve.push(Point2::new(0.0, 10.0 - i as f64));
        }
        let s = simplify_closed(&curve, 0.5);
        assert_eq!(s.len(), 4, "{s:?}");
        assert!((signed_area2(&s) - 200.0).abs() < 1e-9);
    }

    #[test]
    fn traces_the_solid_part_of_a_rectangle() {
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 10.0, 20.0, 5.0, 9.0);
        // Solid everywhere: the edge runs through the centres of the rectangle's border cells.
        let e = ccw(simplify_closed(
            &trace_within(&r, |_| true).expect("edge"),
            0.5,
        ));
        assert!((signed_area2(&e) - 2.0 * 9.0 * 3.0).abs() < 1e-9, "{e:?}");
        assert!(trace_within(&r, |_| false).is_none());
    }

    #[test]
    fn clip_to_rectangle() {
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 4.0, 0.0, 2.0);
        let c = clip(&square(4.0), &r);
        assert!((signed_area2(&c) - 16.0).abs() < 1e-9, "{c:?}");
    }
}
