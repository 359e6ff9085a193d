//! Pass 1+2 on the GPU: key and atomic count per particle (`shaders/hash.wgsl`). The
//! atomic's return value is kept as the particle's slot within its bucket.

use super::context::GpuContext;
use super::layout::SimParams;
use super::{GpuError, shader_source};
use bytemuck::cast_slice;

pub const SOURCE: &str = include_str!("../../../shaders/hash.wgsl");

/// The hash kernel: `(params, pos, keys, slots, counts)`.
pub struct HashKernel {
    pub layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl HashKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let layout = ctx.layout(
            "hash",
            &[None, Some(true), Some(false), Some(false), Some(false)],
        );
        let pipeline = ctx.pipeline("hash", &shader_source(SOURCE), "main", &layout, &[])?;
        Ok(HashKernel { layout, pipeline })
    }

    /// Binds `(params, pos, keys, slots, counts)`; `counts` has `bucket_count + 1`
    /// entries and must be zeroed before each dispatch.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        pos: &wgpu::Buffer,
        keys: &wgpu::Buffer,
        slots: &wgpu::Buffer,
        counts: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        ctx.bind("hash", &self.layout, &[params, pos, keys, slots, counts])
    }

    /// Records the dispatch over `n` particles.
    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        ctx.record_per_element(pass, &self.pipeline, bg, n);
    }

    /// For conformance tests: runs the kernel alone on `positions` and returns
    /// `(keys, counts, slots)`; `counts` has `bucket_count` entries.
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        positions: &[[f32; 3]],
    ) -> Result<(Vec<u32>, Vec<u32>, Vec<u32>), GpuError> {
        let k = HashKernel::new(ctx)?;
        let n = positions.len();
        let buckets = params.bucket_count as usize;
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let pos = ctx.storage_init(
            "pos",
            cast_slice(&super::to_vec4(positions)),
            wgpu::BufferUsages::empty(),
        );
        let keys = ctx.storage("keys", n as u64 * 4);
        let slots = ctx.storage("slots", n as u64 * 4);
        let counts = ctx.storage("counts", (buckets as u64 + 1) * 4);
        let bg = k.bind(ctx, &pb, &pos, &keys, &slots, &counts);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record(ctx, &mut pass, &bg, n as u32);
        }
        ctx.queue.submit([enc.finish()]);
        let keys = super::read_u32(ctx, &keys, n)?;
        let counts = super::read_u32(ctx, &counts, buckets)?;
        let slots = super::read_u32(ctx, &slots, n)?;
        Ok((keys, counts, slots))
    }
}
