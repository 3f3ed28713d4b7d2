//! The semantic map against the stocked store's ground truth (paper VI, Tables II–IV): how much
//! shelf length carries the wrong department, how far each department's length is off, how many
//! products are misclassified before and after segmentation, and detection precision/recall.

use crate::result::{DepartmentSection, MapObject, SemanticMap};
use serde::{Deserialize, Serialize};
use shared::stock::{Facing, SideStock, Stocking};
use std::collections::BTreeMap;
use std::fmt::Write as _;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepartmentScore {
    pub name: String,
    /// Fraction of this department's true shelf length labelled otherwise; absent when the
    /// truth has none of it.
    pub labelling_error: Option<f64>,
    pub true_length_m: f64,
    pub measured_length_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Fraction of all stocked shelf length labelled with the wrong department (or none).
    pub overall_department_error: f64,
    /// Mean over departments (in the truth or the map) of |measured − true| total length.
    pub mean_department_length_error_m: f64,
    /// Mean over the truth's departments of |measured − true| / true.
    pub mean_department_length_error_pct: f64,
    /// Mean over department sections (one department's stretch of one shelf side, the unit
    /// the paper measures: its model store has one section per department) of |measured −
    /// true| length: a true section is measured by the map's section of its department that
    /// overlaps it most (0 m if none), and a map section overlapping no true section of its
    /// department counts its whole length.
    #[serde(default)]
    pub mean_section_length_error_m: f64,
    /// Mean over the true sections of |measured − true| / true.
    #[serde(default)]
    pub mean_section_length_error_pct: f64,
    /// True sections plus the map's sections that match none.
    #[serde(default)]
    pub sections_compared: usize,
    /// Matched products whose most likely class after template classification is wrong.
    pub misclassified_before: usize,
    /// … and whose class after segmentation is wrong (or none).
    pub misclassified_after: usize,
    pub matched_products: usize,
    pub detected_objects: usize,
    pub true_facings: usize,
    pub precision: f64,
    pub recall: f64,
    /// Department id → its figures.
    pub per_department: BTreeMap<String, DepartmentScore>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("the ground truth has no department sections to compare with")]
    NoTruth,
}

/// Slack around a facing within which an object's centre still counts as that facing.
const MATCH_SLACK_M: f64 = 0.02;

/// The facing's extent along its side. `along_m` is the facing's edge nearer the side's start
/// (the stocking generator's convention), so it spans `along_m .. along_m + width_m`.
fn facing_span(f: &Facing) -> (f64, f64) {
    (f.along_m, f.along_m + f.width_m)
}

