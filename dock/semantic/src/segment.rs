//! Department segmentation (paper IV-E, Algorithm 1): the virtual objects along a run of shelf
//! face are split into departments maximising the sum of per-department log-likelihoods, and each
//! object whose class cannot stand in its department takes the most likely class that can.
//!
//! Likelihood of object o in department t: `(1 − α)·m_t(o)·n̄/n_t + α/T`, with `m_t(o)` the soft
//! label's mass on classes the catalog allows in t, n_t how many products t stocks (n̄ their
//! mean: `P(class | t)` is uniform over t's products), and α the chance that recognition gave
//! nothing useful (a floor, so one confident mistake cannot veto a department).
//!
//! Choosing the number of departments k (MDL): Algorithm 1 gives the best score for every
//! k ≤ k_max; the segmentation kept maximises that score minus the code length of the
//! segmentation itself, `ln C(s−1, k−1)` nats for which object boundaries are department
//! boundaries and `k·ln T` for their departments. An extra department must explain more evidence
//! than it costs to describe, so isolated look-alike errors do not become departments, while a
//! genuine short department (the paper's model store averages 0.39 m, five or six products)
//! still pays for itself.
//!
//! Boundaries go where the next department's first facing starts ([`BoundaryRule`]), at the
//! corner when that is within a placement's scatter of one, and a section too short to hold
//! one facing of its department's narrowest product is given to its neighbour.
//!
//! End caps: consecutive sides of one shelf that share a corner (counter-clockwise order, the
//! order of `along_m`) are segmented as one concatenated run, so a department that turns the
//! corner is one department, reported as one section on each side. Where all four sides of a
//! shelf carry products the run is cut at the corner where side 0 starts.

use crate::result::{DepartmentSection, SoftLabel};
use crate::side::ShelfSide;
use crate::virtual_map::{VirtualMap, VirtualObject};
use shared::catalog::Catalog;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentConfig {
    /// Most departments on one run of shelf (Algorithm 1's k_max).
    pub k_max: usize,
    /// α above.
    pub outlier_prob: f64,
    /// Multiplies the MDL code length (1 = plain MDL; 0 = maximum likelihood, as many
    /// departments as k_max allows).
    pub penalty_scale: f64,
    /// Where a department boundary is put between the objects on either side of it.
    pub boundary: BoundaryRule,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            k_max: 64,
            outlier_prob: 0.1,
            penalty_scale: 1.0,
            boundary: BoundaryRule::NextStart,
        }
    }
}

/// Where a boundary falls between the last object of one department and the first of the next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundaryRule {
    /// At the facing edge where the next department's products start. Shelves are stocked
    /// left to right (`along_m` runs left to right for a shopper facing the side): each row of
    /// a section starts at the section's start, and the room left over, less than one facing,
    /// is at its end. On the model store a row's last facing ends 5.7 cm before its section
    /// does on average and its first starts 0.4 cm after the section's start, so halfway
    /// between the neighbours' edges puts boundaries about 3 cm early. That room is less than
    /// one facing; a wider gap holds products no frame found (an end cap seen only while
    /// turning), and what it holds beyond one facing of the last product is split halfway.
    NextStart,
    /// Halfway between the two neighbours' facing edges, for stores stocked otherwise.
    Midway,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    #[error("the catalog has no departments")]
    NoDepartments,
    #[error("outlier probability {0} is not in (0, 1)")]
    BadOutlierProb(f64),
    #[error("k_max must be at least 1")]
    ZeroKMax,
}

/// One segment of a run: objects `start..end`, department index `label`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub start: usize,
    pub end: usize,
    pub label: usize,
}

