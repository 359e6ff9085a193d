//! Speed against accuracy: run one scene under a grid of settings and measure, for each,
//! the wall time and the error against a reference run.
//!
//! Entry points: [`TradeoffGrid`] (the settings; [`TradeoffGrid::default`] is the full
//! grid), [`run_tradeoff`] / [`run_tradeoff_scene`] (run every setting and the
//! reference), and [`TradeoffReport`] with [`TradeoffReport::write_csv`],
//! [`TradeoffReport::plot_svg`], [`TradeoffReport::pareto_front`] and
//! [`TradeoffReport::table`]. `softsub tradeoff` is the command line around them.
//!
//! # What "error" means here
//!
//! (The text of [`ERROR_DEFINITION_DOC`], which the README can include.)
//!
//! A cloud of particles pushing and pulling each other is chaotic: two runs that differ
//! by one rounding error follow trajectories that separate exponentially, and after a
//! few dozen frames every particle of any two runs is somewhere else, however accurate
//! both are. A position error measured at the end of a long run therefore measures the
//! chaos (it saturates at the size of the blob for every setting), not the accuracy of
//! the setting. So the error has three parts:
//!
//! - **`error`** — the RMS position error against the reference over a *short horizon*
//!   (frames `1..=H`, default [`DEFAULT_HORIZON_FRAMES`], before trajectories
//!   decorrelate): `sqrt(mean over those frames and all particles of |x - x_ref|²)`,
//!   in units of the scene's rest spacing `r₀` (the fluids' smallest `FiniteDistance`,
//!   where the Lennard-Jones force is zero). It is the truncation error of the
//!   integrator and the tables, before the chaos amplifies it; `0.01` means particles
//!   are a hundredth of a spacing away from where they should be.
//! - **`energy_drift`** — `max over all frames |E(t) - E_ref(t)| / (N ε)`: the total
//!   energy (kinetic + pair potential `U(r) = ∫_r^cutoff f` + gravity) against the
//!   reference's at the same time, per particle, in units of the pair-potential well
//!   depth `ε` (see [`energy_scale`]). Energy is a statistical quantity that does *not*
//!   decorrelate, so it is meaningful over the whole run; comparing with the reference
//!   (rather than with `E(0)`) keeps the physical losses of viscosity and walls out.
//! - **`com_drift`** — `max over all frames |c(t) - c_ref(t)| / r₀`: the centre of
//!   mass against the reference's. Pair forces cancel exactly, so it moves only under
//!   gravity and the walls: a cheap whole-run check of the momentum balance.
//!
//! The reference is CPU, `f64`, analytic forces, semi-implicit Euler, at twice the
//! finest substep count of the grid (128 for the full grid). Semi-implicit because it
//! is symplectic: an undamped mode does not gain energy (explicit Euler's amplitude
//! grows by `sqrt(1 + ω²dt²)` per step and needs damping `c > ω² dt` to stay stable),
//! so the reference is stable in every scene where the fastest oscillation is
//! resolved (`ω dt < 2`), including scenes without viscosity. Both integrators are first
//! order and converge to the same trajectory as `dt → 0`, so an explicit row's error is
//! its own truncation error plus the reference's (which is `1/2` of the finest row's).
//!
//! A row whose run diverges (a non-finite value, a speed beyond
//! [`crate::diagnostics::HealthBounds`], or an energy gain above
//! [`ENERGY_BLOWUP`] `N ε`) is reported as unstable with the reason; a setting the
//! build cannot run (the GPU backend not there, `f64` or analytic forces on the GPU) as
//! unavailable with the reason. Neither stops the measurement.
//!
//! `seconds` is the wall time (seconds) of the solver's work for all frames: the
//! substeps plus one snapshot per frame (what `run` does when recording), excluding the
//! error measurement itself.

