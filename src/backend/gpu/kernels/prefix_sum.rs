//! The scan pass on the GPU: an exclusive prefix sum of any length (including 1 and
//! non-multiples of the workgroup size), multi-level (`shaders/prefix_sum.wgsl`):
//! scan each block of [`BLOCK`] elements ([`ITEMS_PER_THREAD`] per thread) and write
//! its total, scan the totals the same way
//! (recursively until one block remains), then add each block's scanned total back.
//! The levels' buffers come from a [`BufferPlan`] ([`add_levels`]); [`Scan`] is one
//! kernel with one plan, for passes that scan one buffer of fixed length.

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{BufferPlan, Buffers, Usage};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::dispatch::{Direct, Dispatch};
use crate::backend::gpu::kernel::{Kernel, Prelude, Shader, read_write, uniform};
use crate::backend::gpu::layout::{ScanParams, WORKGROUP_SIZE, groups_for};

/// `shaders/prefix_sum.wgsl`: `S` is the level's [`ScanParams`], `data` the level's
/// elements (scanned in place), `sums` its block totals.
pub const SHADER: Shader = Shader {
    name: "prefix_sum",
    source: include_str!("../../../../shaders/prefix_sum.wgsl"),
    prelude: Prelude::Constants,
    constants: &[("ITEMS", ITEMS_PER_THREAD)],
    bindings: &[uniform("S"), read_write("data"), read_write("sums")],
    pieces: &[],
    entry_points: &["scan_blocks", "add_back"],
};

/// Elements each thread scans serially (`ITEMS` in the shader, generated).
pub const ITEMS_PER_THREAD: u32 = 16;
/// Elements per scanned block: one workgroup's.
pub const BLOCK: u32 = WORKGROUP_SIZE * ITEMS_PER_THREAD;

/// Blocks of [`BLOCK`] elements covering `n`.
pub fn blocks_for(n: u32) -> u32 {
    n.div_ceil(BLOCK).max(1)
}

/// The elements of each level of a scan over `n`: `n`, then its block count, … until
/// one block remains (level 0 first).
pub fn level_lengths(n: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let mut n = n.max(1);
    loop {
        out.push(n);
        let blocks = blocks_for(n);
        if blocks <= 1 {
            return out;
        }
        n = blocks;
    }
}

/// Adds to `plan` the per-level parameters and block sums of a prefix sum over `n`
/// elements, named `{prefix} params {k}` and `{prefix} block sums {k}`, level 0 first
/// (what [`PrefixSum::plan`] binds).
pub fn add_levels(plan: &mut BufferPlan, prefix: &str, n: u32) {
    for (k, len) in level_lengths(n).into_iter().enumerate() {
        let blocks = blocks_for(len) as u64;
        let params = std::mem::size_of::<ScanParams>() as u64;
        plan.add(
            format!("{prefix} params {k}"),
            "16 bytes",
            Usage::Uniform,
            0,
            0,
            params,
        );
        plan.add(
            format!("{prefix} block sums {k}"),
            "4 bytes × blocks of the level",
            Usage::Storage,
            0,
            0,
            blocks * 4,
        );
    }
}

/// The two scan pipelines of one module.
pub struct PrefixSum {
    kernel: Kernel,
    scan: wgpu::ComputePipeline,
    add: wgpu::ComputePipeline,
}

/// The bind groups of a scan over one buffer of a fixed length.
pub struct ScanPlan {
    /// `(elements, bind group)` per level, level 0 first.
    levels: Vec<(u32, wgpu::BindGroup)>,
}

impl ScanPlan {
    /// Number of levels (1 for at most [`BLOCK`] elements).
    pub fn level_count(&self) -> usize {
        self.levels.len()
    }
}

impl PrefixSum {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let scan = kernel.pipeline(ctx, "scan_blocks", &[])?;
        let add = kernel.pipeline(ctx, "add_back", &[])?;
        Ok(PrefixSum { kernel, scan, add })
    }

    /// Plans a scan over the first `n` u32s of `data`, on the level buffers
    /// [`add_levels`]`(plan, prefix, n)` added to the plan of `buffers`
    /// (`{prefix} params {k}`, `{prefix} block sums {k}`); writes each level's
    /// parameters.
    pub fn plan(
        &self,
        ctx: &GpuContext,
        data: &wgpu::Buffer,
        n: u32,
        buffers: &Buffers,
        prefix: &str,
    ) -> Result<ScanPlan, GpuError> {
        let mut levels = Vec::new();
        for (k, len) in level_lengths(n).into_iter().enumerate() {
            let params = ScanParams {
                n: len,
                _pad0: 0,
                _pad1: 0,
                _pad2: 0,
            };
            let name = format!("{prefix} params {k}");
            buffers.write(ctx, &name, bytemuck::bytes_of(&params))?;
            let src = if k == 0 {
                data
            } else {
                buffers.get(&format!("{prefix} block sums {}", k - 1))?
            };
            let bg = self.kernel.bind(
                ctx,
                &[
                    ("S", buffers.get(&name)?),
                    ("data", src),
                    ("sums", buffers.get(&format!("{prefix} block sums {k}"))?),
                ],
            )?;
            levels.push((len, bg));
        }
        Ok(ScanPlan { levels })
    }

    /// Records the whole scan: scan every level bottom-up, add back top-down.
    pub fn record(&self, ctx: &GpuContext, pass: &mut wgpu::ComputePass<'_>, plan: &ScanPlan) {
        self.record_with(ctx, pass, plan, &mut Direct);
    }

    /// [`Self::record`] through the dispatcher `d` (one dispatch per level and per
    /// add-back).
    pub fn record_with(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        plan: &ScanPlan,
        d: &mut impl Dispatch,
    ) {
        pass.set_pipeline(&self.scan);
        for (n, bg) in &plan.levels {
            let (x, y) = ctx.dispatch(blocks_for(*n));
            pass.set_bind_group(0, bg, &[]);
            d.dispatch(pass, x, y);
        }
        if plan.levels.len() > 1 {
            pass.set_pipeline(&self.add);
            for (n, bg) in plan.levels[..plan.levels.len() - 1].iter().rev() {
                let (x, y) = ctx.dispatch(groups_for(*n));
                pass.set_bind_group(0, bg, &[]);
                d.dispatch(pass, x, y);
            }
        }
    }
}

/// One scan over a fixed buffer: the pipelines and their plan ([`PrefixSum::plan`]).
pub struct Scan {
    pub kernel: PrefixSum,
    pub plan: ScanPlan,
}

impl Scan {
    /// The scan of the first `n` u32s of `data` on the levels [`add_levels`]`(plan,
    /// prefix, n)` of `buffers`' plan.
    pub fn new(
        ctx: &GpuContext,
        data: &wgpu::Buffer,
        n: u32,
        buffers: &Buffers,
        prefix: &str,
    ) -> Result<Scan, GpuError> {
        let kernel = PrefixSum::new(ctx)?;
        let plan = kernel.plan(ctx, data, n, buffers, prefix)?;
        Ok(Scan { kernel, plan })
    }

    /// Records the scan.
    pub fn record(&self, ctx: &GpuContext, pass: &mut wgpu::ComputePass<'_>) {
        self.kernel.record(ctx, pass, &self.plan);
    }
}
