//! The GPU solver's pouring passes (issue 26), below `solver/mod.rs` (it names none
//! of the solver): [`GpuFields`], the fields' pass ([`crate::backend::gpu::kernels::fields`])
//! bound on the state (set 0) and the force buffer, run between the forces and the
//! bodies' reduction (the CPU adds the fields after its forces and before the bodies
//! and the integration read them: the same place in the substep).

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{Buffers, ParticleSet};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernels::fields::{self, FieldsBuffers, FieldsKernel};
use crate::world::World;
use bytemuck::cast_slice;

/// The fields' pass of one solver.
pub struct GpuFields {
    kernel: FieldsKernel,
    bg: wgpu::BindGroup,
    clock: wgpu::Buffer,
}

impl GpuFields {
    /// The pass of `world`'s fields (`None` without fields) on `set` and `force`
    /// (from `buffers`, the solver's plan); `accumulate`: a force pass runs before it.
    pub fn new(
        ctx: &GpuContext,
        world: &World,
        buffers: &Buffers,
        set: &ParticleSet,
        accumulate: bool,
    ) -> Result<Option<GpuFields>, GpuError> {
        if world.fields.is_empty() {
            return Ok(None);
        }
        let masses: Vec<f64> = world.entities.iter().map(|e| e.particle_mass).collect();
        let (gf, affects, mass) = fields::pack(&world.fields, &masses);
        buffers.write(ctx, "fields", cast_slice(&gf))?;
        buffers.write(ctx, "field affects", cast_slice(&affects))?;
        buffers.write(ctx, "field masses", cast_slice(&mass))?;
        let kernel = FieldsKernel::new(ctx, accumulate)?;
        let clock = buffers.get("field clock")?.clone();
        let bg = kernel.bind(
            ctx,
            &FieldsBuffers {
                params: buffers.get("sim params")?,
                pos: &set.pos,
                vel: &set.vel,
                ent: &set.ent,
                force: buffers.get("force")?,
                fields: buffers.get("fields")?,
                affects: buffers.get("field affects")?,
                mass: buffers.get("field masses")?,
                clock: &clock,
            },
        )?;
        Ok(Some(GpuFields { kernel, bg, clock }))
    }

    /// Records the pass over `n` particles (and the clock's tick).
    pub fn record(&self, ctx: &GpuContext, cp: &mut wgpu::ComputePass<'_>, n: u32) {
        self.kernel.record(ctx, cp, &self.bg, n);
    }

    /// Sets the device clock to `steps` substeps run (queued; a resumed run's time).
    pub fn set_clock(&self, ctx: &GpuContext, steps: u32) {
        ctx.queue
            .write_buffer(&self.clock, 0, bytemuck::bytes_of(&steps));
    }

    /// The substeps the device clock counts (blocking).
    pub fn clock(&self, ctx: &GpuContext) -> Result<u32, GpuError> {
        Ok(ctx.read_u32(&self.clock, 1)?[0])
    }
}
