//! The store's floor plan in whole grid cells, so every edge falls on a cell boundary and the
//! rendered map matches the ground truth exactly.
//!
//! Plan (front wall at the bottom, smallest y): a front zone with the door, the checkout and the
//! dock; a cross aisle; columns of gondolas running front to back, split by cross aisles where
//! a column would exceed the longest gondola; a perimeter aisle; shelving on the back wall and
//! along the side walls beside the gondolas. Open floor left over sits on one side; pillars
//! stand only where they keep a wide berth from everything.

use super::{SynthError, SynthParams};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Shelving units at least five feet apart (paper, Section III-A).
pub(crate) const MIN_AISLE_M: f64 = 1.5;
/// Free space every shelf face keeps in front of it, so the robot (radius 0.25 m) can drive
/// 0.61 m from the face.
pub(crate) const MIN_FACE_CLEARANCE_M: f64 = 1.0;
/// How far pillars stay from every other obstacle, so none narrows an aisle.
const PILLAR_CLEARANCE_M: f64 = 1.2;
const GONDOLA_MIN_LEN_M: f64 = 4.0;
const GONDOLA_MAX_LEN_M: f64 = 12.0;
/// Unknown border kept around the building in the map.
const EXTERIOR_MARGIN_M: f64 = 1.0;

/// Half-open cell rectangle `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CellRect {
    pub x0: i64,
    pub y0: i64,
    pub x1: i64,
    pub y1: i64,
}

impl CellRect {
    pub fn new(x0: i64, y0: i64, x1: i64, y1: i64) -> Self {
        Self { x0, y0, x1, y1 }
    }
    pub fn width(&self) -> i64 {
        self.x1 - self.x0
    }
    pub fn height(&self) -> i64 {
        self.y1 - self.y0
    }
    pub fn grow(&self, n: i64) -> Self {
        Self::new(self.x0 - n, self.y0 - n, self.x1 + n, self.y1 + n)
    }
    pub fn intersects(&self, o: &Self) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    pub fn contains(&self, o: &Self) -> bool {
        self.x0 <= o.x0 && o.x1 <= self.x1 && self.y0 <= o.y0 && o.y1 <= self.y1
    }
    pub fn contains_cell(&self, x: i64, y: i64) -> bool {
        self.x0 <= x && x < self.x1 && self.y0 <= y && y < self.y1
    }
}

/// What a rectangle of shelving is, as recorded in the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ShelfKind {
    /// A free-standing double-sided aisle gondola, end caps included.
    Gondola,
    /// Single-sided shelving standing against a wall.
    WallShelf,
    /// The checkout counter by the door.
    Checkout,
}

#[derive(Debug, Clone)]
pub(crate) struct Layout {
    pub grid_width: i64,
    pub grid_height: i64,
    /// Outer faces of the outer walls.
    pub building: CellRect,
    /// Inner faces of the outer walls.
    pub interior: CellRect,
    /// The gap in the front wall.
    pub door: CellRect,
    /// Dock position in continuous cell coordinates, facing into the store (+y).
    pub dock: (f64, f64),
    pub shelves: Vec<(ShelfKind, CellRect)>,
    pub pillars: Vec<CellRect>,
}

/// Metres → cells for sizes drawn at random.
struct Cells {
    res: f64,
}

