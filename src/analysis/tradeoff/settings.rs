//! The settings a trade-off measures: [`Setting`], [`TradeoffGrid`], and the stage's
//! error, [`TradeoffError`].

use super::DEFAULT_HORIZON_FRAMES;
use crate::backend::error::SimError;
use crate::backend::solver::{Backend, Precision};
use crate::model::forces::ForceEval;
use crate::world::{Integrator, WorldError};

/// Errors of a tradeoff measurement (the rows' own failures are rows, not errors).
#[derive(Debug, thiserror::Error)]
pub enum TradeoffError {
    #[error("the tradeoff grid is empty: {0}")]
    EmptyGrid(String),
    #[error("building the world: {0}")]
    World(#[from] WorldError),
    #[error("the reference run ({setting}) failed: {source}")]
    Reference {
        setting: String,
        #[source]
        source: Box<SimError>,
    },
    #[error("writing {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("drawing {path}: {what}")]
    Plot { path: String, what: String },
}

/// One combination of settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    pub substeps: u32,
    pub table: ForceEval,
    pub precision: Precision,
    pub integrator: Integrator,
    pub backend: Backend,
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} substeps, table {}, {}, {}, {}",
            self.substeps,
            self.table,
            self.precision,
            self.integrator,
            backend_name(self.backend)
        )
    }
}

/// The name of a backend as the CLI spells it.
pub fn backend_name(b: Backend) -> &'static str {
    match b {
        Backend::Auto => "auto",
        Backend::Cpu => "cpu",
        Backend::Gpu => "gpu",
    }
}

/// The settings to measure: the cartesian product of these lists.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffGrid {
    pub substeps: Vec<u32>,
    pub tables: Vec<ForceEval>,
    pub precisions: Vec<Precision>,
    pub integrators: Vec<Integrator>,
    pub backends: Vec<Backend>,
    /// Substeps of the reference run; `None`: twice the largest of [`Self::substeps`].
    pub reference_substeps: Option<u32>,
    /// Frames of the short horizon of the position error.
    pub horizon_frames: u32,
}

impl Default for TradeoffGrid {
    /// The full grid: substeps 1–64, tables 64–4096 and analytic, f32 and f64, both
    /// integrators, CPU and GPU.
    fn default() -> Self {
        TradeoffGrid {
            substeps: vec![1, 2, 4, 8, 16, 32, 64],
            tables: vec![
                ForceEval::Table(64),
                ForceEval::Table(256),
                ForceEval::Table(1024),
                ForceEval::Table(4096),
                ForceEval::Analytic,
            ],
            precisions: vec![Precision::F32, Precision::F64],
            integrators: vec![Integrator::Explicit, Integrator::SemiImplicit],
            backends: vec![Backend::Cpu, Backend::Gpu],
            reference_substeps: None,
            horizon_frames: DEFAULT_HORIZON_FRAMES,
        }
    }
}

impl TradeoffGrid {
    /// Every setting: backends vary slowest, then integrators, precisions, tables; substeps fastest.
    pub fn settings(&self) -> Vec<Setting> {
        let mut out = Vec::new();
        for &backend in &self.backends {
            for &integrator in &self.integrators {
                for &precision in &self.precisions {
                    for &table in &self.tables {
                        for &substeps in &self.substeps {
                            out.push(Setting {
                                substeps: substeps.max(1),
                                table,
                                precision,
                                integrator,
                                backend,
                            });
                        }
                    }
                }
            }
        }
        out
    }

    /// The reference setting: CPU, f64, analytic, semi-implicit, at
    /// [`Self::reference_substeps`] or twice the finest substep count.
    pub fn reference(&self) -> Setting {
        let finest = self.substeps.iter().copied().max().unwrap_or(64).max(1);
        Setting {
            substeps: self.reference_substeps.unwrap_or(2 * finest).max(1),
            table: ForceEval::Analytic,
            precision: Precision::F64,
            integrator: Integrator::SemiImplicit,
            backend: Backend::Cpu,
        }
    }
}
