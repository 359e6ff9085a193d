//! The GPU Verlet neighbour list (`shaders/neighbours.wgsl`): the candidates of each
//! particle within the cut-off plus a skin, in a fixed number of slots per particle,
//! rebuilt on the device only when some particle has moved more than half the skin
//! (the CPU twin is [`crate::backend::verlet`], same skin, same rebuild distance).
//!
//! Entry points: [`uses_list`] (which scenes run it: those with some force),
//! [`list_slots`] (slots per particle), [`add_to_plan`] (its buffers in the
//! [`BufferPlan`]), [`NeighboursKernel`] (the pipelines and [`NeighboursKernel::bind`]),
//! [`list_params`] (the [`ListParams`], mirrored in WGSL), [`rebuild_dispatches`]. The
//! rebuild records through the dispatchers [`crate::backend::gpu::dispatch::Indirect`]
//! and [`crate::backend::gpu::dispatch::Collect`].
//!
//! A substep with the list: `check` (moved too far, or NaN → flag) → `decide` (one
//! thread writes the indirect arguments of the rebuild: their sizes, or zero) → the
//! rebuild, every dispatch indirect: the counting sort of set 0 on the list grid (cells
//! of cut-off + skin; its bucket starts equal the CPU's) into set 1, copied back into
//! set 0, the list `build` (a cell's candidates are consecutive places) → the forces
//! from the list (`forces.wgsl` `listed`) → the integration in place. Set 0 always
//! holds the state, in the list grid's order while the list lives; set 1 keeps the
//! state at the last build (the reference positions).
//! No read-back: the device decides. A particle with more candidates than slots is
//! counted (`flags[2]`) and its forces walk the list grid's cells instead, so no pair
//! is dropped; the slots are chosen from the scene (a sample of its initial state,
//! × [`HEADROOM`]) and capped so the list fits a 128 MiB binding (WebGPU's default, lavapipe's
//! limit): at a million particles and more, fewer slots, more particles walk.

use super::prefix_sum;
use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{BufferPlan, Usage};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::dispatch::Dispatch;
use crate::backend::gpu::kernel::{
    Kernel, PerElement, Prelude, Shader, held, held_constants, read, read_write, uniform,
};
use crate::backend::gpu::layout::{ListParams, SimParams, capacity, sim_params};
use crate::world::World;

/// `shaders/neighbours.wgsl`; `P` is the list grid's [`SimParams`].
pub const SHADER: Shader = Shader {
    name: "neighbours",
    source: include_str!("../../../../shaders/neighbours.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        uniform("Q"),
        read_write("pos"),
        read_write("vel"),
        read_write("ent"),
        read_write("id"),
        read_write("ref_pos"),
        read_write("ref_vel"),
        read_write("ref_ent"),
        read_write("ref_id"),
        read("list_starts"),
        read_write("list"),
        read_write("list_count"),
        read("rules"),
        read_write("flags"),
        read_write("args"),
        read("args_full"),
        read_write("counts"),
        held(read_write("held")),
        held(read_write("ref_held")),
    ],
    pieces: &[],
    entry_points: &["check", "decide", "clear", "settle", "copy_back", "build"],
};

/// Slots per particle over the mean candidates of the initial state: a melting
/// lattice or a compressed fluid grows its candidates, and a particle that overflows
/// walks its cells (slower; measured on the moving lattice, README "Performance").
pub const HEADROOM: f64 = 1.5;
/// Most slots per particle.
pub const MAX_SLOTS: u32 = 64;
/// Fewest slots per particle chosen from a scene (unless the binding limit forces
/// fewer).
pub const MIN_SLOTS: u32 = 8;
/// The largest list binding planned (bytes): WebGPU's default
/// `max_storage_buffer_binding_size`, lavapipe's.
pub const LIST_BINDING_BYTES: u64 = 128 << 20;
/// Words of `list flags`: rebuild wanted, rebuilds so far, overflowed particles, unused.
pub const FLAG_WORDS: u64 = 4;

/// Whether the GPU solver of `world` runs the list: some force function (dynamic
/// bodies included: their particles are placed before the rebuild test, which counts
/// them like any, and `bodies.wgsl`'s `invert` follows every substep's order).
pub fn uses_list(world: &World) -> bool {
    !world.rules.functions.is_empty()
}

/// Slots per particle for `world`: the mean candidates of a sample of its initial
/// state ([`crate::backend::verlet::estimated_candidates`]) × [`HEADROOM`], a multiple of 4
/// within [`MIN_SLOTS`]..=[`MAX_SLOTS`],
/// and at most what fits a binding of `max_binding` bytes (possibly 0: then every
/// particle walks the cells). [`BufferPlan::of`] (what `softsub check` prints) assumes
/// [`LIST_BINDING_BYTES`]; the solver passes its device's limit.
pub fn list_slots(world: &World, max_binding: u64) -> u32 {
    let est = crate::backend::verlet::estimated_candidates(world, false);
    let want = ((est * HEADROOM).ceil().clamp(0.0, MAX_SLOTS as f64) as u32)
        .next_multiple_of(4)
        .clamp(MIN_SLOTS, MAX_SLOTS);
    let n = capacity(world).max(1) as u64;
    let fit = (max_binding / (4 * n)).min(MAX_SLOTS as u64) as u32;
    want.min(fit)
}