impl Cells {
    fn round(&self, m: f64) -> i64 {
        (m / self.res).round() as i64
    }
    /// The fewest cells covering at least `m` metres.
    fn at_least(&self, m: f64) -> i64 {
        (m / self.res - 1e-9).ceil() as i64
    }
    fn draw(&self, rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> i64 {
        self.round(rng.random_range(lo..hi)).max(1)
    }
}

/// A length that may be shrunk down to `min` when space runs short.
#[derive(Debug, Clone, Copy)]
struct Flex {
    len: i64,
    min: i64,
}

impl Flex {
    fn new(len: i64, min: i64) -> Self {
        Self {
            len: len.max(min),
            min,
        }
    }
}

/// Shrinks the lengths one cell at a time (longest above its minimum first) until they sum to
/// at most `avail`; `false` when even the minima do not fit.
fn shrink_to_fit(parts: &mut [Flex], avail: i64) -> bool {
    if parts.iter().map(|p| p.min).sum::<i64>() > avail {
        return false;
    }
    let mut total: i64 = parts.iter().map(|p| p.len).sum();
    while total > avail {
        let Some(p) = parts
            .iter_mut()
            .filter(|p| p.len > p.min)
            .max_by_key(|p| p.len - p.min)
        else {
            return false;
        };
        p.len -= 1;
        total -= 1;
    }
    true
}

pub(crate) fn plan(p: &SynthParams, rng: &mut ChaCha8Rng) -> Result<Layout, SynthError> {
    let c = Cells { res: p.resolution };
    let min_aisle = c.at_least(MIN_AISLE_M);
    let clearance = c.at_least(MIN_FACE_CLEARANCE_M);
    let margin = c.at_least(EXTERIOR_MARGIN_M);
    let (bw, bh) = (c.round(p.width_m), c.round(p.height_m));
    let wall = c.draw(rng, 0.15, 0.2);
    let building = CellRect::new(margin, margin, margin + bw, margin + bh);
    let interior = CellRect::new(
        building.x0 + wall,
        building.y0 + wall,
        building.x1 - wall,
        building.y1 - wall,
    );

    // Front to back: cashier passage, checkout, front cross aisle, gondolas, perimeter aisle,
    // back-wall shelving.
    let mut ys = [
        Flex::new(c.draw(rng, 1.2, 1.6), c.at_least(1.2)),
        Flex::new(c.draw(rng, 0.6, 0.8), c.round(0.6)),
        Flex::new(c.draw(rng, 1.6, 2.4), min_aisle),
        Flex::new(c.at_least(GONDOLA_MIN_LEN_M), c.at_least(GONDOLA_MIN_LEN_M)),
        Flex::new(c.draw(rng, 1.6, 2.2), min_aisle),
        Flex::new(c.draw(rng, 0.4, 0.6), c.round(0.4)),
    ];
    if !shrink_to_fit(&mut ys, interior.height()) {
        return Err(SynthError::DoesNotFit(format!(
            "a {:.2} m deep store has no room for a front zone, {GONDOLA_MIN_LEN_M} m gondolas \
             and a perimeter aisle; it needs at least {:.2} m",
            p.height_m,
            (ys.iter().map(|f| f.min).sum::<i64>() + 2 * wall) as f64 * p.resolution
        )));
    }
    let [co_gap, co_depth, front_aisle, _, back_aisle, back_depth] = ys.map(|f| f.len);
    let co_y0 = interior.y0 + co_gap;
    let gy0 = co_y0 + co_depth + front_aisle;
    let back_face = interior.y1 - back_depth;
    let gy1 = back_face - back_aisle;

    // Left to right: wall shelving, then aisle, gondola, aisle, …, aisle, wall shelving.
    let too_many = |needed_m: f64| {
        let fit = (interior.width() as f64 * p.resolution - 0.8 + 0.9) / (MIN_AISLE_M + 0.9);
        SynthError::DoesNotFit(format!(
            "{} aisles need at least {needed_m:.2} m of width but the store is {:.2} m wide; at \
             most {} fit",
            p.aisles,
            p.width_m,
            fit.floor().max(0.0)
        ))
    };
    // Every aisle takes at least 1.5 m: refuse absurd counts before allocating for them.
    if p.aisles as f64 * MIN_AISLE_M > p.width_m {
        return Err(too_many(p.aisles as f64 * MIN_AISLE_M));
    }
    let gondolas = p.aisles.saturating_sub(1);
    let mut xs = Vec::with_capacity(2 * p.aisles + 1);
    xs.push(Flex::new(c.draw(rng, 0.4, 0.6), c.round(0.4)));
    for i in 0..p.aisles {
        xs.push(Flex::new(c.draw(rng, 1.6, 2.0), min_aisle));
        if i < gondolas {
            xs.push(Flex::new(c.draw(rng, 0.9, 1.2), c.round(0.9)));
        }
    }
    xs.push(Flex::new(c.draw(rng, 0.4, 0.6), c.round(0.4)));
    if !shrink_to_fit(&mut xs, interior.width()) {
        let needed = xs.iter().map(|f| f.min).sum::<i64>() + 2 * wall;
        return Err(too_many(needed as f64 * p.resolution));
    }
    // Spare width widens the aisles up to 2.4 m, then becomes open floor on one side.
    let mut slack = interior.width() - xs.iter().map(|f| f.len).sum::<i64>();
    let widest = c.round(2.4);
    'widen: while slack > 0 {
        let mut grew = false;
        for i in (1..xs.len() - 1).step_by(2) {
            if slack == 0 {
                break 'widen;
            }
            if xs[i].len < widest {
                xs[i].len += 1;
                slack -= 1;
                grew = true;
            }
        }
        if !grew {
            break;
        }
    }
    let open_side = if rng.random_bool(0.5) {
        1
    } else {
        xs.len() - 2
    };
    xs[open_side].len += slack;

