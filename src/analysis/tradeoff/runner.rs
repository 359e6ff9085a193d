//! Running a trade-off: every setting and the reference, timed and measured.
//! Entry points: [`run_tradeoff`], [`run_tradeoff_scene`].

use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::{SimError, error_chain};
use crate::backend::factory::create_solver;
use crate::backend::solver::{Backend, PairMode, Precision, Snapshot, SolverOptions};
use crate::model::forces::ForceEval;
use crate::scene::SceneDesc;
use crate::world::{World, WorldError, WorldOptions};
use std::time::Instant;

use super::ENERGY_BLOWUP;
use super::report::{Outcome, TradeoffReport, TradeoffRow};
use super::settings::{Setting, TradeoffError, TradeoffGrid};
use crate::analysis::energy::{
    Potentials, centre_of_mass, energy_scale, rest_spacing, total_energy,
};

/// The per-frame measures of one run.
struct Trace {
    /// Positions by id at frames `1..=horizon`.
    early: Vec<Vec<[f64; 3]>>,
    /// Total energy at frames `0..=frames`.
    energy: Vec<f64>,
    /// Centre of mass at frames `0..=frames`.
    com: Vec<[f64; 3]>,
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
    /// The run stopped at a frame: a divergence ([`SimError::Diverged`]) or another
    /// solver failure.
    Stopped(u32, SimError, f64),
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
    if s.backend != Backend::Gpu
        && let Err(e) = crate::backend::memory::check_memory(&world, &options)
    {
        return RunEnd::Unavailable(e.to_string());
    }
    let bounds = HealthBounds::of(&world);
    let measure_world = world.clone();
    let mut solver = match create_solver(world, options) {
        Ok(s) => s,
        Err(e) => return RunEnd::Unavailable(error_chain(&e)),
    };
    let mut trace = Trace {
        early: Vec::new(),
        energy: Vec::new(),
        com: Vec::new(),
    };
    let mut seconds = 0.0;
    let diverged = |frame: u32, what: String| SimError::Diverged {
        frame,
        substance: "the scene".into(),
        what,
        cause: "its total energy grew without bound".into(),
        advice: crate::analysis::stability::assess(&measure_world).advice(
            measure_world.substeps,
            measure_world.substeps.saturating_mul(2),
        ),
    };
    let record = |snap: &Snapshot, trace: &mut Trace| -> Result<(), SimError> {
        check_health(&measure_world, snap, &bounds)?;
        let e = total_energy(&measure_world, pot, snap);
        if !e.is_finite() {
            return Err(diverged(snap.frame, "non-finite energy".into()));
        }
        if let Some((reference, unit)) = energy_limit
            && let Some(&er) = reference.get(snap.frame as usize)
            && e - er > ENERGY_BLOWUP * unit
        {
            return Err(diverged(
                snap.frame,
                format!(
                    "energy blew up: {:.3e} above the reference's, more than {ENERGY_BLOWUP} N eps",
                    e - er
                ),
            ));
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
            if let Err(e) = record(&snap, &mut trace) {
                return RunEnd::Stopped(0, e, seconds);
            }
        }
        Err(e) => return RunEnd::Unavailable(error_chain(&e)),
    }
    for f in 1..=frames {
        let t = Instant::now();
        let step = solver.step_frame(f).and_then(|_| solver.snapshot_now(f));
        seconds += t.elapsed().as_secs_f64();
        match step {
            Ok(snap) => {
                if let Err(e) = record(&snap, &mut trace) {
                    return RunEnd::Stopped(f, e, seconds);
                }
            }
            Err(e) => return RunEnd::Stopped(f, e, seconds),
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
    let ref_world = build(world_options(&reference))?;
    let pot = Potentials::of(&ref_world);
    let r0 = rest_spacing(&ref_world);
    let unit = energy_scale(&ref_world, &pot);
    let particles = ref_world.particle_count();
    let scene = ref_world.scene.name.clone();
    let (rt, reference_seconds) = run_reference(ref_world, &reference, frames, horizon, &pot)?;
    // Probe the GPU once: when there is none every GPU row says why, without retrying.
    let gpu_missing = if settings.iter().any(|s| s.backend == Backend::Gpu) {
        let probe = build(world_options(&settings[0]))?;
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
            rows.push(unmeasured_row(
                s,
                Outcome::Unavailable {
                    reason: reason.clone(),
                },
                None,
            ));
            continue;
        }
        log::debug!("tradeoff: {s}");
        let world = build(world_options(&s))?;
        let end = run_one(world, &s, frames, horizon, &pot, Some((&rt.energy, unit)));
        rows.push(row_of(s, end, &rt, r0, unit, frames));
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

/// The world a setting simulates: its substeps and force evaluation.
fn world_options(s: &Setting) -> WorldOptions {
    WorldOptions {
        substeps: Some(s.substeps),
        force_eval: s.table,
    }
}

/// The reference run's trace and seconds; its failure fails the whole trade-off.
fn run_reference(
    world: World,
    reference: &Setting,
    frames: u32,
    horizon: u32,
    pot: &Potentials,
) -> Result<(Trace, f64), TradeoffError> {
    let source = match run_one(world, reference, frames, horizon, pot, None) {
        RunEnd::Done(t, s) => return Ok((t, s)),
        RunEnd::Stopped(_, e, _) => Box::new(e),
        RunEnd::Unavailable(why) => Box::new(SimError::Unsupported(why)),
    };
    Err(TradeoffError::Reference {
        setting: reference.to_string(),
        source,
    })
}

/// A row without measures: `outcome`, and the seconds run before it (if any).
fn unmeasured_row(setting: Setting, outcome: Outcome, seconds: Option<f64>) -> TradeoffRow {
    TradeoffRow {
        setting,
        outcome,
        seconds,
        error: None,
        energy_drift: None,
        com_drift: None,
    }
}

/// Setting `s`'s row from how its run ended, measured against the reference's trace
/// `rt`: the early positions' RMS error (in rest spacings `r0`), the largest energy
/// drift (in `unit`s), the largest centre-of-mass drift (in `r0`).
fn row_of(s: Setting, end: RunEnd, rt: &Trace, r0: f64, unit: f64, frames: u32) -> TradeoffRow {
    let (t, secs) = match end {
        RunEnd::Unavailable(reason) => {
            return unmeasured_row(s, Outcome::Unavailable { reason }, None);
        }
        RunEnd::Stopped(frame, e, secs) => {
            let reason = match e {
                SimError::Diverged { .. } => e.to_string(),
                other => format!("the solver failed: {}", error_chain(&other)),
            };
            return unmeasured_row(s, Outcome::Unstable { frame, reason }, Some(secs));
        }
        RunEnd::Done(t, secs) => (t, secs),
    };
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
        let outcome = Outcome::Unstable {
            frame: frames,
            reason: "non-finite error".into(),
        };
        unmeasured_row(s, outcome, Some(secs))
    }
}

/// [`run_tradeoff`] on a parsed scene.
pub fn run_tradeoff_scene(
    scene: &SceneDesc,
    grid: &TradeoffGrid,
    frames: u32,
) -> Result<TradeoffReport, TradeoffError> {
    run_tradeoff(|o| World::from_scene(scene.clone(), o), grid, frames)
}
