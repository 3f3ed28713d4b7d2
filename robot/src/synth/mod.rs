//! Synthetic drugstore maps with exact ground truth, so the shelf extractor, the planner and the
//! simulator can be tested on stores of any size without a real SLAM run.
//!
//! The map frame has its origin at the lower-left corner of the grid (pose (0, 0, 0)); the
//! building sits 1 m in from the grid's edges, with unknown cells outside its walls. The same
//! parameters (seed included) always give the same map and truth, bit for bit, and the SLAM
//! artefacts only change the drawing, never the layout.

mod layout;
mod raster;
mod truth;

pub use layout::ShelfKind;
pub use truth::{GroundTruth, TruthBox, TruthDoor, TruthShelf, TruthWalls};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::map::OccupancyGrid;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthParams {
    pub seed: u64,
    /// Aisles running front to back, each lined with shelving on both sides (so `aisles − 1`
    /// gondola columns between the side-wall shelving).
    pub aisles: usize,
    /// Outer size of the building; the front wall (with the door) runs along x.
    pub width_m: f64,
    pub height_m: f64,
    /// Metres per cell.
    pub resolution: f64,
    /// Draw like a lidar SLAM map (outlined shelves, speckle, ragged walls) instead of clean
    /// solid blocks.
    pub slam_artefacts: bool,
}

impl Default for SynthParams {
    /// A small drugstore: 30 m × 20 m, six aisles, the usual 5 cm ROS map resolution.
    fn default() -> Self {
        Self {
            seed: 0,
            aisles: 6,
            width_m: 30.0,
            height_m: 20.0,
            resolution: 0.05,
            slam_artefacts: false,
        }
    }
}

impl SynthParams {
    /// A corner shop, 14 m × 10 m with two aisles (seed 3): big enough for every kind of leg
    /// (shelf sides, end caps, connections), small enough that a simulated tour takes seconds.
    /// The tests and quick demos share it.
    pub fn corner_shop() -> Self {
        Self {
            seed: 3,
            aisles: 2,
            width_m: 14.0,
            height_m: 10.0,
            ..Self::default()
        }
    }
}

/// A generated store: its map and what is really in it.
#[derive(Debug, Clone)]
pub struct SynthStore {
    pub grid: OccupancyGrid,
    pub truth: GroundTruth,
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("bad `{name}`: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("the store does not fit: {0}")]
    DoesNotFit(String),
}

/// Limits that keep stores plausible and grids of a sane size.
const RESOLUTION_RANGE: (f64, f64) = (0.02, 0.1);
const SIZE_RANGE_M: (f64, f64) = (8.0, 200.0);
const MAX_CELLS: f64 = 25e6;

/// Generates the store described by `p`.
pub fn generate(p: &SynthParams) -> Result<SynthStore, SynthError> {
    check(p)?;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let plan = layout::plan(p, &mut rng)?;
    let mut truth = GroundTruth::from_layout(&plan, p);
    let mut grid = raster::solid(&plan, p.resolution);
    if p.slam_artefacts {
        // A stream of its own, so the artefacts never shift the layout.
        let mut art_rng = ChaCha8Rng::seed_from_u64(p.seed);
        art_rng.set_stream(1);
        let outlines = raster::add_slam_artefacts(&mut grid, &plan, p.resolution, &mut art_rng);
        for (s, o) in truth.shelves.iter_mut().zip(outlines) {
            s.outline_only = o;
        }
    }
    Ok(SynthStore { grid, truth })
}

fn check(p: &SynthParams) -> Result<(), SynthError> {
    let bad = |name, msg: String| Err(SynthError::BadParameter { name, msg });
    let (rlo, rhi) = RESOLUTION_RANGE;
    if !(rlo..=rhi).contains(&p.resolution) {
        return bad(
            "resolution",
            format!(
                "{} m per cell is outside {rlo}–{rhi} m (walls and shelf outlines need a few cells)",
                p.resolution
            ),
        );
    }
    let (slo, shi) = SIZE_RANGE_M;
    for (name, v) in [("width", p.width_m), ("height", p.height_m)] {
        if !(slo..=shi).contains(&v) {
            return bad(name, format!("{v} m is outside {slo}–{shi} m"));
        }
    }
    // The building plus the 1 m unknown margin on each side.
    let cells = ((p.width_m + 2.0) / p.resolution) * ((p.height_m + 2.0) / p.resolution);
    if cells > MAX_CELLS {
        return bad(
            "resolution",
            format!(
                "{:.0} cells for a {} m × {} m store at {} m; at most {MAX_CELLS:.0}",
                cells, p.width_m, p.height_m, p.resolution
            ),
        );
    }
    if p.aisles == 0 {
        return bad("aisles", "a store needs at least one aisle".into());
    }
    Ok(())
}
