//! What a backend will allocate, estimated before it does: [`memory_estimate`] (the CPU
//! backend), [`available_memory`] (the least of `MemAvailable`, `RLIMIT_AS` and the
//! cgroup's limit), and [`check_memory`] (refuse a world that would not fit).

use crate::backend::solver::{PairMode, SolverOptions};
use crate::world::World;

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

/// Bytes of a run's process independent of the scene (measured: the binary's resident
/// pages, thread stacks, the allocator's own): 8 MiB.
pub const RUNTIME_FIXED_BYTES: usize = 8 << 20;

/// Bytes of a recorded frame in memory a fluid particle (`f32` positions and
/// velocities; `FrameRecord::bytes_for`).
pub const FRAME_BYTES_PER_PARTICLE: u64 = 24;

/// Bytes of frames the writer's queue may hold when frames are large: 16 MiB.
pub const QUEUE_BYTES: u64 = 16 << 20;

/// Frames the writer's queue holds at most (small frames): 4 (the writer's
/// `DEFAULT_QUEUE_FRAMES`).
pub const QUEUE_FRAMES: usize = 4;

/// The writer queue's length for frames of `frame_bytes` bytes in memory: as many as
/// fit in [`QUEUE_BYTES`], at most [`QUEUE_FRAMES`], possibly 0 (each submit then
/// waits for the writer thread to take the frame). At 24 bytes a particle: 4 frames up
/// to 174 762 particles, 0 from 699 051.
pub fn queue_frames_for(frame_bytes: u64) -> usize {
    (QUEUE_BYTES / frame_bytes.max(1)).min(QUEUE_FRAMES as u64) as usize
}

/// What a CPU run holds a particle, by part (bytes): the model behind
/// [`memory_estimate`], printed by `softsub check`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CpuParts {
    /// The solver's state: positions, velocities and forces (`3 × real` each), ids and
    /// entities (4 each), the counting sort's keys and order (4 each).
    pub state: usize,
    /// The substep's scratch: the sort's second buffers of positions, velocities, ids
    /// and entities (`3 × real` and 4 each; a rebuild sorts once, on the list's grid,
    /// with the state's counting sort), and pair-once's per-thread force buffers (`3 × real` for each thread
    /// but the first, which sums into the forces). With the Verlet list the second
    /// buffers live only through a rebuild's sorts (the position buffer stays, as the
    /// list's reference positions), and the list is refilled in place, a wave of rows
    /// at a time. The cluster pass ([`crate::backend::cpu::cluster`]) holds instead of
    /// the per-thread buffers its packed positions and velocities and a packed force
    /// array a thread (64 bytes a cluster each), freed before a rebuild's sort: the
    /// larger of the second buffers and those with the reference positions counts.
    pub scratch: usize,
    /// Of [`Self::scratch`], what a frame's end keeps: the cluster pass's packed
    /// positions and velocities (64 bytes a cluster each; 0 without the pass), which
    /// the next substep overwrites in place instead of faulting them in again.
    pub kept: usize,
    /// The Verlet list (every scene with forces): row offsets (4; the state
    /// is kept in the list's order, so rows need no index) and the candidates (4 each);
    /// on the cluster pass ([`crate::backend::cpu::cluster`]) each cluster's start and
    /// row offset (4 each) and its partner clusters (4 each).
    pub list: usize,
    /// The world's entity index (4), kept for the frame records.
    pub world: usize,
    /// One frame in flight to the writer (24: `f32` positions and velocities), written
    /// while the next frame's substeps run.
    pub frame: usize,
}

impl CpuParts {
    /// The substeps' peak a particle: every part at once.
    pub fn substeps(&self) -> usize {
        self.state + self.scratch + self.list + self.world + self.frame
    }
}

/// The parts of a CPU run of `world` a particle ([`CpuParts`]).
pub fn cpu_parts(world: &World, options: &SolverOptions) -> CpuParts {
    let real = options.precision.bytes();
    let threads = rayon::current_num_threads().max(1);
    let mut scratch = 3 * real * 2 + 4 * 2;
    let mut kept = 0;
    let list = if crate::backend::cpu::clusters_apply(world, options) {
        // The cluster pass: its packed positions and velocities and one packed force
        // array a thread (a 64-byte block a cluster each) instead of the per-thread
        // buffers; the list holds each cluster's start and row offset and the partners
        // (4 bytes each).
        // A rebuild frees them before its sort, so they never meet the sort's second
        // buffers: the larger of those and the reference positions with them counts.
        let (clusters, partners) = crate::backend::cpu::cluster::estimated_per_particle(world);
        let packed = (clusters * 64.0 * (2 + threads) as f64).ceil() as usize;
        scratch = scratch.max(3 * real + packed);
        kept = (clusters * 64.0 * 2.0).ceil() as usize;
        (clusters * 8.0 + partners * 4.0).ceil() as usize
    } else {
        if options.pair_mode == PairMode::PairOnce {
            scratch += 3 * real * (threads - 1);
        }
        let half = options.pair_mode == PairMode::PairOnce;
        let candidates = crate::backend::verlet::estimated_candidates(world, half);
        4 + (candidates * 4.0).ceil() as usize
    };
    CpuParts {
        state: state_per_particle(real),
        scratch,
        kept,
        list,
        world: WORLD_PER_PARTICLE,
        frame: FRAME_BYTES_PER_PARTICLE as usize,
    }
}