/// The optimal segmentation of `ll` (`s` rows of `t` log-likelihoods, row-major) into at most
/// `k_max` segments, `penalty(k)` being charged for using k of them. Prefix sums make a
/// segment's score O(1) per department; for each (start, end) pair the best department is found
/// once and shared by all segment counts, so the cost is O(s²·(T + k_max)) time and
/// O(s·k_max) memory.
pub fn optimal_segments(
    ll: &[f64],
    t: usize,
    k_max: usize,
    penalty: &dyn Fn(usize) -> f64,
) -> Vec<Segment> {
    if t == 0 || k_max == 0 || ll.is_empty() || !ll.len().is_multiple_of(t) {
        return Vec::new();
    }
    let s = ll.len() / t;
    let kk = k_max.min(s);
    let mut prefix = vec![0.0; (s + 1) * t];
    for j in 0..s {
        for d in 0..t {
            prefix[(j + 1) * t + d] = prefix[j * t + d] + ll[j * t + d];
        }
    }
    // opt[k * (s + 1) + j]: best score of the first j objects in exactly k segments.
    let width = s + 1;
    let mut opt = vec![f64::NEG_INFINITY; (kk + 1) * width];
    let mut back = vec![(0u32, 0u32); (kk + 1) * width];
    opt[0] = 0.0;
    let mut best = vec![0.0; s];
    let mut arg = vec![0u32; s];
    for j in 1..=s {
        let pj = &prefix[j * t..(j + 1) * t];
        for i in 0..j {
            let pi = &prefix[i * t..(i + 1) * t];
            let (mut b, mut a) = (f64::NEG_INFINITY, 0);
            for d in 0..t {
                let v = pj[d] - pi[d];
                if v > b {
                    b = v;
                    a = d;
                }
            }
            best[i] = b;
            arg[i] = a as u32;
        }
        // The k-th segment starts after at least k − 1 objects.
        for k in 1..=kk.min(j) {
            let row = &opt[(k - 1) * width..(k - 1) * width + j];
            let (mut m, mut at) = (f64::NEG_INFINITY, 0);
            for (i, (&o, &b)) in row.iter().zip(&best[..j]).enumerate().skip(k - 1) {
                let v = o + b;
                if v > m {
                    m = v;
                    at = i;
                }
            }
            opt[k * width + j] = m;
            back[k * width + j] = (at as u32, arg[at]);
        }
    }
    let total = |k: usize| opt[k * width + s] - penalty(k);
    let Some(k_best) = (1..=kk).max_by(|&a, &b| total(a).total_cmp(&total(b))) else {
        return Vec::new();
    };
    let mut out = Vec::with_capacity(k_best);
    let (mut k, mut j) = (k_best, s);
    while k > 0 && j > 0 {
        let (i, label) = back[k * width + j];
        out.push(Segment {
            start: i as usize,
            end: j,
            label: label as usize,
        });
        j = i as usize;
        k -= 1;
    }
    out.reverse();
    out
}

/// Per object: the department it was put in and its class after relabelling.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    pub department: String,
    /// `None` when no class of its soft label may stand in that department.
    pub upc: Option<String>,
    /// The final class's probability among the classes allowed there.
    pub confidence: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// Per side, ordered along it.
    pub sections: Vec<DepartmentSection>,
    /// `assignments[side][k]` for `map.objects_on(side)[k]`.
    pub assignments: Vec<Vec<Assignment>>,
}

