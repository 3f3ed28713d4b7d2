//! The semantic map (paper IV-D, IV-E): detections projected onto shelf sides, merged into a
//! virtual map of soft-labelled objects, segmented into departments, evaluated against a stocked
//! store's ground truth, drawn and exported.

pub mod changes;
pub mod eval;
pub mod export;
pub mod font;
pub mod project;
pub mod render;
pub mod result;
pub mod segment;
pub mod side;
pub mod virtual_map;

pub use eval::{evaluate, DepartmentScore, EvalError, Evaluation};
pub use project::{
    project_detection, ImageDetection, ProjectError, ProjectedDetection, ProjectionConfig,
    ScanView, SizeEvidence,
};
pub use result::{build_semantic_map, DepartmentSection, MapObject, SemanticMap, SoftLabel};
pub use segment::{segment_map, BoundaryRule, SegmentConfig};
pub use side::ShelfSide;
pub use virtual_map::{VirtualMap, VirtualMapConfig, VirtualObject};
