//! The GPU backend (wgpu compute, WGSL shaders in `shaders/`).
//!
//! Entry points: [`create_gpu_solver`] (the [`Solver`] for `--backend gpu`/`auto`),
//! [`context::adapters`] (what `softsub info` lists), [`buffers::BufferPlan`] (every buffer a scene
//! needs: the allocations, `softsub check`'s estimate and the limit checks),
//! [`GpuError`].
//!
//! A substep runs entirely on the device, in storage buffers, as the pass list of
//! [`solver::Pass`]: key and atomic count per particle ([`hash`]) → exclusive prefix
//! sum over the buckets ([`prefix_sum`]) → scatter into bucket order ([`scatter`]) →
//! forces gathered over the 27 neighbour cells ([`forces`]) → Euler and the walls
//! ([`integrate`]). With forces the sort and the cell walk give way to a Verlet list
//! ([`neighbours`]'s kernel, owned with the rebuild's sort by [`list::GpuList`]): a
//! device-side displacement check decides, through indirect
//! dispatch, whether this substep sorts and rebuilds the list; the forces read it
//! (`forces.wgsl` `listed`; its cell walk `main` is the kernel twin of the CPU's
//! per-substep search, run by the conformance tests). With dynamic rigid bodies,
//! [`bodies`] places their particles before the list's check and sums the forces on
//! them per body before the integration; the sums come back every substep for the
//! CPU's [`crate::backend::rigid_pass::RigidPass`] (one
//! submission per substep, not per frame). [`solver::GpuSolver`] owns the buffers and
//! batches a frame's substeps into one submission; snapshots are copied into one of
//! two staging buffers and read back while later frames run.
//!
//! Each kernel is a file `x.rs` owning the pipelines of `shaders/x.wgsl`, built with
//! the helper of [`kernel`] (named bindings, one module per source, the workgroup size
//! generated from [`layout::WORKGROUP_SIZE`]); each has a `run_alone` path the
//! conformance tests (`tests/integration/gpu_conformance.rs`) compare against its CPU twin.

pub mod bodies;
pub mod buffers;
pub mod context;
pub mod forces;
pub mod hash;
pub mod integrate;
pub mod kernel;
pub mod layout;
pub mod list;
pub mod neighbours;
pub mod prefix_sum;
pub mod scatter;
pub mod solver;

use crate::backend::error::{GpuError, SimError};
use crate::backend::solver::{Solver, SolverOptions};
use crate::world::World;

/// Pads `[x, y, z]` to `[x, y, z, 0]` (the GPU's `vec4<f32>`).
pub fn to_vec4(v: &[[f32; 3]]) -> Vec<[f32; 4]> {
    v.iter().map(|a| [a[0], a[1], a[2], 0.0]).collect()
}

/// Reads `n` u32s back (blocking).
pub fn read_u32(
    ctx: &context::GpuContext,
    buf: &wgpu::Buffer,
    n: usize,
) -> Result<Vec<u32>, GpuError> {
    let bytes = ctx.read_back(buf, n as u64 * 4)?;
    Ok(bytemuck::cast_slice::<u8, u32>(&bytes[..n * 4]).to_vec())
}

/// The [`layout::SimParams`] of a world.
pub fn sim_params(world: &World) -> layout::SimParams {
    let g = world.grid;
    let w4 = |a: [f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32, 0.0];
    let (wmin, wmax, na, ta) = match &world.walls {
        Some(w) => (
            w4(w.min),
            w4(w.max),
            w.normal_attenuation as f32,
            w.tangent_attenuation as f32,
        ),
        None => ([0.0; 4], [0.0; 4], 1.0, 1.0),
    };
    layout::SimParams {
        n: world.particle_count() as u32,
        entity_count: world.rules.entity_count,
        bucket_count: g.bucket_count,
        mask_x: g.mask_x,
        mask_y: g.mask_y,
        mask_z: g.mask_z,
        shift_y: g.shift_y,
        shift_z: g.shift_z,
        cell_size: g.cell_size(),
        inv_cell: g.inv_cell(),
        dt: world.dt as f32,
        max_cutoff2: (world.rules.max_cutoff * world.rules.max_cutoff) as f32,
        gravity: w4(world.gravity),
        wall_min: wmin,
        wall_max: wmax,
        normal_attenuation: na,
        tangent_attenuation: ta,
        _pad0: 0,
        _pad1: 0,
    }
}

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
