//! A processed run's figures: the plan's path lengths (Table I), the HIL run's, and the
//! recognition evaluation against the stocking (Tables II–IV, the object `dock eval --json`
//! prints), from the files the dock's semantic job writes under `runs/<run id>/` (C3).

use super::hil::DayRun;
use super::store::Store;
use super::DemoConfig;
use crate::run::Report;
use anyhow::{Context, Result};
use semantic::changes::{self, ChangeScore, Changes};
use semantic::eval::Evaluation;
use serde::Deserialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The plan's lengths, from `plan/report.json`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct PlanFigures {
    pub shelf_length_m: f64,
    pub greedy_length_m: f64,
    pub optimal_length_m: f64,
    pub tour_length_m: f64,
}

/// Everything one day prints.
#[derive(Debug, Clone)]
pub struct Figures {
    pub day: usize,
    pub plan: PlanFigures,
    pub hil: Report,
    pub evaluation: Evaluation,
    pub semantic_map: PathBuf,
    pub evaluation_json: PathBuf,
}

/// Reads the plan's report.
pub fn plan_figures(plan_dir: &Path) -> Result<PlanFigures> {
    let path = plan_dir.join("report.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a plan report", path.display()))
}

/// Evaluates day `day`'s semantic map against that day's stocking and keeps the dock's map
/// picture and the evaluation in the day's folder.
pub fn collect(cfg: &DemoConfig, store: &Store, run: &DayRun, day: usize) -> Result<Figures> {
    let run_dir = dock::jobs::semantic::run_dir(&cfg.dock_dir(), run.dock_id);
    let evaluation = evaluate_run(&run_dir, &cfg.stock_path(day), store)?;
    let day_dir = cfg.day_dir(day);
    let evaluation_json = day_dir.join("evaluation.json");
    std::fs::write(
        &evaluation_json,
        serde_json::to_string_pretty(&evaluation)? + "\n",
    )
    .with_context(|| format!("cannot write {}", evaluation_json.display()))?;
    let semantic_map = day_dir.join("semantic_map.png");
    let from = run_dir.join("semantic_map.png");
    std::fs::copy(&from, &semantic_map)
        .with_context(|| format!("cannot copy {}", from.display()))?;
    Ok(Figures {
        day,
        plan: plan_figures(&cfg.plan_dir())?,
        hil: run.report.clone(),
        evaluation,
        semantic_map,
        evaluation_json,
    })
}

/// `dock eval`'s figures for the run whose results are in `run_dir`, the catalog's department
/// names shown.
pub fn evaluate_run(run_dir: &Path, stock: &Path, store: &Store) -> Result<Evaluation> {
    let path = run_dir.join("semantic.json");
    let mut map = semantic::SemanticMap::load(&path)
        .with_context(|| format!("cannot load the run's semantic map {}", path.display()))?;
    map.departments = store.catalog.departments.clone();
    let truth = crate::stock::load_stocking(stock)?;
    Ok(semantic::eval::evaluate(&map, &truth)?)
}

/// The day's figures as the demo prints them.
pub fn render(f: &Figures) -> String {
    let mut s = String::new();
    let h = &f.hil;
    let _ = writeln!(s, "--- day {} ---", f.day);
    let _ = writeln!(s, "Path lengths (Table I style, contour tour):");
    let _ = writeln!(s, "  shelf        {:>8.1} m", f.plan.shelf_length_m);
    let _ = writeln!(
        s,
        "  planned      {:>8.1} m (greedy {:.1} m, optimal {:.1} m)",
        f.plan.tour_length_m, f.plan.greedy_length_m, f.plan.optimal_length_m
    );
    let _ = writeln!(
        s,
        "  driven       {:>8.1} m ({:+.2} % of planned)",
        h.driven_length_m, h.driven_vs_planned_pct
    );
    let _ = writeln!(s, "HIL run:");
    let _ = writeln!(
        s,
        "  {} in {:.1} s; collisions {}, min clearance {:.3} m",
        if h.finished {
            "finished"
        } else {
            "NOT finished"
        },
        h.duration_s,
        h.collisions,
        h.min_clearance_m
    );
    let _ = writeln!(
        s,
        "  localization error mean (rmse) {:.3} m, max {:.3} m, heading rmse {:.2} deg",
        h.loc_rmse_m, h.loc_max_error_m, h.heading_rmse_deg
    );
    let _ = writeln!(
        s,
        "  coverage {:.1} %, skipped {:.2} m ({} waypoints)",
        100.0 * h.coverage,
        h.skipped_m,
        h.skipped_waypoints
    );
    let _ = writeln!(
        s,
        "  control loop p50 {:.3} ms, p99 {:.3} ms, {} deadline misses in {} cycles; {} frames",
        h.loop_p50_ms, h.loop_p99_ms, h.deadline_misses, h.cycles, h.camera_frames
    );
    let _ = writeln!(s, "Recognition (Tables II-IV style):");
    for line in f.evaluation.table().lines() {
        let _ = writeln!(s, "  {line}");
    }
    let _ = writeln!(s, "semantic map: {}", f.semantic_map.display());
    let _ = writeln!(s, "evaluation:   {}", f.evaluation_json.display());
    s
}

