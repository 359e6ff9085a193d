//! Pass 5 on the GPU: forces gathered over the 27 neighbour cells
//! (`shaders/forces.wgsl`), with the same sampled tables as the CPU. The pipeline is
//! specialised to the scene: one entity → no rule lookup, no viscosity → no
//! viscosity term, no damping → no damping term.

use super::context::GpuContext;
use super::layout::SimParams;
use super::scatter::ParticleSet;
use super::{GpuError, shader_source};
use crate::model::forces::PairRule;
use bytemuck::cast_slice;

pub const SOURCE: &str = include_str!("../../../shaders/forces.wgsl");

/// What the force pipeline is specialised for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForceSpec {
    /// More than one entity: rules are looked up per pair.
    pub multi: bool,
    pub viscosity: bool,
    pub damping: bool,
}

impl ForceSpec {
    /// What a world's rules need.
    pub fn of(rules: &crate::model::forces::InteractionRules) -> ForceSpec {
        ForceSpec {
            multi: rules.entity_count > 1,
            viscosity: rules.any_viscosity(),
            damping: rules.any_damping(),
        }
    }
}

/// The force kernel.
pub struct ForcesKernel {
    pub layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
    pub spec: ForceSpec,
}

impl ForcesKernel {
    pub fn new(ctx: &GpuContext, spec: ForceSpec) -> Result<Self, GpuError> {
        let mut kinds = vec![None];
        kinds.extend(std::iter::repeat_n(Some(true), 7));
        kinds.push(Some(false));
        let layout = ctx.layout("forces", &kinds);
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let constants = [
            ("MULTI", b(spec.multi)),
            ("VISC", b(spec.viscosity)),
            ("DAMP", b(spec.damping)),
        ];
        let pipeline = ctx.pipeline(
            "forces",
            &shader_source(SOURCE),
            "main",
            &layout,
            &constants,
        )?;
        Ok(ForcesKernel {
            layout,
            pipeline,
            spec,
        })
    }

    /// Binds the force pass over the sorted `set`.
    #[allow(clippy::too_many_arguments)]
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        set: &ParticleSet,
        starts: &wgpu::Buffer,
        rules: &wgpu::Buffer,
        tables: &wgpu::Buffer,
        force: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        ctx.bind(
            "forces",
            &self.layout,
            &[
                params, &set.pos, &set.vel, &set.ent, &set.id, starts, rules, tables, force,
            ],
        )
    }

    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        ctx.record_per_element(pass, &self.pipeline, bg, n);
    }

    /// For conformance tests: the forces on an already sorted state (`starts` has
    /// `bucket_count + 1` entries), in sorted order.
    #[allow(clippy::too_many_arguments)]
    pub fn run_alone(
        ctx: &GpuContext,
        spec: ForceSpec,
        params: &SimParams,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        id: &[u32],
        starts: &[u32],
        rules: &[PairRule],
        tables: &[f32],
    ) -> Result<Vec<[f32; 3]>, GpuError> {
        let k = ForcesKernel::new(ctx, spec)?;
        let n = pos.len();
        let e = wgpu::BufferUsages::empty();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let set = ParticleSet::new(ctx, "sorted", n);
        set.write(ctx, &super::to_vec4(pos), &super::to_vec4(vel), ent, id);
        let sb = ctx.storage_init("starts", cast_slice(starts), e);
        let rb = ctx.storage_init("rules", cast_slice(rules), e);
        let tb = ctx.storage_init("tables", cast_slice(tables), e);
        let fb = ctx.storage("force", n as u64 * 16);
        let bg = k.bind(ctx, &pb, &set, &sb, &rb, &tb, &fb);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record(ctx, &mut pass, &bg, n as u32);
        }
        ctx.queue.submit([enc.finish()]);
        let bytes = ctx.read_back(&fb, n as u64 * 16)?;
        let v: &[[f32; 4]] = cast_slice(&bytes[..n * 16]);
        Ok(v.iter().map(|a| [a[0], a[1], a[2]]).collect())
    }
}
