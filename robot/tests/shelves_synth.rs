//! Shelf extraction and shelf-side segments against the synthetic stores' ground truth.

use robot::plan::clearance::Clearance;
use robot::plan::segments::{shelf_segments, SegmentParams};
use robot::plan::shelves::{extract_shelves, Shelf, ShelfParams};
use robot::synth::{generate, SynthParams, TruthShelf};
use shared::geometry::Point2;

mod common;
use common::iou;

/// One-to-one greedy matching by IoU: for every truth shelf, the index of its shelf.
fn matching(truth: &[TruthShelf], shelves: &[Shelf]) -> (Vec<Option<usize>>, Vec<bool>) {
    let mut pairs = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        for (j, s) in shelves.iter().enumerate() {
            let o = iou(&s.corners, &t.corners);
            if o > 0.0 {
                pairs.push((o, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut t_used, mut s_used) = (vec![None; truth.len()], vec![false; shelves.len()]);
    for (_, i, j) in pairs {
        if t_used[i].is_none() && !s_used[j] {
            t_used[i] = Some(j);
            s_used[j] = true;
        }
    }
    (t_used, s_used)
}

/// The side of `s` whose outward normal is closest to that of truth side `k` of `t`.
fn our_side(s: &Shelf, t: &TruthShelf, k: usize) -> usize {
    let normal = |c: &[Point2; 4], k: usize| {
        let d = c[(k + 1) % 4] - c[k];
        Point2::new(d.y, -d.x).normalized()
    };
    let want = normal(&t.corners, k);
    (0..4)
        .max_by(|&i, &j| {
            normal(&s.corners, i)
                .dot(want)
                .total_cmp(&normal(&s.corners, j).dot(want))
        })
        .unwrap()
}

fn check_store(seed: u64, slam: bool) {
    let store = generate(&SynthParams {
        seed,
        slam_artefacts: slam,
        ..SynthParams::default()
    })
    .unwrap();
    let shelves = extract_shelves(&store.grid, &ShelfParams::default());
    let truth = &store.truth.shelves;
    let (t_used, s_used) = matching(truth, &shelves);
    let tag = format!("seed {seed} slam {slam}");
    assert!(
        s_used.iter().all(|u| *u),
        "{tag}: extra shelves {:?}",
        shelves
            .iter()
            .zip(&s_used)
            .filter(|(_, u)| !**u)
            .map(|(s, _)| s.center)
            .collect::<Vec<_>>()
    );
    let clearance = Clearance::new(&store.grid);
    let segs = shelf_segments(&store.grid, &clearance, &shelves, &SegmentParams::default());
    let mut ious = Vec::new();
    let (mut free, mut missed, mut lost) = (0, 0, 0);
    for (i, t) in truth.iter().enumerate() {
        let Some(j) = t_used[i] else {
            // A shelf no deeper than the thickest wall is told from a wall only by what it
            // backs onto; drawn as a bare SLAM outline it can be lost (reported, bounded).
            let wall = ShelfParams::default().max_wall_thickness_m;
            assert!(
                slam && t.depth <= wall + 0.05,
                "{tag}: truth {i} {:?} not found",
                t.center
            );
            lost += 1;
            continue;
        };
        let s = &shelves[j];
        let o = iou(&s.corners, &t.corners);
        // SLAM outlines are ragged, and a wall they stand against is drawn ragged too: there
        // the box may keep a strip of wall.
        let close = s.center.dist(t.center) <= 0.2
            && (s.length - t.length).abs() <= 0.3
            && (s.depth - t.depth).abs() <= 0.3;
        assert!(
            o >= 0.8 || (slam && close),
            "{tag}: truth {i} {:?} {}x{} iou {o:.2} with {:?} {}x{}",
            t.center,
            t.length,
            t.depth,
            s.center,
            s.length,
            s.depth
        );
        ious.push(o);
        for k in 0..4 {
            let side = our_side(s, t, k);
            let has = segs
                .segments
                .iter()
                .any(|g| g.shelf == s.id && g.side == side);
            // The short end of a wall shelf leaves the robot less room than its length: it must
            // keep its radius off the wall, and what is left may fall below the minimum.
            let p = SegmentParams::default();
            let side_len = t.corners[k].dist(t.corners[(k + 1) % 4]);
            if t.free_sides[k] && !has && side_len < p.min_segment_m + 2.0 * p.robot_radius_m {
                continue;
            }
            if t.free_sides[k] {
                free += 1;
            }
            // Speckle (unknown cells count as obstacles) may block a side in a SLAM map.
            if slam && t.free_sides[k] && !has {
                missed += 1;
                continue;
            }
            assert_eq!(
                has,
                t.free_sides[k],
                "{tag}: truth {i} side {k} (free {}) at {:?}: {:?}",
                t.free_sides[k],
                t.center,
                segs.dropped
                    .iter()
                    .filter(|d| d.shelf == s.id && d.side == side)
                    .collect::<Vec<_>>()
            );
        }
    }
    assert!(
        missed * 10 <= free,
        "{tag}: {missed} of {free} free sides without a segment"
    );
    assert!(lost <= 1, "{tag}: {lost} thin shelves lost");
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    assert!(
        mean >= if slam { 0.85 } else { 0.9 },
        "{tag}: mean IoU {mean}"
    );
}

#[test]
fn clean_synthetic_stores_match_their_truth() {
    for seed in 0..15 {
        check_store(seed, false);
    }
}

#[test]
fn slam_synthetic_stores_match_their_truth() {
    for seed in 0..15 {
        check_store(seed, true);
    }
}
