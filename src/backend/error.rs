//! The errors of the simulation stage: [`SimError`] (what any backend returns) and
//! [`GpuError`] (the GPU backend's own, carried by [`SimError::Gpu`] as its source).

/// Errors while simulating.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(
        "frame {frame}: {substance} diverged ({what}); likely cause: {cause}; try `--substeps {suggested_substeps}`"
    )]
    Diverged {
        frame: u32,
        substance: String,
        what: String,
        cause: String,
        suggested_substeps: u32,
    },
    #[error("GPU backend")]
    Gpu(#[from] GpuError),
    #[error("{0}")]
    Unsupported(String),
    #[error(transparent)]
    World(#[from] crate::world::WorldError),
}

/// Errors of the GPU backend.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found; {0}")]
    NoAdapter(String),
    #[error("no hardware GPU adapter (only software/CPU adapters such as lavapipe)")]
    NoHardwareAdapter,
    #[error("could not open the device: {0}")]
    Device(String),
    #[error("the GPU device was lost ({0}); rerun, or use `--backend cpu`")]
    DeviceLost(String),
    #[error("GPU validation error: {0}")]
    Validation(String),
    #[error("shader compilation failed: {0}")]
    Shader(String),
    #[error(
        "the scene does not fit the device: {what} needs {size} bytes, more than its {name} of {limit} bytes; use fewer particles or `--backend cpu`"
    )]
    TooLarge {
        what: String,
        size: u64,
        limit: u64,
        name: &'static str,
    },
    #[error("{0}")]
    Unsupported(String),
}
