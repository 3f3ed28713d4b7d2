//! Drawing the floor plan into an occupancy grid: clean solid blocks, or with the flaws a lidar
//! SLAM map shows (shelves seen only as outlines, speckle, ragged walls).

use super::layout::{CellRect, Layout};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use shared::geometry::Pose2;
use shared::map::{Cell, OccupancyGrid};

fn fill(grid: &mut OccupancyGrid, r: &CellRect, c: Cell) {
    for y in r.y0..r.y1 {
        for x in r.x0..r.x1 {
            grid.set(x, y, c);
        }
    }
}

/// The clean map: unknown outside, occupied walls with the door gap, free floor, solid shelves
/// and pillars.
pub(crate) fn solid(l: &Layout, res: f64) -> OccupancyGrid {
    let mut g = OccupancyGrid::new(
        l.grid_width as usize,
        l.grid_height as usize,
        res,
        Pose2::default(),
        Cell::Unknown,
    );
    fill(&mut g, &l.building, Cell::Occupied);
    fill(&mut g, &l.interior, Cell::Free);
    fill(&mut g, &l.door, Cell::Free);
    for (_, r) in &l.shelves {
        fill(&mut g, r, Cell::Occupied);
    }
    for r in &l.pillars {
        fill(&mut g, r, Cell::Occupied);
    }
    g
}

/// Adds SLAM artefacts to a [`solid`] map; returns which shelves were drawn as outlines.
pub(crate) fn add_slam_artefacts(
    g: &mut OccupancyGrid,
    l: &Layout,
    res: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<bool> {
    let outlines: Vec<bool> = l
        .shelves
        .iter()
        .map(|(_, r)| {
            let outline = rng.random_bool(0.6);
            if outline {
                draw_outline(g, r, rng);
            }
            outline
        })
        .collect();
    ragged_walls(g, l, rng);
    speckle(g, l, res, rng);
    outlines
}

/// A 1–2 cell occupied border around an unknown interior, sometimes with a short gap on a long
/// side (the laser slipped between products).
fn draw_outline(g: &mut OccupancyGrid, r: &CellRect, rng: &mut ChaCha8Rng) {
    let border = rng.random_range(1..=2);
    let inner = CellRect::new(r.x0 + border, r.y0 + border, r.x1 - border, r.y1 - border);
    fill(g, &inner, Cell::Unknown);
    if !rng.random_bool(0.3) {
        return;
    }
    let along_x = r.width() >= r.height();
    let len = if along_x { r.width() } else { r.height() };
    let gap = rng.random_range(1..=3);
    if len < gap + 2 * border + 2 {
        return;
    }
    let at = rng.random_range(border + 1..=len - border - gap - 1);
    let far_side = rng.random_bool(0.5);
    let gap_rect = match (along_x, far_side) {
        (true, false) => CellRect::new(r.x0 + at, r.y0, r.x0 + at + gap, r.y0 + border),
        (true, true) => CellRect::new(r.x0 + at, r.y1 - border, r.x0 + at + gap, r.y1),
        (false, false) => CellRect::new(r.x0, r.y0 + at, r.x0 + border, r.y0 + at + gap),
        (false, true) => CellRect::new(r.x1 - border, r.y0 + at, r.x1, r.y0 + at + gap),
    };
    fill(g, &gap_rect, Cell::Unknown);
}

/// A cross-section of a wall: the floor cell against its inner face and its outermost cell.
type WallSlice = ((i64, i64), (i64, i64));

/// Walls ±1 cell: runs where the inner face bulges into the floor (only onto free cells) and
/// runs where the outer face is eaten away (becomes unknown). The door gap is left alone.
fn ragged_walls(g: &mut OccupancyGrid, l: &Layout, rng: &mut ChaCha8Rng) {
    let (b, i) = (l.building, l.interior);
    // Per wall, each position along it as (floor cell on the inner face, outermost wall cell).
    let walls: [Vec<WallSlice>; 4] = [
        (i.x0..i.x1).map(|x| ((x, i.y0), (x, b.y0))).collect(),
        (i.x0..i.x1)
            .map(|x| ((x, i.y1 - 1), (x, b.y1 - 1)))
            .collect(),
        (i.y0..i.y1).map(|y| ((i.x0, y), (b.x0, y))).collect(),
        (i.y0..i.y1)
            .map(|y| ((i.x1 - 1, y), (b.x1 - 1, y)))
            .collect(),
    ];
    for wall in walls {
        let mut state = 0i8;
        for ((fx, fy), (ox, oy)) in wall {
            if rng.random_bool(0.08) {
                state = rng.random_range(-1..=1);
            }
            if l.door.grow(1).contains_cell(ox, oy) {
                continue;
            }
            match state {
                1 if g.get(fx, fy) == Cell::Free => g.set(fx, fy, Cell::Occupied),
                -1 => g.set(ox, oy, Cell::Unknown),
                _ => {}
            }
        }
    }
}

/// Isolated occupied or unknown cells on the floor, at least two cells apart, none near the
/// dock or in the doorway.
fn speckle(g: &mut OccupancyGrid, l: &Layout, res: f64, rng: &mut ChaCha8Rng) {
    let (free, _, _) = g.counts();
    let want = (free as f64 * rng.random_range(0.0005..0.0015)) as usize;
    let (dx, dy) = (l.dock.0.floor() as i64, l.dock.1.floor() as i64);
    let keep = (0.75 / res).ceil() as i64;
    let dock_keep_out = CellRect::new(dx, dy, dx + 1, dy + 1).grow(keep);
    let door_keep_out = l.door.grow(keep);
    let i = l.interior;
    let mut placed = 0;
    for _ in 0..want * 4 {
        if placed == want {
            break;
        }
        let x = rng.random_range(i.x0..i.x1);
        let y = rng.random_range(i.y0..i.y1);
        if dock_keep_out.contains_cell(x, y) || door_keep_out.contains_cell(x, y) {
            continue;
        }
        let clear = (-1..=1).all(|ddy| (-1..=1).all(|ddx| g.get(x + ddx, y + ddy) == Cell::Free));
        if clear {
            let c = if rng.random_bool(0.5) {
                Cell::Occupied
            } else {
                Cell::Unknown
            };
            g.set(x, y, c);
            placed += 1;
        }
    }
}
