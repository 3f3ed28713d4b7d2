//! What the viewer reads of a run: its row, its semantic map (`DIR/runs/<run>/semantic.json`,
//! written by the processing), the previous processed run of its store, the driven path from the
//! frames table, and the store profile under `DIR/stores/<store>/`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OptionalExtension};
use semantic::SemanticMap;

use crate::api::error::ApiError;

/// A run as the viewer needs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunRow {
    pub id: i64,
    pub name: String,
    pub robot: String,
    pub created_ms: i64,
}

const RUN_SELECT: &str = "SELECT r.id, r.name, b.name, r.created_ms
     FROM runs r JOIN robots b ON b.id = r.robot_id";

fn run_of(r: &rusqlite::Row<'_>) -> rusqlite::Result<RunRow> {
    Ok(RunRow {
        id: r.get(0)?,
        name: r.get(1)?,
        robot: r.get(2)?,
        created_ms: r.get(3)?,
    })
}

pub fn run_row(c: &Connection, id: i64) -> Result<Option<RunRow>, ApiError> {
    Ok(
        c.query_row(&format!("{RUN_SELECT} WHERE r.id = ?1"), [id], run_of)
            .optional()?,
    )
}

pub fn all_runs(c: &Connection) -> Result<Vec<RunRow>, ApiError> {
    let mut st = c.prepare(&format!("{RUN_SELECT} ORDER BY r.id"))?;
    let rows = st.query_map([], run_of)?;
    Ok(rows.collect::<Result<_, _>>()?)
}

/// The robot's driven path: the posed frames' positions in time order.
pub fn driven_path(c: &Connection, run: i64) -> Result<Vec<(f64, f64)>, ApiError> {
    let mut st = c.prepare(
        "SELECT f.x, f.y FROM frames f JOIN segments s ON s.id = f.segment_id
         WHERE s.run_id = ?1 AND f.x IS NOT NULL AND f.y IS NOT NULL
         ORDER BY f.stamp_ns, f.id",
    )?;
    let rows = st.query_map([run], |r| Ok((r.get(0)?, r.get(1)?)))?;
    Ok(rows.collect::<Result<_, _>>()?)
}

/// A name usable as one path component (store and run names come from files and logs).
fn safe_component(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

/// The run's `semantic.json`, under its numeric id or, failing that, its name.
pub fn semantic_path(data_dir: &Path, run: &RunRow) -> Option<PathBuf> {
    let by_id = data_dir
        .join("runs")
        .join(run.id.to_string())
        .join("semantic.json");
    if by_id.is_file() {
        return Some(by_id);
    }
    if !safe_component(&run.name) {
        return None;
    }
    let by_name = data_dir.join("runs").join(&run.name).join("semantic.json");
    by_name.is_file().then_some(by_name)
}

/// The run's semantic map, `None` while it is not processed.
pub fn load_semantic(data_dir: &Path, run: &RunRow) -> Result<Option<SemanticMap>, ApiError> {
    let Some(path) = semantic_path(data_dir, run) else {
        return Ok(None);
    };
    SemanticMap::load(&path).map(Some).map_err(|e| {
        tracing::error!("run {}: {e}", run.id);
        ApiError::internal(format!("run {}: unreadable semantic map: {e}", run.id))
    })
}

/// The latest processed run of `store` created before `run` (by created time, then id).
pub fn previous_processed(
    data_dir: &Path,
    runs: &[RunRow],
    run: &RunRow,
    store: &str,
) -> Option<(RunRow, SemanticMap)> {
    let mut earlier: Vec<&RunRow> = runs
        .iter()
        .filter(|r| (r.created_ms, r.id) < (run.created_ms, run.id))
        .collect();
    earlier.sort_by_key(|r| std::cmp::Reverse((r.created_ms, r.id)));
    earlier
        .into_iter()
        .find_map(|r| match load_semantic(data_dir, r) {
            Ok(Some(m)) if m.store == store => Some((r.clone(), m)),
            // A broken result of another run must not hide the comparison: it is logged and skipped.
            _ => None,
        })
}

/// `DIR/stores/<store>/`, when the store's name is a plain path component.
pub fn store_dir(data_dir: &Path, store: &str) -> Option<PathBuf> {
    safe_component(store).then(|| data_dir.join("stores").join(store))
}

/// Product names by UPC from the store's catalog; empty when it has none.
pub fn product_names(data_dir: &Path, store: &str) -> HashMap<String, String> {
    let Some(dir) = store_dir(data_dir, store) else {
        return HashMap::new();
    };
    let catalog = dir.join("catalog");
    if !catalog.exists() {
        return HashMap::new();
    }
    match shared::catalog::load_catalog(&catalog) {
        Ok((c, _)) => c.products.into_iter().map(|p| (p.upc, p.name)).collect(),
        Err(e) => {
            tracing::warn!("store {store}: catalog: {e}");
            HashMap::new()
        }
    }
}

/// The store's occupancy map, when its profile has one that loads.
pub fn store_map(data_dir: &Path, store: &str) -> Option<shared::map_io::RosMap> {
    let yaml = store_dir(data_dir, store)?.join("map.yaml");
    if !yaml.is_file() {
        return None;
    }
    match shared::map_io::load_ros_map(&yaml) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!("store {store}: {e}");
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_become_paths() {
        for ok in ["store-1", "a.b", "S_2"] {
            assert!(safe_component(ok), "{ok}");
        }
        for bad in ["", "..", ".hidden", "a/b", "a\\b", "x y", "é"] {
            assert!(!safe_component(bad), "{bad}");
        }
        assert!(store_dir(Path::new("/d"), "../etc").is_none());
    }
}
