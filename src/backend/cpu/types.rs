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