/// Segments every run of shelf face in the virtual map.
pub fn segment_map(
    map: &VirtualMap,
    catalog: &Catalog,
    cfg: &SegmentConfig,
) -> Result<Segmentation, SegmentError> {
    if catalog.departments.is_empty() {
        return Err(SegmentError::NoDepartments);
    }
    if !(cfg.outlier_prob > 0.0 && cfg.outlier_prob < 1.0) {
        return Err(SegmentError::BadOutlierProb(cfg.outlier_prob));
    }
    if cfg.k_max == 0 {
        return Err(SegmentError::ZeroKMax);
    }
    let depts: Vec<&str> = catalog.departments.iter().map(|d| d.id.as_str()).collect();
    let allowed: BTreeMap<&str, Vec<usize>> = catalog
        .products
        .iter()
        .map(|p| {
            let ds = depts
                .iter()
                .enumerate()
                .filter(|(_, d)| p.departments.iter().any(|x| x == *d))
                .map(|(i, _)| i)
                .collect();
            (p.upc.as_str(), ds)
        })
        .collect();
    let t = depts.len();
    // P(class | department) is 1/n_t over a department's n_t products: an object's evidence for
    // a department is the soft-label mass on its products scaled by n̄/n_t, so a department that
    // also stocks others' products (Seasonal Flu) does not win every run of them.
    let mut n_products = vec![0usize; t];
    for ds in allowed.values() {
        for &d in ds {
            n_products[d] += 1;
        }
    }
    let mean_products = n_products.iter().sum::<usize>() as f64 / t as f64;
    let size_factor: Vec<f64> = n_products
        .iter()
        .map(|&n| {
            if n == 0 {
                0.0
            } else {
                mean_products / n as f64
            }
        })
        .collect();
    // The narrowest front face each department stocks.
    let mut narrowest = vec![f64::INFINITY; t];
    for p in &catalog.products {
        for (d, id) in depts.iter().enumerate() {
            if p.departments.iter().any(|x| x == id) && p.width_m.is_finite() {
                narrowest[d] = narrowest[d].min(p.width_m);
            }
        }
    }
    let mut sections = Vec::new();
    let mut assignments: Vec<Vec<Assignment>> =
        (0..map.sides().len()).map(|_| Vec::new()).collect();

    for run in runs(map) {
        let objects: Vec<(usize, &VirtualObject)> = run
            .iter()
            .flat_map(|&si| map.objects_on(si).iter().map(move |o| (si, o)))
            .collect();
        let s = objects.len();
        let mut ll = Vec::with_capacity(s * t);
        for (_, o) in &objects {
            let mut p = vec![0.0; t];
            for l in &o.labels {
                for &d in allowed.get(l.upc.as_str()).map_or(&[][..], Vec::as_slice) {
                    p[d] += l.prob;
                }
            }
            ll.extend(p.iter().zip(&size_factor).map(|(&q, &k)| {
                libm::log((1.0 - cfg.outlier_prob) * q.min(1.0) * k + cfg.outlier_prob / t as f64)
            }));
        }
        let penalty = |k: usize| cfg.penalty_scale * mdl_code_length(s, t, k);
        let mut segs = optimal_segments(&ll, t, cfg.k_max, &penalty);

        // Run coordinates: each side starts where the previous one ended.
        let mut offset = BTreeMap::new();
        let mut corners = Vec::new();
        let mut acc = 0.0;
        for &si in &run {
            offset.insert(si, acc);
            if acc > 0.0 {
                corners.push(acc);
            }
            acc += map.sides()[si].length_m();
        }
        let pos = |k: usize| {
            let (si, o) = objects[k];
            offset.get(&si).copied().unwrap_or(0.0) + o.along_m
        };
        // An object's facing edges, in run coordinates, kept on its own side: a product does
        // not stand round a corner, so a department starting on an end cap's next side does
        // not spill back onto the end cap.
        let edges = |k: usize| {
            let (si, o) = objects[k];
            let off = offset.get(&si).copied().unwrap_or(0.0);
            let end = off + map.sides()[si].length_m();
            let at = off + o.along_m;
            (
                (at - o.width_m / 2.0).clamp(off, end),
                (at + o.width_m / 2.0).clamp(off, end),
            )
        };
        let extent = |segs: &[Segment], n: usize| {
            let from = match n.checked_sub(1) {
                Some(p) => boundary(segs[p], segs[n], &pos, &edges, &corners, cfg.boundary),
                None => 0.0,
            };
            let to = match segs.get(n + 1) {
                Some(&next) => boundary(segs[n], next, &pos, &edges, &corners, cfg.boundary),
                None => acc,
            };
            (from, to)
        };
        // A department section holds at least one facing of its narrowest product; a shorter
        // one is a stray detection's, and its objects go to the neighbour on the same side (a
        // sliver next to a corner is not the department round it), else to the neighbour that
        // explains them better.
        while segs.len() > 1 {
            let short = (0..segs.len()).find(|&n| {
                let (from, to) = extent(&segs, n);
                to - from < narrowest[segs[n].label]
            });
            let Some(n) = short else { break };
            let fit = |label: usize| -> f64 {
                (segs[n].start..segs[n].end)
                    .map(|k| ll[k * t + label])
                    .sum()
            };
            let side = objects[segs[n].start].0;
            let into_previous = match (n.checked_sub(1), segs.get(n + 1)) {
                (Some(p), Some(next)) => {
                    let before = objects[segs[p].end - 1].0 == side;
                    let after = objects[next.start].0 == side;
                    if before != after {
                        before
                    } else {
                        fit(segs[p].label) >= fit(next.label)
                    }
                }
                (Some(_), None) => true,
                _ => false,
            };
            let gone = segs.remove(n);
            if into_previous {
                segs[n - 1].end = gone.end;
            } else {
                segs[n].start = gone.start;
            }
            // Neighbours of one department that now touch are one segment.
            let mut merged: Vec<Segment> = Vec::with_capacity(segs.len());
            for seg in segs.drain(..) {
                match merged.last_mut() {
                    Some(last) if last.label == seg.label => last.end = seg.end,
                    _ => merged.push(seg),
                }
            }
            segs = merged;
        }
        for (n, seg) in segs.iter().enumerate() {
            let (from, to) = extent(&segs, n);
            let dept = depts[seg.label];
            for &si in &run {
                let side = &map.sides()[si];
                let off = offset.get(&si).copied().unwrap_or(0.0);
                let (a, b) = (from.max(off), to.min(off + side.length_m()));
                if b - a > 1e-9 {
                    push_section(&mut sections, side, dept, a - off, b - off);
                }
            }
            for &(si, o) in &objects[seg.start..seg.end] {
                assignments[si].push(relabel(&o.labels, seg.label, dept, &allowed));
            }
        }
    }
    Ok(Segmentation {
        sections,
        assignments,
    })
}

/// Nats to describe a segmentation of `s` objects into `k` departments out of `t`: which of the
/// `s − 1` object boundaries are department boundaries, and each department's label.
pub fn mdl_code_length(s: usize, t: usize, k: usize) -> f64 {
    if k == 0 || k > s {
        return f64::INFINITY;
    }
    let ln_choose =
        |n: f64, r: f64| libm::lgamma(n + 1.0) - libm::lgamma(r + 1.0) - libm::lgamma(n - r + 1.0);
    ln_choose((s - 1) as f64, (k - 1) as f64) + k as f64 * libm::log(t as f64)
}

