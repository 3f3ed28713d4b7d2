//! Binary masks of the grid with an empty margin, so that morphology sees the map's outside as
//! background instead of clamping at the image edge (which would thicken walls on the border).

use image::{GrayImage, ImageBuffer, Luma};
use imageproc::distance_transform::{euclidean_squared_distance_transform, Norm};
use imageproc::morphology;
use imageproc::region_labelling::{connected_components, Connectivity};
use shared::map::{Cell, OccupancyGrid};

pub(super) const ON: u8 = 255;

/// An enclosed region this little of which is free was never seen from inside: the interior of
/// an outlined shelf (the free cells are the sensor's blur just inside the outline).
const UNSEEN_FREE_SHARE: f64 = 0.1;

/// An enclosed region is an outline's inside only if at least this much of the band of 1.5
/// cells round it is occupied: half of what a solid outline one cell thick fills.
const RIM_OCCUPIED_SHARE: f64 = 1.0 / 3.0;

/// An unknown region whose boundary is at least this much occupied is an outlined interior.
const POCKET_OUTLINE_SHARE: f64 = 0.6;

/// Maps between grid cells and the pixels of a mask padded by `pad` on every side.
#[derive(Clone, Copy, Debug)]
pub(super) struct Frame {
    pub pad: u32,
    pub width: u32,
    pub height: u32,
}

impl Frame {
    pub fn new(grid: &OccupancyGrid, pad: u32) -> Option<Self> {
        let w = u32::try_from(grid.width()).ok()?;
        let h = u32::try_from(grid.height()).ok()?;
        Some(Self {
            pad,
            width: w.checked_add(pad.checked_mul(2)?)?,
            height: h.checked_add(pad.checked_mul(2)?)?,
        })
    }

    /// The cell under pixel `(x, y)`.
    pub fn cell(&self, x: u32, y: u32) -> (i64, i64) {
        (
            i64::from(x) - i64::from(self.pad),
            i64::from(y) - i64::from(self.pad),
        )
    }

    pub fn blank(&self) -> GrayImage {
        GrayImage::new(self.width, self.height)
    }

    /// The pixel holding cell `(cx, cy)`, if the mask has one.
    pub fn pixel(&self, cx: i64, cy: i64) -> Option<(u32, u32)> {
        let x = u32::try_from(cx + i64::from(self.pad)).ok()?;
        let y = u32::try_from(cy + i64::from(self.pad)).ok()?;
        (x < self.width && y < self.height).then_some((x, y))
    }
}

/// Whether pixel `(cx, cy)` (in cell coordinates) is set; everything off the mask is unset.
pub(super) fn is_on(mask: &GrayImage, frame: &Frame, cx: i64, cy: i64) -> bool {
    frame
        .pixel(cx, cy)
        .is_some_and(|(x, y)| mask.get_pixel(x, y).0[0] != 0)
}

/// Occupied cells (unknown is not: an unknown region only becomes solid when occupied cells
/// enclose it, see [`enclosed`]).
pub(super) fn occupied(grid: &OccupancyGrid, frame: &Frame) -> GrayImage {
    let mut img = frame.blank();
    let w = grid.width();
    for (i, c) in grid.cells().iter().enumerate() {
        if *c == Cell::Occupied {
            let (cx, cy) = ((i % w) as u32, (i / w) as u32);
            img.put_pixel(cx + frame.pad, cy + frame.pad, Luma([ON]));
        }
    }
    img
}

/// Squared distance of every pixel to the nearest set pixel of `img`, in cells (infinite when
/// nothing is set); the basis of every dilation and erosion here, shared where it can be.
pub(super) type Dist2 = ImageBuffer<Luma<f64>, Vec<f64>>;

pub(super) fn dist2(img: &GrayImage) -> Dist2 {
    euclidean_squared_distance_transform(img)
}

/// Pixels within `radius` of a set pixel (a dilation with a disk, as imageproc's `dilate`).
pub(super) fn within(d2: &Dist2, radius: u8) -> GrayImage {
    let r2 = f64::from(radius).powi(2);
    map_raw(d2, |d| if d <= r2 { ON } else { 0 })
}

/// A mask computed pixel by pixel from another image of the same size.
fn map_raw<P: image::Primitive>(
    img: &ImageBuffer<Luma<P>, Vec<P>>,
    f: impl Fn(P) -> u8,
) -> GrayImage {
    let raw = img.as_raw().iter().map(|&v| f(v)).collect();
    GrayImage::from_raw(img.width(), img.height(), raw)
        .unwrap_or_else(|| GrayImage::new(img.width(), img.height()))
}