pub fn evaluate(map: &SemanticMap, truth: &Stocking) -> Result<Evaluation, EvalError> {
    let mut true_len: BTreeMap<String, f64> = BTreeMap::new();
    let mut wrong_len: BTreeMap<String, f64> = BTreeMap::new();
    let mut sections = SectionErrors::default();
    for side in &truth.sides {
        let predicted: Vec<&DepartmentSection> = map
            .sections
            .iter()
            .filter(|s| s.shelf == side.shelf && s.side == side.side)
            .collect();
        compare_side(side, &predicted, &mut true_len, &mut wrong_len);
        sections.add_side(side, &predicted);
    }
    let total: f64 = true_len.values().sum();
    if total <= 0.0 {
        return Err(EvalError::NoTruth);
    }
    let wrong: f64 = wrong_len.values().sum();

    let mut measured: BTreeMap<String, f64> = BTreeMap::new();
    for s in &map.sections {
        *measured.entry(s.department.clone()).or_default() += s.length_m().max(0.0);
    }
    let mut per_department = BTreeMap::new();
    let (mut abs_sum, mut pct_sum, mut pct_n) = (0.0, 0.0, 0usize);
    let ids: Vec<String> = true_len
        .keys()
        .chain(measured.keys())
        .cloned()
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    for id in &ids {
        let t = true_len.get(id).copied().unwrap_or(0.0);
        let m = measured.get(id).copied().unwrap_or(0.0);
        abs_sum += (m - t).abs();
        if t > 0.0 {
            pct_sum += (m - t).abs() / t;
            pct_n += 1;
        }
        per_department.insert(
            id.clone(),
            DepartmentScore {
                name: map.department_name(id).to_string(),
                labelling_error: (t > 0.0).then(|| wrong_len.get(id).copied().unwrap_or(0.0) / t),
                true_length_m: t,
                measured_length_m: m,
            },
        );
    }

    let (pairs, facings) = match_products(map, truth);
    let misclassified_before = pairs.iter().filter(|(o, f)| o.initial_upc != f.upc).count();
    let misclassified_after = pairs
        .iter()
        .filter(|(o, f)| o.upc.as_deref() != Some(f.upc.as_str()))
        .count();
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Ok(Evaluation {
        overall_department_error: wrong / total,
        mean_department_length_error_m: abs_sum / ids.len().max(1) as f64,
        mean_department_length_error_pct: 100.0 * pct_sum / pct_n.max(1) as f64,
        mean_section_length_error_m: sections.abs_sum / sections.n.max(1) as f64,
        mean_section_length_error_pct: 100.0 * sections.pct_sum / sections.n_true.max(1) as f64,
        sections_compared: sections.n,
        misclassified_before,
        misclassified_after,
        matched_products: pairs.len(),
        detected_objects: map.objects.len(),
        true_facings: facings,
        precision: ratio(pairs.len(), map.objects.len()),
        recall: ratio(pairs.len(), facings),
        per_department,
    })
}

/// Adds, per true department, the side length it covers and how much of that the map labels
/// otherwise.
fn compare_side(
    side: &SideStock,
    predicted: &[&DepartmentSection],
    true_len: &mut BTreeMap<String, f64>,
    wrong_len: &mut BTreeMap<String, f64>,
) {
    let len = side.length_m();
    let mut cuts: Vec<f64> = side
        .sections
        .iter()
        .flat_map(|s| [s.start_m, s.end_m])
        .chain(predicted.iter().flat_map(|s| [s.start_m, s.end_m]))
        .map(|x| x.clamp(0.0, len))
        .chain([0.0, len])
        .collect();
    cuts.sort_by(f64::total_cmp);
    cuts.dedup();
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let mid = 0.5 * (a + b);
        let Some(truth) = side.department_at(mid) else {
            continue;
        };
        *true_len.entry(truth.to_string()).or_default() += b - a;
        let label = predicted
            .iter()
            .find(|s| s.start_m <= mid && mid < s.end_m)
            .map(|s| s.department.as_str());
        if label != Some(truth) {
            *wrong_len.entry(truth.to_string()).or_default() += b - a;
        }
    }
}

/// Sums for the per-section length error.
#[derive(Default)]
struct SectionErrors {
    abs_sum: f64,
    pct_sum: f64,
    n: usize,
    n_true: usize,
}

impl SectionErrors {
    fn add_side(&mut self, side: &SideStock, predicted: &[&DepartmentSection]) {
        let overlap = |a: (f64, f64), b: (f64, f64)| (a.1.min(b.1) - a.0.max(b.0)).max(0.0);
        let mut matched = vec![false; predicted.len()];
        for t in &side.sections {
            let span = (t.start_m, t.end_m);
            let true_len = t.end_m - t.start_m;
            if true_len <= 0.0 {
                continue;
            }
            let best = predicted
                .iter()
                .enumerate()
                .filter(|(_, p)| p.department == t.department)
                .map(|(i, p)| (i, overlap(span, (p.start_m, p.end_m))))
                .filter(|&(_, o)| o > 0.0)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let measured = best.map_or(0.0, |(i, _)| {
                matched[i] = true;
                predicted[i].length_m().max(0.0)
            });
            let err = (measured - true_len).abs();
            self.abs_sum += err;
            self.pct_sum += err / true_len;
            self.n += 1;
            self.n_true += 1;
        }
        for (p, _) in predicted.iter().zip(&matched).filter(|(_, &m)| !m) {
            let of_its_department = side.sections.iter().any(|t| {
                t.department == p.department
                    && overlap((t.start_m, t.end_m), (p.start_m, p.end_m)) > 0.0
            });
            if !of_its_department {
                self.abs_sum += p.length_m().max(0.0);
                self.n += 1;
            }
        }
    }
}

