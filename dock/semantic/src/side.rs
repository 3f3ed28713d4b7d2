//! Shelf sides as the semantic map uses them: `shared::stock::ShelfSide`, the geometry of a side
//! without its ground truth, so a map can be built for a store nobody stocked by hand.

pub use shared::stock::ShelfSide;
