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
const DIRS: [(i64, i64); 16] = [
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

/// Node not in any component (no such node).
pub(super) const NO_COMPONENT: u32 = u32::MAX;

/// Offset marking a coarse cell without a node.
const NO_NODE: (u8, u8) = (u8::MAX, u8::MAX);

/// Largest coarse cell side in map cells, so in-cell offsets fit a byte next to [`NO_NODE`].
const MAX_CELLS_PER_NODE: usize = 128;

/// Nodes are indexed by coarse cell, with a few bytes each (move masks, offset of the node in its
/// cell) and move lengths from tables: a flat list of moves was several times larger and slower.
#[derive(Debug, Clone)]
pub(super) struct Lattice {
    /// Map cells per coarse cell side.
    k: i64,
    width: usize,
    height: usize,
    /// Map cell the node sits on, as an offset inside its coarse cell; [`NO_NODE`] where the
    /// robot fits nowhere in the cell.
    offset: Vec<(u8, u8)>,
    /// Bit `d` set when the move in `DIRS[d]` is clear; bit `16 + d` as well when both ends sit
    /// at the usual place in their cells, so the move has the plain length `plain[d]`.
    mask: Vec<u32>,
    plain: [u32; 16],
    /// Where a node sits in its cell when the whole cell is free.
    usual: (u8, u8),
    /// Connected component of each node.
    component: Vec<u32>,
    /// Index step and map-cell step of each direction.
    step: [isize; 16],
    reach: [(i32, i32); 16],
    /// Move lengths in units by map-cell offset `(|dx|, |dy|)`, row `|dx|`, `span` wide: a move
    /// spans less than three coarse cells, so `span = 3k` covers them all.
    span: usize,
    lengths: Vec<u32>,
}

impl Lattice {
    /// `k` is clamped to `1..=MAX_CELLS_PER_NODE`.
    pub(super) fn new(fits: &FitMask, k: usize) -> Self {
        let k = k.clamp(1, MAX_CELLS_PER_NODE) as i64;
        let (fw, fh) = (fits.width() as i64, fits.height() as i64);
        let width = ((fw + k - 1) / k) as usize;
        let height = ((fh + k - 1) / k) as usize;
        let mut offset = Vec::with_capacity(width * height);
        for y in 0..height as i64 {
            for x in 0..width as i64 {
                offset.push(place_node(fits, k, x, y).unwrap_or(NO_NODE));
            }
        }
        let span = 3 * k as usize;
        let usual = nearest_to_centre(k, |_, _| true).unwrap_or(NO_NODE);
        let mut lattice = Self {
            k,
            width,
            height,
            offset,
            mask: vec![0; width * height],
            plain: DIRS.map(|(dx, dy)| units(((dx * k) as f64).hypot((dy * k) as f64))),
            usual,
            component: vec![NO_COMPONENT; width * height],
            step: DIRS.map(|(dx, dy)| dy as isize * width as isize + dx as isize),
            reach: DIRS.map(|(dx, dy)| ((dx * k) as i32, (dy * k) as i32)),
            span,
            lengths: (0..span * span)
                .map(|i| units(((i / span) as f64).hypot((i % span) as f64)))
                .collect(),
        };
        lattice.connect(fits);
        lattice.label_components();
        lattice
    }

    /// Number of node slots (coarse cells); node indices are below it.
    pub(super) fn len(&self) -> usize {
        self.offset.len()
    }
    pub(super) fn cells_per_node(&self) -> i64 {
        self.k
    }
    /// Longest possible move in units.
    pub(super) fn longest_move(&self) -> u32 {
        self.lengths.last().copied().unwrap_or(0)
    }

    /// Grid coordinates (map cell units) of node `n`.
    pub(super) fn position(&self, n: usize) -> Option<Point2> {
        let (ox, oy) = self.offset.get(n).copied().filter(|&o| o != NO_NODE)?;
        let (x, y) = ((n % self.width) as i64, (n / self.width) as i64);
        Some(Point2::new(
            (x * self.k) as f64 + f64::from(ox) + 0.5,
            (y * self.k) as f64 + f64::from(oy) + 0.5,
        ))
    }

    pub(super) fn component(&self, n: usize) -> u32 {
        self.component.get(n).copied().unwrap_or(NO_COMPONENT)
    }

    /// Coarse cell containing grid point `g`.
    pub(super) fn coarse_of(&self, g: Point2) -> (i64, i64) {
        let k = self.k as f64;
        ((g.x / k).floor() as i64, (g.y / k).floor() as i64)
    }

    /// The node in coarse cell `(x, y)`, if there is one.
    pub(super) fn node_at(&self, x: i64, y: i64) -> Option<usize> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return None;
        }
        let n = y as usize * self.width + x as usize;
        (self.offset[n] != NO_NODE).then_some(n)
    }

    /// Calls `f(neighbour, length in units)` for each clear move out of node `n`. The hot loop
    /// of every search: most moves have the plain length and need no look-up of the neighbour.
    #[inline]
    pub(super) fn for_each_move(&self, n: usize, mut f: impl FnMut(usize, u32)) {
        let Some(&word) = self.mask.get(n) else {
            return;
        };
        let mut clear = word & 0xffff;
        let plain = word >> 16;
        while clear != 0 {
            let d = clear.trailing_zeros() as usize;
            clear &= clear - 1;
            let m = n.wrapping_add_signed(self.step[d]);
            if plain & (1 << d) != 0 {
                f(m, self.plain[d]);
            } else if let Some(w) = self.irregular_length(n, m, d) {
                f(m, w);
            }
        }
    }

    /// Length of the move `d` from `n` to `m` for nodes off their usual place.
    fn irregular_length(&self, n: usize, m: usize, d: usize) -> Option<u32> {
        let (ax, ay) = *self.offset.get(n)?;
        let (bx, by) = *self.offset.get(m)?;
        let (rx, ry) = self.reach[d];
        let ex = (rx + i32::from(bx) - i32::from(ax)).unsigned_abs() as usize;
        let ey = (ry + i32::from(by) - i32::from(ay)).unsigned_abs() as usize;
        self.lengths.get(ex * self.span + ey).copied()
    }

    /// Checks every move on the full-resolution map, each undirected move once.
    fn connect(&mut self, fits: &FitMask) {
        for y in 0..self.height as i64 {
            for x in 0..self.width as i64 {
                let Some(a) = self.node_at(x, y) else {
                    continue;
                };
                let Some(pa) = self.position(a) else { continue };
                for (d, &(dx, dy)) in DIRS.iter().enumerate().take(8) {
                    let Some(b) = self.node_at(x + dx, y + dy) else {
                        continue;
                    };
                    let Some(pb) = self.position(b) else { continue };
                    if fits.segment_clear(pa, pb) {
                        let back = (d + 8) % 16;
                        let plain = self.offset[a] == self.usual && self.offset[b] == self.usual;
                        let extra = if plain { 1 << 16 } else { 0 };
                        self.mask[a] |= (1 << d) | (extra << d);
                        self.mask[b] |= (1 << back) | (extra << back);
                    }
                }
            }
        }
    }

    fn label_components(&mut self) {
        let mut next = 0;
        let mut queue = VecDeque::new();
        for start in 0..self.len() {
            if self.offset[start] == NO_NODE || self.component[start] != NO_COMPONENT {
                continue;
            }
            self.component[start] = next;
            queue.push_back(start);
            while let Some(n) = queue.pop_front() {
                let mut neighbours = Vec::with_capacity(16);
                self.for_each_move(n, |m, _| neighbours.push(m));
                for m in neighbours {
                    if self.component[m] == NO_COMPONENT {
                        self.component[m] = next;
                        queue.push_back(m);
                    }
                }
            }
            next += 1;
        }
    }
}

