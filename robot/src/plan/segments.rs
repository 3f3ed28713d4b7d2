//! Shelf-side segments the robot drives along, offset from each free-facing shelf side.
