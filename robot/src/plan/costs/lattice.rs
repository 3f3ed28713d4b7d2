//! The working grid the searches run on: one node a coarse cell, 16-connected.
//!
//! A coarse cell is a node when any map cell inside it lets the robot fit; the node sits on the
//! fitting map cell nearest the coarse cell's centre. So an aisle just wider than the robot
//! stays open even when it misses every coarse centre, and in open floor the nodes form a
//! regular lattice. An edge exists only when the straight move between the two nodes is clear
//! on the full-resolution map, so every graph path is a drivable polyline.

use super::sight::FitMask;
use shared::geometry::Point2;
use std::collections::VecDeque;

/// Coarse-cell steps of the 16-connected neighbourhood, ordered by angle so that the opposite of
/// direction `d` is `(d + 8) % 16`.
pub(super) const DIRS: [(i64, i64); 16] = [
    (1, 0),
    (2, 1),
    (1, 1),
    (1, 2),
    (0, 1),
    (-1, 2),
    (-1, 1),
    (-2, 1),
    (-1, 0),
    (-2, -1),
    (-1, -1),
    (-1, -2),
    (0, -1),
    (1, -2),
    (1, -1),
    (2, -1),
];

/// Integer length units per map cell. Lengths are rounded up to these, so a graph length is
/// never below the polyline it stands for, and all searches agree to the unit.
pub(super) const UNITS_PER_CELL: f64 = 4096.0;

/// Length of a straight move in [`UNITS_PER_CELL`], rounded up.
pub(super) fn units(length_cells: f64) -> u32 {
    let u = (length_cells * UNITS_PER_CELL).ceil();
    if u >= f64::from(u32::MAX) {
        u32::MAX
    } else {
        u as u32
    }
}

/// Node not in any component (no node in that coarse cell).
pub(super) const NO_COMPONENT: u32 = u32::MAX;

#[derive(Debug, Clone)]
pub(super) struct Lattice {
    /// Map cells per coarse cell side.
    k: i64,
    width: usize,
    height: usize,
    /// Map cell the node sits on, per coarse cell; `None` where the robot fits nowhere.
    node: Vec<Option<(i32, i32)>>,
    /// Bit `d` set when the move in `DIRS[d]` is clear.
    edges: Vec<u16>,
    /// Connected component of each node.
    component: Vec<u32>,
}

impl Lattice {
    pub(super) fn new(fits: &FitMask, k: usize) -> Self {
        let k = k.max(1) as i64;
        let (fw, fh) = (fits.width() as i64, fits.height() as i64);
        let width = ((fw + k - 1) / k) as usize;
        let height = ((fh + k - 1) / k) as usize;
        let mut node = Vec::with_capacity(width * height);
        for y in 0..height as i64 {
            for x in 0..width as i64 {
                node.push(place_node(fits, k, x, y));
            }
        }
        let mut lattice = Self {
            k,
            width,
            height,
            node,
            edges: vec![0; width * height],
            component: vec![NO_COMPONENT; width * height],
        };
        lattice.connect(fits);
        lattice.label_components();
        lattice
    }

    pub(super) fn len(&self) -> usize {
        self.node.len()
    }
    pub(super) fn cells_per_node(&self) -> i64 {
        self.k
    }

    /// Grid coordinates (map cell units) of node `i`, or `None` when there is no node.
    pub(super) fn position(&self, i: usize) -> Option<Point2> {
        self.node
            .get(i)
            .copied()
            .flatten()
            .map(|(x, y)| Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
    }

    pub(super) fn component(&self, i: usize) -> u32 {
        self.component.get(i).copied().unwrap_or(NO_COMPONENT)
    }

    /// Coarse cell containing grid point `g`.
    pub(super) fn coarse_of(&self, g: Point2) -> (i64, i64) {
        let k = self.k as f64;
        ((g.x / k).floor() as i64, (g.y / k).floor() as i64)
    }

    /// Index of coarse cell `(x, y)` when it is inside the lattice.
    pub(super) fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    /// The clear moves out of node `i`: neighbour index and length in units.
    pub(super) fn moves(&self, i: usize) -> impl Iterator<Item = (usize, u32)> + '_ {
        let mask = self.edges.get(i).copied().unwrap_or(0);
        let from = self.node.get(i).copied().flatten();
        let (x, y) = (
            (i % self.width.max(1)) as i64,
            (i / self.width.max(1)) as i64,
        );
        DIRS.iter().enumerate().filter_map(move |(d, &(dx, dy))| {
            if mask & (1 << d) == 0 {
                return None;
            }
            let j = self.index(x + dx, y + dy)?;
            let (ax, ay) = from?;
            let (bx, by) = self.node[j]?;
            let (ex, ey) = (f64::from(bx - ax), f64::from(by - ay));
            Some((j, units(ex.hypot(ey))))
        })
    }

