//! The backends and what they share.
//!
//! - [`solver`]: the [`solver::Solver`] interface every backend implements, its options
//!   and the [`solver::Snapshot`] it returns;
//! - [`factory`]: [`factory::create_solver`], the choice between backends;
//! - [`memory`]: what a backend will allocate, checked before it does;
//! - [`cpu`]: the CPU reference backend ([`cpu::CpuSolver`]`::substep` is one substep);
//! - [`gpu`]: the wgpu compute backend (`shaders/*.wgsl`, one Rust file per kernel);
//! - [`rigid_pass`]: the per-substep rigid-body sequence both backends run.
//! - [`verlet`]: the CPU solver's Verlet neighbour list (cut-off plus skin, rebuild test).

pub mod cpu;
pub mod error;
pub mod factory;
pub mod gpu;
pub mod memory;
pub mod rigid_pass;
pub mod solver;
pub mod state_bytes;
pub mod verlet;
