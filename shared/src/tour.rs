//! The tour format: what the planner writes to `tour.json` and the robot and the simulator read.
//!
//! A tour starts and ends at the dock. It alternates connections (transit between shelves, the
//! camera's view does not matter) and shelf-side segments (driven with the shelf on the robot's
//! right, where the camera looks). `waypoints` is the flattened, ordered list the robot follows;
//! everything else is there to explain and draw the plan. All coordinates are metres in the map
//! frame. See `docs/tour-format.md` for the field-by-field description.

use crate::geometry::{Point2, Pose2};
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Bumped whenever a field changes meaning or disappears.
pub const TOUR_FORMAT_VERSION: u32 = 1;

/// How segments follow a shelf: along its bounding box or along its outline (paper IV-A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentMode {
    Line,
    Contour,
}

impl SegmentMode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Line => "line",
            Self::Contour => "contour",
        }
    }
}

/// The whole plan the robot follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tour {
    pub version: u32,
    /// The map's YAML file name, as given to the planner.
    pub map: String,
    pub mode: SegmentMode,
    pub dock: Pose2,
    /// Distance kept from the shelf face while photographing it.
    pub offset_m: f64,
    /// Spacing of the waypoints along segments and connections.
    pub spacing_m: f64,
    pub robot_radius_m: f64,
    /// Shelf-side segments in visiting order.
    pub segments: Vec<TourSegment>,
    /// `connections[k]` leads to `segments[k]`; the last one leads from the last segment back to
    /// the dock, so there is one more connection than segments.
    pub connections: Vec<Connection>,
    /// Every waypoint in driving order, from the dock back to the dock.
    pub waypoints: Vec<Waypoint>,
    pub shelf_length_m: f64,
    pub connection_length_m: f64,
    pub total_length_m: f64,
}

/// One shelf side to photograph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TourSegment {
    /// Index of the shelf in the plan's shelf list.
    pub shelf: usize,
    /// Side of the shelf's bounding box: corners\[side\] → corners\[side+1\].
    pub side: usize,
    /// The driven polyline, shelf on the right.
    pub points: Vec<Point2>,
    pub length_m: f64,
}

/// Transit between two segments (or the dock).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Connection {
    pub points: Vec<Point2>,
    pub length_m: f64,
}

/// What the robot does at a waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaypointKind {
    /// On a connection: drive, no photographs needed.
    Transit,
    /// On a shelf segment: photograph the shelf on the right.
    Capture,
}

/// A goal for the waypoint follower: position and the heading of travel there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub kind: WaypointKind,
    /// Index into `Tour::segments` for capture waypoints.
    pub segment: Option<usize>,
}
