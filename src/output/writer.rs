//! TODO
pub struct FrameWriter; #[derive(Debug)] pub struct OutputError;
