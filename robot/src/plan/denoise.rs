//! SLAM speckle removal for navigation: isolated specks of occupied or unknown cells in free
//! space are mapping noise, not obstacles, and treating them as obstacles chops shelf-side
//! segments into pieces and bends travel paths around nothing. Anything larger stays, so real
//! clutter and pillars remain obstacles; the reactive controller deals with what is left.
//!
//! Shelf extraction reads the map as loaded: a dashed SLAM outline is made of such specks.

use image::{GrayImage, Luma};
use imageproc::region_labelling::{connected_components, Connectivity};
use shared::map::{Cell, OccupancyGrid};

/// The grid with every 8-connected blob of non-free cells smaller than `max_area_m2` and not
/// touching the map border turned free.
pub fn remove_speckle(grid: &OccupancyGrid, max_area_m2: f64) -> OccupancyGrid {
    let (w, h) = (grid.width(), grid.height());
    let mut mask = GrayImage::new(w as u32, h as u32);
    for (i, c) in grid.cells().iter().enumerate() {
        if *c != Cell::Free {
            mask.put_pixel((i % w) as u32, (i / w) as u32, Luma([255]));
        }
    }
    let labels = connected_components(&mask, Connectivity::Eight, Luma([0]));
    let n_labels = labels.pixels().map(|p| p.0[0]).max().unwrap_or(0) as usize;
    let mut size = vec![0usize; n_labels + 1];
    let mut on_border = vec![false; n_labels + 1];
    for (x, y, p) in labels.enumerate_pixels() {
        let l = p.0[0] as usize;
        if l != 0 {
            size[l] += 1;
            if x == 0 || y == 0 || x as usize == w - 1 || y as usize == h - 1 {
                on_border[l] = true;
            }
        }
    }
    let max_cells = max_area_m2 / (grid.resolution() * grid.resolution());
    let mut out = grid.clone();
    for (x, y, p) in labels.enumerate_pixels() {
        let l = p.0[0] as usize;
        if l != 0 && !on_border[l] && (size[l] as f64) < max_cells {
            out.set(i64::from(x), i64::from(y), Cell::Free);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;

    #[test]
    fn specks_go_obstacles_stay() {
        let mut g = OccupancyGrid::new(100, 100, 0.05, Pose2::default(), Cell::Free);
        g.set(10, 10, Cell::Unknown);
        g.set(30, 30, Cell::Occupied);
        g.set(31, 31, Cell::Occupied); // diagonal neighbour: one 2-cell blob
        for x in 50..56 {
            for y in 50..56 {
                g.set(x, y, Cell::Occupied); // a 0.3 m pillar
            }
        }
        g.set(0, 70, Cell::Unknown); // touches the border: outside, not noise
        let clean = remove_speckle(&g, 0.02);
        assert_eq!(clean.get(10, 10), Cell::Free);
        assert_eq!(clean.get(30, 30), Cell::Free);
        assert_eq!(clean.get(31, 31), Cell::Free);
        assert_eq!(clean.get(52, 52), Cell::Occupied);
        assert_eq!(clean.get(0, 70), Cell::Unknown);
        assert_eq!(clean.counts().1, 36);
    }
}