/// One-to-one pairs of objects and the true facings they stand on (nearest centres first), and
/// the number of facings.
fn match_products<'a>(
    map: &'a SemanticMap,
    truth: &'a Stocking,
) -> (Vec<(&'a MapObject, &'a Facing)>, usize) {
    let mut pairs = Vec::new();
    let mut facings = 0;
    for side in &truth.sides {
        facings += side.facings.len();
        let objects: Vec<&MapObject> = map
            .objects
            .iter()
            .filter(|o| o.shelf == side.shelf && o.side == side.side)
            .collect();
        let mut cands: Vec<(f64, usize, usize)> = Vec::new();
        for (oi, o) in objects.iter().enumerate() {
            for (fi, f) in side.facings.iter().enumerate() {
                let (a, b) = facing_span(f);
                let (lo, hi) = (f.bottom_m, f.bottom_m + f.height_m);
                let inside = o.along_m >= a - MATCH_SLACK_M
                    && o.along_m <= b + MATCH_SLACK_M
                    && o.height_m >= lo - MATCH_SLACK_M
                    && o.height_m <= hi + MATCH_SLACK_M;
                if inside {
                    let d = libm::hypot(o.along_m - 0.5 * (a + b), o.height_m - 0.5 * (lo + hi));
                    cands.push((d, oi, fi));
                }
            }
        }
        cands.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut used_o = vec![false; objects.len()];
        let mut used_f = vec![false; side.facings.len()];
        for (_, oi, fi) in cands {
            if !used_o[oi] && !used_f[fi] {
                used_o[oi] = true;
                used_f[fi] = true;
                pairs.push((objects[oi], &side.facings[fi]));
            }
        }
    }
    (pairs, facings)
}