/// A particle's solver state at `real` bytes a number ([`CpuParts::state`]): positions,
/// velocities and forces (`3 × real` each), ids and entities (4 each), the counting
/// sort's keys and order (4 each).
fn state_per_particle(real: usize) -> usize {
    3 * real * 3 + 4 * 2 + 4 * 2
}

/// A particle's share of the world ([`CpuParts::world`]): its entity index.
const WORLD_PER_PARTICLE: usize = 4;

/// What a run's start holds a particle beyond its state and the world: frame 0's
/// snapshot (48) and its health check (36).
const START_EXTRA_PER_PARTICLE: usize = 48 + 36;

/// A particle's bytes at a CPU run's start ([`CpuPhases::start`]), needing no
/// neighbour count: [`memory_floor`] and [`cpu_phases`] both use it.
fn start_per_particle(real: usize) -> usize {
    state_per_particle(real) + WORLD_PER_PARTICLE + START_EXTRA_PER_PARTICLE
}

/// The peak resident memory of a CPU `softsub run` of `world`, recording on (the
/// figure `check` prints and [`check_memory`] refuses by). Per particle, the largest
/// of three phases:
///
/// - the substeps: every part of [`cpu_parts`] at once;
/// - a recorded frame's end: the state, the list with its reference positions and the
///   cluster pass's packed state ([`CpuParts::kept`]; the substep's other scratch is
///   freed first, `CpuSolver::request_snapshot`), the entity index, and the snapshot
///   (48: `f64` positions and velocities, by id) turning into the `f32` frame record
///   ([`SNAPSHOT_PEAK_PER_PARTICLE`]). The frame's run state is streamed to its file a piece at a time afterwards
///   ([`crate::run::simulate_long`]) and adds nothing;
/// - the start: the state without scratch, the entity index, the frame-0 snapshot
///   and the health bound's energy sum over it (36: an `f64` sorted copy, keys,
///   order, entities).
///
/// Not counted: frames waiting for the writer beyond the one in flight, and the
/// previous frame still being written at a frame's end: both happen only while the disk
/// is slower than the solver, and then add at most [`writer_queue_bytes`] plus one
/// frame (`check` prints it beside this figure).
///
/// Fixed: the world's tables, rules and grid buckets ([`World::fixed_bytes`]) and
/// [`RUNTIME_FIXED_BYTES`]. Measured figures are in the README ("Memory of large
/// runs", `benches/memory.sh`) and checked by `tests/integration/memory.rs`.
pub fn memory_estimate(world: &World, options: &SolverOptions) -> MemoryEstimate {
    let p = cpu_phases(world, options);
    MemoryEstimate {
        per_particle: p.substeps.max(p.frame_end).max(p.start),
        fixed: world.fixed_bytes() + RUNTIME_FIXED_BYTES,
        // A pouring scene's peak (issue 26): its emitters' births by the scene's end.
        particles: world.peak_particle_count(world.scene.frames),
    }
}

/// Bytes a particle in each phase of a CPU run ([`memory_estimate`] takes the largest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuPhases {
    pub substeps: usize,
    pub frame_end: usize,
    pub start: usize,
}

/// The three phases of [`memory_estimate`], a particle.
pub fn cpu_phases(world: &World, options: &SolverOptions) -> CpuPhases {
    let parts = cpu_parts(world, options);
    let real = options.precision.bytes();
    // The list's reference positions stay through a snapshot.
    let reference = 3 * real;
    CpuPhases {
        substeps: parts.substeps(),
        frame_end: parts.state
            + parts.list
            + reference
            + parts.kept
            + parts.world
            + SNAPSHOT_PEAK_PER_PARTICLE,
        start: start_per_particle(real),
    }
}

