//! Clearance field: how far each cell is from the nearest cell the robot must not touch.
//!
//! Unknown cells count as obstacles: the planner never sends the robot through space the map has
//! not seen. Both segment trimming and travel costs test the robot's footprint against this one
//! field, so they agree on what is traversable.

use image::{GrayImage, Luma};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};

/// Distance in metres from each cell to the nearest non-free cell's edge.
#[derive(Debug, Clone)]
pub struct Clearance {
    width: usize,
    height: usize,
    resolution: f64,
    /// Row-major, bottom row first (the grid's order).
    dist: Vec<f32>,
}

impl Clearance {
    /// Exact Euclidean distance transform of the grid's non-free cells. Outside the map counts
    /// as an obstacle too (the robot's body must stay on the map), so the transform runs on the
    /// grid padded by one obstacle cell on every side.
    pub fn new(grid: &OccupancyGrid) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let mut obstacles = GrayImage::from_pixel(w as u32 + 2, h as u32 + 2, Luma([255]));
        for (i, c) in grid.cells().iter().enumerate() {
            if *c == Cell::Free {
                obstacles.put_pixel((i % w) as u32 + 1, (i / w) as u32 + 1, Luma([0]));
            }
        }
        let sq = imageproc::distance_transform::euclidean_squared_distance_transform(&obstacles);
        let res = grid.resolution();
        let mut dist = Vec::with_capacity(w * h);
        for cy in 0..h as u32 {
            for cx in 0..w as u32 {
                let d = sq.get_pixel(cx + 1, cy + 1).0[0].sqrt();
                // Centre-to-centre distance less half a cell: distance to the obstacle's edge.
                dist.push(if d == 0.0 {
                    0.0
                } else {
                    ((d - 0.5) * res) as f32
                });
            }
        }
        Self {
            width: w,
            height: h,
            resolution: res,
            dist,
        }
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

    /// Clearance of cell `(cx, cy)`; zero outside the map.
    pub fn at_cell(&self, cx: i64, cy: i64) -> f64 {
        if cx < 0 || cy < 0 || cx as usize >= self.width || cy as usize >= self.height {
            return 0.0;
        }
        f64::from(self.dist[cy as usize * self.width + cx as usize])
    }

    /// Clearance at map point `p` (of the cell containing it).
    pub fn at(&self, grid: &OccupancyGrid, p: Point2) -> f64 {
        let (cx, cy) = grid.world_to_cell(p);
        self.at_cell(cx, cy)
    }

    /// Whether a disc of `radius` centred in cell `(cx, cy)` touches no obstacle.
    pub fn cell_fits(&self, cx: i64, cy: i64, radius: f64) -> bool {
        self.at_cell(cx, cy) >= radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;

    #[test]
    fn distance_to_a_wall() {
        let mut g = OccupancyGrid::new(40, 40, 0.05, Pose2::default(), Cell::Free);
        for cy in 0..40 {
            g.set(0, cy, Cell::Occupied);
        }
        let c = Clearance::new(&g);
        assert_eq!(c.at_cell(0, 20), 0.0);
        // Cell 10's centre is 10 cells from cell 0's centre, 9.5 cells from its edge.
        assert!((c.at_cell(10, 20) - 9.5 * 0.05).abs() < 1e-6);
        assert!(c.cell_fits(10, 20, 0.25) && !c.cell_fits(4, 20, 0.25));
        assert_eq!(c.at_cell(-1, 20), 0.0);
    }

    #[test]
    fn the_map_edge_is_an_obstacle() {
        let g = OccupancyGrid::new(20, 20, 0.1, Pose2::default(), Cell::Free);
        let c = Clearance::new(&g);
        // Cell 0's centre is one cell from the padding's centre: half a cell from the edge.
        assert!((c.at_cell(0, 10) - 0.05).abs() < 1e-6);
        assert!((c.at_cell(10, 10) - 0.95).abs() < 1e-6);
    }

    #[test]
    fn unknown_is_an_obstacle() {
        let mut g = OccupancyGrid::new(20, 20, 0.1, Pose2::default(), Cell::Free);
        g.set(10, 10, Cell::Unknown);
        let c = Clearance::new(&g);
        assert_eq!(c.at_cell(10, 10), 0.0);
        assert!((c.at_cell(13, 10) - 0.25).abs() < 1e-6);
    }
}
