//! Oriented rectangles in grid-cell coordinates (cell `(i, j)` covers `[i, i+1) × [j, j+1)`):
//! fitting one to a traced edge, splitting blobs that several shelves merged into, and pulling a
//! side that swallowed the wall behind it back to the wall's inner face.

use imageproc::geometry::min_area_rect;
use imageproc::point::Point;
use shared::geometry::Point2;

/// Sub-cell precision for `min_area_rect`, which rounds its corners to the point type.
const FIT_SCALE: f64 = 16.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Rect {
    pub c: Point2,
    /// Unit vector along the long side, pointing into the right half-plane.
    pub u: Point2,
    /// Half extent along `u`.
    pub a: f64,
    /// Half extent along `u.perp()`; never more than `a`.
    pub b: f64,
}

/// One side of a rectangle, `corners[k] → corners[k + 1]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Side {
    /// Outward unit normal.
    pub n: Point2,
    /// Unit direction from `corners[k]` to `corners[k + 1]` (counter-clockwise).
    pub d: Point2,
    pub half_len: f64,
    /// Distance of the side's line from the centre.
    pub offset: f64,
}

impl Rect {
    /// From extents along `u` and `u.perp()`, made canonical (long axis first, `u.x ≥ 0`).
    pub fn from_extents(u: Point2, lo_u: f64, hi_u: f64, lo_v: f64, hi_v: f64) -> Self {
        let v = u.perp();
        let c = u * (0.5 * (lo_u + hi_u)) + v * (0.5 * (lo_v + hi_v));
        let (a, b) = (0.5 * (hi_u - lo_u), 0.5 * (hi_v - lo_v));
        let (mut u, a, b) = if a >= b { (u, a, b) } else { (v, b, a) };
        if u.x < 0.0 || (u.x == 0.0 && u.y < 0.0) {
            u = u * -1.0;
        }
        Self { c, u, a, b }
    }

    pub fn v(&self) -> Point2 {
        self.u.perp()
    }

    /// Counter-clockwise, starting at the corner behind the centre on both axes.
    pub fn corners(&self) -> [Point2; 4] {
        let (u, v) = (self.u * self.a, self.v() * self.b);
        [
            self.c - u - v,
            self.c + u - v,
            self.c + u + v,
            self.c - u + v,
        ]
    }

    pub fn side(&self, k: usize) -> Side {
        let (u, v) = (self.u, self.v());
        let (n, d, half_len, offset) = match k % 4 {
            0 => (v * -1.0, u, self.a, self.b),
            1 => (u, v, self.b, self.a),
            2 => (v, u * -1.0, self.a, self.b),
            _ => (u * -1.0, v * -1.0, self.b, self.a),
        };
        Side {
            n,
            d,
            half_len,
            offset,
        }
    }

    /// The rectangle with each side `k` moved inwards by `by[k]` cells.
    pub fn shrink(&self, by: [f64; 4]) -> Self {
        let r = Self::from_extents(
            self.u,
            -self.a + by[3],
            self.a - by[1],
            -self.b + by[0],
            self.b - by[2],
        );
        Self {
            c: self.c + r.c,
            ..r
        }
    }

    /// How far `p` lies outside the line of side `k` (negative inside).
    pub fn beyond(&self, k: usize, p: Point2) -> f64 {
        let s = self.side(k);
        (p - self.c).dot(s.n) - s.offset
    }

    pub fn area(&self) -> f64 {
        4.0 * self.a * self.b
    }
}

