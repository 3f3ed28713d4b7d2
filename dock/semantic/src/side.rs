//! Shelf sides as the semantic map uses them: the same convention as `shared::stock::SideStock`
//! (positions are metres from `start`, the face looks to the right of `start → end`), without the
//! ground truth, so a map can be built for a store nobody stocked by hand.

use serde::{Deserialize, Serialize};
use shared::geometry::Point2;
use shared::stock::SideStock;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShelfSide {
    pub shelf: usize,
    pub side: usize,
    pub start: Point2,
    pub end: Point2,
}

impl ShelfSide {
    pub fn from_stock(s: &SideStock) -> Self {
        Self {
            shelf: s.shelf,
            side: s.side,
            start: s.start,
            end: s.end,
        }
    }

    pub fn length_m(&self) -> f64 {
        self.start.dist(self.end)
    }

    pub fn direction(&self) -> Point2 {
        (self.end - self.start).normalized()
    }

    /// Unit normal from the shelf into the aisle.
    pub fn outward_normal(&self) -> Point2 {
        let d = self.direction();
        Point2::new(d.y, -d.x)
    }

    pub fn point_at(&self, along_m: f64) -> Point2 {
        self.start + self.direction() * along_m
    }

    /// Position along the side (unclamped) and signed distance into the aisle of a map point.
    pub fn locate(&self, p: Point2) -> (f64, f64) {
        let d = p - self.start;
        (d.dot(self.direction()), d.dot(self.outward_normal()))
    }

    /// Distance from `p` to the side's segment.
    pub fn distance(&self, p: Point2) -> f64 {
        let (along, _) = self.locate(p);
        p.dist(self.point_at(along.clamp(0.0, self.length_m())))
    }

    /// Whether `next` continues this side around a corner of the same shelf (an end cap), so a
    /// department may run on from one to the other.
    pub fn continues_into(&self, next: &ShelfSide) -> bool {
        /// Corners are shared exactly by construction; this allows for rounding in files.
        const CORNER_TOLERANCE_M: f64 = 0.02;
        self.shelf == next.shelf
            && self.side != next.side
            && self.end.dist(next.start) <= CORNER_TOLERANCE_M
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_and_continuation_follow_the_stock_convention() {
        let a = ShelfSide {
            shelf: 2,
            side: 0,
            start: Point2::new(0.0, 0.0),
            end: Point2::new(2.0, 0.0),
        };
        let b = ShelfSide {
            shelf: 2,
            side: 1,
            start: Point2::new(2.0, 0.0),
            end: Point2::new(2.0, 1.0),
        };
        // The aisle of side 0 of a counter-clockwise box lies at negative y.
        let (along, out) = a.locate(Point2::new(0.5, -0.7));
        assert!((along - 0.5).abs() < 1e-12 && (out - 0.7).abs() < 1e-12);
        assert!((a.distance(Point2::new(3.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!(a.continues_into(&b));
        assert!(!b.continues_into(&a));
        assert!(!a.continues_into(&ShelfSide { shelf: 3, ..b }));
    }
}
