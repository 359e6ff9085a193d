//! The GPU backend (wgpu compute, WGSL shaders in `shaders/`).
//!
//! Entry points: [`create_gpu_solver`] (the [`Solver`] for `--backend gpu`/`auto`),
//! [`context::adapters`] (what `softsub info` lists), [`buffers::BufferPlan::of`]
//! (every buffer a scene needs: the allocations, `softsub check`'s estimate and the
//! limit checks; written in [`plan`]), [`GpuError`].
//!
//! The files import in one direction, each only from the layers below it (checked by
//! `tests/integration/module_graph.rs`, down to single files):
//!
//! | layer | files | what |
//! |---|---|---|
//! | 0 | [`layout`], [`dispatch`] | the uploaded Pod structs, the workgroup size and dispatch sizes; how a dispatch is issued |
//! | 1 | [`context`] | instance, adapter, device, buffer creation, modules, pipelines, read-back |
//! | 2 | [`buffers`], [`kernel`] | named buffer plans, their allocation, the particle sets; the shader description and the one per-element kernel type |
//! | 3 | [`kernels`] | one pair `kernels/x.rs` + `shaders/x.wgsl` per kernel |
//! | 4 | [`plan`], [`list`], [`bodies`] | the scene's buffer plan; the Verlet list's pass; the dynamic bodies' pass |
//! | 5 | [`solver`] (with `solver/readback.rs`, `solver/state.rs`) | the [`Solver`]: the substep's pass list, a frame's submission, snapshots, the state `--resume` continues from |
//! | 6 | this file | [`create_gpu_solver`] |
//!
//! A substep runs entirely on the device, in storage buffers, as the pass list of
//! [`solver::Pass`]. With forces the particles are sorted only at the Verlet list's
//! rebuilds ([`kernels::neighbours`]'s kernel, owned with the rebuild's sort by
//! [`list::GpuList`]): key and atomic count per particle ([`kernels::hash`]) →
//! exclusive prefix sum over the buckets ([`kernels::prefix_sum`]) → scatter into
//! bucket order ([`kernels::scatter`]) → the list; a device-side displacement check
//! decides, through indirect dispatch, whether this substep sorts and rebuilds the
//! list. Then the forces from the list ([`kernels::forces`], `forces.wgsl` `listed`;
//! its cell walk `main` is the kernel twin of the CPU's per-substep search, run by the
//! conformance tests) → Euler and the walls ([`kernels::integrate`]). With dynamic
//! rigid bodies, [`bodies`] places their particles before the list's check and sums
//! the forces on them per body before the integration; the sums come back every
//! substep for the CPU's [`crate::backend::rigid_pass::RigidPass`] (one submission per
//! substep, not per frame). Emitters, sinks and lifespans (beside static and dynamic
//! bodies) change the live count at a substep's start (`solver/pour.rs`: the
//! candidates gathered on the device, decided on the CPU with the CPU backend's code,
//! the state compacted on the device, the list rebuilt).
//! [`solver::GpuSolver`] owns the buffers and batches a
//! frame's substeps into one submission; snapshots are copied into one of two staging
//! buffers and read back while later frames run.
//!
//! Each kernel file `kernels/x.rs` owns the pipelines of `shaders/x.wgsl`, built with
//! the helper of [`kernel`] (named bindings, one module per source, the workgroup size
//! generated from [`layout::WORKGROUP_SIZE`], a [`kernel::PerElement`] per entry
//! point, whose `run_alone` the conformance tests (`tests/integration/gpu_conformance.rs`) use to
//! compare each kernel against its CPU twin).

pub mod bodies;
pub mod buffers;
pub mod context;
pub mod dispatch;
pub mod kernel;
pub mod kernels;
pub mod layout;
pub mod list;
pub mod plan;
pub mod solver;

use crate::backend::error::{GpuError, SimError};
use crate::backend::solver::{Solver, SolverOptions};
use crate::world::World;

/// Builds the GPU solver. With `auto_only_hardware`, software adapters (lavapipe and
/// other CPU device types) are refused, so `--backend auto` falls back to the CPU.
pub fn create_gpu_solver(
    world: World,
    options: SolverOptions,
    auto_only_hardware: bool,
) -> Result<Box<dyn Solver>, SimError> {
    if options.precision == crate::backend::solver::Precision::F64 {
        return Err(GpuError::Unsupported(
            "the GPU backend runs in f32; use `--precision f32` or `--backend cpu`".into(),
        )
        .into());
    }
    if world.force_eval == crate::model::forces::ForceEval::Analytic {
        return Err(GpuError::Unsupported(
            "analytic forces are CPU only; the GPU evaluates sampled tables (`--table N`)".into(),
        )
        .into());
    }
    let ctx = context::GpuContext::new(auto_only_hardware)?;
    log::info!(
        "GPU backend on {}{}",
        ctx.describe(),
        if auto_only_hardware { " (auto)" } else { "" }
    );
    let s = solver::GpuSolver::new(ctx, world, options)?;
    Ok(Box::new(s))
}