/// The least-area rectangle around pixel centres `pts` (cell coordinates), grown by half a cell
/// on every side so it covers the pixels rather than their centres.
pub(super) fn fit(pts: &[Point2]) -> Option<Rect> {
    let first = *pts.first()?;
    let scaled: Vec<Point<i64>> = pts
        .iter()
        .map(|p| {
            let q = (*p - first) * FIT_SCALE;
            Point::new(q.x.round() as i64, q.y.round() as i64)
        })
        .collect();
    let r = min_area_rect(&scaled);
    let e1 = Point2::new((r[1].x - r[0].x) as f64, (r[1].y - r[0].y) as f64);
    let e2 = Point2::new((r[2].x - r[1].x) as f64, (r[2].y - r[1].y) as f64);
    let dir = if e1.norm() >= e2.norm() { e1 } else { e2 };
    let u = if dir.norm() > 0.0 {
        dir.normalized()
    } else {
        Point2::new(1.0, 0.0)
    };
    fit_along(pts, u)
}

/// The rectangle around pixel centres `pts` with its long or short side along `u`.
pub(super) fn fit_along(pts: &[Point2], u: Point2) -> Option<Rect> {
    pts.first()?;
    let v = u.perp();
    let (mut lo_u, mut hi_u, mut lo_v, mut hi_v) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in pts {
        let (pu, pv) = (p.dot(u), p.dot(v));
        lo_u = lo_u.min(pu);
        hi_u = hi_u.max(pu);
        lo_v = lo_v.min(pv);
        hi_v = hi_v.max(pv);
    }
    Some(Rect::from_extents(
        u,
        lo_u - 0.5,
        hi_u + 0.5,
        lo_v - 0.5,
        hi_v + 0.5,
    ))
}

/// The direction (modulo a right angle) most of a polygon's boundary runs along: the frame in
/// which touching rectangular shelves separate (the least-area box of an L shape is diagonal).
pub(super) fn dominant_axis(poly: &[Point2]) -> Point2 {
    const TOLERANCE: f64 = 0.035; // 2°
    let quarter = std::f64::consts::FRAC_PI_2;
    let n = poly.len();
    let edges: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let d = poly[(i + 1) % n] - poly[i];
            (d.y.atan2(d.x).rem_euclid(quarter), d.norm())
        })
        .collect();
    let near = |a: f64, b: f64| {
        let diff = (a - b).rem_euclid(quarter);
        diff.min(quarter - diff) < TOLERANCE
    };
    let best = edges
        .iter()
        .map(|&(a, _)| {
            let score: f64 = edges.iter().filter(|e| near(e.0, a)).map(|e| e.1).sum();
            (a, score)
        })
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .map_or(0.0, |(a, _)| a);
    // Length-weighted mean of the supporting edges, unwrapped around `best`.
    let (mut sum, mut weight) = (0.0, 0.0);
    for &(a, len) in edges.iter().filter(|e| near(e.0, best)) {
        let mut d = a - best;
        if d > quarter / 2.0 {
            d -= quarter;
        } else if d < -quarter / 2.0 {
            d += quarter;
        }
        sum += d * len;
        weight += len;
    }
    let angle = if weight > 0.0 {
        best + sum / weight
    } else {
        best
    };
    Point2::new(angle.cos(), angle.sin())
}

/// Splits the part of `r` where `inside` holds into the rectangles of shelves that touch each
/// other (L and T shapes): repeatedly takes the largest solid rectangle, aligned with `r`, while
/// it is at least `min_long × min_short` cells.
pub(super) fn split(
    r: &Rect,
    inside: impl Fn(Point2) -> bool,
    min_long: f64,
    min_short: f64,
) -> Vec<Rect> {
    const MAX_PIECES: usize = 32;
    let nx = (2.0 * r.a).ceil().max(1.0) as usize;
    let ny = (2.0 * r.b).ceil().max(1.0) as usize;
    let (u, v) = (r.u, r.v());
    let origin = r.c - u * r.a - v * r.b;
    let centre = |i: usize, j: usize| origin + u * (i as f64 + 0.5) + v * (j as f64 + 0.5);
    let mut solid: Vec<bool> = (0..nx * ny)
        .map(|k| inside(centre(k % nx, k / nx)))
        .collect();
    let mut pieces = Vec::new();
    while pieces.len() < MAX_PIECES {
        let Some(best) = largest_rectangle(&solid, nx, ny) else {
            break;
        };
        let (w, h) = ((best.x1 - best.x0) as f64, (best.y1 - best.y0) as f64);
        if w.max(h) < min_long || w.min(h) < min_short {
            break;
        }
        for y in best.y0..best.y1 {
            for x in best.x0..best.x1 {
                solid[y * nx + x] = false;
            }
        }
        let piece = Rect::from_extents(
            u,
            best.x0 as f64,
            best.x1 as f64,
            best.y0 as f64,
            best.y1 as f64,
        );
        pieces.push(Rect {
            c: origin + piece.c,
            ..piece
        });
    }
    pieces
}