/// The list's settings for `world` with `slots` slots.
pub fn list_params(world: &World, slots: u32) -> ListParams {
    let rc = world.rules.max_cutoff;
    let skin = crate::backend::verlet::skin_of(rc);
    let rebuild = crate::backend::verlet::REBUILD_MARGIN * skin / 2.0;
    ListParams {
        n: world.particle_count() as u32,
        slots,
        rebuild2: (rebuild * rebuild) as f32,
        radius2: ((rc + skin) * (rc + skin)) as f32,
    }
}

/// The world's [`SimParams`] on the list grid ([`crate::backend::verlet::list_grid`]).
pub fn list_sim_params(world: &World) -> SimParams {
    let g = crate::backend::verlet::list_grid(world);
    let mut p = sim_params(world);
    p.bucket_count = g.bucket_count;
    p.mask_x = g.mask_x;
    p.mask_y = g.mask_y;
    p.mask_z = g.mask_z;
    p.shift_y = g.shift_y;
    p.shift_z = g.shift_z;
    p.cell_size = g.cell_size();
    p.inv_cell = g.inv_cell();
    p
}

/// Dispatches of one rebuild over `list_buckets + 1` bucket counts: clear, hash, scan,
/// scatter, settle, copy back, build.
pub fn rebuild_dispatches(list_buckets: u32) -> u64 {
    let scan = |n: u32| 2 * prefix_sum::level_lengths(n).len() as u64 - 1;
    6 + scan(list_buckets + 1)
}

/// Adds the list's buffers for `world` with `slots` slots to `p`.
pub fn add_to_plan(p: &mut BufferPlan, world: &World, slots: u32) {
    let n = capacity(world) as u64;
    let lb = crate::backend::verlet::list_grid(world).bucket_count;
    let sim = std::mem::size_of::<SimParams>() as u64;
    let lp = std::mem::size_of::<ListParams>() as u64;
    p.add("list params", "SimParams", Usage::Uniform, n, 0, sim);
    p.add("list settings", "ListParams", Usage::Uniform, n, 0, lp);
    p.add(
        "list",
        "4 bytes × slots × particles",
        Usage::Storage,
        n,
        4 * slots as u64,
        0,
    );
    p.add("list count", "4 bytes × particles", Usage::Storage, n, 4, 0);
    p.add(
        "list starts",
        "4 bytes × (list buckets + 1)",
        Usage::Storage,
        n,
        0,
        (lb as u64 + 1) * 4,
    );
    prefix_sum::add_levels(p, "list scan", lb + 1);
    p.add(
        "list flags",
        "16 bytes",
        Usage::Storage,
        n,
        0,
        FLAG_WORDS * 4,
    );
    let args = 12 * rebuild_dispatches(lb);
    p.add(
        "list args",
        "12 bytes × rebuild dispatches",
        Usage::Indirect,
        n,
        0,
        args,
    );
    p.add(
        "list args full",
        "12 bytes × rebuild dispatches",
        Usage::Storage,
        n,
        0,
        args,
    );
    p.add("list placeholder", "4 bytes", Usage::Storage, n, 0, 4);
    p.add("list scratch", "4 bytes", Usage::Storage, n, 0, 4);
}

/// The list's pipelines.
pub struct NeighboursKernel {
    pub kernel: Kernel,
    check: PerElement,
    /// One thread: the rebuild's indirect arguments.
    decide: PerElement,
    clear: PerElement,
    settle: PerElement,
    copy_back: PerElement,
    build: PerElement,
}

/// One of the list's per-element entry points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Check,
    Clear,
    /// Per list-grid bucket: set 1's particles in id order.
    Settle,
    CopyBack,
    Build,
}

impl NeighboursKernel {
    /// The pipelines; `multi`: more than one entity (the build looks rules up);
    /// `groups` held groups `settle` and `copy_back` move too (0: none, the variant
    /// without `held`, `ref_held`).
    pub fn new(ctx: &GpuContext, multi: bool, groups: u32) -> Result<Self, GpuError> {
        let kernel = Kernel::new_for(ctx, &SHADER, groups > 0)?;
        let mut m = vec![("MULTI", if multi { 1.0 } else { 0.0 })];
        m.extend(held_constants(groups));
        let p = |e: &str| kernel.per_element(ctx, e, &m);
        Ok(NeighboursKernel {
            check: p("check")?,
            decide: p("decide")?,
            clear: p("clear")?,
            settle: p("settle")?,
            copy_back: p("copy_back")?,
            build: p("build")?,
            kernel,
        })
    }

    /// A bind group of every binding (by name).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        buffers: &[(&str, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        self.kernel.bind(ctx, buffers)
    }

    /// Records `step` over `n` elements through `d`.
    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        step: Step,
        n: u32,
        d: &mut impl Dispatch,
    ) {
        let p = match step {
            Step::Check => &self.check,
            Step::Clear => &self.clear,
            Step::Settle => &self.settle,
            Step::CopyBack => &self.copy_back,
            Step::Build => &self.build,
        };
        p.record_with(ctx, pass, bg, n, d);
    }

    /// Records `decide` (one workgroup, direct).
    pub fn record_decide(&self, pass: &mut wgpu::ComputePass<'_>, bg: &wgpu::BindGroup) {
        self.decide.record_groups(pass, bg, 1);
    }
}
