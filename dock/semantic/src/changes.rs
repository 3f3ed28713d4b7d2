//! Run-to-run changes of floor space (the paper's motivation, issue 7): which departments grew,
//! shrank, appeared, disappeared or moved between two semantic maps of one store, per shelf side
//! and store-wide.

use crate::result::{DepartmentSection, SemanticMap};
use serde::{Deserialize, Serialize};
use shared::geometry::Point2;
use shared::stock::Stocking;
use std::collections::{BTreeMap, BTreeSet};

/// How much difference counts as a change; below these a department is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChangeTolerances {
    /// Length difference (m) below which a department neither grew nor shrank; also the
    /// length below which it counts as absent.
    pub length_m: f64,
    /// Shift of a department's centre (m) below which it did not move.
    pub shift_m: f64,
}

impl Default for ChangeTolerances {
    /// About one product facing: segmentation boundaries wander by that much between runs of
    /// an unchanged store.
    fn default() -> Self {
        Self {
            length_m: 0.10,
            shift_m: 0.20,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChangeKind {
    Grew,
    Shrank,
    Appeared,
    Disappeared,
    Moved,
}

impl ChangeKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ChangeKind::Grew => "grew",
            ChangeKind::Shrank => "shrank",
            ChangeKind::Appeared => "appeared",
            ChangeKind::Disappeared => "disappeared",
            ChangeKind::Moved => "moved",
        }
    }
}

/// One department's change, store-wide (`shelf`/`side` absent) or on one shelf side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    pub shelf: Option<usize>,
    pub side: Option<usize>,
    pub department: String,
    pub department_name: String,
    pub kind: ChangeKind,
    /// Linear length before and after, metres.
    pub before_m: f64,
    pub after_m: f64,
    /// How far the department's length-weighted centre moved, metres: signed along the side
    /// for a side, the map-frame distance store-wide; absent unless it is on both runs.
    pub shift_m: Option<f64>,
}

impl Change {
    pub fn delta_m(&self) -> f64 {
        self.after_m - self.before_m
    }
}

/// The changes from `before_run` to `after_run` of `store`: store-wide rows first, then per
/// side, each ordered by department.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Changes {
    pub store: String,
    pub before_run: String,
    pub after_run: String,
    pub tolerances: ChangeTolerances,
    pub changes: Vec<Change>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChangeError {
    #[error("the maps are of different stores ({before:?} and {after:?})")]
    DifferentStores { before: String, after: String },
    #[error("tolerances must be finite and not negative (length {length_m}, shift {shift_m})")]
    BadTolerances { length_m: f64, shift_m: f64 },
}

/// A department's footprint in one scope: total length, and the length-weighted sums of the
/// section centres (along the side, and in the map frame).
#[derive(Debug, Clone, Copy, Default)]
struct Footprint {
    length: f64,
    along: f64,
    xy: Point2,
}

impl Footprint {
    fn add(&mut self, len: f64, along: f64, xy: Point2) {
        self.length += len;
        self.along += len * along;
        self.xy = self.xy + xy * len;
    }

    fn centre_along(&self) -> f64 {
        self.along / self.length
    }

    fn centre_xy(&self) -> Point2 {
        self.xy * (1.0 / self.length)
    }
}

type Scope = Option<(usize, usize)>;

fn footprints(map: &SemanticMap) -> BTreeMap<(Scope, String), Footprint> {
    let mut out: BTreeMap<(Scope, String), Footprint> = BTreeMap::new();
    for s in &map.sections {
        let len = s.length_m();
        if len <= 0.0 || !len.is_finite() {
            continue;
        }
        let mid = 0.5 * (s.start_m + s.end_m);
        // A section on a side the map does not list still counts, without a map position.
        let xy = map
            .sides
            .iter()
            .find(|x| x.shelf == s.shelf && x.side == s.side)
            .map_or(Point2::new(0.0, 0.0), |side| side.point_at(mid));
        for scope in [None, Some((s.shelf, s.side))] {
            out.entry((scope, s.department.clone()))
                .or_default()
                .add(len, mid, xy);
        }
    }
    out
}

