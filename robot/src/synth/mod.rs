//! Synthetic store maps.
