//! Pass 6 on the GPU: explicit or semi-implicit Euler, then the container's walls
//! (`shaders/integrate.wgsl`), specialised by override constants.

use super::context::GpuContext;
use super::layout::SimParams;
use super::{GpuError, shader_source};
use bytemuck::cast_slice;

pub const SOURCE: &str = include_str!("../../../shaders/integrate.wgsl");

/// The integration kernel.
pub struct IntegrateKernel {
    pub layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl IntegrateKernel {
    pub fn new(ctx: &GpuContext, semi_implicit: bool, walls: bool) -> Result<Self, GpuError> {
        let layout = ctx.layout(
            "integrate",
            &[
                None,
                Some(false),
                Some(false),
                Some(true),
                Some(true),
                Some(true),
            ],
        );
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let constants = [("SEMI_IMPLICIT", b(semi_implicit)), ("WALLS", b(walls))];
        let pipeline = ctx.pipeline(
            "integrate",
            &shader_source(SOURCE),
            "main",
            &layout,
            &constants,
        )?;
        Ok(IntegrateKernel { layout, pipeline })
    }

    /// Binds `(params, pos, vel, ent, force, inv_mass)`.
    #[allow(clippy::too_many_arguments)]
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        pos: &wgpu::Buffer,
        vel: &wgpu::Buffer,
        ent: &wgpu::Buffer,
        force: &wgpu::Buffer,
        inv_mass: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        ctx.bind(
            "integrate",
            &self.layout,
            &[params, pos, vel, ent, force, inv_mass],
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

    /// For conformance tests: integrates one step, returns `(pos, vel)`.
    #[allow(clippy::too_many_arguments)]
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        semi_implicit: bool,
        walls: bool,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        force: &[[f32; 3]],
        inv_mass: &[f32],
    ) -> Result<(Vec<[f32; 3]>, Vec<[f32; 3]>), GpuError> {
        let k = IntegrateKernel::new(ctx, semi_implicit, walls)?;
        let n = pos.len();
        let e = wgpu::BufferUsages::empty();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let p = ctx.storage_init("pos", cast_slice(&super::to_vec4(pos)), e);
        let v = ctx.storage_init("vel", cast_slice(&super::to_vec4(vel)), e);
        let eb = ctx.storage_init("ent", cast_slice(ent), e);
        let fb = ctx.storage_init("force", cast_slice(&super::to_vec4(force)), e);
        let mb = ctx.storage_init("inv mass", cast_slice(inv_mass), e);
        let bg = k.bind(ctx, &pb, &p, &v, &eb, &fb, &mb);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record(ctx, &mut pass, &bg, n as u32);
        }
        ctx.queue.submit([enc.finish()]);
        let conv = |b: Vec<u8>| -> Vec<[f32; 3]> {
            let v: &[[f32; 4]] = cast_slice(&b[..n * 16]);
            v.iter().map(|a| [a[0], a[1], a[2]]).collect()
        };
        Ok((
            conv(ctx.read_back(&p, n as u64 * 16)?),
            conv(ctx.read_back(&v, n as u64 * 16)?),
        ))
    }
}
