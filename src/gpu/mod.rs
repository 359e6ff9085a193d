//! The GPU backend (wgpu compute). Not built yet: `--backend gpu` fails with a clear
//! message and `auto` means cpu.

use crate::solver::{SimError, Solver, SolverOptions};
use crate::world::World;

/// Builds the GPU solver. With `auto_only_hardware`, software adapters are refused
/// (so `--backend auto` falls back to the CPU path).
pub fn create_gpu_solver(
    _world: World,
    _options: SolverOptions,
    _auto_only_hardware: bool,
) -> Result<Box<dyn Solver>, SimError> {
    Err(SimError::Unsupported(
        "the GPU backend is not built yet; use `--backend cpu`".into(),
    ))
}

/// `softsub info`: the adapters and their limits.
pub fn print_adapters() -> anyhow::Result<()> {
    println!("no GPU backend yet");
    Ok(())
}
