//! Hostile inputs to the limits path.
