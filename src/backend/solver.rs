//! The interface every backend implements.
//!
//! Entry points: [`Solver`] (advance frames, request and collect snapshots),
//! [`Snapshot`] (particle state by id), [`SolverOptions`], [`Backend`], [`Precision`],
//! [`PairMode`]. [`crate::backend::factory::create_solver`] builds the backend a run
//! asked for.

use crate::backend::error::SimError;
use crate::backend::rigid_pass::BodyState;
use crate::model::forces::ForceEval;
use crate::world::{Integrator, World};

/// Which backend runs the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// A hardware GPU adapter if there is one, else the CPU.
    #[default]
    Auto,
    Cpu,
    Gpu,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Backend::Auto),
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            _ => Err(format!("backend `{s}`: expected auto, cpu or gpu")),
        }
    }
}

/// Floating-point precision of the CPU state and arithmetic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    #[default]
    F32,
    /// CPU only: the reference for accuracy measurements.
    F64,
}

impl Precision {
    /// Bytes of one real number at this precision.
    pub fn bytes(self) -> usize {
        match self {
            Precision::F32 => 4,
            Precision::F64 => 8,
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        })
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(Precision::F32),
            "f64" => Ok(Precision::F64),
            _ => Err(format!("precision `{s}`: expected f32 or f64")),
        }
    }
}

/// How the CPU evaluates particle pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PairMode {
    /// Each particle gathers the forces of all its neighbours (each pair evaluated
    /// twice, no write conflicts; what the GPU does).
    Gather,
    /// Each pair evaluated once and applied to both (Newton's third law, the thesis's
    /// optimisation), with one force buffer per thread. The default: measured faster
    /// here (README, "Performance").
    #[default]
    PairOnce,
}

impl std::str::FromStr for PairMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "gather" => Ok(PairMode::Gather),
            "pair-once" | "paironce" => Ok(PairMode::PairOnce),
            _ => Err(format!("pair mode `{s}`: expected gather or pair-once")),
        }
    }
}

/// Options of a solver (not of the scene).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolverOptions {
    pub backend: Backend,
    pub integrator: Integrator,
    pub precision: Precision,
    pub pair_mode: PairMode,
}

/// Particle state at one frame, by particle id (scene order).
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub frame: u32,
    /// Length.
    pub positions: Vec<[f64; 3]>,
    /// Length/time.
    pub velocities: Vec<[f64; 3]>,
    /// One per object, in scene order (`World::bodies` order): where the body is.
    pub bodies: Vec<BodyState>,
    /// `None`: `positions[i]` is particle `i`, every particle of the scene (a run whose
    /// count never changes). `Some`: a pouring run (emitters, sinks, lifespans):
    /// `positions[k]` is the live particle `ids[k]`, ids ascending.
    pub live: Option<LiveParticles>,
}

/// Which particles a pouring run's [`Snapshot`] holds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LiveParticles {
    /// Ids, ascending (the scene's particles first, then births in birth order).
    pub ids: Vec<u32>,
    /// Entity of each (`World::entities` index).
    pub entities: Vec<u32>,
}

impl Snapshot {
    /// The entity (`World::entities` index) of the snapshot's particle `k`.
    pub fn entity(&self, world: &World, k: usize) -> u32 {
        match &self.live {
            Some(l) => l.entities[k],
            None => world.entity_of[k],
        }
    }

    /// The id of the snapshot's particle `k`.
    pub fn id(&self, k: usize) -> u32 {
        match &self.live {
            Some(l) => l.ids[k],
            None => k as u32,
        }
    }

    /// The world's initial state as frame 0 (a copy of its positions and velocities,
    /// 48 bytes a particle; each body where the scene places it).
    pub fn initial(world: &World) -> Snapshot {
        Snapshot {
            frame: 0,
            positions: world.positions.clone(),
            velocities: world.velocities.clone(),
            bodies: world
                .bodies
                .iter()
                .map(|b| BodyState::of(&b.body))
                .collect(),
            live: None,
        }
    }
}

/// A backend: owns the evolving state of a [`World`].
pub trait Solver: Send {
    /// One line: backend, device, precision, options.
    fn describe(&self) -> String;
    /// The world being simulated.
    fn world(&self) -> &World;
    /// Advances one substep of `world().dt`.
    fn substep(&mut self) -> Result<(), SimError>;
    /// Advances one frame (`world().substeps` substeps). `frame` is the number of the
    /// frame this produces; no backend reads it today.
    fn step_frame(&mut self, frame: u32) -> Result<(), SimError> {
        let _ = frame;
        for _ in 0..self.world().substeps {
            self.substep()?;
        }
        Ok(())
    }
    /// Asks for a snapshot of the current state, labelled `frame`. A GPU backend copies
    /// it aside and reads it back while later frames run.
    fn request_snapshot(&mut self, frame: u32) -> Result<(), SimError>;
    /// The oldest requested snapshot if it is ready (with `wait`, waited for), one at a
    /// time: a run loop that hands each to the writer before taking the next holds one
    /// snapshot at once, where [`Self::take_snapshots`] may return several.
    fn take_snapshot(&mut self, wait: bool) -> Result<Option<Snapshot>, SimError>;
    /// Snapshots that are ready, oldest first; with `wait`, every requested one.
    fn take_snapshots(&mut self, wait: bool) -> Result<Vec<Snapshot>, SimError> {
        let mut out = Vec::new();
        while let Some(s) = self.take_snapshot(wait)? {
            out.push(s);
        }
        Ok(out)
    }
    /// Everything a later [`Self::restore_state`] needs to continue bit for bit, as
    /// opaque bytes (a checkpoint stores them); `None` when this backend cannot resume.
    fn save_state(&mut self) -> Result<Option<Vec<u8>>, SimError> {
        let mut bytes = Vec::new();
        let saved = self.save_state_to(&mut |b| bytes.extend_from_slice(b))?;
        Ok(saved.then_some(bytes))
    }
    /// [`Self::save_state`]'s bytes handed to `sink` in pieces (a checkpoint streams
    /// them to its file, so the whole state is never held a second time); returns
    /// `false`, having written nothing, when this backend cannot resume. Two calls on
    /// an unchanged solver give the same bytes.
    fn save_state_to(&mut self, sink: &mut dyn FnMut(&[u8])) -> Result<bool, SimError> {
        let _ = sink;
        Ok(false)
    }
    /// Replaces the state by one [`Self::save_state`] returned (same scene, backend and
    /// precision). On error the state is unchanged.
    fn restore_state(&mut self, state: &[u8]) -> Result<(), SimError> {
        let _ = state;
        Err(SimError::Unsupported(format!(
            "{} cannot resume from a saved state",
            self.describe()
        )))
    }
    /// Frees the world's copy of the initial state ([`World::release_initial_state`])
    /// once the backend holds its own; `world().positions` is empty afterwards. The
    /// run loop calls it after computing its health bounds.
    fn release_initial_state(&mut self) {}
    /// The current state now (waits for the device).
    fn snapshot_now(&mut self, frame: u32) -> Result<Snapshot, SimError> {
        let mut earlier = self.take_snapshots(true)?;
        self.request_snapshot(frame)?;
        earlier.clear();
        let mut s = self.take_snapshots(true)?;
        s.pop()
            .ok_or_else(|| SimError::Unsupported("the backend returned no snapshot".into()))
    }
}

/// Force evaluation a solver will use, for descriptions.
pub fn describe_eval(e: ForceEval) -> String {
    match e {
        ForceEval::Table(n) => format!("{n}-sample tables"),
        ForceEval::Analytic => "analytic forces".into(),
    }
}