/// Set where `img` is unset and the other way round.
fn invert(img: &GrayImage) -> GrayImage {
    map_raw(img, |v| if v == 0 { ON } else { 0 })
}

/// Pixels farther than `radius` from every unset pixel (an erosion with a disk).
pub(super) fn erode(img: &GrayImage, radius: u8) -> GrayImage {
    let r2 = f64::from(radius).powi(2);
    map_raw(&dist2(&invert(img)), |d| if d > r2 { ON } else { 0 })
}

/// Morphological closing with a disk of `radius`, given the distances to the set pixels.
pub(super) fn close(d2: &Dist2, radius: u8) -> GrayImage {
    erode(&within(d2, radius), radius)
}

pub(super) fn open(img: &GrayImage, radius: u8) -> GrayImage {
    if radius == 0 {
        img.clone()
    } else {
        morphology::open(img, Norm::L2, radius)
    }
}

/// The background regions of `barrier` that are shelf interiors rather than aisles, rooms or the
/// map's outside: enclosed (not reaching the mask's edge) and either never seen free by the
/// sensor (mostly unknown cells bounded by occupied ones) or too narrow to be a room.
///
/// `barrier` is the occupied cells grown by `grown` cells, which seals gaps in outlines (a
/// closing would not seal a dashed line: a disk fits into each gap from the side); the regions
/// found are grown back by as much. `occ_d2` are the squared distances to the occupied cells,
/// from which the regions' widths are measured; `wall_cells` the greatest wall thickness.
pub(super) fn enclosed(
    barrier: &GrayImage,
    grown: u8,
    occ_d2: &Dist2,
    grid: &OccupancyGrid,
    frame: &Frame,
    max_width_cells: f64,
    wall_cells: f64,
) -> GrayImage {
    let labels = connected_components(&invert(barrier), Connectivity::Four, Luma([0u8]));
    #[derive(Clone, Copy)]
    struct Stats {
        at_edge: bool,
        area: u32,
        free: u32,
        max_dist2: f64,
        lo: (u32, u32),
        hi: (u32, u32),
    }
    let empty = Stats {
        at_edge: false,
        area: 0,
        free: 0,
        max_dist2: 0.0,
        lo: (u32::MAX, u32::MAX),
        hi: (0, 0),
    };
    let n = labels.as_raw().iter().copied().max().unwrap_or(0) as usize;
    let mut stats = vec![empty; n + 1];
    let (w, h) = labels.dimensions();
    let cells = grid.cells();
    let (gw, gh) = (grid.width(), grid.height());
    let pad = frame.pad as usize;
    let (lab, d2) = (labels.as_raw(), occ_d2.as_raw());
    for (i, (&l, &d)) in lab.iter().zip(d2).enumerate() {
        if l == 0 {
            continue;
        }
        let s = &mut stats[l as usize];
        let (x, y) = ((i % w as usize) as u32, (i / w as usize) as u32);
        s.area += 1;
        if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
            s.at_edge = true;
        }
        let (cx, cy) = (
            (x as usize).wrapping_sub(pad),
            (y as usize).wrapping_sub(pad),
        );
        if cx < gw && cy < gh && cells[cy * gw + cx] == Cell::Free {
            s.free += 1;
        }
        s.max_dist2 = s.max_dist2.max(d);
        s.lo = (s.lo.0.min(x), s.lo.1.min(y));
        s.hi = (s.hi.0.max(x), s.hi.1.max(y));
    }
    let mut out = GrayImage::new(w, h);
    let shell = f64::from(grown) + wall_cells;
    for (l, s) in stats.iter().enumerate().skip(1) {
        let unseen = f64::from(s.free) <= UNSEEN_FREE_SHARE * f64::from(s.area);
        // The widest disc inside the region, edge to edge, before the barrier grew.
        let width = 2.0 * s.max_dist2.sqrt() - 1.0;
        if s.at_edge || !(unseen || width <= max_width_cells) {
            continue;
        }
        // Work within the region's window, which is all the growing and the shell reach, so
        // the cost follows the shelves' size rather than the map's.
        let m = shell.ceil() as u32 + 1;
        let (x0, y0) = (s.lo.0.saturating_sub(m), s.lo.1.saturating_sub(m));
        let (x1, y1) = ((s.hi.0 + m).min(w - 1), (s.hi.1 + m).min(h - 1));
        let local = GrayImage::from_fn(x1 - x0 + 1, y1 - y0 + 1, |x, y| {
            Luma([if labels.get_pixel(x + x0, y + y0).0[0] as usize == l {
                ON
            } else {
                0
            }])
        });
        let d2 = dist2(&local);
        // The region's rim (where the barrier began before it grew) must be mostly occupied:
        // an outline with gaps, not a ring of speckle that the growing happened to close.
        let (rim_lo, rim_hi) = (f64::from(grown).powi(2), (f64::from(grown) + 1.5).powi(2));
        let (mut rim, mut occupied) = (0u32, 0u32);
        for (x, y, d) in d2.enumerate_pixels() {
            if d.0[0] > rim_lo && d.0[0] <= rim_hi {
                rim += 1;
                let (cx, cy) = frame.cell(x + x0, y + y0);
                occupied += u32::from(grid.get(cx, cy) == Cell::Occupied);
            }
        }
        if f64::from(occupied) < RIM_OCCUPIED_SHARE * f64::from(rim) {
            continue;
        }
        if !unseen {
            // A free region is an outline's inside only if free space lies just beyond its
            // boundary, one wall's thickness out; a pocket between solid blocks is not.
            let (lo, hi) = ((shell - 1.0).max(0.0).powi(2), shell.powi(2));
            let (mut ring, mut free) = (0u32, 0u32);
            for (x, y, d) in d2.enumerate_pixels() {
                if d.0[0] > lo && d.0[0] <= hi {
                    ring += 1;
                    let (cx, cy) = frame.cell(x + x0, y + y0);
                    free += u32::from(grid.get(cx, cy) == Cell::Free);
                }
            }
            if f64::from(free) < 0.5 * f64::from(ring) {
                continue;
            }
        }
        for (x, y, p) in within(&d2, grown).enumerate_pixels() {
            if p.0[0] != 0 {
                out.put_pixel(x + x0, y + y0, Luma([ON]));
            }
        }
    }
    out
}

