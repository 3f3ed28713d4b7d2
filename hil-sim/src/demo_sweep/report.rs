//! The sweep's figures: one row per case and day, read back from the case's folder and its
//! dock, and the distribution of each figure over the seeds.

use super::absent::{absent_placements, Absent};
use super::StoreSize;
use crate::demo::results::{load_semantic, score_against_stock};
use anyhow::{Context, Result};
use semantic::changes::{compare, ChangeTolerances};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// Products listed for the worst seed.
const WORST_PRODUCTS: usize = 8;

/// One day of one case.
#[derive(Debug, Clone, Serialize)]
pub struct DayFigures {
    pub day: usize,
    pub labelling_error: f64,
    pub section_length_error_m: f64,
    pub precision: f64,
    pub recall: f64,
    pub misclassified_before: usize,
    pub misclassified_after: usize,
    /// The change report against the previous day's run (day 2 on).
    pub change_precision: Option<f64>,
    pub change_recall: Option<f64>,
    /// Placed detections, and those of products the side does not stock, most first.
    pub placed: usize,
    pub absent: Vec<Absent>,
}

/// One seed of one store size.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    pub store: &'static str,
    pub seed: u64,
    pub days: Vec<DayFigures>,
}

impl Case {
    /// The figures of the case in `dir` whose runs the dock in `dock_dir` holds as `ids`
    /// (day 1 first), against the case's stockings and catalogue.
    pub fn read(
        dir: &Path,
        store: StoreSize,
        seed: u64,
        ids: &[i64],
        dock_dir: &Path,
    ) -> Result<Self> {
        let (catalog, _) = shared::catalog::load_catalog(&dir.join("catalog"))?;
        let stock = |day: usize| {
            if day <= 1 {
                dir.join("stock.json")
            } else {
                dir.join(format!("day{day}")).join("stock.json")
            }
        };
        let mut days = Vec::new();
        let mut previous: Option<semantic::SemanticMap> = None;
        for (i, &id) in ids.iter().enumerate() {
            let day = i + 1;
            let mut map = load_semantic(dock_dir, id)?;
            map.departments = catalog.departments.clone();
            let truth = crate::stock::load_stocking(&stock(day))?;
            let e = semantic::eval::evaluate(&map, &truth)?;
            let change = match &previous {
                Some(before) => {
                    let detected = compare(before, &map, &ChangeTolerances::default())?;
                    Some(score_against_stock(
                        before,
                        &map,
                        &detected,
                        &stock(day - 1),
                        &stock(day),
                    )?)
                }
                None => None,
            };
            let (placed, absent) = absent_placements(dock_dir, id, &truth, &catalog)
                .with_context(|| format!("{} day {day}", dir.display()))?;
            days.push(DayFigures {
                day,
                labelling_error: e.overall_department_error,
                section_length_error_m: e.mean_section_length_error_m,
                precision: e.precision,
                recall: e.recall,
                misclassified_before: e.misclassified_before,
                misclassified_after: e.misclassified_after,
                change_precision: change.as_ref().map(|c| c.precision),
                change_recall: change.as_ref().map(|c| c.recall),
                placed,
                absent,
            });
            previous = Some(map);
        }
        Ok(Self {
            store: store.name(),
            seed,
            days,
        })
    }
}

/// A whole sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub reprocessed: bool,
    pub days: usize,
    pub cases: Vec<Case>,
}

fn row(store: &str, seed: u64, d: &DayFigures) -> String {
    let change = match (d.change_precision, d.change_recall) {
        (Some(p), Some(r)) => format!("{p:>6.2} {r:>6.2}"),
        _ => format!("{:>6} {:>6}", "-", "-"),
    };
    let absent: usize = d.absent.iter().map(|a| a.count).sum();
    format!(
        "{store:<6} {seed:>6} {:>4} {:>8.2} % {:>7.1} cm {:>6.3} {:>6.3} {:>5} → {:<5} {change} {:>5} / {:<5}\n",
        d.day,
        100.0 * d.labelling_error,
        100.0 * d.section_length_error_m,
        d.precision,
        d.recall,
        d.misclassified_before,
        d.misclassified_after,
        absent,
        d.placed,
    )
}

const HEADER: &str =
    "store    seed  day  labelling    section   prec recall  misclassified  change p/r  absent / placed\n";

/// A case's rows, as printed when it finishes.
pub fn case_line(c: &Case) -> String {
    let mut out = HEADER.to_string();
    for d in &c.days {
        out += &row(c.store, c.seed, d);
    }
    out
}

/// Min, median, max of `v` (empty: none).
fn spread(mut v: Vec<f64>) -> Option<(f64, f64, f64)> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = match n {
        0 => return None,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    };
    Some((v[0], median, v[n - 1]))
}

