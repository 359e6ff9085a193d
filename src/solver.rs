//! The interface every backend implements, and the choice between them.
//!
//! Entry points: [`Solver`] (advance frames, request and collect snapshots),
//! [`Snapshot`] (particle state by id), [`SolverOptions`], [`Backend`], [`Precision`],
//! [`PairMode`], and [`create_solver`] (build the backend a run asked for).

use crate::forces::ForceEval;
use crate::output::{FluidFrame, FrameRecord, ObjectFrame};
pub use crate::rigid_pass::BodyState;
use crate::world::{Integrator, World};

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
    #[error("GPU backend: {0}")]
    Gpu(String),
    #[error("{0}")]
    Unsupported(String),
    #[error(transparent)]
    World(#[from] crate::world::WorldError),
}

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
}

impl Snapshot {
    /// The frame's output record, one [`FluidFrame`] per fluid and one [`ObjectFrame`]
    /// per object (its origin, rotation `x y z w`, `UniformScale`, and the mesh
    /// [`object_mesh_filename`] names).
    pub fn to_frame_record(&self, world: &World) -> FrameRecord {
        let f32x3 = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let fluids = world
            .entities
            .iter()
            .filter(|e| e.kind == crate::forces::EntityKind::Fluid)
            .map(|e| {
                let r = e.first as usize..(e.first + e.count) as usize;
                FluidFrame {
                    name: e.name.clone(),
                    positions: self.positions[r.clone()].iter().map(f32x3).collect(),
                    velocities: self.velocities[r].iter().map(f32x3).collect(),
                    first_id: e.first,
                }
            })
            .collect();
        FrameRecord {
            number: self.frame,
            time: self.frame as f64 * world.frame_time(),
            fluids,
            objects: world
                .bodies
                .iter()
                .zip(&self.bodies)
                .map(|(b, s)| ObjectFrame {
                    name: b.body.name.clone(),
                    uniform_scale: b.uniform_scale,
                    position: s.origin,
                    rotation: s.rotation,
                    filename: object_mesh_filename(&world.scene.name, &b.body.name),
                })
                .collect(),
        }
    }
}

/// The `Filename` a `.sim` file gives object `object` of scene `scene`:
/// `<SceneName>Geo/<ObjectName>.obj`, relative to the folder that holds the
/// `<SceneName>Sim` folder (the scene's folder, or the parent of `--out DIR`), where
/// [`crate::run::simulate`] writes the object's mesh once before frame 0 (thesis §4.3: the
/// `Sim` and `Geo` folders side by side).
pub fn object_mesh_filename(scene: &str, object: &str) -> String {
    format!("{scene}Geo/{object}.obj")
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
    /// frame this produces (for error messages).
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
    /// Snapshots that are ready, oldest first; with `wait`, every requested one.
    fn take_snapshots(&mut self, wait: bool) -> Result<Vec<Snapshot>, SimError>;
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

/// Builds the solver a run asked for. `Auto` picks a hardware GPU if one exists
/// (see [`crate::gpu::pick_backend`]) and logs which.
pub fn create_solver(world: World, options: SolverOptions) -> Result<Box<dyn Solver>, SimError> {
    match options.backend {
        Backend::Cpu => Ok(cpu_solver(world, options)),
        Backend::Gpu => crate::gpu::create_gpu_solver(world, options, false),
        Backend::Auto => crate::gpu::create_gpu_solver(world.clone(), options, true).or_else(|e| {
            log::info!("backend auto: using the CPU ({e})");
            Ok(cpu_solver(world, options))
        }),
    }
}

fn cpu_solver(world: World, options: SolverOptions) -> Box<dyn Solver> {
    use crate::cpu_solver::CpuSolver;
    match options.precision {
        Precision::F32 => Box::new(CpuSolver::<f32>::new(world, options)),
        Precision::F64 => Box::new(CpuSolver::<f64>::new(world, options)),
    }
}

/// Force evaluation a solver will use, for descriptions.
pub fn describe_eval(e: ForceEval) -> String {
    match e {
        ForceEval::Table(n) => format!("{n}-sample tables"),
        ForceEval::Analytic => "analytic forces".into(),
    }
}

/// Bytes a backend allocates for a world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// Bytes per particle.
    pub per_particle: usize,
    /// Bytes independent of the particle count (tables, rules, grid buckets).
    pub fixed: usize,
    pub particles: usize,
}

impl MemoryEstimate {
    pub fn total(&self) -> u64 {
        self.per_particle as u64 * self.particles as u64 + self.fixed as u64
    }
}

/// What the CPU backend will allocate (state, double buffers, scratch, snapshots aside).
pub fn memory_estimate(world: &World, options: &SolverOptions) -> MemoryEstimate {
    let real = match options.precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    let threads = rayon::current_num_threads().max(1);
    // pos, vel and their sort buffers; force; id, entity and their sort buffers; key, order.
    let mut per = 3 * real * 5 + 4 * 4 + 4 * 2;
    if options.pair_mode == PairMode::PairOnce {
        per += 3 * real * threads;
    }
    MemoryEstimate {
        per_particle: per,
        fixed: world.fixed_bytes(),
        particles: world.particle_count(),
    }
}

/// Memory this machine has available (bytes), from `/proc/meminfo`'s `MemAvailable`.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Refuses a world whose CPU state would not fit in the available memory, before any
/// of it is allocated.
pub fn check_memory(
    world: &World,
    options: &SolverOptions,
) -> Result<(), crate::world::WorldError> {
    let est = memory_estimate(world, options);
    if let Some(avail) = available_memory() {
        if est.total() > avail {
            return Err(crate::world::WorldError::TooLarge {
                scene: world.scene.name.clone(),
                backend: "cpu".into(),
                particles: est.particles,
                per_particle: est.per_particle,
                fixed: est.fixed,
                needed: est.total(),
                limit: avail,
                rule: "the memory this machine has available (MemAvailable)".into(),
            });
        }
    }
    Ok(())
}
