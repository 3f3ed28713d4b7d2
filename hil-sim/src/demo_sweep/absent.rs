//! Products placed where they are not stocked: the dock's placed detections of a run against
//! the stocking. A product whose template fires on other packages or on the shelf itself shows
//! up here first, whatever segmentation later makes of it.

use anyhow::{Context, Result};
use serde::Serialize;
use shared::catalog::Catalog;
use shared::stock::Stocking;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// One product's placements on sides that do not stock it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Absent {
    pub upc: String,
    pub name: String,
    pub count: usize,
    /// The sides it was placed on without being stocked there.
    pub sides: usize,
}

/// The run's placed detections (top label) and, most first, the products among them placed on
/// a side that does not stock them.
pub fn absent_placements(
    dock_dir: &Path,
    run: i64,
    truth: &Stocking,
    catalog: &Catalog,
) -> Result<(usize, Vec<Absent>)> {
    let conn = rusqlite::Connection::open_with_flags(
        dock::server::db_path(dock_dir),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .with_context(|| format!("cannot open the dock database in {}", dock_dir.display()))?;
    let mut stmt = conn.prepare(
        "SELECT upc, shelf, side FROM detections
         WHERE run_id = ?1 AND unplaced IS NULL AND shelf IS NOT NULL AND side IS NOT NULL",
    )?;
    let placed: Vec<(String, u32, u32)> = stmt
        .query_map([run], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
        .collect::<Result<_, _>>()?;
    let stocked: BTreeMap<(u32, u32), BTreeSet<&str>> = truth
        .sides
        .iter()
        .map(|s| {
            (
                (s.shelf as u32, s.side as u32),
                s.facings.iter().map(|f| f.upc.as_str()).collect(),
            )
        })
        .collect();
    let names: BTreeMap<&str, &str> = catalog
        .products
        .iter()
        .map(|p| (p.upc.as_str(), p.name.as_str()))
        .collect();
    // Per product: its absent placements and the sides they were on.
    type Tally = (usize, BTreeSet<(u32, u32)>);
    let mut count: BTreeMap<&str, Tally> = BTreeMap::new();
    for (upc, shelf, side) in &placed {
        let here = stocked.get(&(*shelf, *side));
        if here.is_some_and(|s| s.contains(upc.as_str())) {
            continue;
        }
        let e = count.entry(upc.as_str()).or_default();
        e.0 += 1;
        e.1.insert((*shelf, *side));
    }
    let mut out: Vec<Absent> = count
        .into_iter()
        .map(|(upc, (n, sides))| Absent {
            upc: upc.to_string(),
            name: names.get(upc).copied().unwrap_or("?").to_string(),
            count: n,
            sides: sides.len(),
        })
        .collect();
    out.sort_by(|a, b| b.count.cmp(&a.count).then(a.upc.cmp(&b.upc)));
    Ok((placed.len(), out))
}
