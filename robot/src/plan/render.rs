//! `plan.png`: the map with shelves (blue boxes), shelf segments (green, with direction arrows and
//! visiting order) and connections (red), so a person can check a plan at a glance.

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use shared::geometry::{Point2, Pose2};
use shared::map::{Cell, OccupancyGrid};

/// What to draw, in map metres.
pub struct PlanDrawing<'a> {
    pub grid: &'a OccupancyGrid,
    pub shelves: &'a [[Point2; 4]],
    /// Segments in visiting order.
    pub segments: &'a [&'a [Point2]],
    pub connections: &'a [&'a [Point2]],
    pub dock: Pose2,
}

const SHELF: Rgb<u8> = Rgb([40, 90, 230]);
const SEGMENT: Rgb<u8> = Rgb([0, 170, 40]);
const CONNECTION: Rgb<u8> = Rgb([220, 30, 30]);
const TEXT: Rgb<u8> = Rgb([0, 0, 0]);
const LABEL_BG: Rgb<u8> = Rgb([255, 255, 210]);

/// Renders the drawing; small maps are scaled up so numbers stay legible.
pub fn render(d: &PlanDrawing) -> RgbImage {
    let (w, h) = (d.grid.width(), d.grid.height());
    let scale = (1800 / w.max(h).max(1)).clamp(1, 4) as u32;
    let mut img = RgbImage::new(w as u32 * scale, h as u32 * scale);
    for cy in 0..h {
        for cx in 0..w {
            let c = match d.grid.get(cx as i64, cy as i64) {
                Cell::Free => Rgb([255, 255, 255]),
                Cell::Occupied => Rgb([60, 60, 60]),
                Cell::Unknown => Rgb([190, 190, 190]),
            };
            let (x0, y0) = (cx as u32 * scale, (h - 1 - cy) as u32 * scale);
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel(x0 + dx, y0 + dy, c);
                }
            }
        }
    }
    let to_px = |p: Point2| {
        let g = d.grid.world_to_grid(p);
        (
            (g.x * scale as f64) as f32,
            ((h as f64 - g.y) * scale as f64) as f32,
        )
    };
    let thick_line = |img: &mut RgbImage, a: (f32, f32), b: (f32, f32), c: Rgb<u8>| {
        for (ox, oy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)] {
            draw_line_segment_mut(img, (a.0 + ox, a.1 + oy), (b.0 + ox, b.1 + oy), c);
        }
    };
    for corners in d.shelves {
        for k in 0..4 {
            thick_line(
                &mut img,
                to_px(corners[k]),
                to_px(corners[(k + 1) % 4]),
                SHELF,
            );
        }
    }
    for line in d.connections {
        for w in line.windows(2) {
            draw_line_segment_mut(&mut img, to_px(w[0]), to_px(w[1]), CONNECTION);
        }
    }
    let arrow_len = 5.0 * scale as f32 + 4.0;
    for (order, line) in d.segments.iter().enumerate() {
        for w in line.windows(2) {
            thick_line(&mut img, to_px(w[0]), to_px(w[1]), SEGMENT);
        }
        let Some((mid, dir)) = midpoint(line) else {
            continue;
        };
        let (mx, my) = to_px(mid);
        // Arrow head: image y grows downwards, so flip the map direction's y.
        let (ux, uy) = (dir.x as f32, -dir.y as f32);
        for side in [-1.0f32, 1.0] {
            let (bx, by) = (
                mx - arrow_len * (ux * 0.8 - side * uy * 0.5),
                my - arrow_len * (uy * 0.8 + side * ux * 0.5),
            );
            thick_line(&mut img, (mx, my), (bx, by), SEGMENT);
        }
        // Order number beside the segment, away from the shelf (the shelf is on the right).
        let (lx, ly) = (mx + uy * 12.0, my - ux * 12.0);
        draw_number(&mut img, lx as i32, ly as i32, order + 1, scale.min(2));
    }
    let (dx, dy) = to_px(d.dock.position());
    for r in [4, 6] {
        draw_hollow_circle_mut(
            &mut img,
            (dx as i32, dy as i32),
            r * scale as i32,
            CONNECTION,
        );
    }
    img
}

/// The point halfway along a polyline and the unit direction there.
fn midpoint(line: &[Point2]) -> Option<(Point2, Point2)> {
    let total: f64 = line.windows(2).map(|w| w[0].dist(w[1])).sum();
    let mut left = total / 2.0;
    for w in line.windows(2) {
        let len = w[0].dist(w[1]);
        if len > 0.0 && left <= len {
            return Some((w[0].lerp(w[1], left / len), (w[1] - w[0]).normalized()));
        }
        left -= len;
    }
    None
}

/// 3×5 bitmap digits, one row per `u8` (bit 2 = left column), so no font file is needed.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

/// Draws `n` centred on (x, y) on a light label, each font pixel `px`×`px`… doubled.
fn draw_number(img: &mut RgbImage, x: i32, y: i32, n: usize, px: u32) {
    let digits: Vec<usize> = n
        .to_string()
        .bytes()
        .map(|b| usize::from(b - b'0'))
        .collect();
    let cell = 2 * px as i32;
    let width = digits.len() as i32 * 4 * cell - cell;
    let (x0, y0) = (x - width / 2, y - 5 * cell / 2);
    draw_filled_rect_mut(
        img,
        Rect::at(x0 - cell, y0 - cell).of_size((width + 2 * cell) as u32, (7 * cell) as u32),
        LABEL_BG,
    );
    for (k, &dgt) in digits.iter().enumerate() {
        for (row, bits) in DIGITS[dgt].iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    let rx = x0 + (k as i32 * 4 + col) * cell;
                    let ry = y0 + row as i32 * cell;
                    draw_filled_rect_mut(
                        img,
                        Rect::at(rx, ry).of_size(cell as u32, cell as u32),
                        TEXT,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_shelves_segments_and_connections() {
        let grid = OccupancyGrid::new(200, 100, 0.05, Pose2::default(), Cell::Free);
        let shelf = [
            Point2::new(3.0, 2.0),
            Point2::new(7.0, 2.0),
            Point2::new(7.0, 3.0),
            Point2::new(3.0, 3.0),
        ];
        let seg = [Point2::new(7.0, 1.4), Point2::new(3.0, 1.4)];
        let con = [Point2::new(0.5, 0.5), Point2::new(7.0, 1.4)];
        let img = render(&PlanDrawing {
            grid: &grid,
            shelves: &[shelf],
            segments: &[&seg],
            connections: &[&con],
            dock: Pose2::new(0.5, 0.5, 0.0),
        });
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert!(count(SHELF) > 100, "shelf box drawn");
        assert!(count(SEGMENT) > 50, "segment drawn");
        assert!(count(CONNECTION) > 20, "connection drawn");
        assert!(count(TEXT) > 5, "order number drawn");
    }
}
