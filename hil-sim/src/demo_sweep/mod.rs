//! `hil-sim demo-sweep`: the demo over many fresh seeds of each store size, as the benchmark of
//! recognition. Each case is a whole `hil-sim demo --no-serve` (store, catalogue, stocking and
//! drive all from the seed) in `OUT/<store>-<seed>/`; the sweep prints per seed the labelling
//! error, the section length error, precision, recall, misclassified before → after, the change
//! report's precision and recall (with `--days 2` or more), the distribution of each over the
//! seeds, and the products most often placed on sides that do not stock them on the worst seed.
//!
//! `--reprocess` reuses the drives already in `OUT/`: each case's dock folder is copied to
//! `OUT/<store>-<seed>/reprocessed/`, its library rebuilt and every frame recognised again by
//! this build, so a dock-side change is measured on the same frames. The headline figures come
//! from fresh drives.

pub mod absent;
pub mod report;
pub mod reprocess;

use crate::demo::{self, DemoArgs, DemoConfig};
use anyhow::{bail, Context, Result};
use semantic::ProjectionConfig;
use std::path::{Path, PathBuf};
use vision::calibrate::CalibrationParams;

/// A store size of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StoreSize {
    /// The paper's model store: 64 products in 6 departments.
    Model,
    /// The paper's real aisle: 500 products in 8 departments.
    Aisle,
}

impl StoreSize {
    pub fn name(self) -> &'static str {
        match self {
            StoreSize::Model => "model",
            StoreSize::Aisle => "aisle",
        }
    }

    /// (products, departments).
    pub fn catalogue(self) -> (usize, usize) {
        match self {
            StoreSize::Model => (64, 6),
            StoreSize::Aisle => (500, 8),
        }
    }
}

/// Flags of `hil-sim demo-sweep`.
#[derive(clap::Parser, Debug, Clone)]
#[command(name = "hil-sim demo-sweep")]
pub struct SweepArgs {
    /// Seeds: a range `A-B` (inclusive) or a comma-separated list.
    #[arg(long, default_value = "101-110")]
    pub seeds: String,
    /// Store sizes, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "model,aisle")]
    pub stores: Vec<StoreSize>,
    /// Days per case; from 2 on the change report is scored too.
    #[arg(long, default_value_t = 1)]
    pub days: usize,
    /// The demo's `--speedup` (the drive runs in real time).
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Folder of the cases (`OUT/<store>-<seed>/`) and `OUT/sweep.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Re-run the dock's processing with this build on the frames the cases in OUT already
    /// hold, instead of driving.
    #[arg(long)]
    pub reprocess: bool,
    /// The robot binary (default: next to this one).
    #[arg(long)]
    pub robot_bin: Option<PathBuf>,
    /// With --reprocess: the library calibration's null scenes (0: no calibration).
    #[arg(long, default_value_t = CalibrationParams::default().scenes, requires = "reprocess")]
    pub calibration_scenes: usize,
    /// With --reprocess: the size check's largest box-to-catalogue size ratio (a large value
    /// turns it off).
    #[arg(long, default_value_t = ProjectionConfig::default().max_size_ratio, requires = "reprocess")]
    pub max_size_ratio: f64,
}

/// The seeds `spec` names: `A-B` or `A,B,C`.
pub fn parse_seeds(spec: &str) -> Result<Vec<u64>> {
    let bad = || format!("--seeds {spec:?}: expected A-B or a comma-separated list of seeds");
    let seeds: Vec<u64> = match spec.split_once('-') {
        Some((a, b)) => {
            let (a, b): (u64, u64) = (
                a.trim().parse().with_context(bad)?,
                b.trim().parse().with_context(bad)?,
            );
            if a > b {
                bail!(bad());
            }
            (a..=b).collect()
        }
        None => spec
            .split(',')
            .map(|s| s.trim().parse::<u64>())
            .collect::<Result<_, _>>()
            .with_context(bad)?,
    };
    if seeds.is_empty() {
        bail!(bad());
    }
    Ok(seeds)
}

/// The folder of one case.
pub fn case_dir(out: &Path, store: StoreSize, seed: u64) -> PathBuf {
    out.join(format!("{}-{seed}", store.name()))
}

/// Runs the sweep and prints its report; writes `OUT/sweep.json`.
pub fn run(args: &SweepArgs) -> Result<report::Sweep> {
    let seeds = parse_seeds(&args.seeds)?;
    anyhow::ensure!(!args.stores.is_empty(), "--stores: name at least one size");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut cases = Vec::new();
    for &store in &args.stores {
        for &seed in &seeds {
            let dir = case_dir(&args.out, store, seed);
            println!("== {} seed {seed} ({})", store.name(), dir.display());
            let case = if args.reprocess {
                reprocess::case(&dir, store, seed, &reprocess::Settings::of(args))?
            } else {
                drive_case(args, &dir, store, seed)?
            };
            print!("{}", report::case_line(&case));
            cases.push(case);
        }
    }
    let sweep = report::Sweep {
        reprocessed: args.reprocess,
        days: args.days,
        cases,
    };
    let path = args.out.join(if args.reprocess {
        "sweep-reprocessed.json"
    } else {
        "sweep.json"
    });
    std::fs::write(&path, serde_json::to_string_pretty(&sweep)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    print!("{}", report::render(&sweep));
    println!("sweep: {}", path.display());
    Ok(sweep)
}

/// One fresh demo, then its figures read back from its folder.
fn drive_case(args: &SweepArgs, dir: &Path, store: StoreSize, seed: u64) -> Result<report::Case> {
    let (products, departments) = store.catalogue();
    // The demo's own defaults for everything the sweep does not set.
    let mut demo_args = <DemoArgs as clap::Parser>::try_parse_from(["hil-sim demo"])?;
    demo_args.no_serve = true;
    demo_args.seed = seed;
    demo_args.products = products;
    demo_args.departments = departments;
    demo_args.days = args.days;
    demo_args.speedup = args.speedup;
    demo_args.out = dir.to_path_buf();
    demo_args.robot_bin = args.robot_bin.clone();
    let cfg = DemoConfig::from_args(&demo_args)?;
    let outcome = demo::run(&cfg).with_context(|| format!("{} seed {seed}", store.name()))?;
    let ids: Vec<i64> = outcome.runs.iter().map(|r| r.dock_id).collect();
    report::Case::read(dir, store, seed, &ids, &cfg.dock_dir())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_a_range_or_a_list() {
        assert_eq!(parse_seeds("101-104").unwrap(), vec![101, 102, 103, 104]);
        assert_eq!(parse_seeds("4711, 9876").unwrap(), vec![4711, 9876]);
        assert_eq!(parse_seeds("7").unwrap(), vec![7]);
        for bad in ["", "5-3", "a-b", "1,,2", "1-"] {
            let err = parse_seeds(bad).unwrap_err().to_string();
            assert!(err.contains("--seeds"), "{bad}: {err}");
        }
    }

    #[test]
    fn cases_live_under_their_store_and_seed() {
        assert_eq!(
            case_dir(Path::new("/s"), StoreSize::Aisle, 3),
            Path::new("/s/aisle-3")
        );
        assert_eq!(StoreSize::Aisle.catalogue(), (500, 8));
        assert_eq!(StoreSize::Model.catalogue(), (64, 6));
    }
}
