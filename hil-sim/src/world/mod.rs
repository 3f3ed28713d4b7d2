//! What the fake sensors see.

pub mod people;
pub mod scene;
