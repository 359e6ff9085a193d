//! The errors of the simulation stage: [`SimError`] (what any backend returns) and
//! [`GpuError`] (the GPU backend's own, carried by [`SimError::Gpu`] as its source), and
//! [`error_chain`] for one-line messages that keep the sources; [`SubstepAdvice`] (what
//! a divergence or an unstable time step calls for).

/// Errors while simulating.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("frame {frame}: {substance} diverged ({what}); likely cause: {cause}; {advice}")]
    Diverged {
        frame: u32,
        substance: String,
        what: String,
        cause: String,
        advice: SubstepAdvice,
    },
    #[error("GPU backend")]
    Gpu(#[from] GpuError),
    #[error("{0}")]
    Unsupported(String),
    #[error(transparent)]
    World(#[from] crate::world::WorldError),
}

/// The most substeps a frame softsub suggests: beyond it the frame rate, not the
/// substep count, is what to change.
pub const MAX_SUGGESTED_SUBSTEPS: u32 = 1_000_000;

/// What to do about a time step too long to stay stable
/// ([`crate::analysis::stability`] decides which).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SubstepAdvice {
    /// This many substeps a frame are stable by the rule.
    Substeps(u32),
    /// No substep count up to [`MAX_SUGGESTED_SUBSTEPS`] is: a frame lasts
    /// `frame_seconds` (`1 / fps`) and a stable substep at most `dt_max` seconds.
    FrameTooLong {
        frame_seconds: f64,
        fps: f64,
        dt_max: f64,
    },
}

impl std::fmt::Display for SubstepAdvice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            SubstepAdvice::Substeps(n) => write!(f, "try `--substeps {n}`"),
            SubstepAdvice::FrameTooLong {
                frame_seconds,
                fps,
                dt_max,
            } => write!(
                f,
                "no substep count fixes it: at FramesPerSecond={fps} a frame lasts {frame_seconds:.3e} s \
                 and a stable substep at most {dt_max:.3e} s, about {:.3e} substeps a frame, more than \
                 the {MAX_SUGGESTED_SUBSTEPS} softsub suggests; raise the scene's FramesPerSecond",
                frame_seconds / dt_max
            ),
        }
    }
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

/// `e` and its sources, `: `-separated.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut src = e.source();
    while let Some(s) = src {
        out.push_str(": ");
        out.push_str(&s.to_string());
        src = s.source();
    }
    out
}