    fn connect(&mut self, fits: &FitMask) {
        for y in 0..self.height as i64 {
            for x in 0..self.width as i64 {
                let Some(i) = self.index(x, y) else { continue };
                let Some(a) = self.position(i) else { continue };
                // Each undirected edge once, from the half of the directions pointing "forward".
                for (d, &(dx, dy)) in DIRS.iter().enumerate().take(8) {
                    let Some(j) = self.index(x + dx, y + dy) else {
                        continue;
                    };
                    let Some(b) = self.position(j) else { continue };
                    if fits.segment_clear(a, b) {
                        self.edges[i] |= 1 << d;
                        self.edges[j] |= 1 << ((d + 8) % 16);
                    }
                }
            }
        }
    }

    fn label_components(&mut self) {
        let mut next = 0;
        let mut queue = VecDeque::new();
        for start in 0..self.len() {
            if self.node[start].is_none() || self.component[start] != NO_COMPONENT {
                continue;
            }
            self.component[start] = next;
            queue.push_back(start);
            while let Some(i) = queue.pop_front() {
                let neighbours: Vec<usize> = self.moves(i).map(|(j, _)| j).collect();
                for j in neighbours {
                    if self.component[j] == NO_COMPONENT {
                        self.component[j] = next;
                        queue.push_back(j);
                    }
                }
            }
            next += 1;
        }
    }
}

/// The fitting map cell of coarse cell `(x, y)` nearest its centre (first in scan order on ties,
/// so open floor gets a regular lattice).
fn place_node(fits: &FitMask, k: i64, x: i64, y: i64) -> Option<(i32, i32)> {
    let mut best: Option<(i64, (i32, i32))> = None;
    for fy in y * k..(y + 1) * k {
        for fx in x * k..(x + 1) * k {
            if !fits.fits(fx, fy) {
                continue;
            }
            // Doubled offsets from the coarse centre keep this in integers.
            let ox = 2 * fx + 1 - (2 * x + 1) * k;
            let oy = 2 * fy + 1 - (2 * y + 1) * k;
            let d2 = ox * ox + oy * oy;
            if best.is_none_or(|(b, _)| d2 < b) {
                best = Some((d2, (fx as i32, fy as i32)));
            }
        }
    }
    best.map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::clearance::Clearance;
    use shared::geometry::Pose2;
    use shared::map::{Cell, OccupancyGrid};

    #[test]
    fn opposite_directions_pair_up() {
        for (d, &(dx, dy)) in DIRS.iter().enumerate() {
            assert_eq!(DIRS[(d + 8) % 16], (-dx, -dy));
        }
    }

    #[test]
    fn narrow_aisle_off_the_coarse_centres_stays_open() {
        // 0.05 m map cells, coarse cells of 4. Walls leave map columns 8–16 free; with r = 0.2 the
        // robot fits only in column 12 (clearance 4.5 cells), which is not the cell nearest the
        // centre (14.0) of its coarse column 3 (map columns 12–15).
        let mut g = OccupancyGrid::new(24, 40, 0.05, Pose2::default(), Cell::Free);
        for cy in 0..40 {
            for cx in (0..8).chain(17..24) {
                g.set(cx, cy, Cell::Occupied);
            }
        }
        let fits = FitMask::new(&Clearance::new(&g), 0.2);
        assert!(fits.fits(12, 20) && !fits.fits(13, 20) && !fits.fits(11, 20));
        let l = Lattice::new(&fits, 4);
        let column: Vec<usize> = (0..10).filter_map(|y| l.index(3, y)).collect();
        for &i in &column[1..9] {
            let p = l.position(i).expect("node in the aisle");
            assert_eq!(p.x, 12.5);
        }
        let first = l.component(column[1]);
        assert_ne!(first, NO_COMPONENT);
        assert!(column[1..9].iter().all(|&i| l.component(i) == first));
        assert!(l.index(2, 3).and_then(|i| l.position(i)).is_none());
    }
}
