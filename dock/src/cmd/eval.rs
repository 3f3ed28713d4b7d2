//! `dock eval RESULT.json --truth stock.json [--catalog DIR] [--json]`, or
//! `dock eval --data DIR --run ID --truth stock.json`: the paper's evaluation figures for one
//! run's semantic map (a file, or the one the dock's semantic job wrote for a run).

use anyhow::{bail, Context, Result};
use semantic::eval::{evaluate, Evaluation};
use semantic::SemanticMap;
use shared::catalog::load_catalog;
use shared::stock::{Stocking, STOCK_FORMAT_VERSION};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run's semantic map result (RESULT.json); or give --data and --run.
    #[arg(required_unless_present = "run", conflicts_with_all = ["data", "run"])]
    pub result: Option<PathBuf>,
    /// The dock's data directory (with --run).
    #[arg(long, requires = "run")]
    pub data: Option<PathBuf>,
    /// A processed run of that dock: its id, or its name when that is unique.
    #[arg(long, requires = "data")]
    pub run: Option<String>,
    /// The stocked store's ground truth (stock.json).
    #[arg(long)]
    pub truth: PathBuf,
    /// Catalog (folder or catalog.json) whose department names to show.
    #[arg(long)]
    pub catalog: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    print!("{}", report(&args)?);
    Ok(())
}

fn report(args: &Args) -> Result<String> {
    let result = match (&args.result, &args.data, &args.run) {
        (Some(r), _, _) => r.clone(),
        (None, Some(d), Some(run)) => dock::jobs::semantic::result_of_run(d, run)?,
        _ => bail!("give RESULT.json, or --data DIR and --run ID"),
    };
    let e = figures(&result, &args.truth, args.catalog.as_deref())?;
    if args.json {
        Ok(format!("{}\n", serde_json::to_string(&e)?))
    } else {
        Ok(e.table())
    }
}

fn figures(result: &Path, truth: &Path, catalog: Option<&Path>) -> Result<Evaluation> {
    let mut map = SemanticMap::load(result)?;
    let text =
        std::fs::read_to_string(truth).with_context(|| format!("reading {}", truth.display()))?;
    let stock: Stocking = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a stocking ground truth", truth.display()))?;
    if stock.version != STOCK_FORMAT_VERSION {
        bail!(
            "{}: stocking format version {} is not supported (this build reads {STOCK_FORMAT_VERSION})",
            truth.display(),
            stock.version
        );
    }
    if let Some(dir) = catalog {
        let (cat, _) = load_catalog(dir)?;
        map.departments = cat.departments;
    }
    Ok(evaluate(&map, &stock)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use semantic::result::RESULT_FORMAT_VERSION;
    use semantic::{DepartmentSection, ShelfSide};
    use shared::geometry::Point2;
    use shared::stock::{Section, SideStock};

    fn write_case(dir: &Path) -> (PathBuf, PathBuf) {
        let (start, end) = (Point2::new(0.0, 0.0), Point2::new(2.0, 0.0));
        let truth = Stocking {
            version: STOCK_FORMAT_VERSION,
            map: "m.yaml".into(),
            catalog: "c".into(),
            sides: vec![SideStock {
                shelf: 0,
                side: 0,
                start,
                end,
                sections: vec![Section {
                    department: "soda".into(),
                    start_m: 0.0,
                    end_m: 2.0,
                }],
                facings: vec![],
                glass: vec![],
            }],
        };
        let map = SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: "s".into(),
            run: "r".into(),
            departments: vec![],
            sides: vec![ShelfSide {
                shelf: 0,
                side: 0,
                start,
                end,
            }],
            sections: vec![
                DepartmentSection {
                    shelf: 0,
                    side: 0,
                    department: "soda".into(),
                    start_m: 0.0,
                    end_m: 1.5,
                },
                DepartmentSection {
                    shelf: 0,
                    side: 0,
                    department: "flu".into(),
                    start_m: 1.5,
                    end_m: 2.0,
                },
            ],
            objects: vec![],
        };
        let r = dir.join("result.json");
        let t = dir.join("stock.json");
        map.save(&r).unwrap();
        std::fs::write(&t, serde_json::to_string(&truth).unwrap()).unwrap();
        (r, t)
    }

    #[test]
    fn prints_the_table_or_one_json_object_and_rejects_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let (result, truth) = write_case(dir.path());
        let mut args = Args {
            result: Some(result.clone()),
            data: None,
            run: None,
            truth: truth.clone(),
            catalog: None,
            json: true,
        };
        let out = report(&args).unwrap();
        let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        // 0.5 m of the 2 m soda stretch is labelled flu.
        assert!((v["overall_department_error"].as_f64().unwrap() - 0.25).abs() < 1e-12);
        assert!(
            (v["per_department"]["soda"]["measured_length_m"]
                .as_f64()
                .unwrap()
                - 1.5)
                .abs()
                < 1e-12
        );
        args.json = false;
        assert!(report(&args).unwrap().contains("25.00 %"));
        std::fs::write(&truth, "{}").unwrap();
        let err = report(&args).unwrap_err().to_string();
        assert!(err.contains("not a stocking"), "{err}");
        args.result = Some(dir.path().join("missing.json"));
        assert!(report(&args).is_err());
        args.result = None;
        args.data = Some(dir.path().to_path_buf());
        args.run = Some("7".into());
        let err = report(&args).unwrap_err().to_string();
        assert!(err.contains("no dock database"), "{err}");
    }
}
