//! Hostile inputs to the resume path.