/// Compares two semantic maps of one store.
pub fn compare(
    before: &SemanticMap,
    after: &SemanticMap,
    tol: &ChangeTolerances,
) -> Result<Changes, ChangeError> {
    if before.store != after.store {
        return Err(ChangeError::DifferentStores {
            before: before.store.clone(),
            after: after.store.clone(),
        });
    }
    let valid = |v: f64| v.is_finite() && v >= 0.0;
    if !valid(tol.length_m) || !valid(tol.shift_m) {
        return Err(ChangeError::BadTolerances {
            length_m: tol.length_m,
            shift_m: tol.shift_m,
        });
    }
    let (a, b) = (footprints(before), footprints(after));
    let keys: BTreeSet<&(Scope, String)> = a.keys().chain(b.keys()).collect();
    let mut changes = Vec::new();
    for key in keys {
        let (scope, dept) = key;
        let fa = a.get(key).copied().unwrap_or_default();
        let fb = b.get(key).copied().unwrap_or_default();
        let present_a = fa.length > tol.length_m;
        let present_b = fb.length > tol.length_m;
        let shift = (fa.length > 0.0 && fb.length > 0.0).then(|| match scope {
            Some(_) => fb.centre_along() - fa.centre_along(),
            None => fb.centre_xy().dist(fa.centre_xy()),
        });
        let delta = fb.length - fa.length;
        let kind = match (present_a, present_b) {
            (false, false) => None,
            (false, true) => Some(ChangeKind::Appeared),
            (true, false) => Some(ChangeKind::Disappeared),
            (true, true) if delta > tol.length_m => Some(ChangeKind::Grew),
            (true, true) if delta < -tol.length_m => Some(ChangeKind::Shrank),
            (true, true) => shift
                .filter(|s| s.abs() > tol.shift_m)
                .map(|_| ChangeKind::Moved),
        };
        if let Some(kind) = kind {
            changes.push(Change {
                shelf: scope.map(|s| s.0),
                side: scope.map(|s| s.1),
                department: dept.clone(),
                department_name: after
                    .departments
                    .iter()
                    .chain(&before.departments)
                    .find(|d| &d.id == dept)
                    .map_or_else(|| dept.clone(), |d| d.name.clone()),
                kind,
                before_m: fa.length,
                after_m: fb.length,
                shift_m: shift,
            });
        }
    }
    Ok(Changes {
        store: after.store.clone(),
        before_run: before.run.clone(),
        after_run: after.run.clone(),
        tolerances: *tol,
        changes,
    })
}

/// RFC 4180 CSV with a header row; empty shelf/side for store-wide rows, metres to the
/// millimetre.
pub fn changes_csv(c: &Changes) -> String {
    use crate::export::csv_field;
    let mut out = String::from(
        "store,before_run,after_run,shelf,side,department,kind,before_m,after_m,delta_m,shift_m\r\n",
    );
    let opt = |v: Option<usize>| v.map(|v| v.to_string()).unwrap_or_default();
    for r in &c.changes {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{:.3},{:.3},{:.3},{}\r\n",
            csv_field(&c.store),
            csv_field(&c.before_run),
            csv_field(&c.after_run),
            opt(r.shelf),
            opt(r.side),
            csv_field(&r.department),
            r.kind.as_str(),
            r.before_m,
            r.after_m,
            r.delta_m(),
            r.shift_m.map(|s| format!("{s:.3}")).unwrap_or_default(),
        ));
    }
    out
}

/// What a perfect run of `like`'s store would have mapped of `truth`: the stocking's department
/// sections, with `like`'s store, sides and departments (so [`compare`] treats it as a run).
pub fn truth_map(truth: &Stocking, like: &SemanticMap) -> SemanticMap {
    let sections = truth
        .sides
        .iter()
        .flat_map(|side| {
            side.sections.iter().map(|s| DepartmentSection {
                shelf: side.shelf,
                side: side.side,
                department: s.department.clone(),
                start_m: s.start_m,
                end_m: s.end_m,
            })
        })
        .collect();
    SemanticMap {
        version: like.version,
        store: like.store.clone(),
        run: format!("truth of {}", like.run),
        departments: like.departments.clone(),
        sides: like.sides.clone(),
        sections,
        objects: Vec::new(),
    }
}

/// Detected run-to-run changes against the true ones (both from [`compare`], the truth's
/// from [`truth_map`]s of the two stockings), per shelf side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeScore {
    /// Per-side changes in the truth.
    pub true_changes: usize,
    /// Per-side changes the runs show.
    pub detected_changes: usize,
    /// Detected changes with a true one of the same department on the same side in the same
    /// direction (grew or appeared; shrank or disappeared; moved).
    pub matched: usize,
    pub precision: f64,
    pub recall: f64,
    /// Mean over the matched changes of |detected − true| change of length, metres.
    pub mean_length_change_error_m: f64,
    /// True changes no run showed, and changes shown that did not happen.
    pub missed: Vec<Change>,
    pub spurious: Vec<Change>,
}