/// Scores the dock's changes from `prev`'s run to `run`'s (`detected`, as its changes API
/// gives them) against the truth: the same comparison of the two days' stockings.
pub fn score_changes(
    cfg: &DemoConfig,
    prev: &DayRun,
    run: &DayRun,
    detected: &serde_json::Value,
) -> Result<ChangeScore> {
    let load = |r: &DayRun| load_semantic(&cfg.dock_dir(), r.dock_id);
    let detected: Changes = serde_json::from_value(detected.clone())
        .context("the dock's changes are not a changes object")?;
    score_against_stock(
        &load(prev)?,
        &load(run)?,
        &detected,
        &cfg.stock_path(prev.day),
        &cfg.stock_path(run.day),
    )
}

/// The semantic map the dock in `dock_dir` wrote for its run `dock_id`.
pub fn load_semantic(dock_dir: &Path, dock_id: i64) -> Result<semantic::SemanticMap> {
    let path = dock::jobs::semantic::run_dir(dock_dir, dock_id).join("semantic.json");
    semantic::SemanticMap::load(&path)
        .with_context(|| format!("cannot load the semantic map {}", path.display()))
}

/// Scores `detected`, the changes from the map `before` to `after`, against the same comparison
/// of the two stockings, each taken as a perfect run's map.
pub fn score_against_stock(
    before: &semantic::SemanticMap,
    after: &semantic::SemanticMap,
    detected: &Changes,
    stock_before: &Path,
    stock_after: &Path,
) -> Result<ChangeScore> {
    let truth_before = crate::stock::load_stocking(stock_before)?;
    let truth_after = crate::stock::load_stocking(stock_after)?;
    let truth = changes::compare(
        &changes::truth_map(&truth_before, before),
        &changes::truth_map(&truth_after, after),
        &detected.tolerances,
    )?;
    Ok(changes::score(detected, &truth))
}

/// The change score as the demo prints it.
pub fn render_change_score(s: &ChangeScore) -> String {
    let mut out = format!(
        "Changes against the restock truth (per shelf side):\n  \
         {} true, {} detected, {} right: precision {:.2}, recall {:.2}, \
         length change off by {:.2} m on average\n",
        s.true_changes,
        s.detected_changes,
        s.matched,
        s.precision,
        s.recall,
        s.mean_length_change_error_m
    );
    let line = |c: &semantic::changes::Change| {
        format!(
            "shelf {} side {} {} {} ({:+.2} m)",
            c.shelf.unwrap_or_default(),
            c.side.unwrap_or_default(),
            c.department_name,
            c.kind.as_str(),
            c.delta_m()
        )
    };
    for c in &s.missed {
        let _ = writeln!(out, "  missed:   {}", line(c));
    }
    for c in &s.spurious {
        let _ = writeln!(out, "  spurious: {}", line(c));
    }
    out
}

