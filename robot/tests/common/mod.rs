//! Polygon helpers shared by the shelf tests: ground truth is compared by intersection over union.

use shared::geometry::Point2;

pub fn area(p: &[Point2]) -> f64 {
    (0..p.len())
        .map(|i| p[i].cross(p[(i + 1) % p.len()]))
        .sum::<f64>()
        .abs()
        / 2.0
}

/// Area of the intersection of two convex counter-clockwise polygons.
pub fn overlap(a: &[Point2], b: &[Point2]) -> f64 {
    let mut out = a.to_vec();
    for i in 0..b.len() {
        let (p, q) = (b[i], b[(i + 1) % b.len()]);
        let side = |x: Point2| (q - p).cross(x - p);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (s, e) = (input[j], input[(j + 1) % input.len()]);
            let (ds, de) = (side(s), side(e));
            if ds >= 0.0 {
                out.push(s);
            }
            if (ds >= 0.0) != (de >= 0.0) {
                out.push(s.lerp(e, ds / (ds - de)));
            }
        }
    }
    area(&out)
}

pub fn iou(a: &[Point2], b: &[Point2]) -> f64 {
    let i = overlap(a, b);
    i / (area(a) + area(b) - i)
}