    let mut shelves = Vec::new();
    let columns = gondola_columns(&c, rng, gy0, gy1)?;
    let mut x = interior.x0 + xs[0].len;
    for (i, f) in xs.iter().enumerate().skip(1).take(xs.len() - 2) {
        if i % 2 == 0 {
            for &(y0, y1) in &columns {
                let (t0, t1) = trims(&c, rng, y1 - y0);
                shelves.push((
                    ShelfKind::Gondola,
                    CellRect::new(x, y0 + t0, x + f.len, y1 - t1),
                ));
            }
        }
        x += f.len;
    }

    // Side walls, beside the gondola zone, sometimes with a gap.
    let (dl, dr) = (xs[0].len, xs[xs.len() - 1].len);
    for (x0, x1) in [
        (interior.x0, interior.x0 + dl),
        (interior.x1 - dr, interior.x1),
    ] {
        for (y0, y1) in split_run(&c, rng, gy0, gy1, 0.5) {
            shelves.push((ShelfKind::WallShelf, CellRect::new(x0, y0, x1, y1)));
        }
    }
    // Back wall, corner to corner, in sections.
    for (x0, x1) in split_run(&c, rng, interior.x0, interior.x1, 0.8) {
        shelves.push((
            ShelfKind::WallShelf,
            CellRect::new(x0, back_face, x1, interior.y1),
        ));
    }

    // Door in the front wall, at least 2 m from the side walls; checkout on its roomier side,
    // the dock on the other.
    let door_w = c.draw(rng, 1.5, 2.0);
    let side_room = c.at_least(2.0);
    let (lo, hi) = (interior.x0 + side_room, interior.x1 - side_room - door_w);
    if hi < lo {
        return Err(SynthError::DoesNotFit(format!(
            "a {:.2} m wide store has no room for a door 2 m from each side wall",
            p.width_m
        )));
    }
    let door_x0 = rng.random_range(lo..=hi);
    let door = CellRect::new(door_x0, building.y0, door_x0 + door_w, interior.y0);
    let room_right = interior.x1 - door.x1;
    let room_left = door.x0 - interior.x0;
    let co_off = c.draw(rng, 1.0, 1.5).max(clearance);
    let co_end_room = c.at_least(1.2);
    let room = room_right.max(room_left);
    let co_len = c.draw(rng, 2.0, 3.0).min(room - co_off - co_end_room);
    if co_len < c.round(1.2) {
        return Err(SynthError::DoesNotFit(format!(
            "a {:.2} m wide store has no room for a checkout counter beside the door",
            p.width_m
        )));
    }
    let dock_off = 0.8 / p.resolution;
    let dock_y = interior.y0 as f64 + 0.5 / p.resolution;
    let (checkout, dock) = if room_right >= room_left {
        let x0 = door.x1 + co_off;
        (
            CellRect::new(x0, co_y0, x0 + co_len, co_y0 + co_depth),
            (door.x0 as f64 - dock_off, dock_y),
        )
    } else {
        let x1 = door.x0 - co_off;
        (
            CellRect::new(x1 - co_len, co_y0, x1, co_y0 + co_depth),
            (door.x1 as f64 + dock_off, dock_y),
        )
    };
    shelves.push((ShelfKind::Checkout, checkout));