/// Unknown regions mostly bounded by occupied cells: interiors of outlined shelves whose outline
/// has gaps too wide to seal (the gaps face free space, the rest of the boundary is outline).
/// Unexplored space is bounded by free cells instead, the map's outside reaches its edge.
pub(super) fn unseen_pockets(grid: &OccupancyGrid, frame: &Frame) -> GrayImage {
    let mut unknown = frame.blank();
    let (gw, gh) = (grid.width(), grid.height());
    let cells = grid.cells();
    for (i, c) in cells.iter().enumerate() {
        if *c == Cell::Unknown {
            let (cx, cy) = ((i % gw) as u32, (i / gw) as u32);
            unknown.put_pixel(cx + frame.pad, cy + frame.pad, Luma([ON]));
        }
    }
    let labels = connected_components(&unknown, Connectivity::Four, Luma([0u8]));
    let n = labels.as_raw().iter().copied().max().unwrap_or(0) as usize;
    // Per region: reaches the map's edge, boundary cells occupied, boundary cells free.
    let mut stats = vec![(false, 0u32, 0u32); n + 1];
    let (pad, w) = (frame.pad as usize, frame.width as usize);
    let lab = labels.as_raw();
    for (i, c) in cells.iter().enumerate() {
        if *c != Cell::Unknown {
            continue;
        }
        let (cx, cy) = (i % gw, i / gw);
        let l = lab[(cy + pad) * w + cx + pad] as usize;
        let s = &mut stats[l];
        if cx == 0 || cy == 0 || cx + 1 == gw || cy + 1 == gh {
            s.0 = true;
            continue;
        }
        for j in [i - 1, i + 1, i - gw, i + gw] {
            match cells[j] {
                Cell::Occupied => s.1 += 1,
                Cell::Free => s.2 += 1,
                Cell::Unknown => {}
            }
        }
    }
    let keep: Vec<bool> = stats
        .iter()
        .map(|&(edge, occ, free)| {
            !edge && f64::from(occ) >= POCKET_OUTLINE_SHARE * f64::from(occ + free)
        })
        .collect();
    map_raw(&labels, |l| if l != 0 && keep[l as usize] { ON } else { 0 })
}

