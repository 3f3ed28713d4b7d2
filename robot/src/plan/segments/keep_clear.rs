//! Bending a shelf-side path around small obstacles the navigation map leaves out.
//!
//! Segments are planned on the map with SLAM speckle removed, so that a speck does not chop a
//! side into pieces. Some specks are real (chair and table legs in a bookstore), and the robot's
//! laser sees them: where one stands closer to the path than the avoidance keeps, the robot
//! cannot follow the path and swings wide around it (measured on aws_bookstore: metres of the
//! planned sides missed at shelf ends). So the path is moved sideways just enough to keep the
//! clearance from the map as loaded, bending in and out gently so the robot can follow it.

use crate::plan::clearance::Clearance;
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point;
use shared::geometry::Point2;
use shared::map::OccupancyGrid;

/// The path is bent at points this far apart...
const SAMPLE_M: f64 = 0.075;
/// ... by multiples of this sideways, changing by at most one step from point to point: a slope
/// of 1/3 turns the robot by under 20°, so the follower does not take the bend for a corner.
const OFFSET_STEP_M: f64 = 0.025;
/// Bends go no farther than this; a point needing more is left to the avoidance. Specks inside
/// a shelf's outline can stand half a metre into the offset path (aws_bookstore's shelf 3: a
/// 0.35 m bend left the path 0.22 m from one, and the robot swung wide there).
const MAX_OFFSET_M: f64 = 0.6;
/// Cost of a metre of missing clearance against a metre of bend (per sample point).
const DEFICIT_WEIGHT: f64 = 100.0;

/// `path` bent sideways where the clearance `raw` (of the map as loaded) is below `need`, or
/// `None` when nothing needed bending or no bend helped. The bend is the least total sideways
/// offset, over offsets that change gently along the path, that leaves the least clearance
/// missing (a Viterbi pass over offsets per sample point).
pub(crate) fn keep_clear(
    path: &[Point2],
    grid: &OccupancyGrid,
    raw: &Clearance,
    need: f64,
) -> Option<Vec<Point2>> {
    let res = grid.resolution();
    if path.len() < 2 || !(res > 0.0 && need > 0.0) {
        return None;
    }
    // The path every SAMPLE_M or less, each point with its left normal.
    let mut pts: Vec<(Point2, Point2)> = Vec::new();
    for w in path.windows(2) {
        let len = w[0].dist(w[1]);
        if len < 1e-9 {
            continue;
        }
        let d = (w[1] - w[0]) * (1.0 / len);
        let normal = Point2::new(-d.y, d.x);
        let n = (len / SAMPLE_M).ceil() as usize;
        pts.extend((0..n).map(|i| (w[0].lerp(w[1], i as f64 / n as f64), normal)));
    }
    if let (Some(&last), Some(&(_, normal))) = (path.last(), pts.last()) {
        pts.push((last, normal));
    }
    let deficit = |q: Point2| (need - raw.at(grid, q)).max(0.0);
    if pts.iter().all(|&(q, _)| deficit(q) == 0.0) {
        return None;
    }
    let k = (MAX_OFFSET_M / OFFSET_STEP_M).round() as i64;
    let states = (2 * k + 1) as usize;
    let offset = |s: usize| (s as i64 - k) as f64 * OFFSET_STEP_M;
    let at = |i: usize, s: usize| pts[i].0 + pts[i].1 * offset(s);
    // A bend may not stand on an obstacle, nor step across one (a thin wall, to the free space
    // behind it), nor come nearer one than the path did where that was short of clear: trading
    // one speck for another put a contour segment of aws_bookstore 0.17 m from a blob at
    // (-5.4, 1.3) (the planner test caught it). The path as planned is always allowed,
    // obstacles and all.
    let blocked = |q: Point2| raw.at(grid, q) <= 0.0;
    let mut standable: Vec<Vec<bool>> = (0..pts.len())
        .map(|i| {
            let least = raw.at(grid, pts[i].0).min(need);
            (0..states)
                .map(|s| {
                    let q = at(i, s);
                    s == k as usize || (!blocked(q) && raw.at(grid, q) >= least)
                })
                .collect()
        })
        .collect();
    // The bend starts from the path's first point sideways, so that too crosses nothing.
    for dir in [-1i64, 1] {
        let mut cut = false;
        for j in 1..=k {
            let s = (k + dir * j) as usize;
            cut |= blocked(at(0, s));
            standable[0][s] &= !cut;
        }
    }
    let step_clear = |i: usize, p: usize, s: usize| {
        if p == k as usize && s == k as usize {
            return true;
        }
        let (a, b) = (at(i - 1, p), at(i, s));
        [0.25, 0.5, 0.75].iter().all(|&f| !blocked(a.lerp(b, f)))
    };
    let cost = |i: usize, s: usize| {
        if !standable[i][s] {
            return f64::INFINITY;
        }
        DEFICIT_WEIGHT * deficit(at(i, s)) + offset(s).abs()
    };
    // total[s]: the cheapest bend up to the current point ending at offset s; back[i][s]: the
    // offset it came from.
    let mut total: Vec<f64> = (0..states).map(|s| cost(0, s)).collect();
    let mut back: Vec<Vec<u8>> = Vec::with_capacity(pts.len());
    back.push(vec![0; states]);
    for i in 1..pts.len() {
        let mut next = vec![f64::INFINITY; states];
        let mut from = vec![0u8; states];
        for (s, slot) in next.iter_mut().enumerate() {
            let lo = s.saturating_sub(1);
            for (p, &t) in total.iter().enumerate().take(s + 2).skip(lo) {
                if t < *slot && step_clear(i, p, s) {
                    *slot = t;
                    from[s] = p as u8;
                }
            }
            *slot += cost(i, s);
        }
        total = next;
        back.push(from);
    }
    let mut s = (0..states).min_by(|&a, &b| total[a].total_cmp(&total[b]))?;
    let mut chosen = vec![0usize; pts.len()];
    for i in (0..pts.len()).rev() {
        chosen[i] = s;
        s = usize::from(back[i][s]);
    }
    let moved: Vec<Point2> = chosen.iter().enumerate().map(|(i, &s)| at(i, s)).collect();
    let before: f64 = pts.iter().map(|&(q, _)| deficit(q)).sum();
    let after: f64 = moved.iter().map(|&q| deficit(q)).sum();
    if chosen.iter().all(|&s| offset(s) == 0.0) || after >= before {
        return None;
    }
    // Offset far to the inside of a turn, consecutive points fold back on each other; a fold
    // would send the robot back and forth, so only points that move on along the path stay.
    // A step must go on along the path both where it starts and where it ends; a point it
    // leaves from that is past the fold gives way (never the first).
    let mut onward: Vec<(Point2, Point2)> = Vec::with_capacity(moved.len());
    for (&(_, n), &q) in pts.iter().zip(&moved) {
        let ahead = Point2::new(n.y, -n.x);
        loop {
            let Some(&(l, l_ahead)) = onward.last() else {
                onward.push((q, ahead));
                break;
            };
            let step = q - l;
            if step.dot(ahead) <= 0.0 {
                break;
            }
            if step.dot(l_ahead) <= 0.0 && onward.len() > 1 {
                onward.pop();
                continue;
            }
            onward.push((q, ahead));
            break;
        }
    }
    let onward: Vec<Point2> = onward.into_iter().map(|(q, _)| q).collect();
    Some(simplify(&onward, 0.25 * res))
}