/// The run-to-run changes (C4's `/api/v1/runs/{id}/changes`) as a table: store-wide rows
/// ("store") first, then one row per shelf side and department, with lengths before and after,
/// the change and, for a move, how far.
pub fn render_changes(v: &serde_json::Value) -> Result<String> {
    let c: Changes =
        serde_json::from_value(v.clone()).context("the dock's changes are not a changes object")?;
    let mut s = format!(
        "Changes from run {} to run {}:\n",
        c.before_run, c.after_run
    );
    if c.changes.is_empty() {
        s.push_str("  none\n");
        return Ok(s);
    }
    let _ = writeln!(
        s,
        "  {:<14} {:<24} {:<12} {:>8} {:>8} {:>9} {:>8}",
        "where", "department", "change", "before m", "after m", "change m", "moved m"
    );
    for ch in &c.changes {
        let place = match (ch.shelf, ch.side) {
            (Some(shelf), Some(side)) => format!("shelf {shelf} side {side}"),
            _ => "store".to_string(),
        };
        let moved = ch
            .shift_m
            .map_or_else(|| "-".to_string(), |m| format!("{m:+.2}"));
        let _ = writeln!(
            s,
            "  {:<14} {:<24} {:<12} {:>8.2} {:>8.2} {:>+9.2} {:>8}",
            place,
            ch.department_name,
            ch.kind.as_str(),
            ch.before_m,
            ch.after_m,
            ch.delta_m(),
            moved
        );
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hil_report() -> Report {
        Report {
            map: "m.yaml".into(),
            transport: "pty",
            seed: 1,
            people: 2,
            boxes: 1,
            finished: true,
            collisions: 0,
            min_clearance_m: 0.21,
            loc_rmse_m: 0.031,
            loc_max_error_m: 0.094,
            heading_rmse_deg: 0.8,
            coverage: 0.987,
            uncovered_m: 0.5,
            skipped_m: 0.42,
            skipped_waypoints: 2,
            planned_length_m: 71.3,
            driven_length_m: 74.9,
            driven_vs_planned_pct: 5.05,
            duration_s: 160.2,
            loop_p50_ms: 1.234,
            loop_p99_ms: 4.567,
            loop_max_ms: 9.0,
            deadline_misses: 3,
            cycles: 6400,
            obstacle_stops: 1,
            camera_frames: 161,
        }
    }

    fn evaluation() -> Evaluation {
        serde_json::from_str(
            r#"{"overall_department_error":0.125,"mean_department_length_error_m":0.31,
                "mean_department_length_error_pct":7.5,"misclassified_before":14,
                "misclassified_after":5,"matched_products":80,"detected_objects":95,
                "true_facings":120,"precision":0.842,"recall":0.667,
                "per_department":{"soda":{"name":"Soda","labelling_error":0.1,
                  "true_length_m":4.0,"measured_length_m":3.6}}}"#,
        )
        .unwrap()
    }

    #[test]
    fn the_plan_report_gives_the_table_one_lengths() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("report.json"),
            r#"{"map":"m.yaml","mode":"contour","shelf_length_m":52.5,"greedy_length_m":80.1,
               "optimal_length_m":71.3,"tour_length_m":73.0,"waypoints":240}"#,
        )
        .unwrap();
        let p = plan_figures(dir.path()).unwrap();
        assert_eq!(p.shelf_length_m, 52.5);
        assert_eq!(p.tour_length_m, 73.0);
        std::fs::write(dir.path().join("report.json"), "{}").unwrap();
        assert!(plan_figures(dir.path()).is_err());
    }

    #[test]
    fn every_figure_the_demo_promises_is_printed() {
        let f = Figures {
            day: 1,
            plan: PlanFigures {
                shelf_length_m: 52.5,
                greedy_length_m: 80.1,
                optimal_length_m: 71.3,
                tour_length_m: 73.0,
            },
            hil: hil_report(),
            evaluation: evaluation(),
            semantic_map: PathBuf::from("/out/semantic_map.png"),
            evaluation_json: PathBuf::from("/out/evaluation.json"),
        };
        let text = render(&f);
        for want in [
            "52.5 m",
            "73.0 m",
            "74.9 m",
            "+5.05 %",
            "collisions 0",
            "rmse) 0.031 m",
            "max 0.094 m",
            "coverage 98.7 %",
            "skipped 0.42 m",
            "p50 1.234 ms",
            "p99 4.567 ms",
            "3 deadline misses",
            "12.50 %",
            "/out/semantic_map.png",
        ] {
            assert!(text.contains(want), "{want:?} missing from\n{text}");
        }
    }

    #[test]
    fn changes_read_as_a_table() {
        let v: serde_json::Value = serde_json::from_str(
            r#"{"store":"s","before_run":"r1","after_run":"r2",
                "tolerances":{"length_m":0.15,"shift_m":0.3},
                "changes":[
                {"shelf":null,"side":null,"department":"soda","department_name":"Soda",
                 "kind":"grew","before_m":2.0,"after_m":2.35,"shift_m":null},
                {"shelf":1,"side":2,"department":"flu","department_name":"Seasonal Flu",
                 "kind":"moved","before_m":1.2,"after_m":1.2,"shift_m":0.8}]}"#,
        )
        .unwrap();
        let text = render_changes(&v).unwrap();
        assert_eq!(text.lines().count(), 4, "{text}");
        assert!(!text.contains("null"), "{text}");
        assert!(text.contains("run r1 to run r2"), "{text}");
        let soda = text.lines().find(|l| l.contains("Soda")).unwrap();
        assert!(soda.trim_start().starts_with("store"), "{text}");
        assert!(soda.contains("grew") && soda.contains("+0.35"), "{text}");
        let flu = text.lines().find(|l| l.contains("Seasonal Flu")).unwrap();
        assert!(
            flu.contains("shelf 1 side 2") && flu.contains("+0.80"),
            "{text}"
        );
        let none = serde_json::json!({"store":"s","before_run":"a","after_run":"b",
            "tolerances":{"length_m":0.15,"shift_m":0.3},"changes":[]});
        assert!(render_changes(&none).unwrap().contains("none"));
        assert!(render_changes(&serde_json::json!([])).is_err());
    }
}