/// Pixel-wise union.
pub(super) fn union(a: &GrayImage, b: &GrayImage) -> GrayImage {
    let raw = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(p, q)| p | q)
        .collect();
    GrayImage::from_raw(a.width(), a.height(), raw).unwrap_or_else(|| a.clone())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;

    fn ring(grid: &mut OccupancyGrid, x0: i64, y0: i64, x1: i64, y1: i64) {
        for x in x0..=x1 {
            grid.set(x, y0, Cell::Occupied);
            grid.set(x, y1, Cell::Occupied);
        }
        for y in y0..=y1 {
            grid.set(x0, y, Cell::Occupied);
            grid.set(x1, y, Cell::Occupied);
        }
    }

    #[test]
    fn fills_unknown_and_narrow_interiors_but_not_rooms() {
        let mut g = OccupancyGrid::new(120, 60, 0.05, Pose2::default(), Cell::Free);
        // A narrow free interior, a wide free room, and a wide unknown interior.
        ring(&mut g, 5, 5, 40, 15);
        ring(&mut g, 50, 5, 110, 55);
        ring(&mut g, 5, 25, 40, 55);
        for y in 26..55 {
            for x in 6..40 {
                g.set(x, y, Cell::Unknown);
            }
        }
        let f = Frame::new(&g, 4).expect("frame");
        let occ = occupied(&g, &f);
        let holes = enclosed(&occ, 0, &dist2(&occ), &g, &f, 20.0, 4.0);
        assert!(is_on(&holes, &f, 20, 10));
        assert!(is_on(&holes, &f, 20, 40));
        assert!(!is_on(&holes, &f, 80, 30));
        assert!(!is_on(&holes, &f, 45, 2), "outside is never a hole");
    }

    #[test]
    fn pockets_between_solid_blocks_stay_free() {
        let mut g = OccupancyGrid::new(80, 40, 0.05, Pose2::default(), Cell::Free);
        for y in 5..35 {
            for x in 5..75 {
                g.set(x, y, Cell::Occupied);
            }
        }
        for y in 15..25 {
            for x in 30..40 {
                g.set(x, y, Cell::Free);
            }
        }
        let f = Frame::new(&g, 4).expect("frame");
        let occ = occupied(&g, &f);
        let holes = enclosed(&occ, 0, &dist2(&occ), &g, &f, 20.0, 4.0);
        assert!(!is_on(&holes, &f, 35, 20));
    }

    #[test]
    fn dashed_outlines_still_enclose() {
        let mut g = OccupancyGrid::new(60, 40, 0.05, Pose2::default(), Cell::Free);
        ring(&mut g, 10, 10, 50, 30);
        // Gaps of 3 cells every 6 along the long sides.
        for x in (12..48).filter(|x| x % 6 < 3) {
            g.set(x, 10, Cell::Free);
            g.set(x, 30, Cell::Free);
        }
        let f = Frame::new(&g, 6).expect("frame");
        let occ = occupied(&g, &f);
        let d2 = dist2(&occ);
        assert!(!is_on(
            &enclosed(&occ, 0, &d2, &g, &f, 30.0, 4.0),
            &f,
            30,
            20
        ));
        // Closing does not seal the dashes either.
        assert!(!is_on(
            &enclosed(&close(&d2, 3), 0, &d2, &g, &f, 30.0, 4.0),
            &f,
            30,
            20
        ));
        let holes = enclosed(&within(&d2, 3), 3, &d2, &g, &f, 30.0, 4.0);
        assert!(is_on(&holes, &f, 30, 20) && is_on(&holes, &f, 12, 12));
        assert!(!is_on(&holes, &f, 30, 5) && !is_on(&holes, &f, 5, 20));
    }

    #[test]
    fn unknown_pockets_behind_wide_gaps() {
        let mut g = OccupancyGrid::new(80, 40, 0.05, Pose2::default(), Cell::Free);
        ring(&mut g, 5, 5, 40, 20);
        for y in 6..20 {
            for x in 6..40 {
                g.set(x, y, Cell::Unknown);
            }
        }
        // A gap of 10 cells in the long side, and an unexplored patch without outline.
        for x in 15..25 {
            g.set(x, 20, Cell::Free);
        }
        for y in 25..35 {
            for x in 50..70 {
                g.set(x, y, Cell::Unknown);
            }
        }
        let f = Frame::new(&g, 2).expect("frame");
        let p = unseen_pockets(&g, &f);
        assert!(is_on(&p, &f, 20, 12) && !is_on(&p, &f, 60, 30) && !is_on(&p, &f, 5, 5));
    }

    #[test]
    fn closing_matches_imageproc() {
        let mut img = GrayImage::new(30, 20);
        for (x, y) in [(5, 5), (8, 5), (20, 10), (22, 12), (3, 18), (28, 1)] {
            img.put_pixel(x, y, Luma([ON]));
        }
        assert_eq!(close(&dist2(&img), 3), morphology::close(&img, Norm::L2, 3));
    }

    #[test]
    fn opening_removes_walls_on_the_map_edge() {
        let mut g = OccupancyGrid::new(60, 60, 0.05, Pose2::default(), Cell::Free);
        for y in 0..60 {
            for x in 0..4 {
                g.set(x, y, Cell::Occupied);
            }
        }
        let f = Frame::new(&g, 4).expect("frame");
        let opened = open(&occupied(&g, &f), 3);
        assert!(opened.pixels().all(|p| p.0[0] == 0));
    }
}
