//! What the synthetic store really contains, in metres in the map frame, for scoring the shelf
//! extractor and the planner against.

use super::layout::{CellRect, Layout, ShelfKind};
use serde::{Deserialize, Serialize};
use shared::geometry::{Point2, Pose2};

/// The generated store's ground truth (written as `ground_truth.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub seed: u64,
    /// Metres per map cell.
    pub resolution: f64,
    /// Outer size of the building (outer wall faces), after snapping to the grid.
    pub width_m: f64,
    pub height_m: f64,
    pub aisles: usize,
    pub slam_artefacts: bool,
    pub walls: TruthWalls,
    pub door: TruthDoor,
    /// A free pose by the door, facing into the store, for the robot's dock.
    pub dock: Pose2,
    pub shelves: Vec<TruthShelf>,
    pub pillars: Vec<TruthBox>,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthBox {
    pub min: Point2,
    pub max: Point2,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthWalls {
    /// Outer faces of the outer walls.
    pub outer: TruthBox,
    /// Inner faces: the sales floor.
    pub inner: TruthBox,
    pub thickness: f64,
}

/// The entrance: a gap in the front wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthDoor {
    /// Middle of the gap on the wall's inner face.
    pub center: Point2,
    pub width: f64,
    /// Unit vector pointing out of the store.
    pub outward: Point2,
}

/// One rectangular shelving unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthShelf {
    pub id: usize,
    pub kind: ShelfKind,
    pub center: Point2,
    /// Along the long axis.
    pub length: f64,
    pub depth: f64,
    /// Direction of the long axis, radians.
    pub angle: f64,
    /// Counter-clockwise, starting at `center − u·length/2 − v·depth/2` where `u` is the long
    /// axis and `v` its left normal.
    pub corners: [Point2; 4],
    /// Side `k` runs `corners[k] → corners[k + 1]`; `false` where it stands against a wall.
    pub free_sides: [bool; 4],
    /// Drawn as a border with an unknown interior (SLAM artefacts only).
    pub outline_only: bool,
}

/// Cell counts → metres, rounded to a nanometre so the JSON stays readable.
fn metres(cells: f64, res: f64) -> f64 {
    (cells * res * 1e9).round() / 1e9
}

fn point(x: f64, y: f64, res: f64) -> Point2 {
    Point2::new(metres(x, res), metres(y, res))
}

fn truth_box(r: &CellRect, res: f64) -> TruthBox {
    TruthBox {
        min: point(r.x0 as f64, r.y0 as f64, res),
        max: point(r.x1 as f64, r.y1 as f64, res),
    }
}

/// The one-cell strips just outside each side of `r`, in the order of [`TruthShelf::corners`].
pub(crate) fn side_strips(r: &CellRect) -> [CellRect; 4] {
    let south = CellRect::new(r.x0, r.y0 - 1, r.x1, r.y0);
    let east = CellRect::new(r.x1, r.y0, r.x1 + 1, r.y1);
    let north = CellRect::new(r.x0, r.y1, r.x1, r.y1 + 1);
    let west = CellRect::new(r.x0 - 1, r.y0, r.x0, r.y1);
    if r.width() >= r.height() {
        // Long axis +x: sides south, east, north, west.
        [south, east, north, west]
    } else {
        // Long axis +y: the first corner is the south-east one.
        [east, north, west, south]
    }
}

fn shelf(id: usize, kind: ShelfKind, r: &CellRect, interior: &CellRect, res: f64) -> TruthShelf {
    let (x0, y0, x1, y1) = (r.x0 as f64, r.y0 as f64, r.x1 as f64, r.y1 as f64);
    let along_x = r.width() >= r.height();
    let (length, depth, angle, corners) = if along_x {
        (
            r.width(),
            r.height(),
            0.0,
            [(x0, y0), (x1, y0), (x1, y1), (x0, y1)],
        )
    } else {
        (
            r.height(),
            r.width(),
            core::f64::consts::FRAC_PI_2,
            [(x1, y0), (x1, y1), (x0, y1), (x0, y0)],
        )
    };
    TruthShelf {
        id,
        kind,
        center: point((x0 + x1) / 2.0, (y0 + y1) / 2.0, res),
        length: metres(length as f64, res),
        depth: metres(depth as f64, res),
        angle,
        corners: corners.map(|(x, y)| point(x, y, res)),
        free_sides: side_strips(r).map(|s| interior.contains(&s)),
        outline_only: false,
    }
}

impl GroundTruth {
    pub(crate) fn from_layout(l: &Layout, p: &super::SynthParams) -> Self {
        let res = p.resolution;
        let wall = l.interior.x0 - l.building.x0;
        GroundTruth {
            seed: p.seed,
            resolution: res,
            width_m: metres(l.building.width() as f64, res),
            height_m: metres(l.building.height() as f64, res),
            aisles: p.aisles,
            slam_artefacts: p.slam_artefacts,
            walls: TruthWalls {
                outer: truth_box(&l.building, res),
                inner: truth_box(&l.interior, res),
                thickness: metres(wall as f64, res),
            },
            door: TruthDoor {
                center: point(
                    (l.door.x0 + l.door.x1) as f64 / 2.0,
                    l.interior.y0 as f64,
                    res,
                ),
                width: metres(l.door.width() as f64, res),
                outward: Point2::new(0.0, -1.0),
            },
            dock: Pose2::new(
                metres(l.dock.0, res),
                metres(l.dock.1, res),
                core::f64::consts::FRAC_PI_2,
            ),
            shelves: l
                .shelves
                .iter()
                .enumerate()
                .map(|(id, (kind, r))| shelf(id, *kind, r, &l.interior, res))
                .collect(),
            pillars: l.pillars.iter().map(|r| truth_box(r, res)).collect(),
        }
    }
}