impl Evaluation {
    /// The figures as a text table for a terminal.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let pct = |x: f64| 100.0 * x;
        let _ = writeln!(
            out,
            "overall department labelling error  {:6.2} %",
            pct(self.overall_department_error)
        );
        let _ = writeln!(
            out,
            "mean department length error        {:6.1} cm ({:.1} %)",
            100.0 * self.mean_department_length_error_m,
            self.mean_department_length_error_pct
        );
        let _ = writeln!(
            out,
            "mean section length error           {:6.1} cm ({:.1} %, {} sections)",
            100.0 * self.mean_section_length_error_m,
            self.mean_section_length_error_pct,
            self.sections_compared
        );
        let _ = writeln!(
            out,
            "products misclassified              {} before segmentation, {} after (of {} matched)",
            self.misclassified_before, self.misclassified_after, self.matched_products
        );
        let _ = writeln!(
            out,
            "detection precision / recall        {:.3} / {:.3} ({} objects, {} facings)",
            self.precision, self.recall, self.detected_objects, self.true_facings
        );
        let _ = writeln!(
            out,
            "\n{:<24} {:>10} {:>10} {:>10}",
            "department", "error %", "true m", "measured m"
        );
        for (id, d) in &self.per_department {
            let err = d
                .labelling_error
                .map_or_else(|| "-".to_string(), |e| format!("{:.1}", pct(e)));
            let label = if d.name == *id {
                id.clone()
            } else {
                format!("{} ({id})", d.name)
            };
            let _ = writeln!(
                out,
                "{label:<24} {err:>10} {:>10.2} {:>10.2}",
                d.true_length_m, d.measured_length_m
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::{SoftLabel, RESULT_FORMAT_VERSION};
    use crate::side::ShelfSide;
    use shared::catalog::Department;
    use shared::geometry::Point2;
    use shared::stock::{Section, STOCK_FORMAT_VERSION};

    fn section(d: &str, a: f64, b: f64) -> Section {
        Section {
            department: d.into(),
            start_m: a,
            end_m: b,
        }
    }

    fn facing(upc: &str, along: f64) -> Facing {
        Facing {
            upc: upc.into(),
            along_m: along,
            bottom_m: 0.3,
            width_m: 0.1,
            height_m: 0.2,
        }
    }

    fn object(upc_before: &str, upc_after: Option<&str>, along: f64) -> MapObject {
        MapObject {
            shelf: 0,
            side: 0,
            along_m: along,
            height_m: 0.4,
            width_m: 0.1,
            object_height_m: 0.2,
            labels: vec![SoftLabel {
                upc: upc_before.into(),
                prob: 1.0,
            }],
            sightings: 1,
            initial_upc: upc_before.into(),
            upc: upc_after.map(str::to_string),
            confidence: 1.0,
            department: String::new(),
            evidence: Vec::new(),
        }
    }

    /// A 4 m side: truth a on [0, 2), b on [2, 4); map a on [0, 2.5), b on [2.5, 4).
    fn case() -> (SemanticMap, Stocking) {
        let start = Point2::new(0.0, 0.0);
        let end = Point2::new(4.0, 0.0);
        let truth = Stocking {
            version: STOCK_FORMAT_VERSION,
            map: "m.yaml".into(),
            catalog: "c".into(),
            sides: vec![SideStock {
                shelf: 0,
                side: 0,
                start,
                end,
                sections: vec![section("a", 0.0, 2.0), section("b", 2.0, 4.0)],
                facings: vec![
                    facing("p1", 0.0),
                    facing("p2", 0.1),
                    facing("p3", 2.0),
                    facing("p4", 2.1),
                ],
                glass: vec![],
            }],
        };
        let sec = |d: &str, a: f64, b: f64| DepartmentSection {
            shelf: 0,
            side: 0,
            department: d.into(),
            start_m: a,
            end_m: b,
        };
        let map = SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: "s".into(),
            run: "r".into(),
            departments: vec![Department {
                id: "a".into(),
                name: "Aisle A".into(),
            }],
            sides: vec![ShelfSide {
                shelf: 0,
                side: 0,
                start,
                end,
            }],
            sections: vec![sec("a", 0.0, 2.5), sec("b", 2.5, 4.0)],
            objects: vec![
                // On p1, right before and after.
                object("p1", Some("p1"), 0.05),
                // On p2, wrong before, right after.
                object("p9", Some("p2"), 0.16),
                // On p3, wrong both times.
                object("p9", None, 2.05),
                // Between facings' reach: a false detection.
                object("p4", Some("p4"), 3.0),
            ],
        };
        (map, truth)
    }

    #[test]
    fn hand_computed_figures() {
        let (map, truth) = case();
        let e = evaluate(&map, &truth).unwrap();
        // 0.5 m of b's 2 m is labelled a: 0.5 / 4 overall, 25 % of b, none of a.
        assert!((e.overall_department_error - 0.125).abs() < 1e-12);
        let a = &e.per_department["a"];
        let b = &e.per_department["b"];
        assert_eq!(a.name, "Aisle A");
        assert_eq!(b.name, "b");
        assert!((a.labelling_error.unwrap()).abs() < 1e-12);
        assert!((b.labelling_error.unwrap() - 0.25).abs() < 1e-12);
        assert!((a.measured_length_m - 2.5).abs() < 1e-12 && (a.true_length_m - 2.0).abs() < 1e-12);
        assert!((b.measured_length_m - 1.5).abs() < 1e-12);
        // Both departments off by 0.5 m: 25 % of 2 m each.
        assert!((e.mean_department_length_error_m - 0.5).abs() < 1e-12);
        assert!((e.mean_department_length_error_pct - 25.0).abs() < 1e-9);
        // Per section the same: a's section 0.5 m long, b's 0.5 m short.
        assert!((e.mean_section_length_error_m - 0.5).abs() < 1e-12);
        assert!((e.mean_section_length_error_pct - 25.0).abs() < 1e-9);
        assert_eq!(e.sections_compared, 2);
        assert_eq!(
            (e.matched_products, e.detected_objects, e.true_facings),
            (3, 4, 4)
        );
        assert_eq!((e.misclassified_before, e.misclassified_after), (2, 1));
        assert!((e.precision - 0.75).abs() < 1e-12 && (e.recall - 0.75).abs() < 1e-12);
        let json = serde_json::to_value(&e).unwrap();
        for key in [
            "overall_department_error",
            "mean_department_length_error_m",
            "misclassified_before",
            "misclassified_after",
            "precision",
            "recall",
            "per_department",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert!(e.table().contains("Aisle A (a)"));
    }

    /// A department's total can be right while each of its sections is wrong; the section
    /// figure sees it, and a section of a department the side does not have counts whole.
    #[test]
    fn section_errors_do_not_cancel_and_spurious_sections_count_whole() {
        let (mut map, mut truth) = case();
        // Truth a [0, 1) b [1, 2) a [2, 4); map a [0, 1.5) b [1.5, 2.5) a [2.5, 4):
        // a's total 3 m is right, b's 1 m too.
        truth.sides[0].sections = vec![
            section("a", 0.0, 1.0),
            section("b", 1.0, 2.0),
            section("a", 2.0, 4.0),
        ];
        let sec = map.sections[0].clone();
        let mk = |d: &str, a: f64, b: f64| DepartmentSection {
            department: d.into(),
            start_m: a,
            end_m: b,
            ..sec.clone()
        };
        map.sections = vec![mk("a", 0.0, 1.5), mk("b", 1.5, 2.5), mk("a", 2.5, 4.0)];
        let e = evaluate(&map, &truth).unwrap();
        assert!(e.mean_department_length_error_m.abs() < 1e-12);
        // 0.5, 0 and 0.5 m off.
        assert!((e.mean_section_length_error_m - 1.0 / 3.0).abs() < 1e-12);
        assert!((e.mean_section_length_error_pct - 100.0 * (0.5 + 0.0 + 0.25) / 3.0).abs() < 1e-9);
        assert_eq!(e.sections_compared, 3);
        // A map section of a department the side does not have: its 0.5 m counts in full.
        map.sections = vec![
            mk("a", 0.0, 1.0),
            mk("b", 1.0, 2.0),
            mk("c", 2.0, 2.5),
            mk("a", 2.5, 4.0),
        ];
        let e = evaluate(&map, &truth).unwrap();
        assert_eq!(e.sections_compared, 4);
        assert!((e.mean_section_length_error_m - (0.0 + 0.0 + 0.5 + 0.5) / 4.0).abs() < 1e-12);
    }

    #[test]
    fn unlabelled_stretches_count_as_wrong_and_empty_truth_is_an_error() {
        let (mut map, mut truth) = case();
        // The map says nothing about [3, 4): 0.5 m labelled a plus 1 m unlabelled, of 4 m.
        map.sections[1].end_m = 3.0;
        let e = evaluate(&map, &truth).unwrap();
        assert!((e.overall_department_error - 0.375).abs() < 1e-12);
        assert!((e.per_department["b"].labelling_error.unwrap() - 0.75).abs() < 1e-12);
        truth.sides[0].sections.clear();
        assert_eq!(evaluate(&map, &truth), Err(EvalError::NoTruth));
    }
}
