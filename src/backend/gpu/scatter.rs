//! Pass 4 on the GPU: move the particle state into bucket order
//! (`shaders/scatter.wgsl`), the id with it.

use super::context::GpuContext;
use super::layout::SimParams;
use super::{GpuError, shader_source};
use bytemuck::cast_slice;

pub const SOURCE: &str = include_str!("../../../shaders/scatter.wgsl");

/// One set of particle arrays (the state is double-buffered: two sets).
pub struct ParticleSet {
    pub pos: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub ent: wgpu::Buffer,
    pub id: wgpu::Buffer,
}

impl ParticleSet {
    /// Zeroed arrays for `n` particles.
    pub fn new(ctx: &GpuContext, label: &str, n: usize) -> ParticleSet {
        let n = n as u64;
        ParticleSet {
            pos: ctx.storage(&format!("{label} pos"), n * 16),
            vel: ctx.storage(&format!("{label} vel"), n * 16),
            ent: ctx.storage(&format!("{label} ent"), n * 4),
            id: ctx.storage(&format!("{label} id"), n * 4),
        }
    }

    /// Uploads a state.
    pub fn write(
        &self,
        ctx: &GpuContext,
        pos: &[[f32; 4]],
        vel: &[[f32; 4]],
        ent: &[u32],
        id: &[u32],
    ) {
        let w = |b: &wgpu::Buffer, d: &[u8]| {
            if !d.is_empty() {
                ctx.queue.write_buffer(b, 0, d);
            }
        };
        w(&self.pos, cast_slice(pos));
        w(&self.vel, cast_slice(vel));
        w(&self.ent, cast_slice(ent));
        w(&self.id, cast_slice(id));
    }
}

/// The scatter kernel.
pub struct ScatterKernel {
    pub layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl ScatterKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let mut kinds = vec![None];
        kinds.extend(std::iter::repeat_n(Some(true), 7));
        kinds.extend(std::iter::repeat_n(Some(false), 4));
        let layout = ctx.layout("scatter", &kinds);
        let pipeline = ctx.pipeline("scatter", &shader_source(SOURCE), "main", &layout, &[])?;
        Ok(ScatterKernel { layout, pipeline })
    }

    /// Binds a scatter from `src` into `dst`.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        keys: &wgpu::Buffer,
        slots: &wgpu::Buffer,
        starts: &wgpu::Buffer,
        src: &ParticleSet,
        dst: &ParticleSet,
    ) -> wgpu::BindGroup {
        ctx.bind(
            "scatter",
            &self.layout,
            &[
                params, keys, slots, starts, &src.pos, &src.vel, &src.ent, &src.id, &dst.pos,
                &dst.vel, &dst.ent, &dst.id,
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

    /// For conformance tests: scatters ids `0..n` (with keys, slots and the bucket
    /// starts given) and returns the ids in sorted order.
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        keys: &[u32],
        slots: &[u32],
        starts: &[u32],
    ) -> Result<Vec<u32>, GpuError> {
        let k = ScatterKernel::new(ctx)?;
        let n = keys.len();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let e = wgpu::BufferUsages::empty();
        let kb = ctx.storage_init("keys", cast_slice(keys), e);
        let sb = ctx.storage_init("slots", cast_slice(slots), e);
        let stb = ctx.storage_init("starts", cast_slice(starts), e);
        let src = ParticleSet::new(ctx, "src", n);
        let dst = ParticleSet::new(ctx, "dst", n);
        let ids: Vec<u32> = (0..n as u32).collect();
        let zeros = vec![[0f32; 4]; n];
        src.write(ctx, &zeros, &zeros, &ids, &ids);
        let bg = k.bind(ctx, &pb, &kb, &sb, &stb, &src, &dst);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record(ctx, &mut pass, &bg, n as u32);
        }
        ctx.queue.submit([enc.finish()]);
        super::read_u32(ctx, &dst.id, n)
    }
}