/// A snapshot (`f64` positions and velocities, 48 bytes a particle): the most a frame's
/// hand-over holds at once, since its conversion into the `f32` frame record frees
/// it block by block as it fills the record (`FrameRecord::from_snapshot_owned`).
pub const SNAPSHOT_PEAK_PER_PARTICLE: usize = 48;

/// The most a run holds beyond [`memory_estimate`] while the disk is slower than the
/// solver: the writer's queue ([`writer_queue_bytes`]) and the frame being written.
pub fn slow_disk_bytes(particles: usize) -> u64 {
    writer_queue_bytes(particles) + FRAME_BYTES_PER_PARTICLE * particles as u64
}

/// The most the writer's queue holds for frames of `particles` fluid particles when
/// the disk falls behind (bytes): [`queue_frames_for`] frames of
/// [`FRAME_BYTES_PER_PARTICLE`] a particle.
pub fn writer_queue_bytes(particles: usize) -> u64 {
    let frame = FRAME_BYTES_PER_PARTICLE * particles as u64;
    queue_frames_for(frame) as u64 * frame
}

/// The most bytes of the run state file ([`crate::checkpoint`]) a run rewrites after
/// every recorded frame: its header (with the run's settings, about 512 bytes) and the
/// solver's state, at the run's peak count ([`World::peak_particle_count`]). CPU: its
/// precision and particle count, positions and velocities at the run's precision, ids
/// and entities (4 each), 160 bytes a rigid body, and a pouring run's own state
/// ([`pour_state_bytes`]). GPU (`--backend gpu`):
/// [`crate::backend::gpu::solver::saved_state_bytes`], 40 bytes a particle, with a
/// device name of [`GPU_DEVICE_NAME_BYTES`], and, when its count changes (emitters,
/// sinks, lifespans: the GPU saves no pouring state for fields alone), the same
/// pouring state as the CPU's. `None` when the size has no bound known before the run
/// ([`World::births_bound`]).
pub fn run_state_bytes(world: &World, options: &SolverOptions) -> Option<u64> {
    let n = world.peak_particle_count(world.scene.frames) as u64;
    if options.backend == crate::backend::solver::Backend::Gpu {
        let state = crate::backend::gpu::solver::saved_state_bytes(
            n,
            crate::backend::gpu::kernels::neighbours::uses_list(world),
            world.bodies.len() as u64,
            world.has_dynamic_bodies(),
            GPU_DEVICE_NAME_BYTES,
        );
        let pour = if world.count_changes() {
            pour_state_bytes(world)?
        } else {
            0
        };
        return Some(512 + state + 8 + pour);
    }
    let real = options.precision.bytes();
    let pour = pour_state_bytes(world)?;
    Some(512 + 16 + n * (6 * real as u64 + 8) + 8 + 160 * world.bodies.len() as u64 + pour)
}

/// Bytes a pouring CPU run's state adds ([`crate::backend::cpu`]'s `PourState`), at
/// most, over the scene's frames: the substep count (8), each emitter's births (8, and
/// 32 for one on an `<Object>`: the distance and place it tracks), the number of ids
/// given (8) and every birth's time and entity (12 each, [`World::births_bound`]). 0 for
/// a scene without emitters, sinks, lifespans or fields; `None` when the births have no
/// bound known before the run.
pub fn pour_state_bytes(world: &World) -> Option<u64> {
    let scene = &world.scene;
    let emitters = scene.fluids.iter().flat_map(|f| &f.pour.emitters);
    if !world.count_changes() && world.fields.is_empty() {
        return Some(0);
    }
    let per_emitter: u64 = emitters
        .map(|e| match e.shape {
            crate::scene::desc::EmitterShape::Object { .. } => 40,
            _ => 8,
        })
        .sum();
    let births = world.births_bound(scene.frames)?;
    Some(8 + per_emitter + 8 + births.saturating_mul(12))
}

/// Bytes [`run_state_bytes`] allows for the GPU's description in its state (lavapipe's
/// is about 80).
pub const GPU_DEVICE_NAME_BYTES: u64 = 128;

/// Host memory of a GPU run beyond the device buffers, a particle: the world's entity
/// index (4) and, at a frame's end, the `f64` snapshot read back from the staging
/// buffer turning into the frame record ([`SNAPSHOT_PEAK_PER_PARTICLE`]); during the
/// substeps only the frame in flight to the writer (24) is held, less. Frames held
/// while the disk is slower than the GPU are [`slow_disk_bytes`], as on the CPU.
pub const GPU_HOST_PER_PARTICLE: usize = 4 + SNAPSHOT_PEAK_PER_PARTICLE;

