//! A case's frames processed again by this build: its dock folder copied, the store's library
//! rebuilt from its catalogue, every `recognize` job set pending and the `semantic` jobs
//! dropped (the last frame queues them again), then the dock served on the copy until each run
//! is processed.

use super::report::Case;
use super::{StoreSize, SweepArgs};
use crate::demo::dock::Dock;
use crate::demo::wait::{wait_processed, WaitLimits};
use anyhow::{Context, Result};
use semantic::ProjectionConfig;
use std::path::Path;
use vision::calibrate::CalibrationParams;
use vision::library::{BuildParams, Library};

/// The copy's folder inside the case's.
pub const REPROCESSED: &str = "reprocessed";

/// What the dock-side processing is run with.
#[derive(Debug, Clone)]
pub struct Settings {
    pub build: BuildParams,
    pub projection: ProjectionConfig,
}

impl Settings {
    pub fn of(args: &SweepArgs) -> Self {
        Self {
            build: BuildParams {
                calibration: CalibrationParams {
                    scenes: args.calibration_scenes,
                    ..CalibrationParams::default()
                },
                ..BuildParams::default()
            },
            projection: ProjectionConfig {
                max_size_ratio: args.max_size_ratio,
                ..ProjectionConfig::default()
            },
        }
    }
}

/// Re-processes the case in `dir` and reads its figures from the copy.
pub fn case(dir: &Path, store: StoreSize, seed: u64, settings: &Settings) -> Result<Case> {
    let from = dir.join("dock");
    anyhow::ensure!(
        from.join("dock.sqlite").is_file(),
        "{}: no dock folder with a database: drive the case first (without --reprocess)",
        dir.display()
    );
    let to = dir.join(REPROCESSED).join("dock");
    if to.exists() {
        std::fs::remove_dir_all(&to).with_context(|| format!("cannot remove {}", to.display()))?;
    }
    copy_tree(&from, &to)?;
    let runs = reset(&to, &settings.build)?;
    let dock = Dock::open_with(&to, 0, settings.projection)?;
    for (i, &(id, frames)) in runs.iter().enumerate() {
        let label = format!("reprocess day {}", i + 1);
        wait_processed(&dock.api(), id, &label, WaitLimits::for_frames(frames))?;
    }
    dock.stop()?;
    let ids: Vec<i64> = runs.iter().map(|r| r.0).collect();
    Case::read(dir, store, seed, &ids, &to)
}

/// Rebuilds every store's library and queues every frame again; the runs, oldest first, with
/// their frame counts.
fn reset(data: &Path, build: &BuildParams) -> Result<Vec<(i64, u64)>> {
    let stores = data.join("stores");
    for entry in
        std::fs::read_dir(&stores).with_context(|| format!("cannot read {}", stores.display()))?
    {
        let dir = entry?.path();
        let catalog = dir.join("catalog").join("catalog.json");
        if catalog.is_file() {
            let lib = Library::from_catalog(&catalog, build)
                .with_context(|| format!("cannot rebuild the library of {}", dir.display()))?;
            lib.save(&dir.join("library.bin"))?;
        }
    }
    let conn = dock::db::open(&dock::server::db_path(data))?;
    conn.execute_batch(
        "UPDATE jobs SET state = 'pending', attempts = 0, lease_holder = NULL,
                lease_expires_ms = NULL, last_error = NULL, finished_ms = NULL, run_after_ms = 0
         WHERE kind = 'recognize';
         DELETE FROM jobs WHERE kind = 'semantic';",
    )?;
    let mut stmt = conn.prepare(
        "SELECT r.id, (SELECT count(*) FROM jobs j WHERE j.run_id = r.id AND j.kind = 'recognize')
         FROM runs r ORDER BY r.id",
    )?;
    let runs = stmt
        .query_map([], |r| {
            Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)? as u64))
        })?
        .collect::<Result<Vec<_>, _>>()?;
    Ok(runs)
}

fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    for entry in
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?
    {
        let entry = entry?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if entry.file_type()?.is_dir() {
            copy_tree(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst)
                .with_context(|| format!("cannot copy {} to {}", src.display(), dst.display()))?;
        }
    }
    Ok(())
}
