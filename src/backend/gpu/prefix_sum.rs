//! Pass 3 on the GPU: an exclusive prefix sum of any length (including 1 and
//! non-multiples of the workgroup size), multi-level (`shaders/prefix_sum.wgsl`):
//! scan each block of [`BLOCK`] elements ([`ITEMS_PER_THREAD`] per thread) and write
//! its total, scan the totals the same way
//! (recursively until one block remains), then add each block's scanned total back.

use super::GpuError;
use super::context::GpuContext;
use super::layout::{ScanParams, WORKGROUP_SIZE, groups_for};

pub const SOURCE: &str = include_str!("../../../shaders/prefix_sum.wgsl");

/// Elements each thread scans serially (`ITEMS` in the shader).
pub const ITEMS_PER_THREAD: u32 = 16;
/// Elements per scanned block: one workgroup's.
pub const BLOCK: u32 = WORKGROUP_SIZE * ITEMS_PER_THREAD;

/// Blocks of [`BLOCK`] elements covering `n`.
fn blocks_for(n: u32) -> u32 {
    n.div_ceil(BLOCK).max(1)
}

/// The two scan pipelines.
pub struct PrefixSum {
    pub layout: wgpu::BindGroupLayout,
    scan: wgpu::ComputePipeline,
    add: wgpu::ComputePipeline,
}

/// The buffers and bind groups of a scan over one buffer of a fixed length.
pub struct ScanPlan {
    /// `(elements, bind group)` per level, level 0 first.
    levels: Vec<(u32, wgpu::BindGroup)>,
    _buffers: Vec<wgpu::Buffer>,
}

impl ScanPlan {
    /// Number of levels (1 for at most [`BLOCK`] elements).
    pub fn level_count(&self) -> usize {
        self.levels.len()
    }
}

impl PrefixSum {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let layout = ctx.layout("prefix sum", &[None, Some(false), Some(false)]);
        let scan = ctx.pipeline("scan blocks", SOURCE, "scan_blocks", &layout, &[])?;
        let add = ctx.pipeline("add back", SOURCE, "add_back", &layout, &[])?;
        Ok(PrefixSum { layout, scan, add })
    }

    /// Bytes of block sums a scan over `n` elements needs.
    pub fn scratch_bytes(n: u32) -> u64 {
        let mut total = 0u64;
        let mut n = n.max(1);
        loop {
            let blocks = blocks_for(n);
            total += blocks as u64 * 4 + 16;
            if blocks <= 1 {
                break;
            }
            n = blocks;
        }
        total
    }

    /// Plans a scan over the first `n` u32s of `data`.
    pub fn plan(&self, ctx: &GpuContext, data: &wgpu::Buffer, n: u32) -> ScanPlan {
        let mut levels = Vec::new();
        let mut buffers: Vec<wgpu::Buffer> = Vec::new();
        let mut n = n.max(1);
        let mut level = 0;
        loop {
            let blocks = blocks_for(n);
            let params = ctx.uniform(
                "scan params",
                bytemuck::bytes_of(&ScanParams {
                    n,
                    _pad0: 0,
                    _pad1: 0,
                    _pad2: 0,
                }),
            );
            let sums = ctx.storage("scan block sums", blocks as u64 * 4);
            let src = if level == 0 {
                data
            } else {
                &buffers[buffers.len() - 1]
            };
            let bg = ctx.bind("prefix sum", &self.layout, &[&params, src, &sums]);
            levels.push((n, bg));
            buffers.push(params);
            buffers.push(sums);
            if blocks <= 1 {
                break;
            }
            n = blocks;
            level += 1;
        }
        ScanPlan {
            levels,
            _buffers: buffers,
        }
    }

    /// Records the whole scan: scan every level bottom-up, add back top-down.
    pub fn record(&self, ctx: &GpuContext, pass: &mut wgpu::ComputePass<'_>, plan: &ScanPlan) {
        pass.set_pipeline(&self.scan);
        for (n, bg) in &plan.levels {
            let (x, y) = ctx.dispatch(blocks_for(*n));
            pass.set_bind_group(0, bg, &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
        if plan.levels.len() > 1 {
            pass.set_pipeline(&self.add);
            for (n, bg) in plan.levels[..plan.levels.len() - 1].iter().rev() {
                let (x, y) = ctx.dispatch(groups_for(*n));
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        }
    }

    /// For conformance tests: the exclusive prefix sum of `values`.
    pub fn run_alone(ctx: &GpuContext, values: &[u32]) -> Result<Vec<u32>, GpuError> {
        let k = PrefixSum::new(ctx)?;
        let data = ctx.storage_init(
            "scan data",
            bytemuck::cast_slice(values),
            wgpu::BufferUsages::empty(),
        );
        let plan = k.plan(ctx, &data, values.len() as u32);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record(ctx, &mut pass, &plan);
        }
        ctx.queue.submit([enc.finish()]);
        super::read_u32(ctx, &data, values.len())
    }
}

const _: () = assert!(WORKGROUP_SIZE == 256);
