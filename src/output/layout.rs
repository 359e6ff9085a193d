//! TODO
pub struct OutputLayout;
pub struct OutputFormats;
