//! Pass 1+2 on the GPU: key and atomic count per particle (`shaders/hash.wgsl`). The
//! atomic's return value is kept as the particle's slot within its bucket.

use super::GpuError;
use super::context::GpuContext;
use super::kernel::{Kernel, Prelude, Shader, read, read_write, uniform};
use super::layout::SimParams;
use bytemuck::cast_slice;

/// `shaders/hash.wgsl`: `counts` has `bucket_count + 1` entries and must be zeroed
/// before each dispatch.
pub const SHADER: Shader = Shader {
    name: "hash",
    source: include_str!("../../../shaders/hash.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("pos"),
        read_write("keys"),
        read_write("slots"),
        read_write("counts"),
    ],
    entry_points: &["main"],
};

/// What [`HashKernel::run_alone`] returns: `(keys, counts, slots)`.
pub type KeysCountsSlots = (Vec<u32>, Vec<u32>, Vec<u32>);

/// The hash kernel.
pub struct HashKernel {
    pub kernel: Kernel,
    pipeline: wgpu::ComputePipeline,
}

impl HashKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let pipeline = kernel.pipeline(ctx, "main", &[])?;
        Ok(HashKernel { kernel, pipeline })
    }

    /// Records the dispatch over `n` particles.
    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        self.record_with(ctx, pass, bg, n, &mut super::context::Direct);
    }

    /// [`Self::record`] through the dispatcher `d`.
    pub fn record_with(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
        d: &mut impl super::context::Dispatch,
    ) {
        ctx.record_per_element_with(pass, &self.pipeline, bg, n, d);
    }

    /// For conformance tests: runs the kernel alone on `positions` and returns
    /// `(keys, counts, slots)`; `counts` has `bucket_count` entries.
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        positions: &[[f32; 3]],
    ) -> Result<KeysCountsSlots, GpuError> {
        let k = HashKernel::new(ctx)?;
        let n = positions.len();
        let buckets = params.bucket_count as usize;
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let pos = ctx.storage_init("pos", cast_slice(&super::to_vec4(positions)));
        let keys = ctx.storage("keys", n as u64 * 4);
        let slots = ctx.storage("slots", n as u64 * 4);
        let counts = ctx.storage("counts", (buckets as u64 + 1) * 4);
        let bg = k.kernel.bind(
            ctx,
            &[
                ("P", &pb),
                ("pos", &pos),
                ("keys", &keys),
                ("slots", &slots),
                ("counts", &counts),
            ],
        )?;
        ctx.submit_pass(|pass| k.record(ctx, pass, &bg, n as u32));
        let keys = super::read_u32(ctx, &keys, n)?;
        let counts = super::read_u32(ctx, &counts, buckets)?;
        let slots = super::read_u32(ctx, &slots, n)?;
        Ok((keys, counts, slots))
    }
}
