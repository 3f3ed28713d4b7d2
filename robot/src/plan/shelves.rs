//! Shelf extraction from the occupancy grid (paper IV-A-2, Fig. 6).
