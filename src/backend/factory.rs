//! The choice between backends: [`create_solver`].

use crate::backend::cpu::CpuSolver;
use crate::backend::error::{SimError, error_chain};
use crate::backend::solver::{Backend, Precision, Solver, SolverOptions};
use crate::world::World;

/// Builds the solver a run asked for. `Auto` picks a hardware GPU adapter if one exists
/// (see [`crate::backend::gpu::create_gpu_solver`]), else the CPU, and logs which.
pub fn create_solver(world: World, options: SolverOptions) -> Result<Box<dyn Solver>, SimError> {
    match options.backend {
        Backend::Cpu => Ok(cpu_solver(world, options)),
        Backend::Gpu => crate::backend::gpu::create_gpu_solver(world, options, false),
        Backend::Auto => crate::backend::gpu::create_gpu_solver(world.clone(), options, true)
            .or_else(|e| {
                log::info!("backend auto: using the CPU ({})", error_chain(&e));
                Ok(cpu_solver(world, options))
            }),
    }
}

/// What the GPU backend runs, in words (`softsub info`, `softsub check`).
pub const GPU_RUNS: &str = "pair forces (sampled, f32), both integrators, walls, static and dynamic bodies, fields (all 7 types), emitters, sinks and lifespans (beside static and dynamic bodies)";

fn cpu_solver(world: World, options: SolverOptions) -> Box<dyn Solver> {
    match options.precision {
        Precision::F32 => Box::new(CpuSolver::<f32>::new(world, options)),
        Precision::F64 => Box::new(CpuSolver::<f64>::new(world, options)),
    }
}