    let pillars = place_pillars(&c, rng, interior, &shelves, door, dock);
    Ok(Layout {
        grid_width: building.x1 + margin,
        grid_height: building.y1 + margin,
        building,
        interior,
        door,
        dock,
        shelves,
        pillars,
    })
}

/// The y-ranges of the gondolas in every column: the zone split by cross aisles so no gondola
/// is longer than 12 m.
fn gondola_columns(
    c: &Cells,
    rng: &mut ChaCha8Rng,
    gy0: i64,
    gy1: i64,
) -> Result<Vec<(i64, i64)>, SynthError> {
    let zone = gy1 - gy0;
    let cross = c.draw(rng, 1.6, 2.2).max(c.at_least(MIN_AISLE_M));
    let (min_len, max_len) = (c.at_least(GONDOLA_MIN_LEN_M), c.round(GONDOLA_MAX_LEN_M));
    let mut n = 1;
    while (zone - (n - 1) * cross) / n > max_len {
        n += 1;
    }
    let room = zone - (n - 1) * cross;
    if room < n * min_len {
        return Err(SynthError::DoesNotFit(
            "the gondola zone cannot be split into 4–12 m gondolas".into(),
        ));
    }
    let mut lens = vec![room / n; n as usize];
    lens[0] += room - (room / n) * n;
    // Move the cross aisles a little, keeping every gondola within 4–12 m.
    for i in 1..lens.len() {
        let slack = (lens[i - 1] - min_len)
            .min(lens[i] - min_len)
            .min(max_len - lens[i - 1])
            .min(max_len - lens[i])
            .min(c.round(1.0));
        if slack > 0 {
            let d = rng.random_range(-slack..=slack);
            lens[i - 1] += d;
            lens[i] -= d;
        }
    }
    let mut y = gy0;
    let mut out = Vec::with_capacity(lens.len());
    for l in lens {
        out.push((y, y + l));
        y += l + cross;
    }
    Ok(out)
}

/// Random shortening of a gondola at either end, keeping it at least 4 m long.
fn trims(c: &Cells, rng: &mut ChaCha8Rng, len: i64) -> (i64, i64) {
    let spare = ((len - c.at_least(GONDOLA_MIN_LEN_M)) / 2).min(c.round(0.5));
    let mut one = || {
        if spare > 0 && rng.random_bool(0.4) {
            rng.random_range(0..=spare)
        } else {
            0
        }
    };
    (one(), one())
}

/// Splits `[a, b)` into sections of at least 2 m separated by 1.2–2.5 m gaps; `per_12m` is the
/// chance of a gap for every 12 m of run.
fn split_run(c: &Cells, rng: &mut ChaCha8Rng, a: i64, b: i64, per_12m: f64) -> Vec<(i64, i64)> {
    let min_section = c.round(2.0);
    let chances = ((b - a) as f64 * c.res / 12.0).ceil() as usize;
    let mut runs = vec![(a, b)];
    for _ in 0..chances {
        if !rng.random_bool(per_12m.min(1.0)) {
            continue;
        }
        let gap = c.draw(rng, 1.2, 2.5);
        // Split the longest run if it has room for two sections and the gap.
        let Some((i, &(r0, r1))) = runs.iter().enumerate().max_by_key(|(_, r)| r.1 - r.0) else {
            break;
        };
        if r1 - r0 < 2 * min_section + gap {
            continue;
        }
        let cut = rng.random_range(r0 + min_section..=r1 - min_section - gap);
        runs[i] = (r0, cut);
        runs.insert(i + 1, (cut + gap, r1));
    }
    runs
}

