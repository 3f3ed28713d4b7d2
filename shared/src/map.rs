//! The occupancy grid every map consumer works on.
//!
//! Cells are stored row-major from the origin: cell `(cx, cy)` covers
//! `[origin + cx·res, origin + (cx+1)·res) × [origin + cy·res, …)`, so `cy` grows with map `y`
//! (like ROS's `nav_msgs/OccupancyGrid`, and unlike image rows). The origin's yaw is kept and
//! applied by [`OccupancyGrid::cell_center`] / [`OccupancyGrid::world_to_cell`].

use crate::geometry::{Point2, Pose2};
use alloc::vec;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// What the map says about one cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Cell {
    Free,
    Occupied,
    Unknown,
}

/// A 2-D occupancy grid in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    width: usize,
    height: usize,
    /// Metres per cell.
    resolution: f64,
    /// Pose of the lower-left corner of cell (0, 0).
    origin: Pose2,
    cells: Vec<Cell>,
}

impl OccupancyGrid {
    /// A grid filled with `fill`.
    pub fn new(width: usize, height: usize, resolution: f64, origin: Pose2, fill: Cell) -> Self {
        Self {
            width,
            height,
            resolution,
            origin,
            cells: vec![fill; width * height],
        }
    }

    /// Builds a grid from cells stored row-major, bottom row first. `None` when the length is off.
    pub fn from_cells(
        width: usize,
        height: usize,
        resolution: f64,
        origin: Pose2,
        cells: Vec<Cell>,
    ) -> Option<Self> {
        (cells.len() == width * height).then_some(Self {
            width,
            height,
            resolution,
            origin,
            cells,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    pub fn origin(&self) -> Pose2 {
        self.origin
    }
    /// All cells, row-major, bottom row (smallest y) first.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    pub fn in_bounds(&self, cx: i64, cy: i64) -> bool {
        cx >= 0 && cy >= 0 && (cx as usize) < self.width && (cy as usize) < self.height
    }

    /// The cell at `(cx, cy)`; out of bounds reads as unknown.
    pub fn get(&self, cx: i64, cy: i64) -> Cell {
        if self.in_bounds(cx, cy) {
            self.cells[cy as usize * self.width + cx as usize]
        } else {
            Cell::Unknown
        }
    }

    /// Sets the cell at `(cx, cy)`; out-of-bounds writes are ignored.
    pub fn set(&mut self, cx: i64, cy: i64, c: Cell) {
        if self.in_bounds(cx, cy) {
            let w = self.width;
            self.cells[cy as usize * w + cx as usize] = c;
        }
    }

    /// Map-frame position of the centre of cell `(cx, cy)`.
    pub fn cell_center(&self, cx: i64, cy: i64) -> Point2 {
        let local = Point2::new(
            (cx as f64 + 0.5) * self.resolution,
            (cy as f64 + 0.5) * self.resolution,
        );
        self.origin.transform_point(local)
    }

    /// The cell containing map-frame point `p` (may be out of bounds).
    pub fn world_to_cell(&self, p: Point2) -> (i64, i64) {
        let local = self.origin.inverse().transform_point(p);
        (
            libm::floor(local.x / self.resolution) as i64,
            libm::floor(local.y / self.resolution) as i64,
        )
    }

    /// Cell coordinates as continuous values (cell centres at `.5`), for sub-cell geometry.
    pub fn world_to_grid(&self, p: Point2) -> Point2 {
        let local = self.origin.inverse().transform_point(p);
        Point2::new(local.x / self.resolution, local.y / self.resolution)
    }

    /// Map-frame point for continuous grid coordinates (inverse of [`Self::world_to_grid`]).
    pub fn grid_to_world(&self, g: Point2) -> Point2 {
        self.origin
            .transform_point(Point2::new(g.x * self.resolution, g.y * self.resolution))
    }

    /// How many cells of each kind: (free, occupied, unknown).
    pub fn counts(&self) -> (usize, usize, usize) {
        self.cells.iter().fold((0, 0, 0), |(f, o, u), c| match c {
            Cell::Free => (f + 1, o, u),
            Cell::Occupied => (f, o + 1, u),
            Cell::Unknown => (f, o, u + 1),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_cell_round_trip_with_yaw() {
        let g = OccupancyGrid::new(10, 5, 0.1, Pose2::new(1.0, 2.0, 0.3), Cell::Free);
        for (cx, cy) in [(0, 0), (9, 4), (3, 2)] {
            let p = g.cell_center(cx, cy);
            assert_eq!(g.world_to_cell(p), (cx, cy));
        }
        assert_eq!(g.get(-1, 0), Cell::Unknown);
        assert_eq!(g.get(10, 0), Cell::Unknown);
    }

    #[test]
    fn from_cells_checks_length() {
        assert!(
            OccupancyGrid::from_cells(2, 2, 0.1, Pose2::default(), vec![Cell::Free; 3]).is_none()
        );
        let g = OccupancyGrid::from_cells(
            2,
            1,
            0.1,
            Pose2::default(),
            vec![Cell::Free, Cell::Occupied],
        )
        .expect("sized");
        assert_eq!(g.get(1, 0), Cell::Occupied);
        assert_eq!(g.counts(), (1, 1, 0));
    }
}