/// Which way a change went, for matching: growing and appearing are one direction.
fn direction(k: ChangeKind) -> u8 {
    match k {
        ChangeKind::Grew | ChangeKind::Appeared => 0,
        ChangeKind::Shrank | ChangeKind::Disappeared => 1,
        ChangeKind::Moved => 2,
    }
}

/// Scores `detected` against `truth`, side by side (store-wide rows follow from those).
pub fn score(detected: &Changes, truth: &Changes) -> ChangeScore {
    let key = |c: &Change| {
        c.shelf
            .zip(c.side)
            .map(|(shelf, side)| (shelf, side, c.department.clone(), direction(c.kind)))
    };
    let truth_by_key: BTreeMap<_, &Change> = truth
        .changes
        .iter()
        .filter_map(|c| key(c).map(|k| (k, c)))
        .collect();
    let detected_by_key: BTreeMap<_, &Change> = detected
        .changes
        .iter()
        .filter_map(|c| key(c).map(|k| (k, c)))
        .collect();
    let mut errors = Vec::new();
    let mut spurious = Vec::new();
    for (k, d) in &detected_by_key {
        match truth_by_key.get(k) {
            Some(t) => errors.push((d.delta_m() - t.delta_m()).abs()),
            None => spurious.push((*d).clone()),
        }
    }
    let missed: Vec<Change> = truth_by_key
        .iter()
        .filter(|(k, _)| !detected_by_key.contains_key(*k))
        .map(|(_, t)| (*t).clone())
        .collect();
    let ratio = |a: usize, b: usize| if b == 0 { 1.0 } else { a as f64 / b as f64 };
    ChangeScore {
        true_changes: truth_by_key.len(),
        detected_changes: detected_by_key.len(),
        matched: errors.len(),
        precision: ratio(errors.len(), detected_by_key.len()),
        recall: ratio(errors.len(), truth_by_key.len()),
        mean_length_change_error_m: if errors.is_empty() {
            0.0
        } else {
            errors.iter().sum::<f64>() / errors.len() as f64
        },
        missed,
        spurious,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::RESULT_FORMAT_VERSION;
    use crate::side::ShelfSide;
    use shared::catalog::Department;

    fn section(side: usize, department: &str, start_m: f64, end_m: f64) -> DepartmentSection {
        DepartmentSection {
            shelf: 0,
            side,
            department: department.into(),
            start_m,
            end_m,
        }
    }

    /// Two 6 m sides of one shelf, facing opposite ways.
    fn map(run: &str, sections: Vec<DepartmentSection>) -> SemanticMap {
        let side = |side, start: (f64, f64), end: (f64, f64)| ShelfSide {
            shelf: 0,
            side,
            start: Point2::new(start.0, start.1),
            end: Point2::new(end.0, end.1),
        };
        SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: "s1".into(),
            run: run.into(),
            departments: ["soda", "chips", "flu", "pets"]
                .iter()
                .map(|d| Department {
                    id: (*d).into(),
                    name: d.to_uppercase(),
                })
                .collect(),
            sides: vec![
                side(0, (0.0, 0.0), (6.0, 0.0)),
                side(1, (6.0, 1.0), (0.0, 1.0)),
            ],
            sections,
            objects: vec![],
        }
    }

    fn find<'a>(c: &'a Changes, side: Option<usize>, dept: &str) -> Option<&'a Change> {
        c.changes
            .iter()
            .find(|x| x.side == side && x.department == dept)
    }

    #[test]
    fn an_unchanged_store_within_tolerance_has_no_changes() {
        let a = map(
            "r1",
            vec![section(0, "soda", 0.0, 3.0), section(0, "chips", 3.0, 6.0)],
        );
        let b = map(
            "r2",
            vec![
                section(0, "soda", 0.0, 3.05),
                section(0, "chips", 3.05, 6.0),
            ],
        );
        let c = compare(&a, &b, &ChangeTolerances::default()).unwrap();
        assert!(c.changes.is_empty(), "{:?}", c.changes);
        assert_eq!((c.before_run.as_str(), c.after_run.as_str()), ("r1", "r2"));
    }

    #[test]
    fn each_kind_of_change_is_found_per_side_and_store_wide() {
        let a = map(
            "r1",
            vec![
                section(0, "soda", 0.0, 2.0),
                section(0, "chips", 2.0, 6.0),
                section(1, "flu", 0.0, 2.0),
                section(1, "pets", 4.0, 6.0),
            ],
        );
        let b = map(
            "r2",
            vec![
                // soda grows by 1 m into chips, which shrinks.
                section(0, "soda", 0.0, 3.0),
                section(0, "chips", 3.0, 6.0),
                // flu slides 2 m along side 1 keeping its length; pets leaves side 1 for side 0.
                section(1, "flu", 2.0, 4.0),
                section(0, "pets", 6.0, 6.0),
            ],
        );
        let c = compare(&a, &b, &ChangeTolerances::default()).unwrap();
        let soda = find(&c, Some(0), "soda").unwrap();
        assert_eq!(soda.kind, ChangeKind::Grew);
        assert!((soda.before_m - 2.0).abs() < 1e-9 && (soda.after_m - 3.0).abs() < 1e-9);
        assert!((soda.delta_m() - 1.0).abs() < 1e-9);
        assert_eq!(find(&c, Some(0), "chips").unwrap().kind, ChangeKind::Shrank);
        let flu = find(&c, Some(1), "flu").unwrap();
        assert_eq!(flu.kind, ChangeKind::Moved);
        assert!((flu.shift_m.unwrap() - 2.0).abs() < 1e-9);
        // Store-wide, flu moved by 2 m in the map too.
        let flu_all = find(&c, None, "flu").unwrap();
        assert_eq!(flu_all.kind, ChangeKind::Moved);
        assert!((flu_all.shift_m.unwrap() - 2.0).abs() < 1e-9);
        // A zero-length section is no presence: pets disappeared from side 1 and the store.
        let pets = find(&c, Some(1), "pets").unwrap();
        assert_eq!(pets.kind, ChangeKind::Disappeared);
        assert_eq!(pets.after_m, 0.0);
        assert_eq!(pets.shift_m, None);
        assert_eq!(
            find(&c, None, "pets").unwrap().kind,
            ChangeKind::Disappeared
        );
        assert!(find(&c, Some(0), "pets").is_none());

        let back = compare(&b, &a, &ChangeTolerances::default()).unwrap();
        assert_eq!(
            find(&back, None, "pets").unwrap().kind,
            ChangeKind::Appeared
        );
        assert_eq!(
            find(&back, Some(0), "soda").unwrap().kind,
            ChangeKind::Shrank
        );
        assert_eq!(find(&back, Some(1), "flu").unwrap().shift_m, Some(-2.0));
        assert_eq!(find(&c, Some(0), "soda").unwrap().department_name, "SODA");
    }

    #[test]
    fn a_department_changing_sides_moves_store_wide() {
        let a = map("r1", vec![section(0, "soda", 0.0, 2.0)]);
        let b = map("r2", vec![section(1, "soda", 0.0, 2.0)]);
        let c = compare(&a, &b, &ChangeTolerances::default()).unwrap();
        assert_eq!(
            find(&c, Some(0), "soda").unwrap().kind,
            ChangeKind::Disappeared
        );
        assert_eq!(
            find(&c, Some(1), "soda").unwrap().kind,
            ChangeKind::Appeared
        );
        let all = find(&c, None, "soda").unwrap();
        assert_eq!(all.kind, ChangeKind::Moved);
        // Centre (1, 0) before, (5, 1) after.
        assert!((all.shift_m.unwrap() - 17f64.sqrt()).abs() < 1e-9);
    }

    fn stocking(sections: &[(usize, &str, f64, f64)]) -> Stocking {
        let side = |k: usize| shared::stock::SideStock {
            shelf: 0,
            side: k,
            start: Point2::new(0.0, k as f64),
            end: Point2::new(6.0, k as f64),
            sections: sections
                .iter()
                .filter(|s| s.0 == k)
                .map(|s| shared::stock::Section {
                    department: s.1.into(),
                    start_m: s.2,
                    end_m: s.3,
                })
                .collect(),
            facings: vec![],
            glass: vec![],
        };
        Stocking {
            version: 1,
            map: "m.yaml".into(),
            catalog: "c".into(),
            sides: vec![side(0), side(1)],
        }
    }

    #[test]
    fn detected_changes_are_scored_against_the_restocked_truth() {
        let tol = ChangeTolerances::default();
        // Truth: soda grows 1 m into chips on side 0; flu slides along side 1.
        let day1 = stocking(&[
            (0, "soda", 0.0, 2.0),
            (0, "chips", 2.0, 6.0),
            (1, "flu", 0.0, 2.0),
            (1, "pets", 2.0, 6.0),
        ]);
        let day2 = stocking(&[
            (0, "soda", 0.0, 3.0),
            (0, "chips", 3.0, 6.0),
            (1, "pets", 0.0, 4.0),
            (1, "flu", 4.0, 6.0),
        ]);
        // The runs: soda's growth seen as 0.8 m, chips' shrinking as 0.9 m, flu's move seen,
        // and pets, which moved, seen to shrink.
        let run1 = map(
            "r1",
            vec![
                section(0, "soda", 0.0, 2.0),
                section(0, "chips", 2.0, 6.0),
                section(1, "flu", 0.0, 2.0),
                section(1, "pets", 2.0, 6.0),
            ],
        );
        let run2 = map(
            "r2",
            vec![
                section(0, "soda", 0.0, 2.8),
                section(0, "chips", 2.9, 6.0),
                section(1, "pets", 0.0, 3.5),
                section(1, "flu", 4.0, 6.0),
            ],
        );
        let truth = compare(&truth_map(&day1, &run1), &truth_map(&day2, &run2), &tol).unwrap();
        // soda grew, chips shrank, flu and pets moved.
        assert_eq!(truth.changes.iter().filter(|c| c.side.is_some()).count(), 4);
        let detected = compare(&run1, &run2, &tol).unwrap();
        let s = score(&detected, &truth);
        assert_eq!(s.true_changes, 4);
        assert_eq!(s.detected_changes, 4);
        assert_eq!(s.matched, 3);
        assert_eq!(s.spurious.len(), 1);
        assert_eq!(s.spurious[0].department, "pets");
        assert_eq!(s.missed.len(), 1);
        assert_eq!(
            (s.missed[0].department.as_str(), s.missed[0].kind),
            ("pets", ChangeKind::Moved)
        );
        assert!((s.precision - 0.75).abs() < 1e-12 && (s.recall - 0.75).abs() < 1e-12);
        // |0.8 − 1| for soda, |−0.9 − (−1)| for chips, 0 for flu: 0.1 m on average.
        assert!((s.mean_length_change_error_m - 0.1).abs() < 1e-9, "{s:?}");
        // A perfect run scores 1, 1, 0.
        let perfect = score(&truth, &truth);
        assert_eq!((perfect.precision, perfect.recall), (1.0, 1.0));
        assert_eq!(perfect.mean_length_change_error_m, 0.0);
    }

    #[test]
    fn tolerances_decide_what_counts() {
        let a = map("r1", vec![section(0, "soda", 0.0, 2.0)]);
        let b = map("r2", vec![section(0, "soda", 0.0, 2.3)]);
        let loose = ChangeTolerances {
            length_m: 0.5,
            shift_m: 0.5,
        };
        assert!(compare(&a, &b, &loose).unwrap().changes.is_empty());
        let tight = compare(&a, &b, &ChangeTolerances::default()).unwrap();
        assert_eq!(tight.changes.len(), 2, "{:?}", tight.changes);
        assert!(tight.changes.iter().all(|c| c.kind == ChangeKind::Grew));
    }

    #[test]
    fn bad_input_is_an_error() {
        let a = map("r1", vec![]);
        let mut b = map("r2", vec![]);
        let bad = ChangeTolerances {
            length_m: f64::NAN,
            shift_m: 0.1,
        };
        assert!(matches!(
            compare(&a, &b, &bad),
            Err(ChangeError::BadTolerances { .. })
        ));
        b.store = "elsewhere".into();
        assert!(matches!(
            compare(&a, &b, &ChangeTolerances::default()),
            Err(ChangeError::DifferentStores { .. })
        ));
    }

    #[test]
    fn csv_has_one_row_per_change() {
        let a = map("r1", vec![section(0, "soda", 0.0, 2.0)]);
        let b = map("r,2", vec![section(0, "soda", 0.0, 3.0)]);
        let c = compare(&a, &b, &ChangeTolerances::default()).unwrap();
        let csv = changes_csv(&c);
        let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(
            lines[1],
            "s1,r1,\"r,2\",,,soda,grew,2.000,3.000,1.000,0.500"
        );
        assert_eq!(
            lines[2],
            "s1,r1,\"r,2\",0,0,soda,grew,2.000,3.000,1.000,0.500"
        );
    }
}