/// Where the boundary between two consecutive segments falls. Objects are ordered by centre
/// with the shelf's rows mixed, so the facing edges (`edges(k)`: start, end) are taken over
/// each segment's objects: the farthest reach of the first's and the earliest start of the
/// second's. Evidence that
/// contradicts itself (the two overlap) puts the boundary halfway, kept between the two
/// neighbouring centres.
fn boundary(
    before: Segment,
    after: Segment,
    pos: &dyn Fn(usize) -> f64,
    edges: &dyn Fn(usize) -> (f64, f64),
    corners: &[f64],
    rule: BoundaryRule,
) -> f64 {
    let (reach, facing) =
        (before.start..before.end)
            .map(edges)
            .fold((f64::NEG_INFINITY, 0.0), |(r, w), (s, e)| {
                if e > r {
                    (e, e - s)
                } else {
                    (r, w)
                }
            });
    let start = (after.start..after.end)
        .map(|k| edges(k).0)
        .fold(f64::INFINITY, f64::min);
    let (a, b) = (pos(before.end - 1), pos(after.start));
    let at = match rule {
        BoundaryRule::NextStart if start >= reach => {
            // Room beyond the last facing's width is products nobody saw, of either
            // department: it is split between the two.
            start - 0.5 * (start - reach - facing).max(0.0)
        }
        _ => 0.5 * (reach + start),
    };
    let at = at.clamp(a.min(b), a.max(b));
    // A department that starts within a placement's scatter of a corner between the two
    // neighbours starts at the corner.
    corners
        .iter()
        .copied()
        .find(|&c| (c - at).abs() <= CORNER_SNAP_M && a.min(b) <= c && c <= a.max(b))
        .unwrap_or(at)
}

/// How near a corner a boundary is taken to be at it: two facing gaps and the scatter of a
/// placed product (a row's first facing starts 4–12 mm into its section; products are placed
/// within about 2 cm).
const CORNER_SNAP_M: f64 = 0.05;

fn push_section(out: &mut Vec<DepartmentSection>, side: &ShelfSide, dept: &str, a: f64, b: f64) {
    if let Some(last) = out.last_mut() {
        if last.shelf == side.shelf
            && last.side == side.side
            && last.department == dept
            && (last.end_m - a).abs() < 1e-9
        {
            last.end_m = b;
            return;
        }
    }
    out.push(DepartmentSection {
        shelf: side.shelf,
        side: side.side,
        department: dept.to_string(),
        start_m: a,
        end_m: b,
    });
}

/// The paper's relabelling: keep the class if it may stand in the department, else take the
/// most likely one that may.
fn relabel(
    labels: &[SoftLabel],
    label: usize,
    dept: &str,
    allowed: &BTreeMap<&str, Vec<usize>>,
) -> Assignment {
    let ok = |l: &&SoftLabel| {
        allowed
            .get(l.upc.as_str())
            .is_some_and(|ds| ds.contains(&label))
    };
    let mass: f64 = labels.iter().filter(ok).map(|l| l.prob).sum();
    // Labels are ordered most likely first.
    let pick = labels.iter().find(ok);
    Assignment {
        department: dept.to_string(),
        upc: pick.map(|l| l.upc.clone()),
        confidence: pick.map_or(0.0, |l| if mass > 0.0 { l.prob / mass } else { 0.0 }),
    }
}

