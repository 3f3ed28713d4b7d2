//! `trajectory.png`: where the robot really went against where it was told to go and where it
//! thought it was, with the boxes, the people's tracks and the collisions, on the store map.

use crate::world::boxes::BoxObstacle;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_line_segment_mut, draw_polygon_mut};
use imageproc::point::Point;
use robot::plan::render::{render, PlanDrawing};
use shared::geometry::{Point2, Pose2};
use shared::map::OccupancyGrid;
use shared::tour::Tour;

/// What to draw, in map metres.
pub struct TrajectoryDrawing<'a> {
    pub grid: &'a OccupancyGrid,
    pub tour: &'a Tour,
    /// The robot's true poses, in time order.
    pub truth: &'a [Pose2],
    /// Where the robot believed it was.
    pub estimate: &'a [Pose2],
    pub people_tracks: &'a [Vec<Point2>],
    pub boxes: &'a [BoxObstacle],
    pub collisions: &'a [Point2],
}

pub const TOUR: Rgb<u8> = Rgb([0, 170, 40]);
pub const TRUTH: Rgb<u8> = Rgb([30, 80, 230]);
pub const ESTIMATE: Rgb<u8> = Rgb([255, 140, 0]);
/// Faint so that a busy store does not hide the robot's paths.
pub const PEOPLE: Rgb<u8> = Rgb([205, 180, 235]);
pub const BOX: Rgb<u8> = Rgb([140, 90, 40]);
pub const COLLISION: Rgb<u8> = Rgb([255, 0, 0]);

/// Collision markers: about the robot's footprint (0.3 m), at least a few pixels.
const COLLISION_RADIUS_M: f64 = 0.3;

/// Renders the drawing at the planner's `plan.png` scale, on its map and dock drawing.
pub fn render_trajectory(d: &TrajectoryDrawing) -> RgbImage {
    let mut img = render(&PlanDrawing {
        grid: d.grid,
        shelves: &[],
        segments: &[],
        connections: &[],
        dock: d.tour.dock,
    });
    let h = d.grid.height() as f64;
    let scale = f64::from(img.width()) / d.grid.width().max(1) as f64;
    let to_px = |p: Point2| {
        let g = d.grid.world_to_grid(p);
        ((g.x * scale) as f32, ((h - g.y) * scale) as f32)
    };
    let route: Vec<Point2> = d
        .tour
        .waypoints
        .iter()
        .map(|w| Point2::new(w.x, w.y))
        .collect();
    polyline(&mut img, &route, TOUR, false, &to_px);
    for track in d.people_tracks {
        polyline(&mut img, track, PEOPLE, false, &to_px);
    }
    for b in d.boxes {
        let corners: Vec<Point<i32>> = b
            .corners()
            .iter()
            .map(|&c| {
                let (x, y) = to_px(c);
                Point::new(x.round() as i32, y.round() as i32)
            })
            .collect();
        // A box smaller than a pixel collapses to repeated points, which the filler rejects.
        if corners.windows(2).any(|w| w[0] != w[1]) {
            draw_polygon_mut(&mut img, &corners, BOX);
        }
    }
    let positions = |poses: &[Pose2]| poses.iter().map(|p| p.position()).collect::<Vec<_>>();
    polyline(&mut img, &positions(d.truth), TRUTH, true, &to_px);
    polyline(&mut img, &positions(d.estimate), ESTIMATE, true, &to_px);
    let r = ((COLLISION_RADIUS_M / d.grid.resolution() * scale).round() as i32).max(4);
    for &c in d.collisions {
        let (x, y) = to_px(c);
        for k in 0..2 {
            draw_hollow_circle_mut(&mut img, (x as i32, y as i32), r + k, COLLISION);
        }
    }
    img
}

/// Draws a polyline one pixel wide, or two when `thick`.
fn polyline(
    img: &mut RgbImage,
    points: &[Point2],
    colour: Rgb<u8>,
    thick: bool,
    to_px: &impl Fn(Point2) -> (f32, f32),
) {
    let offsets: &[(f32, f32)] = if thick {
        &[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
    } else {
        &[(0.0, 0.0)]
    };
    for w in points.windows(2) {
        let (a, b) = (to_px(w[0]), to_px(w[1]));
        for (ox, oy) in offsets {
            draw_line_segment_mut(img, (a.0 + ox, a.1 + oy), (b.0 + ox, b.1 + oy), colour);
        }
    }
}
