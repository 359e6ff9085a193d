//! Hostile inputs to the export path.
