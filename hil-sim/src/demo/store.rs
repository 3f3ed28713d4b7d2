//! The demo's store: the map (given or synthesised), the catalog, the tour planned by `robot
//! plan`'s own code, and the stocked shelves with the sides they are on.

use super::DemoConfig;
use crate::catalog::{self, CatalogParams, Preset};
use crate::stock::{self, RestockParams, StockParams};
use anyhow::{Context, Result};
use robot::cmd::plan::{Args as PlanArgs, ModeArg};
use robot::plan::planner::PlanParams;
use robot::plan::shelves::extract_shelves;
use shared::catalog::Catalog;
use shared::stock::ShelfSide;
use shared::tour::Tour;
use std::path::PathBuf;

/// The time `robot plan` gets to prove each tour optimal; a corner shop's is proven in well under it.
const PLAN_TIME_LIMIT_S: f64 = 20.0;

/// What the later stages need of the store.
#[derive(Debug, Clone)]
pub struct Store {
    pub map: PathBuf,
    pub catalog: Catalog,
    pub tour: Tour,
    pub tour_path: PathBuf,
}

/// Makes the store under `cfg.out`: `store/` (a synthesised map), `catalog/`, `plan/` (tour.json,
/// sides.json, plan.png, report.json) and `stock.json`.
pub fn prepare(cfg: &DemoConfig) -> Result<Store> {
    let map = match &cfg.map {
        Some(m) => m.clone(),
        None => {
            let params = robot::synth::SynthParams {
                seed: cfg.seed,
                ..robot::synth::SynthParams::corner_shop()
            };
            let store = robot::synth::generate(&params).context("cannot synthesise the store")?;
            shared::map_io::save_ros_map(&store.grid, &cfg.out.join("store"), "store")?
        }
    };
    let grid = shared::map_io::load_ros_map(&map)?.grid;

    let generated = catalog::generate(&CatalogParams {
        products: cfg.products,
        departments: cfg.departments,
        seed: cfg.seed,
        ..Preset::Model.params(cfg.seed)
    })?;
    catalog::write(&generated, &cfg.catalog_dir())?;
    println!(
        "catalog: {} products in {} departments",
        generated.catalog.products.len(),
        generated.catalog.departments.len()
    );

    // The simulator's clearance, so the planned path is one the robot's avoidance accepts.
    robot::cmd::plan::run(PlanArgs {
        map: map.clone(),
        out: cfg.plan_dir(),
        dock: None,
        offset: PlanParams::default().segments.offset_m,
        spacing: PlanParams::default().spacing_m,
        mode: ModeArg::Contour,
        radius: crate::run::PLAN_RADIUS_M,
        time_limit: PLAN_TIME_LIMIT_S,
    })
    .with_context(|| format!("cannot plan the tour of {}", map.display()))?;
    let tour_path = cfg.plan_dir().join("tour.json");
    let tour = robot::control::tour_file::read_tour(&tour_path)?;

    let shelves = extract_shelves(&grid, &PlanParams::default().shelves);
    let sides = stock::photographed_sides(&tour, &shelves)?;
    let map_name = map
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stocking = stock::stock(
        &map_name,
        &shelves,
        &sides,
        &generated.catalog,
        &StockParams {
            seed: cfg.seed,
            ..StockParams::default()
        },
    )?;
    stock::save_stocking(&stocking, &cfg.stock_path(1))?;
    let geometry: Vec<ShelfSide> = stocking.sides.iter().map(ShelfSide::from_stock).collect();
    let sides_path = cfg.plan_dir().join("sides.json");
    std::fs::write(&sides_path, serde_json::to_string_pretty(&geometry)? + "\n")
        .with_context(|| format!("cannot write {}", sides_path.display()))?;
    println!(
        "stocked {} shelf sides; plan in {}",
        stocking.sides.len(),
        cfg.plan_dir().display()
    );
    Ok(Store {
        map,
        catalog: generated.catalog,
        tour,
        tour_path,
    })
}

/// Day `day`'s stocking: the previous day's with a few departments resized, moved or swapped
/// (`dayN/stock.json`, the changes beside it).
pub fn restock(cfg: &DemoConfig, store: &Store, day: usize) -> Result<()> {
    let prev = stock::load_stocking(&cfg.stock_path(day - 1))?;
    let r = stock::restock(
        &prev,
        &store.catalog,
        &RestockParams {
            seed: cfg.seed.wrapping_add(day as u64),
            ..RestockParams::default()
        },
    )?;
    std::fs::create_dir_all(cfg.day_dir(day))
        .with_context(|| format!("cannot create {}", cfg.day_dir(day).display()))?;
    stock::save_stocking(&r.stocking, &cfg.stock_path(day))?;
    let path = cfg.day_dir(day).join("restock.json");
    std::fs::write(&path, serde_json::to_string_pretty(&r.changes)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!(
        "restocked: {} changes, {:.2} m of shelf changed department ({})",
        r.changes.len(),
        r.changed_m(),
        path.display()
    );
    Ok(())
}
