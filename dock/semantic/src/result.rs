//! The semantic map result (`RESULT.json`): what a run's recognition and segmentation concluded,
//! written by the dock pipeline and read by `dock eval`, the renderer and the exporters.

use crate::segment::{segment_map, SegmentConfig, SegmentError};
use crate::side::ShelfSide;
use crate::virtual_map::VirtualMap;
use serde::{Deserialize, Serialize};
use shared::catalog::{Catalog, Department};
use std::path::Path;

/// Bumped whenever a field changes meaning or disappears.
pub const RESULT_FORMAT_VERSION: u32 = 1;

/// One class of a soft label (eq. 5–6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoftLabel {
    pub upc: String,
    pub prob: f64,
}

/// One sighting behind a virtual object: which frame saw it where, so a viewer can show the
/// photographs a label rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evidence {
    /// The dock's frame id.
    pub frame_id: i64,
    /// Bounding box in the frame, pixels: left, top, width, height.
    pub bbox_px: [f32; 4],
    /// Most likely class of this sighting alone.
    pub upc: String,
    pub score: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SemanticMap {
    pub version: u32,
    pub store: String,
    pub run: String,
    /// The catalog's departments, so the map reads without the catalog.
    pub departments: Vec<Department>,
    pub sides: Vec<ShelfSide>,
    /// Department sections per side, ordered along it (metres from the side's start).
    pub sections: Vec<DepartmentSection>,
    pub objects: Vec<MapObject>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepartmentSection {
    pub shelf: usize,
    pub side: usize,
    /// Department id.
    pub department: String,
    pub start_m: f64,
    pub end_m: f64,
}

impl DepartmentSection {
    pub fn length_m(&self) -> f64 {
        self.end_m - self.start_m
    }
}

/// A virtual object with its verdicts before and after segmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapObject {
    pub shelf: usize,
    pub side: usize,
    /// Centre, metres along the side and above the floor.
    pub along_m: f64,
    pub height_m: f64,
    /// The model's size (its most likely class, catalog).
    pub width_m: f64,
    pub object_height_m: f64,
    /// The template-match evidence: most likely class first, summing to one.
    pub labels: Vec<SoftLabel>,
    pub sightings: usize,
    /// Most likely class after template classification.
    pub initial_upc: String,
    /// After segmentation; absent when no class of the soft label fits its department.
    pub upc: Option<String>,
    pub confidence: f64,
    pub department: String,
    /// The strongest sightings, best first (at most [`crate::virtual_map::MAX_EVIDENCE`]).
    #[serde(default)]
    pub evidence: Vec<Evidence>,
}

#[derive(Debug, thiserror::Error)]
pub enum ResultError {
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a semantic map result: {source}")]
    Json {
        path: std::path::PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: result format version {found} is not supported (this build reads {RESULT_FORMAT_VERSION})")]
    Version {
        path: std::path::PathBuf,
        found: u32,
    },
}

impl SemanticMap {
    pub fn load(path: &Path) -> Result<Self, ResultError> {
        let text = std::fs::read_to_string(path).map_err(|source| ResultError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let map: Self = serde_json::from_str(&text).map_err(|source| ResultError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        if map.version != RESULT_FORMAT_VERSION {
            return Err(ResultError::Version {
                path: path.to_path_buf(),
                found: map.version,
            });
        }
        Ok(map)
    }

    pub fn save(&self, path: &Path) -> Result<(), ResultError> {
        let text = serde_json::to_string_pretty(self).map_err(|source| ResultError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        std::fs::write(path, text).map_err(|source| ResultError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// A department's display name (its id when unknown).
    pub fn department_name<'a>(&'a self, id: &'a str) -> &'a str {
        self.departments
            .iter()
            .find(|d| d.id == id)
            .map_or(id, |d| d.name.as_str())
    }
}

/// Segments the virtual map and records everything a reader of the result needs.
pub fn build_semantic_map(
    store: &str,
    run: &str,
    map: &VirtualMap,
    catalog: &Catalog,
    cfg: &SegmentConfig,
) -> Result<SemanticMap, SegmentError> {
    let seg = segment_map(map, catalog, cfg)?;
    let mut objects = Vec::with_capacity(map.len());
    for (si, side) in map.sides().iter().enumerate() {
        let assigned = seg.assignments.get(si).map_or(&[][..], Vec::as_slice);
        for (o, a) in map.objects_on(si).iter().zip(assigned) {
            objects.push(MapObject {
                shelf: side.shelf,
                side: side.side,
                along_m: o.along_m,
                height_m: o.height_m,
                width_m: o.width_m,
                object_height_m: o.object_height_m,
                labels: o.labels.clone(),
                sightings: o.sightings,
                initial_upc: o.labels.first().map(|l| l.upc.clone()).unwrap_or_default(),
                upc: a.upc.clone(),
                confidence: a.confidence,
                department: a.department.clone(),
                evidence: o.evidence.clone(),
            });
        }
    }
    Ok(SemanticMap {
        version: RESULT_FORMAT_VERSION,
        store: store.to_string(),
        run: run.to_string(),
        departments: catalog.departments.clone(),
        sides: map.sides().to_vec(),
        sections: seg.sections,
        objects,
    })
}