/// Runs of shelf face: sides with objects, chained where one continues into the next around a
/// corner of the same shelf.
fn runs(map: &VirtualMap) -> Vec<Vec<usize>> {
    let sides = map.sides();
    let live: Vec<usize> = (0..sides.len())
        .filter(|&i| !map.objects_on(i).is_empty())
        .collect();
    let next = |i: usize| {
        live.iter()
            .copied()
            .find(|&j| j != i && sides[i].continues_into(&sides[j]))
    };
    let has_prev = |j: usize| {
        live.iter()
            .any(|&i| i != j && sides[i].continues_into(&sides[j]))
    };
    let mut seen = vec![false; sides.len()];
    let mut out = Vec::new();
    let mut starts: Vec<usize> = live.iter().copied().filter(|&j| !has_prev(j)).collect();
    // Closed loops have no start: begin at their lowest side index.
    let mut loops: Vec<usize> = live.clone();
    loops.sort_by_key(|&i| (sides[i].shelf, sides[i].side));
    starts.extend(loops);
    for s in starts {
        if seen[s] {
            continue;
        }
        let mut run = Vec::new();
        let mut cur = Some(s);
        while let Some(i) = cur {
            if seen[i] {
                break;
            }
            seen[i] = true;
            run.push(i);
            cur = next(i);
        }
        out.push(run);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::project::ProjectedDetection;
    use crate::result::SoftLabel;
    use crate::virtual_map::tests::catalog;
    use crate::virtual_map::VirtualMapConfig;
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use shared::geometry::Point2;

    /// Algorithm 1 as printed: every segment's score summed object by object, O(s³·T).
    fn brute_force(ll: &[f64], t: usize, k_max: usize, penalty: &dyn Fn(usize) -> f64) -> f64 {
        let s = ll.len() / t;
        let score = |i: usize, j: usize| {
            (0..t)
                .map(|d| (i..j).map(|o| ll[o * t + d]).sum::<f64>())
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let mut opt = vec![vec![f64::NEG_INFINITY; s + 1]; k_max + 1];
        opt[0][0] = 0.0;
        for k in 1..=k_max {
            for j in 1..=s {
                for i in 0..j {
                    let v = opt[k - 1][i] + score(i, j);
                    if v > opt[k][j] {
                        opt[k][j] = v;
                    }
                }
            }
        }
        (1..=k_max)
            .map(|k| opt[k][s] - penalty(k))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn score_of(ll: &[f64], t: usize, segs: &[Segment], penalty: &dyn Fn(usize) -> f64) -> f64 {
        segs.iter()
            .map(|g| (g.start..g.end).map(|o| ll[o * t + g.label]).sum::<f64>())
            .sum::<f64>()
            - penalty(segs.len())
    }

    #[test]
    fn prefix_sum_dp_equals_the_cubic_reference() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        for case in 0..40 {
            let s = 1 + case % 13;
            let t = 1 + case % 4;
            let k_max = 1 + case % 5;
            let scale = (case % 3) as f64 * 0.7;
            let penalty = move |k: usize| scale * mdl_code_length(s, t, k);
            let ll: Vec<f64> = (0..s * t).map(|_| -rng.random::<f64>() * 4.0).collect();
            let segs = optimal_segments(&ll, t, k_max, &penalty);
            let want = brute_force(&ll, t, k_max, &penalty);
            let got = score_of(&ll, t, &segs, &penalty);
            assert!((got - want).abs() < 1e-9, "case {case}: {got} vs {want}");
            assert!(segs.len() <= k_max && !segs.is_empty());
            assert_eq!(segs[0].start, 0);
            assert_eq!(segs.last().map(|g| g.end), Some(s));
            assert!(segs.windows(2).all(|w| w[0].end == w[1].start));
        }
        let zero = |_: usize| 0.0;
        assert!(optimal_segments(&[], 3, 4, &zero).is_empty());
        assert!(optimal_segments(&[0.0; 5], 3, 4, &zero).is_empty());
        // One object boundary out of four, two labels out of three: ln 4 + 2 ln 3.
        assert!((mdl_code_length(5, 3, 2) - (4f64.ln() + 2.0 * 3f64.ln())).abs() < 1e-9);
        assert_eq!(mdl_code_length(5, 3, 6), f64::INFINITY);
    }

    /// Six departments of `n` products each (two products per department, `p{d}a`, `p{d}b`,
    /// plus `shared` allowed in departments 0 and 1), 0.1 m wide, packed along straight sides.
    fn store() -> (Catalog, Vec<String>) {
        let names: Vec<String> = (0..6).map(|d| format!("d{d}")).collect();
        let mut owned: Vec<(String, Vec<String>)> = Vec::new();
        for d in &names {
            for v in ["a", "b"] {
                owned.push((format!("p{d}{v}"), vec![d.clone()]));
            }
        }
        owned.push(("shared".into(), vec![names[0].clone(), names[1].clone()]));
        let refs: Vec<(&str, Vec<&str>, f64)> = owned
            .iter()
            .map(|(u, ds)| (u.as_str(), ds.iter().map(String::as_str).collect(), 0.1))
            .collect();
        let refs2: Vec<(&str, &[&str], f64)> = refs
            .iter()
            .map(|(u, ds, w)| (*u, ds.as_slice(), *w))
            .collect();
        (catalog(&refs2), names)
    }

    fn label(upc: &str, prob: f64) -> SoftLabel {
        SoftLabel {
            upc: upc.into(),
            prob,
        }
    }

    /// Fills `map` side `side` with products of the given departments (`counts[d]` each), soft
    /// labels wrong for a fraction `p_wrong` of each department's objects, at random places
    /// (then a look-alike from another department leads); returns the true boundaries.
    fn stock_side(
        map: &mut VirtualMap,
        cat: &Catalog,
        side: usize,
        depts: &[(usize, usize)],
        p_wrong: f64,
        rng: &mut rand::rngs::SmallRng,
    ) -> Vec<f64> {
        let mut boundaries = Vec::new();
        let mut k = 0;
        for &(d, count) in depts {
            let mut wrong = vec![false; count];
            let n_wrong = libm::round(count as f64 * p_wrong) as usize;
            wrong[..n_wrong].fill(true);
            wrong.shuffle(rng);
            for is_wrong in wrong {
                let truth = format!("pd{d}{}", if rng.random::<bool>() { "a" } else { "b" });
                let lookalike = format!("pd{}a", (d + rng.random_range(1..6)) % 6);
                let labels = if is_wrong {
                    vec![
                        label(&lookalike, 0.6),
                        label(&truth, 0.25),
                        label("shared", 0.15),
                    ]
                } else {
                    vec![
                        label(&truth, 0.7),
                        label(&lookalike, 0.2),
                        label("shared", 0.1),
                    ]
                };
                let det = ProjectedDetection {
                    point: [0.0; 3],
                    side,
                    along_m: 0.05 + 0.1 * k as f64,
                    height_m: 0.5,
                    labels,
                    score: 1.0,
                    evidence: None,
                };
                map.add(&det, cat).unwrap();
                k += 1;
            }
            boundaries.push(0.1 * k as f64);
        }
        boundaries.pop();
        boundaries
    }

    fn straight(shelf: usize, side: usize, x0: f64, len: f64) -> ShelfSide {
        ShelfSide {
            shelf,
            side,
            start: Point2::new(x0, 0.0),
            end: Point2::new(x0 + len, 0.0),
        }
    }

    /// Shelf 0's side 0 (1 m) and, round its corner, side 1 (0.5 m).
    fn corner() -> Vec<ShelfSide> {
        vec![
            straight(0, 0, 0.0, 1.0),
            ShelfSide {
                shelf: 0,
                side: 1,
                start: Point2::new(1.0, 0.0),
                end: Point2::new(1.0, 0.5),
            },
        ]
    }

    #[test]
    fn noisy_labels_recover_department_boundaries_within_an_object() {
        let (cat, names) = store();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(11);
        for trial in 0..10 {
            let plan = [(0, 12), (3, 7), (1, 20), (4, 5), (2, 9)];
            let len = 0.1 * plan.iter().map(|p| p.1).sum::<usize>() as f64;
            let mut map = VirtualMap::new(
                vec![straight(trial, 0, 0.0, len)],
                VirtualMapConfig::default(),
            );
            let truth = stock_side(&mut map, &cat, 0, &plan, 0.2, &mut rng);
            let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
            let got: Vec<&str> = seg.sections.iter().map(|s| s.department.as_str()).collect();
            let want: Vec<&str> = plan.iter().map(|p| names[p.0].as_str()).collect();
            assert_eq!(got, want, "trial {trial}");
            for (s, b) in seg.sections.iter().zip(&truth) {
                assert!(
                    (s.end_m - b).abs() <= 0.1 + 1e-9,
                    "trial {trial}: {} vs {b}",
                    s.end_m
                );
            }
            assert!((seg.sections[0].start_m).abs() < 1e-12);
            assert!((seg.sections[4].end_m - len).abs() < 1e-9);
            // Relabelling never leaves a class its department cannot hold.
            for (o, a) in map.objects_on(0).iter().zip(&seg.assignments[0]) {
                let upc = a.upc.as_deref().unwrap();
                let p = cat.product(upc).unwrap();
                assert!(
                    p.departments.contains(&a.department),
                    "{upc} in {}",
                    a.department
                );
                assert!(o.labels.iter().any(|l| l.upc == upc));
            }
        }
    }

    #[test]
    fn a_department_stocking_others_products_does_not_win_their_run() {
        // "a_flu" stocks its own two products and the four it shares; "b_med" and "c_skin" two
        // each of those and one of their own.
        let cat = catalog(&[
            ("f1", &["a_flu"], 0.1),
            ("f2", &["a_flu"], 0.1),
            ("m1", &["b_med"], 0.1),
            ("s1", &["a_flu", "b_med"], 0.1),
            ("s2", &["a_flu", "b_med"], 0.1),
            ("k1", &["c_skin"], 0.1),
            ("s3", &["a_flu", "c_skin"], 0.1),
            ("s4", &["a_flu", "c_skin"], 0.1),
        ]);
        let mut map = VirtualMap::new(vec![straight(0, 0, 0.0, 1.0)], VirtualMapConfig::default());
        for k in 0..10 {
            let det = ProjectedDetection {
                point: [0.0; 3],
                side: 0,
                along_m: 0.05 + 0.1 * k as f64,
                height_m: 0.5,
                labels: vec![label(["s1", "s2"][k % 2], 1.0)],
                score: 10.0,
                evidence: None,
            };
            map.add(&det, &cat).unwrap();
        }
        // Both could hold every object; the one with fewer products explains them better.
        let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
        let got: Vec<&str> = seg.sections.iter().map(|s| s.department.as_str()).collect();
        assert_eq!(got, ["b_med"]);
    }

    #[test]
    fn the_penalty_keeps_isolated_errors_from_becoming_departments() {
        let (cat, names) = store();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        let mut map = VirtualMap::new(vec![straight(0, 0, 0.0, 4.0)], VirtualMapConfig::default());
        stock_side(&mut map, &cat, 0, &[(2, 40)], 0.0, &mut rng);
        // Confident look-alike errors: one alone mid-shelf, two together, one at the end.
        let wrong = |k: usize| {
            vec![
                label(&format!("pd5{}", ["a", "b"][k % 2]), 0.9),
                label("pd2a", 0.1),
            ]
        };
        for &k in &[10usize, 20, 21, 39] {
            let det = ProjectedDetection {
                point: [0.0; 3],
                side: 0,
                along_m: 0.05 + 0.1 * k as f64,
                height_m: 0.5,
                labels: wrong(k),
                score: 50.0,
                evidence: None,
            };
            map.add(&det, &cat).unwrap();
        }
        let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
        assert_eq!(seg.sections.len(), 1, "{:?}", seg.sections);
        assert_eq!(seg.sections[0].department, names[2]);
        // The misread objects took their second, allowed class.
        let a = &seg.assignments[0][10];
        assert_eq!(a.upc.as_deref(), Some("pd2a"));
        // Its allowed mass is 5/51 on pd2a, plus at most 0.7/51 on pd2b from its first sighting.
        assert!(
            a.confidence >= 5.0 / 5.7 - 1e-9 && a.confidence <= 1.0,
            "{}",
            a.confidence
        );
        // Without the penalty the same evidence does split off the errors.
        let free = SegmentConfig {
            penalty_scale: 0.0,
            ..SegmentConfig::default()
        };
        assert!(segment_map(&map, &cat, &free).unwrap().sections.len() > 1);
    }

    #[test]
    fn a_department_turns_the_end_cap_and_unconnected_sides_stay_apart() {
        let (cat, names) = store();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(5);
        // Side 0 of shelf 0 ends where side 1 starts; shelf 1's side lies elsewhere.
        let mut sides = corner();
        sides.push(straight(1, 0, 1.0, 0.4));
        let mut map = VirtualMap::new(sides, VirtualMapConfig::default());
        stock_side(&mut map, &cat, 0, &[(0, 7), (3, 3)], 0.0, &mut rng);
        stock_side(&mut map, &cat, 1, &[(3, 2), (1, 3)], 0.0, &mut rng);
        stock_side(&mut map, &cat, 2, &[(3, 4)], 0.0, &mut rng);
        let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
        let got: Vec<(usize, usize, &str)> = seg
            .sections
            .iter()
            .map(|s| (s.shelf, s.side, s.department.as_str()))
            .collect();
        assert_eq!(
            got,
            vec![
                (0, 0, names[0].as_str()),
                (0, 0, names[3].as_str()),
                (0, 1, names[3].as_str()),
                (0, 1, names[1].as_str()),
                (1, 0, names[3].as_str()),
            ]
        );
        // Department 3 runs from 0.7 m on side 0 around the corner to 0.2 m on side 1.
        assert!((seg.sections[1].start_m - 0.7).abs() < 1e-9);
        assert!((seg.sections[1].end_m - 1.0).abs() < 1e-9);
        assert!((seg.sections[2].start_m).abs() < 1e-9);
        assert!((seg.sections[2].end_m - 0.2).abs() < 1e-9);
        assert!((seg.sections[3].end_m - 0.5).abs() < 1e-9);
        // The two department-3 objects on side 1 belong to the department begun on side 0.
        assert_eq!(seg.assignments[1][0].department, names[3]);
        assert_eq!(seg.assignments[1][2].department, names[1]);
    }

    /// One confident sighting of `upc` centred at `along_m` on `side`.
    fn put(map: &mut VirtualMap, cat: &Catalog, side: usize, along_m: f64, upc: &str) {
        let det = ProjectedDetection {
            point: [0.0; 3],
            side,
            along_m,
            height_m: 0.5,
            labels: vec![label(upc, 0.9), label("shared", 0.1)],
            score: 1.0,
            evidence: None,
        };
        map.add(&det, cat).unwrap();
    }

    /// `n` objects of `upc` 0.1 m apart from `first` on `side`.
    fn put_row(map: &mut VirtualMap, cat: &Catalog, side: usize, first: f64, n: usize, upc: &str) {
        for k in 0..n {
            put(map, cat, side, first + 0.1 * k as f64, upc);
        }
    }

    #[test]
    fn a_boundary_falls_where_the_next_department_starts() {
        // Stocked left to right: d0's row ends at 0.7 m, 0.08 m short of its section's end
        // (less than one facing); d3's starts right at 0.78 m. (Objects are 0.1 m wide.)
        let (cat, names) = store();
        let mut map = VirtualMap::new(vec![straight(0, 0, 0.0, 1.5)], VirtualMapConfig::default());
        put_row(&mut map, &cat, 0, 0.05, 7, "pd0a");
        put_row(&mut map, &cat, 0, 0.83, 6, "pd3b");
        let end_of_first = |rule| {
            let cfg = SegmentConfig {
                boundary: rule,
                ..SegmentConfig::default()
            };
            let seg = segment_map(&map, &cat, &cfg).unwrap();
            let got: Vec<&str> = seg.sections.iter().map(|s| s.department.as_str()).collect();
            assert_eq!(got, [names[0].as_str(), names[3].as_str()]);
            seg.sections[0].end_m
        };
        assert!((end_of_first(BoundaryRule::NextStart) - 0.78).abs() < 1e-9);
        assert!((end_of_first(BoundaryRule::Midway) - 0.74).abs() < 1e-9);
    }

    #[test]
    fn a_gap_wider_than_a_facing_is_split_between_the_departments() {
        // d0's row ends at 0.5 m, d3's starts at 1.0 m: 0.5 m nobody saw. One facing (0.1 m)
        // of it is d0's room; the other 0.4 m is split, so the boundary is at 0.8 m.
        let (cat, names) = store();
        let mut map = VirtualMap::new(vec![straight(0, 0, 0.0, 2.0)], VirtualMapConfig::default());
        put_row(&mut map, &cat, 0, 0.05, 5, "pd0a");
        put_row(&mut map, &cat, 0, 1.05, 6, "pd3b");
        let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
        let got: Vec<&str> = seg.sections.iter().map(|s| s.department.as_str()).collect();
        assert_eq!(got, [names[0].as_str(), names[3].as_str()]);
        assert!(
            (seg.sections[0].end_m - 0.8).abs() < 1e-9,
            "{:?}",
            seg.sections
        );
    }

    #[test]
    fn a_section_too_short_for_one_facing_goes_to_its_neighbours() {
        // Without the MDL penalty a stray confident d5 object squeezed between two d0 ones is
        // a department of its own, 5 cm long where d5's narrowest product is 10 cm wide.
        let (cat, names) = store();
        let mut map = VirtualMap::new(vec![straight(0, 0, 0.0, 1.0)], VirtualMapConfig::default());
        put_row(&mut map, &cat, 0, 0.05, 10, "pd0a");
        put(&mut map, &cat, 0, 0.47, "pd5a");
        let cfg = SegmentConfig {
            penalty_scale: 0.0,
            ..SegmentConfig::default()
        };
        let seg = segment_map(&map, &cat, &cfg).unwrap();
        let got: Vec<(&str, f64, f64)> = seg
            .sections
            .iter()
            .map(|s| (s.department.as_str(), s.start_m, s.end_m))
            .collect();
        assert_eq!(got, [(names[0].as_str(), 0.0, 1.0)]);
        assert!(seg.assignments[0].iter().all(|a| a.department == names[0]));
    }

    #[test]
    fn a_department_starting_round_a_corner_does_not_spill_back() {
        // d3's first product stands 0.02 m after the corner, its 0.1 m face reaching back
        // across it; side 0 is d0's to its end.
        let (cat, names) = store();
        let mut map = VirtualMap::new(corner(), VirtualMapConfig::default());
        put_row(&mut map, &cat, 0, 0.05, 9, "pd0a");
        put_row(&mut map, &cat, 1, 0.02, 5, "pd3a");
        let seg = segment_map(&map, &cat, &SegmentConfig::default()).unwrap();
        let got: Vec<(usize, &str, f64, f64)> = seg
            .sections
            .iter()
            .map(|s| (s.side, s.department.as_str(), s.start_m, s.end_m))
            .collect();
        assert_eq!(
            got,
            [
                (0, names[0].as_str(), 0.0, 1.0),
                (1, names[3].as_str(), 0.0, 0.5)
            ]
        );
    }

    #[test]
    fn bad_configuration_is_an_error() {
        let (cat, _) = store();
        let map = VirtualMap::new(vec![], VirtualMapConfig::default());
        let bad = SegmentConfig {
            outlier_prob: 1.0,
            ..SegmentConfig::default()
        };
        assert_eq!(
            segment_map(&map, &cat, &bad),
            Err(SegmentError::BadOutlierProb(1.0))
        );
        let bad = SegmentConfig {
            k_max: 0,
            ..SegmentConfig::default()
        };
        assert_eq!(segment_map(&map, &cat, &bad), Err(SegmentError::ZeroKMax));
        let mut empty = cat.clone();
        empty.departments.clear();
        assert_eq!(
            segment_map(&map, &empty, &SegmentConfig::default()),
            Err(SegmentError::NoDepartments)
        );
    }
}
