//! What the fake sensors see.

pub mod scene;
