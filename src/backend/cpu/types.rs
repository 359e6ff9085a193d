//! The CPU backend's shared vocabulary (layer 0 of `src/backend/cpu.rs`'s table): the
//! 3-vector type and the constants the passes share. Imports nothing of the backend.

/// A 3-vector of `T` (length, length/time or force, by the field that holds it).
pub(super) type V3<T> = [T; 3];

/// Particles per parallel task of the gather pass and of the vector integration.
pub(super) const VECTOR_CHUNK: usize = 4096;

/// A dynamic body whose particles would cross half the Verlet list's skin in fewer
/// substeps than this is a mover: left out of the list, its particles' pairs searched
/// every substep (`CpuSolver::movers`; README, "Performance").
pub const MOVER_LIFE: f64 = 4.0;

/// Places after the Verlet list's (its build's fast fluid particles, then the births
/// since) at most: searched every substep, their pairs among themselves all tested;
/// a birth past it ends the list's life (`solver/pour.rs`).
pub(super) const MAX_UNLISTED: usize = 256;

/// Fast fluid particles a Verlet list build leaves out at most (`solver/force_pass.rs`):
/// half of [`MAX_UNLISTED`], so that births still join the list after them.
pub(super) const MAX_FAST_UNLISTED: usize = MAX_UNLISTED / 2;

/// The longest life (substeps) a Verlet list build expects of the list it builds, and
/// the one it expects where it knows none (the first build, the first after a saved
/// or restored state): a particle the last list left out stays out while its predicted
/// displacement over the list's expected life (the last list's, between
/// [`MOVER_LIFE`] and this) crosses half the skin (`solver/force_pass.rs`).
pub(super) const MAX_LIFE: f64 = 64.0;
