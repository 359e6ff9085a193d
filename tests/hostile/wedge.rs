//! Hostile inputs to the wedge path.
