//! A shelf outline grown outwards by a fixed distance, by rasterising it and taking a level set
//! of its distance transform: robust where polygon offsetting is not (notches, spikes,
//! self-touching outlines), and rounded at the corners like the path a robot keeps at a
//! constant distance.

use image::{GrayImage, Luma};
use imageproc::contours::{find_contours, BorderType};
use imageproc::distance_transform::euclidean_squared_distance_transform;
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point;
use shared::geometry::Point2;

/// Rasters larger than this are refused (a shelf hundreds of metres long, or a bad outline).
const MAX_PIXELS: usize = 16_000_000;

/// The outline `poly` (counter-clockwise) grown by `dist`, counter-clockwise, sampled on a
/// raster of `step` metres and simplified to within `step`. Empty for degenerate input.
pub(super) fn grow_outline(poly: &[Point2], dist: f64, step: f64) -> Vec<Point2> {
    let usable = step.is_finite() && step > 0.0 && dist.is_finite() && dist >= 0.0;
    if poly.len() < 3 || !usable {
        return Vec::new();
    }
    let (mut lo, mut hi) = (poly[0], poly[0]);
    for p in poly {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let margin = dist + 3.0 * step;
    let origin = lo - Point2::new(margin, margin);
    let w = ((hi.x - lo.x + 2.0 * margin) / step).ceil();
    let h = ((hi.y - lo.y + 2.0 * margin) / step).ceil();
    if !(w.is_finite() && h.is_finite()) || w * h > MAX_PIXELS as f64 || w < 1.0 || h < 1.0 {
        return Vec::new();
    }
    let (w, h) = (w as u32, h as u32);
    let centre = |x: u32, y: u32| {
        origin + Point2::new((f64::from(x) + 0.5) * step, (f64::from(y) + 0.5) * step)
    };
    let inside = fill(poly, w, h, origin, step);
    let d2 = euclidean_squared_distance_transform(&inside);
    // Pixel centres inside the outline lie up to half a pixel within it.
    let reach = (dist / step + 0.5).powi(2);
    let grown = GrayImage::from_fn(w, h, |x, y| {
        Luma([if d2.get_pixel(x, y).0[0] <= reach {
            255
        } else {
            0
        }])
    });
    let Some(outer) = find_contours::<i32>(&grown)
        .into_iter()
        .filter(|c| c.border_type == BorderType::Outer)
        .max_by_key(|c| c.points.len())
    else {
        return Vec::new();
    };
    let pts: Vec<Point<f64>> = outer
        .points
        .iter()
        .map(|q| {
            let c = centre(q.x as u32, q.y as u32);
            Point::new(c.x, c.y)
        })
        .collect();
    if pts.len() < 4 {
        return pts.iter().map(|p| Point2::new(p.x, p.y)).collect();
    }
    // Closed Douglas–Peucker: split where the curve is farthest from its start.
    let far = (1..pts.len())
        .max_by(|&i, &j| {
            let (a, b) = (pts[i], pts[j]);
            let d = |p: Point<f64>| (p.x - pts[0].x).hypot(p.y - pts[0].y);
            d(a).total_cmp(&d(b))
        })
        .unwrap_or(1);
    let mut first: Vec<Point<f64>> = approximate_polygon_dp(&pts[..=far], step, false);
    let mut second_in: Vec<Point<f64>> = pts[far..].to_vec();
    second_in.push(pts[0]);
    let second = approximate_polygon_dp(&second_in, step, false);
    first.pop();
    first.extend(second);
    first.pop();
    let mut out: Vec<Point2> = first.into_iter().map(|p| Point2::new(p.x, p.y)).collect();
    let area2: f64 = (0..out.len())
        .map(|i| out[i].cross(out[(i + 1) % out.len()]))
        .sum();
    if area2 < 0.0 {
        out.reverse();
    }
    out
}

/// Pixels whose centre lies inside `poly` (even–odd rule, scanline by scanline).
fn fill(poly: &[Point2], w: u32, h: u32, origin: Point2, step: f64) -> GrayImage {
    let mut img = GrayImage::new(w, h);
    let n = poly.len();
    let mut xs: Vec<f64> = Vec::new();
    for y in 0..h {
        let py = origin.y + (f64::from(y) + 0.5) * step;
        xs.clear();
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            if (a.y <= py) != (b.y <= py) {
                xs.push(a.x + (py - a.y) / (b.y - a.y) * (b.x - a.x));
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            let x0 = ((pair[0] - origin.x) / step - 0.5).ceil().max(0.0);
            let x1 = ((pair[1] - origin.x) / step - 0.5)
                .floor()
                .min(f64::from(w) - 1.0);
            if x0 <= x1 {
                for x in x0 as u32..=x1 as u32 {
                    img.put_pixel(x, y, Luma([255]));
                }
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: f64, h: f64) -> Vec<Point2> {
        vec![
            Point2::new(0.0, 0.0),
            Point2::new(w, 0.0),
            Point2::new(w, h),
            Point2::new(0.0, h),
        ]
    }

    #[test]
    fn grown_rectangle_keeps_its_distance() {
        let (d, step) = (0.6, 0.025);
        let g = grow_outline(&rect(3.0, 1.0), d, step);
        assert!(g.len() > 8, "{g:?}");
        for p in &g {
            // Distance from the rectangle [0,3]×[0,1].
            let dx = (-p.x).max(p.x - 3.0).max(0.0);
            let dy = (-p.y).max(p.y - 1.0).max(0.0);
            let dist = dx.hypot(dy);
            assert!((dist - d).abs() < 1.5 * step, "{p:?} at {dist}");
        }
        // Perimeter of a rounded rectangle: the box's plus a circle.
        let n = g.len();
        let per: f64 = (0..n).map(|i| g[i].dist(g[(i + 1) % n])).sum();
        let expect = 2.0 * (3.0 + 1.0) + 2.0 * std::f64::consts::PI * d;
        assert!((per - expect).abs() < 0.1, "{per} vs {expect}");
    }

    #[test]
    fn degenerate_input_gives_nothing() {
        assert!(grow_outline(&rect(1.0, 1.0)[..2], 0.5, 0.05).is_empty());
        assert!(grow_outline(&rect(1.0, 1.0), 0.5, 0.0).is_empty());
        assert!(grow_outline(&rect(1e6, 1e6), 0.5, 0.01).is_empty());
    }
}