/// The driver's own resident memory on lavapipe (the software Vulkan driver, LLVM
/// included), measured: 80 MiB. A hardware driver's differs.
pub const LAVAPIPE_RUNTIME_BYTES: usize = 80 << 20;

/// The peak of a GPU `softsub run`, recording on, with device memory counted as host
/// memory (as on lavapipe): the buffer plan ([`BufferPlan`](crate::backend::gpu::buffers::BufferPlan),
/// what the solver allocates, staging for snapshots included) plus
/// [`GPU_HOST_PER_PARTICLE`] plus [`LAVAPIPE_RUNTIME_BYTES`]. Measured figures: the
/// README ("Memory of large runs"); `tests/integration/memory.rs` compares them.
pub fn gpu_memory_estimate(world: &World) -> MemoryEstimate {
    let plan = crate::backend::gpu::buffers::BufferPlan::of(world);
    let n = world.particle_count();
    let per = plan.bytes_per_particle() as usize;
    let plan_fixed = plan.total_bytes().saturating_sub(per as u64 * n as u64) as usize;
    MemoryEstimate {
        per_particle: per + GPU_HOST_PER_PARTICLE,
        fixed: plan_fixed + LAVAPIPE_RUNTIME_BYTES,
        particles: n,
    }
}

/// Memory this process may still allocate (bytes): the least of `MemAvailable`,
/// `RLIMIT_AS` and the cgroup's limit ([`crate::host::memory::memory_limit`]).
pub fn available_memory() -> Option<u64> {
    crate::host::memory::memory_limit().map(|l| l.bytes)
}

/// Refuses a world whose run (CPU, or GPU when `options.backend` asks for it) would not
/// fit in the memory this process may still allocate (the least of `MemAvailable`,
/// `RLIMIT_AS` and the cgroup's limit, [`crate::host::memory::memory_limit`]), before
/// any of it is allocated: the figure is [`memory_estimate`]'s peak (the one `check`
/// prints), named in the error with the limit that binds.
pub fn check_memory(
    world: &World,
    options: &SolverOptions,
) -> Result<(), crate::world::WorldError> {
    let limit = crate::host::memory::memory_limit();
    let too_large =
        |est: MemoryEstimate, backend: &str, rule: String| crate::world::WorldError::TooLarge {
            scene: world.scene.name.clone(),
            backend: backend.into(),
            particles: est.particles,
            per_particle: est.per_particle,
            fixed: est.fixed,
            needed: est.total(),
            limit: limit.as_ref().map_or(0, |l| l.bytes),
            rule,
        };
    // The exact CPU estimate sorts the particles to count their neighbours, which
    // itself takes memory: a floor that allocates nothing comes first.
    if options.backend != crate::backend::solver::Backend::Gpu
        && let Some(limit) = &limit
    {
        let floor = memory_floor(world, options);
        let n = floor.particles as u64;
        if floor.total() + n * ESTIMATE_SCRATCH_PER_PARTICLE > limit.bytes {
            return Err(too_large(
                floor,
                "cpu",
                format!(
                    "at least the start of a run (state, entity index, frame 0 and its health check), before the neighbour lists, against {limit}"
                ),
            ));
        }
    }
    let (est, backend) = match options.backend {
        crate::backend::solver::Backend::Gpu => (gpu_memory_estimate(world), "gpu"),
        _ => (memory_estimate(world, options), "cpu"),
    };
    if let Some(limit) = &limit
        && est.total() > limit.bytes
    {
        return Err(too_large(
            est,
            backend,
            format!("the peak `softsub check` prints against {limit}"),
        ));
    }
    Ok(())
}

/// Bytes a particle [`estimated_per_particle`](crate::backend::cpu::cluster::estimated_per_particle)
/// and [`estimated_candidates`](crate::backend::verlet::estimated_candidates) hold
/// while they count (a counting sort's keys and order, sorted `f32` positions, each
/// place's cluster and the packed blocks): 48, rounded up.
pub const ESTIMATE_SCRATCH_PER_PARTICLE: u64 = 48;

/// A floor under [`memory_estimate`] that allocates nothing: its start phase
/// ([`cpu_phases`]' `start`: the state, the entity index, the frame-0 snapshot and its
/// health check), whose parts need no neighbour count.
pub fn memory_floor(world: &World, options: &SolverOptions) -> MemoryEstimate {
    MemoryEstimate {
        per_particle: start_per_particle(options.precision.bytes()),
        fixed: world.fixed_bytes() + RUNTIME_FIXED_BYTES,
        particles: world.particle_count(),
    }
}