use crate::diagnostics::{HealthBounds, check_health};
use crate::forces::{EntityKind, ForceEval, ForceFunction, NO_FUNCTION};
use crate::scene::{FunctionShape, SceneDesc};
use crate::solver::{
    Backend, PairMode, Precision, SimError, Snapshot, SolverOptions, create_solver,
};
use crate::world::{Integrator, World, WorldError, WorldOptions};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// The error definition, as text the README can include.
pub const ERROR_DEFINITION_DOC: &str = "\
Error of a setting (softsub tradeoff). A particle cloud is chaotic: two runs that differ \
by one rounding error separate exponentially, so a position error at the end of a long run \
measures the chaos, not the setting. `error` is therefore the RMS position error against the \
reference over a short horizon (the first H frames, default 3, before trajectories \
decorrelate), in units of the rest spacing r0 (the fluids' smallest FiniteDistance). \
`energy_drift` is max over all frames of |E(t) - E_ref(t)| / (N eps): total energy \
(kinetic + pair potential + gravity) against the reference at the same time, per particle, \
in units of the pair-potential well depth eps; energy does not decorrelate, and comparing \
with the reference keeps viscous and wall losses out. `com_drift` is max over all frames of \
|c(t) - c_ref(t)| / r0 for the centre of mass. The reference is CPU, f64, analytic forces, \
semi-implicit (symplectic) Euler at twice the finest substep count: symplectic so that \
undamped modes do not gain energy (explicit Euler needs damping c > w^2 dt), and both \
integrators converge to the same trajectory as dt -> 0. `seconds` is the solver's wall \
time for all frames including one snapshot per frame.";

/// Default short horizon of the position error (frames).
pub const DEFAULT_HORIZON_FRAMES: u32 = 3;
/// A run whose energy exceeds the reference's by more than this many `N ε` is unstable.
pub const ENERGY_BLOWUP: f64 = 100.0;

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
        source: SimError,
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

/// How a row ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Ran every frame.
    Stable,
    /// Diverged at `frame`.
    Unstable { frame: u32, reason: String },
    /// Could not run here.
    Unavailable { reason: String },
}

impl Outcome {
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Stable => "ok",
            Outcome::Unstable { .. } => "unstable",
            Outcome::Unavailable { .. } => "unavailable",
        }
    }
    pub fn reason(&self) -> &str {
        match self {
            Outcome::Stable => "",
            Outcome::Unstable { reason, .. } | Outcome::Unavailable { reason } => reason,
        }
    }
}

/// One measured setting.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffRow {
    pub setting: Setting,
    pub outcome: Outcome,
    /// Solver wall time (seconds) until the end or the divergence; `None` if unavailable.
    pub seconds: Option<f64>,
    /// Short-horizon RMS position error (rest spacings); `None` unless stable.
    pub error: Option<f64>,
    /// Energy difference against the reference (per particle, in `ε`); `None` unless stable.
    pub energy_drift: Option<f64>,
    /// Centre-of-mass difference against the reference (rest spacings); `None` unless stable.
    pub com_drift: Option<f64>,
}

impl TradeoffRow {
    pub fn stable(&self) -> bool {
        self.outcome == Outcome::Stable
    }
}

/// The whole measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffReport {
    pub scene: String,
    pub particles: usize,
    pub frames: u32,
    pub horizon_frames: u32,
    /// Rest spacing `r₀` (length): the unit of `error` and `com_drift`.
    pub rest_spacing: f64,
    /// `N ε` (energy): the unit of `energy_drift`.
    pub energy_unit: f64,
    pub reference: Setting,
    /// Wall time of the reference run (seconds).
    pub reference_seconds: f64,
    pub rows: Vec<TradeoffRow>,
}

/// The per-frame measures of one run.
struct Trace {
    /// Positions by id at frames `1..=horizon`.
    early: Vec<Vec<[f64; 3]>>,
    /// Total energy at frames `0..=frames`.
    energy: Vec<f64>,
    /// Centre of mass at frames `0..=frames`.
    com: Vec<[f64; 3]>,
}

/// Pair potentials `U(r) = ∫_r^cutoff f(s) ds` of a world's functions, tabulated finely.
pub struct Potentials {
    tables: Vec<Vec<f64>>,
    cutoffs: Vec<f64>,
}

const POTENTIAL_SAMPLES: usize = 8192;

impl Potentials {
    /// Integrates every function of the world (analytic, clamped) by the midpoint rule
    /// on [`POTENTIAL_SAMPLES`] segments.
    pub fn of(world: &World) -> Self {
        let mut tables = Vec::new();
        let mut cutoffs = Vec::new();
        for f in &world.rules.functions {
            tables.push(integrate_potential(f));
            cutoffs.push(f.desc.distance);
        }
        Potentials { tables, cutoffs }
    }

