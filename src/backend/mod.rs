//! The backends and what they share.
//!
//! - [`solver`]: the [`solver::Solver`] interface every backend implements, its options
//!   and the [`solver::Snapshot`] it returns;
//! - [`factory`]: [`factory::create_solver`], the choice between backends;
//! - [`memory`]: what a backend will allocate, checked before it does;
//! - [`cpu`]: the CPU reference backend ([`cpu::CpuSolver`]`::substep` is one substep);
//! - [`gpu`]: the wgpu compute backend (`shaders/*.wgsl`, one Rust file per kernel);
//! - [`rigid_pass`]: the per-substep rigid-body sequence both backends run;
//! - [`verlet`]: the Verlet neighbour list's rules (both backends) and the CPU's list;
//! - [`error`]: [`error::SimError`], what a substep can fail with, and the substep advice
//!   it carries;
//! - [`state_bytes`]: the solver state's little-endian encoding for the run state that
//!   `--resume` reads back.

pub mod cpu;
pub mod error;
pub mod factory;
pub mod gpu;
pub mod memory;
pub mod rigid_pass;
pub mod solver;
pub mod state_bytes;
pub mod verlet;