/// Douglas–Peucker to within `tol` (imageproc's, on an open polyline).
fn simplify(pts: &[Point2], tol: f64) -> Vec<Point2> {
    let open: Vec<Point<f64>> = pts.iter().map(|p| Point::new(p.x, p.y)).collect();
    approximate_polygon_dp(&open, tol, false)
        .into_iter()
        .map(|p| Point2::new(p.x, p.y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;
    use shared::map::Cell;

    /// A 6 m × 3 m free room with a one-cell speck at (3.0, 1.2): a path along y = 1.0 passes
    /// 0.2 m from it.
    fn room() -> (OccupancyGrid, Clearance) {
        let mut g = OccupancyGrid::new(120, 60, 0.05, Pose2::default(), Cell::Free);
        g.set(60, 24, Cell::Occupied);
        let c = Clearance::new(&g);
        (g, c)
    }

    #[test]
    fn a_path_past_a_speck_bends_away_from_it_and_back() {
        let (g, c) = room();
        let path = [Point2::new(1.0, 1.0), Point2::new(5.0, 1.0)];
        let need = 0.32;
        let bent = keep_clear(&path, &g, &c, need).unwrap();
        for q in &bent {
            assert!(c.at(&g, *q) >= need - 1e-9 || q.y <= 1.0 + 1e-9, "{q:?}");
        }
        // Away from the speck (below the path), by enough, and back on the line at both ends.
        let low = bent.iter().map(|q| q.y).fold(f64::INFINITY, f64::min);
        assert!(low < 0.9 && low > 0.5, "{low}");
        assert!(bent.iter().all(|q| q.y <= 1.0 + 1e-9));
        assert!(bent.first().is_some_and(|q| q.dist(path[0]) < 1e-9));
        assert!(bent.last().is_some_and(|q| q.dist(path[1]) < 1e-9));
        // Gently: no piece turns by 20° or more.
        for w in bent.windows(2) {
            let a = (w[1].y - w[0].y).atan2(w[1].x - w[0].x);
            assert!(a.abs() < 20f64.to_radians(), "{w:?}");
        }
        // The robot now passes the speck with the clearance it needs.
        let len: f64 = bent.windows(2).map(|w| w[0].dist(w[1])).sum();
        let n = (len / 0.01) as usize;
        let mut s = 0.0;
        let mut k = 0;
        for i in 0..n {
            let target = i as f64 * 0.01;
            while k + 2 < bent.len() && s + bent[k].dist(bent[k + 1]) < target {
                s += bent[k].dist(bent[k + 1]);
                k += 1;
            }
            let seg = bent[k].dist(bent[k + 1]);
            let q = bent[k].lerp(bent[k + 1], ((target - s) / seg).clamp(0.0, 1.0));
            assert!(c.at(&g, q) >= need - 0.05 - 1e-9, "{q:?}: {}", c.at(&g, q));
        }
    }

    #[test]
    fn a_clear_path_is_left_alone() {
        let (g, c) = room();
        let path = [Point2::new(1.0, 2.5), Point2::new(5.0, 2.5)];
        assert_eq!(keep_clear(&path, &g, &c, 0.32), None);
    }

    #[test]
    fn a_path_with_no_room_either_side_is_left_alone() {
        // A corridor 0.5 m wide: nowhere on it is 0.32 m clear.
        let mut g = OccupancyGrid::new(120, 60, 0.05, Pose2::default(), Cell::Free);
        for x in 0..120 {
            g.set(x, 15, Cell::Occupied);
            g.set(x, 26, Cell::Occupied);
        }
        let c = Clearance::new(&g);
        let path = [Point2::new(1.0, 1.05), Point2::new(5.0, 1.05)];
        assert_eq!(keep_clear(&path, &g, &c, 0.32), None);
    }

    /// Least clearance along `path`, sampled every centimetre.
    fn least_clearance(path: &[Point2], g: &OccupancyGrid, c: &Clearance) -> f64 {
        path.windows(2)
            .flat_map(|w| {
                let n = (w[0].dist(w[1]) / 0.01).ceil().max(1.0) as usize;
                (0..=n).map(move |i| w[0].lerp(w[1], i as f64 / n as f64))
            })
            .map(|q| c.at(g, q))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_speck_standing_on_the_path_is_cleared() {
        // A 0.15 m blob centred on the path: clearing it by 0.32 m takes a 0.4 m bend.
        let mut g = OccupancyGrid::new(120, 60, 0.05, Pose2::default(), Cell::Free);
        for (x, y) in [(59, 19), (60, 19), (61, 19), (59, 20), (60, 20), (61, 20)] {
            g.set(x, y, Cell::Occupied);
        }
        let c = Clearance::new(&g);
        let path = [Point2::new(0.5, 1.0), Point2::new(5.5, 1.0)];
        let bent = keep_clear(&path, &g, &c, 0.32).unwrap();
        let least = least_clearance(&bent, &g, &c);
        assert!(least >= 0.32 - 0.03, "{least}");
    }

    #[test]
    fn a_bend_inside_a_turn_does_not_fold_back() {
        // The path runs east and turns north at (3, 1.5); a post just outside the corner pushes
        // it to the inside, where offset points of the two legs cross.
        let mut g = OccupancyGrid::new(120, 100, 0.05, Pose2::default(), Cell::Free);
        g.set(62, 28, Cell::Occupied);
        g.set(62, 27, Cell::Occupied);
        let c = Clearance::new(&g);
        let path = [
            Point2::new(0.5, 1.5),
            Point2::new(3.0, 1.5),
            Point2::new(3.0, 4.5),
        ];
        let bent = keep_clear(&path, &g, &c, 0.32).unwrap();
        assert!(least_clearance(&bent, &g, &c) >= 0.32 - 0.03);
        // Every step goes on east or north: nothing turns back by more than a right angle.
        for w in bent.windows(2) {
            let step = w[1] - w[0];
            assert!(step.x >= -1e-9 || step.y >= -1e-9, "{w:?}");
            assert!(!(step.x < -1e-9 && step.y < -1e-9), "{w:?}");
        }
        for w in bent.windows(3) {
            let (a, b) = (w[1] - w[0], w[2] - w[1]);
            assert!(a.dot(b) > -1e-9, "folds back at {:?}", w[1]);
        }
    }

    #[test]
    fn a_gap_too_narrow_between_two_specks_is_gone_round() {
        // Specks 0.15 m either side of the path: the gap between them is 0.25 m, and the way
        // round the lower one is open.
        let mut g = OccupancyGrid::new(120, 80, 0.05, Pose2::default(), Cell::Free);
        g.set(60, 23, Cell::Occupied);
        g.set(60, 16, Cell::Occupied);
        let c = Clearance::new(&g);
        let path = [Point2::new(0.5, 1.0), Point2::new(5.5, 1.0)];
        let bent = keep_clear(&path, &g, &c, 0.32).unwrap();
        let least = least_clearance(&bent, &g, &c);
        assert!(least >= 0.32 - 0.03, "{least}: {bent:?}");
    }
}