    /// `U(r)` of function `k` (energy); 0 beyond the cut-off.
    pub fn eval(&self, k: usize, r: f64) -> f64 {
        let c = self.cutoffs[k];
        if !(r < c) {
            return 0.0;
        }
        let t = &self.tables[k];
        let x = (r.max(0.0) / c) * (t.len() - 1) as f64;
        let i = (x as usize).min(t.len() - 2);
        let frac = x - i as f64;
        t[i] + (t[i + 1] - t[i]) * frac
    }

    /// Depth of the deepest well `-min U` over all functions, or `max |U|` at
    /// `0.9 r₀` and beyond for purely repulsive ones; at least `1e-12`.
    pub fn well_depth(&self, rest_spacing: f64) -> f64 {
        let mut depth: f64 = 0.0;
        for (k, t) in self.tables.iter().enumerate() {
            let min = t.iter().copied().fold(0.0, f64::min);
            depth = depth.max(-min);
            if min >= 0.0 {
                depth = depth.max(self.eval(k, 0.9 * rest_spacing).abs());
            }
        }
        depth.max(1e-12)
    }
}

fn integrate_potential(f: &ForceFunction) -> Vec<f64> {
    let n = POTENTIAL_SAMPLES;
    let h = f.desc.distance / n as f64;
    let mut u = vec![0.0; n + 1];
    for k in (0..n).rev() {
        let mid = (k as f64 + 0.5) * h;
        u[k] = u[k + 1] + f.eval(mid) * h;
    }
    u
}

/// The rest spacing `r₀` (length): the smallest equilibrium distance of the fluids'
/// own functions (`FiniteDistance` for Lennard-Jones, the zero of a linear function),
/// else the largest cut-off, else 1.
pub fn rest_spacing(world: &World) -> f64 {
    let mut r0 = f64::INFINITY;
    for e in &world.entities {
        if e.kind != EntityKind::Fluid || e.count == 0 {
            continue;
        }
        let i = (e.first as usize).min(world.entity_of.len().saturating_sub(1));
        let ent = world.entity_of.get(i).copied().unwrap_or(0);
        let rule = world.rules.rule(ent, ent);
        if rule.function == NO_FUNCTION {
            continue;
        }
        let f = &world.rules.functions[rule.function as usize].desc;
        let r = match f.shape {
            FunctionShape::LennardJones {
                finite_distance, ..
            } => finite_distance,
            FunctionShape::Linear { intercept, slope } if slope != 0.0 => {
                let z = -intercept / slope;
                if z > 0.0 && z <= f.distance {
                    z
                } else {
                    f.distance
                }
            }
            FunctionShape::Linear { .. } => f.distance,
        };
        if r > 0.0 {
            r0 = r0.min(r);
        }
    }
    if r0.is_finite() {
        r0
    } else if world.rules.max_cutoff > 0.0 {
        world.rules.max_cutoff
    } else {
        1.0
    }
}

/// The energy unit `N ε` (energy): particle count times the pair-potential well depth
/// (see [`Potentials::well_depth`]).
pub fn energy_scale(world: &World) -> f64 {
    let p = Potentials::of(world);
    world.particle_count().max(1) as f64 * p.well_depth(rest_spacing(world))
}

/// Total energy of a snapshot (energy): kinetic + pair potential + gravity
/// (`-m g·x`).
pub fn total_energy(world: &World, pot: &Potentials, s: &Snapshot) -> f64 {
    let mass = |i: usize| world.entities[world.entity_of[i] as usize].particle_mass;
    let g = world.gravity;
    let mut e = 0.0;
    for (i, (p, v)) in s.positions.iter().zip(&s.velocities).enumerate() {
        let m = mass(i);
        e += 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        e -= m * (g[0] * p[0] + g[1] * p[1] + g[2] * p[2]);
    }
    let cut = world.rules.max_cutoff;
    if cut <= 0.0 || pot.tables.is_empty() {
        return e;
    }
    // Cells of the largest cut-off; each unordered pair once.
    let cell = |p: &[f64; 3]| -> [i64; 3] {
        [
            (p[0] / cut).floor() as i64,
            (p[1] / cut).floor() as i64,
            (p[2] / cut).floor() as i64,
        ]
    };
    let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in s.positions.iter().enumerate() {
        if p.iter().all(|x| x.is_finite()) {
            cells.entry(cell(p)).or_default().push(i);
        } else {
            return f64::NAN;
        }
    }
    for (i, p) in s.positions.iter().enumerate() {
        let c = cell(p);
        let ei = world.entity_of[i];
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    for &j in list {
                        if j <= i {
                            continue;
                        }
                        let rule = world.rules.rule(ei, world.entity_of[j]);
                        if rule.function == NO_FUNCTION {
                            continue;
                        }
                        let q = s.positions[j];
                        let r =
                            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2))
                                .sqrt();
                        e += pot.eval(rule.function as usize, r);
                    }
                }
            }
        }
    }
    e
}