/// Cuts off the layers along each side that the blob covers only sparsely: pillars, clutter or
/// a stray bit of wall merged onto a shelf's side would otherwise widen its box.
pub(super) fn trim_sparse(r: &Rect, inside: impl Fn(Point2) -> bool) -> Rect {
    const MIN_COVER: f64 = 0.15;
    let nx = (2.0 * r.a).ceil().max(1.0) as usize;
    let ny = (2.0 * r.b).ceil().max(1.0) as usize;
    let (u, v) = (r.u, r.v());
    let origin = r.c - u * r.a - v * r.b;
    let solid: Vec<bool> = (0..nx * ny)
        .map(|k| inside(origin + u * ((k % nx) as f64 + 0.5) + v * ((k / nx) as f64 + 0.5)))
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (0, nx, 0, ny);
    let row = |y: usize, x0: usize, x1: usize| (x0..x1).filter(|&x| solid[y * nx + x]).count();
    let col = |x: usize, y0: usize, y1: usize| (y0..y1).filter(|&y| solid[y * nx + x]).count();
    let sparse = |n: usize, of: usize| (n as f64) < MIN_COVER * of as f64;
    // Rows (parallel to the long sides) first: bumps on the long sides are what happens.
    for _ in 0..2 {
        while y1 - y0 > 1 && sparse(row(y0, x0, x1), x1 - x0) {
            y0 += 1;
        }
        while y1 - y0 > 1 && sparse(row(y1 - 1, x0, x1), x1 - x0) {
            y1 -= 1;
        }
        while x1 - x0 > 1 && sparse(col(x0, y0, y1), y1 - y0) {
            x0 += 1;
        }
        while x1 - x0 > 1 && sparse(col(x1 - 1, y0, y1), y1 - y0) {
            x1 -= 1;
        }
    }
    // Keep the fitted extent where nothing was cut (it is not rounded to whole cells).
    let lo_u = if x0 == 0 { 0.0 } else { x0 as f64 };
    let hi_u = if x1 == nx { 2.0 * r.a } else { x1 as f64 };
    let lo_v = if y0 == 0 { 0.0 } else { y0 as f64 };
    let hi_v = if y1 == ny { 2.0 * r.b } else { y1 as f64 };
    let t = Rect::from_extents(u, lo_u, hi_u, lo_v, hi_v);
    Rect {
        c: origin + t.c,
        ..t
    }
}

/// Pushes each side outwards, by at most `max` cells, over layers the blob covers at least
/// half: a rectangle cut out of a blob stops short of the corners the opening rounded off.
pub(super) fn extend_dense(r: &Rect, inside: impl Fn(Point2) -> bool, max: usize) -> Rect {
    let mut by = [0.0; 4];
    for (k, by) in by.iter_mut().enumerate() {
        let s = r.side(k);
        let n = (2.0 * s.half_len).round().max(1.0) as usize;
        for layer in 0..max {
            let depth = s.offset + layer as f64 + 0.5;
            let covered = (0..n)
                .filter(|&i| inside(r.c + s.n * depth + s.d * (i as f64 + 0.5 - s.half_len)))
                .count();
            if 2 * covered < n {
                break;
            }
            *by -= 1.0;
        }
    }
    r.shrink(by)
}

/// Half-open cell ranges of a rectangle in a row-major boolean raster.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Cells {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

