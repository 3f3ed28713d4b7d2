//! A stocked store's ground truth: for every shelf side, its departments (planogram sections) and
//! every product facing on it, where glass covers it. The stocking generator writes it next to a
//! simulated store (`stock.json`); the simulated camera renders from it; the dock's evaluation
//! compares the semantic map with it. Format: `docs/catalog-format.md`.
//!
//! A side is a bounding-box side of a planned shelf (`shelf` indexes the plan's shelf list, `side`
//! is `0..4`, from `corners[side]` to `corners[side + 1]`, corners counter-clockwise). Positions
//! along a side are metres from `start`; the shelf face looks to the right of `start → end`.

use crate::geometry::Point2;
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Bumped whenever a field changes meaning or disappears.
pub const STOCK_FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stocking {
    pub version: u32,
    /// The map's YAML file name and the catalog's name it was stocked for.
    pub map: String,
    pub catalog: String,
    pub sides: Vec<SideStock>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SideStock {
    pub shelf: usize,
    pub side: usize,
    /// The shelf face, map frame.
    pub start: Point2,
    pub end: Point2,
    /// Departments in order along the side, not overlapping.
    pub sections: Vec<Section>,
    pub facings: Vec<Facing>,
    /// Stretches behind glass (reflections, lower contrast).
    #[serde(default)]
    pub glass: Vec<Span>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Section {
    pub department: String,
    pub start_m: f64,
    pub end_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Span {
    pub start_m: f64,
    pub end_m: f64,
}

/// One product's front face on the shelf.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Facing {
    pub upc: String,
    /// The facing spans `along_m .. along_m + width_m` along the side. Seen from the aisle,
    /// facing the shelf, `start` is on the viewer's left and `along_m` grows to the right, so
    /// `along_m` is the facing's left edge.
    pub along_m: f64,
    /// Bottom edge above the floor.
    pub bottom_m: f64,
    pub width_m: f64,
    pub height_m: f64,
}

impl SideStock {
    /// The side's geometry ([`ShelfSide`] has the rest: locating points, continuation).
    pub fn geometry(&self) -> ShelfSide {
        ShelfSide::from_stock(self)
    }

    pub fn length_m(&self) -> f64 {
        self.geometry().length_m()
    }

    /// Unit vector along the side, `start → end`.
    pub fn direction(&self) -> Point2 {
        self.geometry().direction()
    }

    /// Unit normal pointing from the shelf into the aisle.
    pub fn outward_normal(&self) -> Point2 {
        self.geometry().outward_normal()
    }

    /// The map-frame point `along_m` metres from `start`.
    pub fn point_at(&self, along_m: f64) -> Point2 {
        self.geometry().point_at(along_m)
    }

    /// The department at `along_m`, if a section covers it.
    pub fn department_at(&self, along_m: f64) -> Option<&str> {
        self.sections
            .iter()
            .find(|s| s.start_m <= along_m && along_m < s.end_m)
            .map(|s| s.department.as_str())
    }
}

/// One side of a planned shelf: which shelf and side, and its face (`start → end`, the face
/// looking to the right).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShelfSide {
    pub shelf: usize,
    pub side: usize,
    pub start: Point2,
    pub end: Point2,
}

impl ShelfSide {
    /// The geometry of a stocked side.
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

/// A tour segment names a shelf the plan does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "std", derive(thiserror::Error))]
#[cfg_attr(
    feature = "std",
    error("the tour photographs shelf {shelf} side {side}, but the plan has {shelves} shelves")
)]
pub struct UnknownSide {
    pub shelf: usize,
    pub side: usize,
    pub shelves: usize,
}

/// The sides a tour photographs (each once, sorted by shelf and side) with their faces taken
/// from the plan's counter-clockwise shelf boxes: what `sides.json` holds next to `tour.json`.
pub fn tour_sides(
    tour: &crate::tour::Tour,
    boxes: &[[Point2; 4]],
) -> Result<Vec<ShelfSide>, UnknownSide> {
    let mut out: Vec<ShelfSide> = Vec::new();
    for s in &tour.segments {
        let c = boxes
            .get(s.shelf)
            .filter(|_| s.side < 4)
            .ok_or(UnknownSide {
                shelf: s.shelf,
                side: s.side,
                shelves: boxes.len(),
            })?;
        out.push(ShelfSide {
            shelf: s.shelf,
            side: s.side,
            start: c[s.side],
            end: c[(s.side + 1) % 4],
        });
    }
    out.sort_by_key(|s| (s.shelf, s.side));
    out.dedup_by_key(|s| (s.shelf, s.side));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn side_geometry_follows_the_counter_clockwise_convention() {
        // Side 0 of a counter-clockwise box whose interior lies above y = 0.
        let s = SideStock {
            shelf: 0,
            side: 0,
            start: Point2::new(1.0, 2.0),
            end: Point2::new(4.0, 2.0),
            sections: vec![
                Section {
                    department: "a".into(),
                    start_m: 0.0,
                    end_m: 1.2,
                },
                Section {
                    department: "b".into(),
                    start_m: 1.2,
                    end_m: 3.0,
                },
            ],
            facings: vec![],
            glass: vec![],
        };
        assert!((s.length_m() - 3.0).abs() < 1e-12);
        let n = s.outward_normal();
        assert!((n.x).abs() < 1e-12 && (n.y + 1.0).abs() < 1e-12);
        assert_eq!(s.point_at(1.5), Point2::new(2.5, 2.0));
        assert_eq!(s.department_at(1.19), Some("a"));
        assert_eq!(s.department_at(1.2), Some("b"));
        assert_eq!(s.department_at(3.0), None);
    }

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

    #[test]
    fn a_tours_sides_come_once_each_from_the_shelf_boxes() {
        use crate::tour::{SegmentMode, Tour, TourSegment, TOUR_FORMAT_VERSION};
        let seg = |shelf, side| TourSegment {
            shelf,
            side,
            points: vec![],
            length_m: 0.0,
        };
        let boxes = [[
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 0.0),
            Point2::new(2.0, 1.0),
            Point2::new(0.0, 1.0),
        ]];
        let mut tour = Tour {
            version: TOUR_FORMAT_VERSION,
            map: "m.yaml".into(),
            mode: SegmentMode::Line,
            dock: Default::default(),
            offset_m: 0.61,
            spacing_m: 0.3,
            robot_radius_m: 0.25,
            segments: vec![seg(0, 3), seg(0, 0), seg(0, 3)],
            connections: vec![],
            waypoints: vec![],
            shelf_length_m: 0.0,
            connection_length_m: 0.0,
            total_length_m: 0.0,
        };
        let sides = tour_sides(&tour, &boxes).unwrap();
        assert_eq!(sides.len(), 2);
        assert_eq!((sides[0].side, sides[0].end), (0, Point2::new(2.0, 0.0)));
        // Side 3 closes the box: corner 3 back to corner 0.
        assert_eq!(
            (sides[1].start, sides[1].end),
            (Point2::new(0.0, 1.0), Point2::new(0.0, 0.0))
        );
        tour.segments.push(seg(1, 0));
        assert_eq!(
            tour_sides(&tour, &boxes),
            Err(UnknownSide {
                shelf: 1,
                side: 0,
                shelves: 1
            })
        );
    }
}