fn centre_of_mass(world: &World, s: &Snapshot) -> [f64; 3] {
    crate::diagnostics::Measures::of(world, s).centre_of_mass
}

/// Why a setting cannot run on this build, before trying.
fn unavailable_reason(s: &Setting) -> Option<String> {
    if s.backend == Backend::Gpu && s.precision == Precision::F64 {
        return Some("the GPU backend runs f32 only".into());
    }
    if s.backend == Backend::Gpu && s.table == ForceEval::Analytic {
        return Some("analytic forces are CPU only (the GPU samples tables)".into());
    }
    None
}

enum RunEnd {
    Done(Trace, f64),
    Diverged(u32, String, f64),
    Unavailable(String),
}

/// Runs one setting for `frames` frames, measuring every frame.
fn run_one(
    world: World,
    s: &Setting,
    frames: u32,
    horizon: u32,
    pot: &Potentials,
    energy_limit: Option<(&[f64], f64)>,
) -> RunEnd {
    if let Some(r) = unavailable_reason(s) {
        return RunEnd::Unavailable(r);
    }
    let options = SolverOptions {
        backend: s.backend,
        integrator: s.integrator,
        precision: s.precision,
        pair_mode: PairMode::Gather,
    };
    if s.backend != Backend::Gpu {
        if let Err(e) = crate::solver::check_memory(&world, &options) {
            return RunEnd::Unavailable(e.to_string());
        }
    }
    let bounds = HealthBounds::of(&world);
    let measure_world = world.clone();
    let mut solver = match create_solver(world, options) {
        Ok(s) => s,
        Err(e) => return RunEnd::Unavailable(e.to_string()),
    };
    let mut trace = Trace {
        early: Vec::new(),
        energy: Vec::new(),
        com: Vec::new(),
    };
    let mut seconds = 0.0;
    let record = |snap: &Snapshot, trace: &mut Trace| -> Result<(), String> {
        check_health(&measure_world, snap, &bounds).map_err(|e| e.to_string())?;
        let e = total_energy(&measure_world, pot, snap);
        if !e.is_finite() {
            return Err("non-finite energy".into());
        }
        if let Some((reference, unit)) = energy_limit {
            if let Some(&er) = reference.get(snap.frame as usize) {
                if e - er > ENERGY_BLOWUP * unit {
                    return Err(format!(
                        "energy blew up: {:.3e} above the reference's, more than {ENERGY_BLOWUP} N eps",
                        e - er
                    ));
                }
            }
        }
        trace.energy.push(e);
        trace.com.push(centre_of_mass(&measure_world, snap));
        if snap.frame >= 1 && snap.frame <= horizon {
            trace.early.push(snap.positions.clone());
        }
        Ok(())
    };
    let t0 = Instant::now();
    let first = solver.snapshot_now(0);
    seconds += t0.elapsed().as_secs_f64();
    match first {
        Ok(snap) => {
            if let Err(why) = record(&snap, &mut trace) {
                return RunEnd::Diverged(0, why, seconds);
            }
        }
        Err(e) => return RunEnd::Unavailable(e.to_string()),
    }
    for f in 1..=frames {
        let t = Instant::now();
        let step = solver.step_frame(f).and_then(|_| solver.snapshot_now(f));
        seconds += t.elapsed().as_secs_f64();
        match step {
            Ok(snap) => {
                if let Err(why) = record(&snap, &mut trace) {
                    return RunEnd::Diverged(f, why, seconds);
                }
            }
            Err(e @ SimError::Diverged { .. }) => {
                return RunEnd::Diverged(f, e.to_string(), seconds);
            }
            Err(e) => return RunEnd::Diverged(f, format!("the solver failed: {e}"), seconds),
        }
    }
    RunEnd::Done(trace, seconds)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Runs the reference and every setting of `grid` for `frames` frames (at least 1).
/// `build` makes the world for given options (substeps and force evaluation); each
/// setting gets its own world. Rows are in [`TradeoffGrid::settings`] order.
pub fn run_tradeoff(
    build: impl Fn(WorldOptions) -> Result<World, WorldError>,
    grid: &TradeoffGrid,
    frames: u32,
) -> Result<TradeoffReport, TradeoffError> {
    let settings = grid.settings();
    if settings.is_empty() {
        return Err(TradeoffError::EmptyGrid(
            "every list (substeps, tables, precisions, integrators, backends) needs an entry"
                .into(),
        ));
    }
    let frames = frames.max(1);
    let horizon = grid.horizon_frames.clamp(1, frames);
    let reference = grid.reference();
    let options = |s: &Setting| WorldOptions {
        substeps: Some(s.substeps),
        force_eval: s.table,
    };
    let ref_world = build(options(&reference))?;
    let pot = Potentials::of(&ref_world);
    let r0 = rest_spacing(&ref_world);
    let unit = ref_world.particle_count().max(1) as f64 * pot.well_depth(r0);
    let particles = ref_world.particle_count();
    let scene = ref_world.scene.name.clone();
    let (rt, reference_seconds) = match run_one(ref_world, &reference, frames, horizon, &pot, None)
    {
        RunEnd::Done(t, s) => (t, s),
        RunEnd::Diverged(frame, why, _) => {
            return Err(TradeoffError::Reference {
                setting: reference.to_string(),
                source: SimError::Unsupported(format!("diverged at frame {frame}: {why}")),
            });
        }
        RunEnd::Unavailable(why) => {
            return Err(TradeoffError::Reference {
                setting: reference.to_string(),
                source: SimError::Unsupported(why),
            });
        }
    };
    // Probe the GPU once: when there is none every GPU row says why, without retrying.
    let gpu_missing = if settings.iter().any(|s| s.backend == Backend::Gpu) {
        let probe = build(options(&settings[0]))?;
        let opts = SolverOptions {
            backend: Backend::Gpu,
            ..Default::default()
        };
        create_solver(probe, opts).err().map(|e| e.to_string())
    } else {
        None
    };
    let mut rows = Vec::with_capacity(settings.len());
    for s in settings {
        if let (Backend::Gpu, Some(reason)) = (s.backend, gpu_missing.as_ref()) {
            rows.push(TradeoffRow {
                setting: s,
                outcome: Outcome::Unavailable {
                    reason: reason.clone(),
                },
                seconds: None,
                error: None,
                energy_drift: None,
                com_drift: None,
            });
            continue;
        }
        log::debug!("tradeoff: {s}");
        let world = build(options(&s))?;
        let row = match run_one(world, &s, frames, horizon, &pot, Some((&rt.energy, unit))) {
            RunEnd::Unavailable(reason) => TradeoffRow {
                setting: s,
                outcome: Outcome::Unavailable { reason },
                seconds: None,
                error: None,
                energy_drift: None,
                com_drift: None,
            },
            RunEnd::Diverged(frame, reason, secs) => TradeoffRow {
                setting: s,
                outcome: Outcome::Unstable { frame, reason },
                seconds: Some(secs),
                error: None,
                energy_drift: None,
                com_drift: None,
            },
            RunEnd::Done(t, secs) => {
                let mut sum = 0.0;
                let mut count = 0usize;
                for (a, b) in t.early.iter().zip(&rt.early) {
                    for (p, q) in a.iter().zip(b) {
                        let d = dist(*p, *q);
                        sum += d * d;
                        count += 1;
                    }
                }
                let error = (sum / count.max(1) as f64).sqrt() / r0;
                let energy = t
                    .energy
                    .iter()
                    .zip(&rt.energy)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
                    / unit;
                let com = t
                    .com
                    .iter()
                    .zip(&rt.com)
                    .map(|(a, b)| dist(*a, *b))
                    .fold(0.0, f64::max)
                    / r0;
                if error.is_finite() && energy.is_finite() && com.is_finite() {
                    TradeoffRow {
                        setting: s,
                        outcome: Outcome::Stable,
                        seconds: Some(secs),
                        error: Some(error),
                        energy_drift: Some(energy),
                        com_drift: Some(com),
                    }
                } else {
                    TradeoffRow {
                        setting: s,
                        outcome: Outcome::Unstable {
                            frame: frames,
                            reason: "non-finite error".into(),
                        },
                        seconds: Some(secs),
                        error: None,
                        energy_drift: None,
                        com_drift: None,
                    }
                }
            }
        };
        rows.push(row);
    }
    Ok(TradeoffReport {
        scene,
        particles,
        frames,
        horizon_frames: horizon,
        rest_spacing: r0,
        energy_unit: unit,
        reference,
        reference_seconds,
        rows,
    })
}

/// [`run_tradeoff`] on a parsed scene.
pub fn run_tradeoff_scene(
    scene: &SceneDesc,
    grid: &TradeoffGrid,
    frames: u32,
) -> Result<TradeoffReport, TradeoffError> {
    run_tradeoff(|o| World::from_scene(scene.clone(), o), grid, frames)
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.6e}")).unwrap_or_default()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Marker colour of the Pareto front in the SVG (crimson).
pub const PARETO_COLOUR: (u8, u8, u8) = (220, 20, 60);

impl TradeoffReport {
    /// Indices of the stable rows on the Pareto front (no other stable row is both at
    /// least as fast and at least as accurate, and better in one), fastest first.
    pub fn pareto_front(&self) -> Vec<usize> {
        let pts: Vec<(usize, f64, f64)> = self
            .rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| match (r.stable(), r.seconds, r.error) {
                (true, Some(t), Some(e)) => Some((i, t, e)),
                _ => None,
            })
            .collect();
        let mut front: Vec<(usize, f64)> = pts
            .iter()
            .filter(|&&(i, t, e)| {
                !pts.iter()
                    .any(|&(j, t2, e2)| j != i && t2 <= t && e2 <= e && (t2 < t || e2 < e))
            })
            .map(|&(i, t, _)| (i, t))
            .collect();
        front.sort_by(|a, b| a.1.total_cmp(&b.1));
        front.into_iter().map(|(i, _)| i).collect()
    }

    /// The CSV header.
    pub const CSV_HEADER: &'static str = "substeps,table,precision,integrator,backend,seconds,error,energy_drift,com_drift,stable,status,pareto,reason";

    /// Writes one line per row; see [`Self::CSV_HEADER`]. Empty fields where a value
    /// was not measured.
    pub fn write_csv(&self, out: &mut impl Write) -> std::io::Result<()> {
        writeln!(out, "{}", Self::CSV_HEADER)?;
        let front = self.pareto_front();
        for (i, r) in self.rows.iter().enumerate() {
            let s = &r.setting;
            writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                s.substeps,
                s.table,
                s.precision,
                s.integrator,
                backend_name(s.backend),
                opt(r.seconds),
                opt(r.error),
                opt(r.energy_drift),
                opt(r.com_drift),
                r.stable(),
                r.outcome.label(),
                front.contains(&i),
                csv_field(r.outcome.reason())
            )?;
        }
        Ok(())
    }

    /// [`Self::write_csv`] into a file.
    pub fn write_csv_file(&self, path: &Path) -> Result<(), TradeoffError> {
        let io = |source| TradeoffError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        self.write_csv(&mut f).map_err(io)?;
        f.flush().map_err(io)
    }

    /// A plain-text table of every row.
    pub fn table(&self) -> String {
        let mut s = format!(
            "scene `{}`: {} particles, {} frames; error = RMS position over frames 1..={} in rest spacings ({:.4}); energy in N eps ({:.4e}); reference: {} ({:.3} s)\n",
            self.scene,
            self.particles,
            self.frames,
            self.horizon_frames,
            self.rest_spacing,
            self.energy_unit,
            self.reference,
            self.reference_seconds
        );
        s += &format!(
            "{:>8} {:>8} {:>4} {:>13} {:>4} {:>10} {:>10} {:>10} {:>10} {:>11}  {}\n",
            "substeps",
            "table",
            "prec",
            "integrator",
            "back",
            "seconds",
            "error",
            "energy",
            "com",
            "status",
            "note"
        );
        let front = self.pareto_front();
        for (i, r) in self.rows.iter().enumerate() {
            let st = &r.setting;
            let f = |x: Option<f64>| x.map(|v| format!("{v:.3e}")).unwrap_or_else(|| "-".into());
            let note = match &r.outcome {
                Outcome::Stable if front.contains(&i) => "pareto".to_string(),
                Outcome::Stable => String::new(),
                Outcome::Unstable { frame, reason } => format!("frame {frame}: {reason}"),
                Outcome::Unavailable { reason } => reason.clone(),
            };
            s += &format!(
                "{:>8} {:>8} {:>4} {:>13} {:>4} {:>10} {:>10} {:>10} {:>10} {:>11}  {}\n",
                st.substeps,
                st.table.to_string(),
                st.precision.to_string(),
                st.integrator.to_string(),
                backend_name(st.backend),
                f(r.seconds),
                f(r.error),
                f(r.energy_drift),
                f(r.com_drift),
                r.outcome.label(),
                note
            );
        }
        s
    }

    /// Draws error (rest spacings) against wall time (seconds), both log scale, one
    /// point per stable row, the Pareto front as a line with crimson
    /// ([`PARETO_COLOUR`]) markers, into an SVG file. Each front point is also named in
    /// an SVG comment `<!-- pareto: SETTING -->`.
    pub fn plot_svg(&self, path: &Path) -> Result<(), TradeoffError> {
        let svg = self.plot_svg_string()?;
        std::fs::write(path, svg).map_err(|source| TradeoffError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// [`Self::plot_svg`] into a string.
    pub fn plot_svg_string(&self) -> Result<String, TradeoffError> {
        use plotters::prelude::*;
        let err = |e: &dyn std::fmt::Display| TradeoffError::Plot {
            path: "svg".into(),
            what: e.to_string(),
        };
        const FLOOR: f64 = 1e-12;
        let pts: Vec<(f64, f64)> = self
            .rows
            .iter()
            .filter_map(|r| match (r.stable(), r.seconds, r.error) {
                (true, Some(t), Some(e)) => Some((t.max(1e-9), e.max(FLOOR))),
                _ => None,
            })
            .collect();
        let front: Vec<(f64, f64)> = self
            .pareto_front()
            .iter()
            .filter_map(|&i| {
                let r = &self.rows[i];
                Some((r.seconds?.max(1e-9), r.error?.max(FLOOR)))
            })
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
        for &(x, y) in &pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if pts.is_empty() {
            (x0, x1, y0, y1) = (1e-3, 1.0, 1e-6, 1.0);
        }
        let (x0, x1, y0, y1) = (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5);
        let mut buf = String::new();
        {
            let root = SVGBackend::with_string(&mut buf, (900, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!(
                        "{}: error vs wall time ({} frames)",
                        self.scene, self.frames
                    ),
                    ("sans-serif", 20),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(70)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("wall time (s)")
                .y_desc("RMS position error (rest spacings)")
                .x_label_formatter(&|x| format!("{x:.0e}"))
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .draw()
                .map_err(|e| err(&e))?;
            chart
                .draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, 3, RGBColor(70, 110, 180).filled())),
                )
                .map_err(|e| err(&e))?
                .label("setting")
                .legend(|(x, y)| Circle::new((x, y), 3, RGBColor(70, 110, 180).filled()));
            let (r, g, b) = PARETO_COLOUR;
            let c = RGBColor(r, g, b);
            chart
                .draw_series(LineSeries::new(front.iter().copied(), c.stroke_width(2)))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(front.iter().map(|&p| TriangleMarker::new(p, 7, c.filled())))
                .map_err(|e| err(&e))?
                .label("Pareto front")
                .legend(move |(x, y)| TriangleMarker::new((x, y), 7, c.filled()));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(&e))?;
            root.present().map_err(|e| err(&e))?;
        }
        let mut comments = String::new();
        for &i in &self.pareto_front() {
            comments += &format!("<!-- pareto: {} -->\n", self.rows[i].setting);
        }
        Ok(match buf.rfind("</svg>") {
            Some(k) => format!("{}{}{}", &buf[..k], comments, &buf[k..]),
            None => buf + &comments,
        })
    }
}