/// The whole sweep: every row, then per store size each figure's min / median / max over the
/// seeds, the targets' counts, and the worst seed's most misplaced products.
pub fn render(s: &Sweep) -> String {
    let mut out = String::from("\nRecognition sweep\n");
    out += HEADER;
    for c in &s.cases {
        for d in &c.days {
            out += &row(c.store, c.seed, d);
        }
    }
    let mut stores: Vec<&str> = s.cases.iter().map(|c| c.store).collect();
    stores.dedup();
    for store in stores {
        let days: Vec<(u64, &DayFigures)> = s
            .cases
            .iter()
            .filter(|c| c.store == store)
            .flat_map(|c| c.days.iter().map(move |d| (c.seed, d)))
            .collect();
        let _ = writeln!(out, "\n{store}: {} runs", days.len());
        let figure = |out: &mut String, name: &str, v: Vec<f64>, unit: f64, suffix: &str| {
            if let Some((lo, mid, hi)) = spread(v) {
                let _ = writeln!(
                    out,
                    "  {name:<28} min {:>7.2}{suffix}  median {:>7.2}{suffix}  max {:>7.2}{suffix}",
                    lo * unit,
                    mid * unit,
                    hi * unit
                );
            }
        };
        figure(
            &mut out,
            "labelling error",
            days.iter().map(|d| d.1.labelling_error).collect(),
            100.0,
            " %",
        );
        figure(
            &mut out,
            "section length error",
            days.iter().map(|d| d.1.section_length_error_m).collect(),
            100.0,
            " cm",
        );
        figure(
            &mut out,
            "precision",
            days.iter().map(|d| d.1.precision).collect(),
            1.0,
            "",
        );
        figure(
            &mut out,
            "recall",
            days.iter().map(|d| d.1.recall).collect(),
            1.0,
            "",
        );
        figure(
            &mut out,
            "change precision",
            days.iter().filter_map(|d| d.1.change_precision).collect(),
            1.0,
            "",
        );
        figure(
            &mut out,
            "change recall",
            days.iter().filter_map(|d| d.1.change_recall).collect(),
            1.0,
            "",
        );
        let count = |f: &dyn Fn(&DayFigures) -> bool| days.iter().filter(|d| f(d.1)).count();
        let _ = writeln!(
            out,
            "  runs with labelling error ≤ 3 %: {} of {}; precision ≥ 0.95: {}; misclassified after ≤ before: {}",
            count(&|d| d.labelling_error <= 0.03),
            days.len(),
            count(&|d| d.precision >= 0.95),
            count(&|d| d.misclassified_after <= d.misclassified_before),
        );
        if let Some((seed, worst)) = days
            .iter()
            .max_by(|a, b| a.1.labelling_error.total_cmp(&b.1.labelling_error))
        {
            let _ = writeln!(
                out,
                "  worst: seed {seed} day {} ({:.2} %); products most often placed where the side does not stock them:",
                worst.day,
                100.0 * worst.labelling_error
            );
            for a in worst.absent.iter().take(WORST_PRODUCTS) {
                let _ = writeln!(
                    out,
                    "    {:>4} × {} ({}) on {} sides",
                    a.count, a.name, a.upc, a.sides
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn day(error: f64, precision: f64, before: usize, after: usize) -> DayFigures {
        DayFigures {
            day: 1,
            labelling_error: error,
            section_length_error_m: 0.02,
            precision,
            recall: 0.3,
            misclassified_before: before,
            misclassified_after: after,
            change_precision: None,
            change_recall: None,
            placed: 100,
            absent: vec![Absent {
                upc: "1".into(),
                name: "Checker Bran".into(),
                count: 7,
                sides: 2,
            }],
        }
    }

    #[test]
    fn the_summary_counts_targets_and_names_the_worst_seed() {
        let s = Sweep {
            reprocessed: false,
            days: 1,
            cases: vec![
                Case {
                    store: "model",
                    seed: 3,
                    days: vec![day(0.01, 0.97, 20, 20)],
                },
                Case {
                    store: "model",
                    seed: 4,
                    days: vec![day(0.12, 0.90, 20, 25)],
                },
            ],
        };
        let text = render(&s);
        assert!(text.contains("labelling error ≤ 3 %: 1 of 2"), "{text}");
        assert!(text.contains("precision ≥ 0.95: 1"), "{text}");
        assert!(text.contains("misclassified after ≤ before: 1"), "{text}");
        assert!(text.contains("worst: seed 4 day 1 (12.00 %)"), "{text}");
        assert!(text.contains("7 × Checker Bran"), "{text}");
        assert!(
            text.contains("min    1.00 %  median    6.50 %  max   12.00 %"),
            "{text}"
        );
    }

    #[test]
    fn spread_of_nothing_is_none() {
        assert_eq!(spread(vec![]), None);
        assert_eq!(spread(vec![3.0, 1.0, 2.0]), Some((1.0, 2.0, 3.0)));
    }
}