/// Pillars where each keeps [`PILLAR_CLEARANCE_M`] from everything and stays clear of the door
/// and the dock; as many of 2–4 as fit.
fn place_pillars(
    c: &Cells,
    rng: &mut ChaCha8Rng,
    interior: CellRect,
    shelves: &[(ShelfKind, CellRect)],
    door: CellRect,
    dock: (f64, f64),
) -> Vec<CellRect> {
    let want = rng.random_range(2..=4);
    let clear = c.at_least(PILLAR_CLEARANCE_M);
    let door_keep_out = door.grow(c.round(2.0));
    let (dx, dy) = (dock.0.floor() as i64, dock.1.floor() as i64);
    let dock_keep_out = CellRect::new(dx, dy, dx + 1, dy + 1).grow(c.round(1.5));
    let mut pillars: Vec<CellRect> = Vec::new();
    for _ in 0..400 {
        if pillars.len() == want {
            break;
        }
        let s = c.draw(rng, 0.3, 0.6);
        let (xlo, xhi) = (interior.x0 + clear, interior.x1 - clear - s);
        let (ylo, yhi) = (interior.y0 + clear, interior.y1 - clear - s);
        if xhi < xlo || yhi < ylo {
            break;
        }
        let x0 = rng.random_range(xlo..=xhi);
        let y0 = rng.random_range(ylo..=yhi);
        let r = CellRect::new(x0, y0, x0 + s, y0 + s);
        let g = r.grow(clear);
        let blocked = shelves.iter().any(|(_, s)| s.intersects(&g))
            || pillars.iter().any(|o| o.intersects(&g))
            || g.intersects(&door_keep_out)
            || g.intersects(&dock_keep_out);
        if !blocked {
            pillars.push(r);
        }
    }
    pillars
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn shrink_to_fit_takes_from_the_most_generous_part_first() {
        let mut parts = [Flex::new(10, 8), Flex::new(20, 5), Flex::new(4, 4)];
        assert!(shrink_to_fit(&mut parts, 30));
        assert_eq!(parts.map(|p| p.len), [10, 16, 4]);
        assert!(shrink_to_fit(&mut parts, 17));
        assert_eq!(parts.iter().map(|p| p.len).sum::<i64>(), 17);
        assert!(parts.iter().all(|p| p.len >= p.min));
        assert!(!shrink_to_fit(&mut parts, 16));
    }

    #[test]
    fn split_run_keeps_sections_and_gaps_in_range() {
        let c = Cells { res: 0.05 };
        for seed in 0..50 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let runs = split_run(&c, &mut rng, 100, 700, 0.9);
            assert_eq!(runs[0].0, 100);
            assert_eq!(runs[runs.len() - 1].1, 700);
            for r in &runs {
                assert!(r.1 - r.0 >= 40, "{runs:?}");
            }
            for w in runs.windows(2) {
                let gap = w[1].0 - w[0].1;
                assert!((24..=50).contains(&gap), "{runs:?}");
            }
        }
        // A run too short for two 2 m sections and a gap stays whole.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(split_run(&c, &mut rng, 0, 100, 1.0), vec![(0, 100)]);
    }

    #[test]
    fn gondola_columns_respect_the_length_limits() {
        let c = Cells { res: 0.05 };
        for (zone_m, seed) in [(4.0, 0), (11.9, 1), (12.5, 2), (30.0, 3), (60.0, 4)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let zone = c.round(zone_m);
            let cols = gondola_columns(&c, &mut rng, 100, 100 + zone).expect("fits");
            assert_eq!(cols[0].0, 100);
            assert_eq!(cols[cols.len() - 1].1, 100 + zone, "{zone_m}: {cols:?}");
            for (y0, y1) in &cols {
                assert!((80..=240).contains(&(y1 - y0)), "{zone_m}: {cols:?}");
            }
            for w in cols.windows(2) {
                assert!(w[1].0 - w[0].1 >= 30, "{zone_m}: {cols:?}");
            }
        }
    }
}