/// The all-true rectangle of greatest area (row histograms with a monotone stack).
fn largest_rectangle(solid: &[bool], nx: usize, ny: usize) -> Option<Cells> {
    let mut heights = vec![0usize; nx];
    let mut best: Option<(usize, Cells)> = None;
    let mut stack: Vec<(usize, usize)> = Vec::with_capacity(nx + 1);
    for y in 0..ny {
        for x in 0..nx {
            heights[x] = if solid[y * nx + x] { heights[x] + 1 } else { 0 };
        }
        stack.clear();
        for x in 0..=nx {
            let hx = heights.get(x).copied().unwrap_or(0);
            let mut start = x;
            while let Some(&(sx, sh)) = stack.last() {
                if sh < hx {
                    break;
                }
                stack.pop();
                let area = sh * (x - sx);
                if area > 0 && best.is_none_or(|(a, _)| area > a) {
                    best = Some((
                        area,
                        Cells {
                            x0: sx,
                            x1: x,
                            y0: y + 1 - sh,
                            y1: y + 1,
                        },
                    ));
                }
                start = sx;
            }
            stack.push((start, hx));
        }
    }
    best.map(|(_, c)| c)
}

/// Where a rectangle's side has absorbed the wall it stands against (morphological opening keeps
/// a wall strip wherever a shelf backs onto it), moves the side back to the wall's inner face.
/// The wall is recognised beyond the rectangle's ends, where it continues on its own: a thin band
/// of solid cells along the side's line with nothing solid outside it. Its thickness there, at
/// most `max_wall` cells, is what the side gives back. `solid` tells solid (`Some(true)`) from
/// free (`Some(false)`) and is `None` where nothing can be told: off the map, or unknown space
/// such as the outside of the building.
pub(super) fn trim_walls(r: &Rect, solid: impl Fn(Point2) -> Option<bool>, max_wall: f64) -> Rect {
    let limit = max_wall.ceil() as usize;
    let probe = limit.max(4);
    let mut by = [0.0; 4];
    for (k, by) in by.iter_mut().enumerate() {
        let s = r.side(k);
        let mut walls = Vec::new();
        let mut clear = 0usize;
        for end in [-1.0, 1.0] {
            for j in 0..probe {
                let t = end * (s.half_len + 1.5 + j as f64);
                let base = r.c + s.d * t + s.n * s.offset;
                let inner = solid(base - s.n * 0.5);
                if inner.is_none() || solid(base + s.n * 0.5) == Some(true) {
                    continue;
                }
                let run = (0..=limit)
                    .take_while(|&m| solid(base - s.n * (m as f64 + 0.5)) == Some(true))
                    .count();
                match run {
                    0 => clear += 1,
                    n if n <= limit => walls.push(n),
                    _ => {}
                }
            }
        }
        if walls.len() >= 2 && walls.len() > clear {
            walls.sort_unstable();
            *by = walls[walls.len() / 2] as f64;
        }
    }
    // Never trim a rectangle away entirely.
    if by[0] + by[2] >= 2.0 * r.b || by[1] + by[3] >= 2.0 * r.a {
        return *r;
    }
    r.shrink(by)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(x0: i64, y0: i64, x1: i64, y1: i64) -> impl Fn(i64, i64) -> bool {
        move |x, y| x >= x0 && x < x1 && y >= y0 && y < y1
    }

    fn at(f: impl Fn(i64, i64) -> bool) -> impl Fn(Point2) -> bool {
        move |p: Point2| f(p.x.floor() as i64, p.y.floor() as i64)
    }

    /// As [`at`], on a map covering `0..n` in both axes.
    fn on_map(f: impl Fn(i64, i64) -> bool, n: i64) -> impl Fn(Point2) -> Option<bool> {
        move |p: Point2| {
            let (x, y) = (p.x.floor() as i64, p.y.floor() as i64);
            (x >= 0 && y >= 0 && x < n && y < n).then(|| f(x, y))
        }
    }

    fn centres(f: impl Fn(i64, i64) -> bool, n: i64) -> Vec<Point2> {
        let mut v = Vec::new();
        for y in 0..n {
            for x in 0..n {
                if f(x, y) {
                    v.push(Point2::new(x as f64 + 0.5, y as f64 + 0.5));
                }
            }
        }
        v
    }

    #[test]
    fn fit_covers_the_pixels() {
        let r = fit(&centres(block(10, 20, 50, 30), 64)).expect("points");
        assert!(
            (r.a - 20.0).abs() < 1e-6 && (r.b - 5.0).abs() < 1e-6,
            "{r:?}"
        );
        assert!((r.c.x - 30.0).abs() < 1e-6 && (r.c.y - 25.0).abs() < 1e-6);
        assert!((r.u.y).abs() < 1e-9);
        // Vertical blocks get their long axis vertical.
        let r = fit(&centres(block(10, 5, 18, 60), 64)).expect("points");
        assert!(r.u.x.abs() < 1e-9 && (r.a - 27.5).abs() < 1e-6);
        assert!(fit(&[]).is_none());
    }

    #[test]
    fn fit_follows_rotation() {
        let angle: f64 = 0.3;
        let (s, c) = angle.sin_cos();
        let mut pts = Vec::new();
        for i in 0..80 {
            for j in 0..20 {
                let (x, y) = (i as f64 * 0.5 - 20.0, j as f64 * 0.5 - 5.0);
                let p = Point2::new(60.0 + c * x - s * y, 60.0 + s * x + c * y);
                pts.push(Point2::new(p.x.floor() + 0.5, p.y.floor() + 0.5));
            }
        }
        let r = fit(&pts).expect("points");
        assert!((r.u.y.atan2(r.u.x) - angle).abs() < 0.03, "{r:?}");
        // Rasterised, the rotated block covers up to a pixel more than its true extent.
        assert!(
            (2.0 * r.a - 40.0).abs() < 2.0 && (2.0 * r.b - 10.0).abs() < 2.0,
            "{r:?}"
        );
    }

    #[test]
    fn dominant_axis_of_a_rotated_l() {
        let angle: f64 = 0.2;
        let (s, c) = angle.sin_cos();
        let l = [
            (0.0, 0.0),
            (60.0, 0.0),
            (60.0, 40.0),
            (50.0, 40.0),
            (50.0, 10.0),
            (0.0, 10.0),
        ];
        let poly: Vec<Point2> = l
            .iter()
            .map(|&(x, y)| Point2::new(c * x - s * y, s * x + c * y))
            .collect();
        let u = dominant_axis(&poly);
        assert!((u.y.atan2(u.x) - angle).abs() < 1e-9, "{u:?}");
        let r = fit_along(&poly, u).expect("points");
        assert!(
            (r.a - 30.5).abs() < 1e-6 && (r.b - 20.5).abs() < 1e-6,
            "{r:?}"
        );
    }

    #[test]
    fn corners_and_sides_agree() {
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 10.0, 0.0, 4.0);
        let c = r.corners();
        for k in 0..4 {
            let s = r.side(k);
            let (p, q) = (c[k], c[(k + 1) % 4]);
            assert!(((q - p).normalized() - s.d).norm() < 1e-9);
            assert!((p.dist(q) - 2.0 * s.half_len).abs() < 1e-9);
            // The side's points lie on its line, the centre inside.
            assert!(r.beyond(k, p.lerp(q, 0.3)).abs() < 1e-9);
            assert!(r.beyond(k, r.c) < 0.0);
        }
        let pulled = r.shrink([0.0, 0.0, 1.0, 0.0]);
        assert!((pulled.b - 1.5).abs() < 1e-9 && (pulled.c.y - 1.5).abs() < 1e-9);
        assert!((pulled.a - 5.0).abs() < 1e-9);
    }

    #[test]
    fn splits_an_l_shape() {
        // A 60×10 band with a 10×30 leg below its right end.
        let shape = move |x: i64, y: i64| block(0, 30, 60, 40)(x, y) || block(50, 0, 60, 30)(x, y);
        let whole = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 60.0, 0.0, 40.0);
        let pieces = split(&whole, at(shape), 20.0, 5.0);
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert!((pieces[0].a - 30.0).abs() < 1e-9 && (pieces[0].b - 5.0).abs() < 1e-9);
        assert!((pieces[1].a - 15.0).abs() < 1e-9 && (pieces[1].c.x - 55.0).abs() < 1e-9);
    }

    #[test]
    fn sparse_bumps_are_cut_off() {
        // A 60×10 block with a 4×4 pillar stuck to its top side.
        let shape = move |x: i64, y: i64| block(0, 0, 60, 10)(x, y) || block(20, 10, 24, 14)(x, y);
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 60.0, 0.0, 14.0);
        let t = trim_sparse(&r, at(shape));
        assert!(
            (t.b - 5.0).abs() < 1e-9 && (t.c.y - 5.0).abs() < 1e-9,
            "{t:?}"
        );
        assert!((t.a - 30.0).abs() < 1e-9);
        // A solid block is left alone.
        assert_eq!(trim_sparse(&t, at(shape)), t);
    }

    #[test]
    fn extension_restores_rounded_ends() {
        // A 40×10 block whose right end is rounded, cut out 3 cells short.
        let shape = move |x: i64, y: i64| {
            block(0, 0, 37, 10)(x, y) || (block(37, 0, 40, 10)(x, y) && (2..8).contains(&y))
        };
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 37.0, 0.0, 10.0);
        let e = extend_dense(&r, at(shape), 5);
        assert!(
            (e.a - 20.0).abs() < 1e-9 && (e.c.x - 20.0).abs() < 1e-9,
            "{e:?}"
        );
        assert!((e.b - 5.0).abs() < 1e-9);
        assert_eq!(extend_dense(&r, at(shape), 0), r);
    }

    #[test]
    fn largest_rectangle_finds_the_block() {
        let (nx, ny) = (6, 4);
        let mut s = vec![false; nx * ny];
        for y in 1..4 {
            for x in 2..5 {
                s[y * nx + x] = true;
            }
        }
        s[0] = true;
        let r = largest_rectangle(&s, nx, ny).expect("some");
        assert_eq!(
            r,
            Cells {
                x0: 2,
                x1: 5,
                y0: 1,
                y1: 4
            }
        );
        assert!(largest_rectangle(&[false; 4], 2, 2).is_none());
    }

    #[test]
    fn trims_the_wall_a_shelf_backs_onto() {
        // A wall 3 cells thick along y = 0..3, a shelf 12 deep in front of it; the fitted box
        // swallowed the wall strip behind the shelf.
        let solid = move |x: i64, y: i64| block(0, 0, 100, 3)(x, y) || block(30, 3, 70, 15)(x, y);
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 30.0, 70.0, 0.0, 15.0);
        let t = trim_walls(&r, on_map(solid, 100), 4.0);
        assert!(
            (t.b - 6.0).abs() < 1e-9 && (t.c.y - 9.0).abs() < 1e-9,
            "{t:?}"
        );
        assert!((t.a - 20.0).abs() < 1e-9);
        // A free-standing block keeps its sides.
        let alone = trim_walls(&r, on_map(block(30, 0, 70, 15), 100), 4.0);
        assert_eq!(alone, r);
        // In a corner, the wall is seen at one end only; off the map nothing counts.
        let corner = move |x: i64, y: i64| block(0, 0, 100, 3)(x, y) || block(0, 3, 40, 15)(x, y);
        let r = Rect::from_extents(Point2::new(1.0, 0.0), 0.0, 40.0, 0.0, 15.0);
        let t = trim_walls(&r, on_map(corner, 100), 4.0);
        assert!(
            (t.b - 6.0).abs() < 1e-9 && (t.a - 20.0).abs() < 1e-9,
            "{t:?}"
        );
    }
}