/// The fitting map cell of coarse cell `(x, y)` nearest its centre, as an offset in the cell.
fn place_node(fits: &FitMask, k: i64, x: i64, y: i64) -> Option<(u8, u8)> {
    nearest_to_centre(k, |ox, oy| fits.fits(x * k + ox, y * k + oy))
}

/// The cell offset in a `k × k` block nearest its centre among those `fits` accepts (first in
/// scan order on ties, so open floor gets a regular lattice).
fn nearest_to_centre(k: i64, fits: impl Fn(i64, i64) -> bool) -> Option<(u8, u8)> {
    let mut best: Option<(i64, (u8, u8))> = None;
    for oy in 0..k {
        for ox in 0..k {
            if !fits(ox, oy) {
                continue;
            }
            // Doubled offsets from the centre keep this in integers.
            let (dx, dy) = (2 * ox + 1 - k, 2 * oy + 1 - k);
            let d2 = dx * dx + dy * dy;
            if best.is_none_or(|(b, _)| d2 < b) {
                best = Some((d2, (ox as u8, oy as u8)));
            }
        }
    }
    best.map(|(_, o)| o)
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
        // Rows 0 and 9 are within r of the map border.
        let column: Vec<usize> = (1..9).filter_map(|y| l.node_at(3, y)).collect();
        assert_eq!(column.len(), 8);
        for &n in &column {
            assert_eq!(l.position(n).map(|p| p.x), Some(12.5));
        }
        let first = l.component(column[0]);
        assert_ne!(first, NO_COMPONENT);
        assert!(column.iter().all(|&i| l.component(i) == first));
        assert!(l.node_at(2, 3).is_none() && l.node_at(4, 3).is_none());
    }
}
