//! Compaction on the GPU (issue 26): removes the particles a pouring substep drops
//! (`shaders/compact.wgsl`), survivors in their order. [`CompactKernel::record`]
//! records the three steps: `keep` (a flag per element, 1 for a live particle whose
//! index is not in the sorted drop list), the existing exclusive scan of the flags
//! ([`super::prefix_sum`]) and `scatter` (each kept particle to its scanned place in a
//! second set, which the caller copies back). Entry points: [`SHADER`],
//! [`CompactKernel`], [`add_to_plan`] (its buffers), the CPU twins [`keep_flags`] and
//! [`compact`].

use super::prefix_sum::{self, Scan};
use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{BufferPlan, ParticleSet, Usage};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{
    Kernel, PerElement, Prelude, SORTED_SEARCH, Shader, held, held_constants, read, read_write,
    uniform,
};
use crate::backend::gpu::layout::PourParams;

/// `shaders/compact.wgsl`: `P` gives the live count, `C` the flags' length and the
/// drop list's; from the `_in` set into the `_out` set (the held forces too, in the held
/// variant: [`CompactKernel::with_held`]).
pub const SHADER: Shader = Shader {
    name: "compact",
    source: include_str!("../../../../shaders/compact.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        uniform("C"),
        read("drops"),
        read_write("flags"),
        read_write("scan"),
        read("pos_in"),
        read("vel_in"),
        read("ent_in"),
        read("id_in"),
        read_write("pos_out"),
        read_write("vel_out"),
        read_write("ent_out"),
        read_write("id_out"),
        held(read("held_in")),
        held(read_write("held_out")),
    ],
    pieces: &[&SORTED_SEARCH],
    entry_points: &["keep", "scatter"],
};

/// The scan levels' name prefix in the plan ([`prefix_sum::add_levels`]).
pub const SCAN_PREFIX: &str = "pour scan";

/// Adds the buffers a pouring run's device passes share to `plan`, for `n` particles
/// (the capacity): `pour params` (a [`PourParams`]), `pour list` (the sorted list a
/// pass searches, 4 bytes × particles), `pour flags`, `pour scan` (4 bytes ×
/// particles each) and the scan's levels.
pub fn add_to_plan(plan: &mut BufferPlan, n: u64) {
    let params = std::mem::size_of::<PourParams>() as u64;
    plan.add("pour params", "16 bytes", Usage::Uniform, n, 0, params);
    for name in ["pour list", "pour flags", "pour scan"] {
        plan.add(name, "4 bytes × particles", Usage::Storage, n, 4, 0);
    }
    prefix_sum::add_levels(plan, SCAN_PREFIX, u32::try_from(n).unwrap_or(u32::MAX));
}

/// The compaction's pipelines.
pub struct CompactKernel {
    pub kernel: Kernel,
    pub keep: PerElement,
    pub scatter: PerElement,
}

/// What a compaction binds: the parameters (`P`: a `SimParams` whose `n` is the live
/// count; `C`: a [`PourParams`]), the drop list, the flags and their scan (`C.len`
/// elements), the state and the set it is compacted into.
pub struct CompactBuffers<'a> {
    pub params: &'a wgpu::Buffer,
    pub pour: &'a wgpu::Buffer,
    pub drops: &'a wgpu::Buffer,
    pub flags: &'a wgpu::Buffer,
    pub scan: &'a wgpu::Buffer,
    pub src: &'a ParticleSet,
    pub dst: &'a ParticleSet,
}

/// One bound compaction: its bind group and its length.
pub struct BoundCompaction {
    pub bg: wgpu::BindGroup,
    /// Elements the flags cover (`C.len`).
    pub len: u32,
}

impl CompactKernel {
    /// Without held forces.
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        CompactKernel::with_held(ctx, 0)
    }

    /// Moving `groups` held forces a particle too (none for 0: [`Self::new`]).
    pub fn with_held(ctx: &GpuContext, groups: u32) -> Result<Self, GpuError> {
        let kernel = Kernel::new_for(ctx, &SHADER, groups > 0)?;
        let keep = kernel.per_element(ctx, "keep", &[])?;
        let scatter = kernel.per_element(ctx, "scatter", &held_constants(groups))?;
        Ok(CompactKernel {
            kernel,
            keep,
            scatter,
        })
    }

    /// Binds a compaction of `len` flags on `b` (their scan: a [`Scan`] of `b.scan`
    /// over `len`).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        b: &CompactBuffers<'_>,
        len: u32,
    ) -> Result<BoundCompaction, GpuError> {
        let mut list = vec![
            ("P", b.params),
            ("C", b.pour),
            ("drops", b.drops),
            ("flags", b.flags),
            ("scan", b.scan),
        ];
        list.extend(b.src.bindings(["pos_in", "vel_in", "ent_in", "id_in"]));
        list.extend(b.dst.bindings(["pos_out", "vel_out", "ent_out", "id_out"]));
        if self.kernel.held {
            list.extend(b.src.held_binding("held_in"));
            list.extend(b.dst.held_binding("held_out"));
        }
        let bg = self.kernel.bind(ctx, &list)?;
        Ok(BoundCompaction { bg, len })
    }

    /// Records the compaction of the `n` live particles (`P.n`; the drop list and `C`
    /// written before): keep, `scan` (of the flags' copy), scatter.
    pub fn record(
        &self,
        ctx: &GpuContext,
        cp: &mut wgpu::ComputePass<'_>,
        b: &BoundCompaction,
        scan: &Scan,
        n: u32,
    ) {
        self.keep.record(ctx, cp, &b.bg, b.len);
        scan.record(ctx, cp);
        self.scatter.record(ctx, cp, &b.bg, n);
    }
}

/// CPU twin of `keep`: `len` flags, 1 for `i < n` not in `drops` (ascending).
pub fn keep_flags(n: u32, len: u32, drops: &[u32]) -> Vec<u32> {
    (0..len)
        .map(|i| u32::from(i < n && drops.binary_search(&i).is_err()))
        .collect()
}

/// CPU twin of the scan and `scatter`: the elements of `data` whose flag is 1, in
/// their order.
pub fn compact<T: Copy>(flags: &[u32], data: &[T]) -> Vec<T> {
    data.iter()
        .zip(flags)
        .filter(|(_, f)| **f == 1)
        .map(|(d, _)| *d)
        .collect()
}
