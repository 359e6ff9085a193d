//! Pass 5 on the GPU: forces gathered over the Verlet list of [`super::neighbours`]
//! (the solver's path), or over the 27 neighbour cells (the conformance tests' kernel
//! twin of the CPU's per-substep search) (`shaders/forces.wgsl`, entry points `listed`
//! and `main`), with the same sampled tables as the CPU. The pipelines are specialised
//! to the scene: one entity → no rule lookup, no viscosity → no viscosity term, no
//! damping → no damping term.
//!
//! Entry points: [`ForcesKernel`] ([`ForcesKernel::bind`] with [`ListBindings`],
//! [`ForcesKernel::record`], [`ForcesKernel::record_listed`],
//! [`ForcesKernel::run_alone`]), [`ForceSpec`].

use super::GpuError;
use super::context::GpuContext;
use super::kernel::{Kernel, Prelude, Shader, read, read_write, uniform};
use super::layout::SimParams;
use super::scatter::ParticleSet;
use crate::model::forces::PairRule;
use bytemuck::cast_slice;

/// `shaders/forces.wgsl`: over a sorted set; `force` in sorted order.
pub const SHADER: Shader = Shader {
    name: "forces",
    source: include_str!("../../../shaders/forces.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("pos"),
        read("vel"),
        read("ent"),
        read("id"),
        read("starts"),
        read("rules"),
        read("tables"),
        read_write("force"),
        uniform("L"),
        uniform("Q"),
        read("list"),
        read("list_count"),
        read("ref_pos"),
        read("list_starts"),
    ],
    entry_points: &["main", "listed"],
};

/// The list's buffers as the force kernel binds them (`L` the list grid's
/// [`SimParams`], `Q` the [`super::neighbours::ListParams`]); for the cell walk alone,
/// [`ListBindings::placeholders`].
#[derive(Clone, Copy)]
pub struct ListBindings<'a> {
    pub l: &'a wgpu::Buffer,
    pub q: &'a wgpu::Buffer,
    pub list: &'a wgpu::Buffer,
    pub list_count: &'a wgpu::Buffer,
    pub ref_pos: &'a wgpu::Buffer,
    pub list_starts: &'a wgpu::Buffer,
}

impl<'a> ListBindings<'a> {
    /// The uniforms `l`, `q` and one `placeholder` storage buffer for every array
    /// (the `main` entry point reads none of them).
    pub fn placeholders(
        l: &'a wgpu::Buffer,
        q: &'a wgpu::Buffer,
        placeholder: &'a wgpu::Buffer,
    ) -> Self {
        ListBindings {
            l,
            q,
            list: placeholder,
            list_count: placeholder,
            ref_pos: placeholder,
            list_starts: placeholder,
        }
    }

    fn named(&self) -> [(&'static str, &'a wgpu::Buffer); 6] {
        [
            ("L", self.l),
            ("Q", self.q),
            ("list", self.list),
            ("list_count", self.list_count),
            ("ref_pos", self.ref_pos),
            ("list_starts", self.list_starts),
        ]
    }
}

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
    pub kernel: Kernel,
    pipeline: wgpu::ComputePipeline,
    listed: wgpu::ComputePipeline,
    pub spec: ForceSpec,
}

impl ForcesKernel {
    pub fn new(ctx: &GpuContext, spec: ForceSpec) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let constants = [
            ("MULTI", b(spec.multi)),
            ("VISC", b(spec.viscosity)),
            ("DAMP", b(spec.damping)),
        ];
        let pipeline = kernel.pipeline(ctx, "main", &constants)?;
        let listed = kernel.pipeline(ctx, "listed", &constants)?;
        Ok(ForcesKernel {
            kernel,
            pipeline,
            listed,
            spec,
        })
    }

    /// Binds the force pass over the sorted `set` (and the list's buffers).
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
        list: ListBindings<'_>,
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut b = vec![
            ("P", params),
            ("starts", starts),
            ("rules", rules),
            ("tables", tables),
            ("force", force),
        ];
        b.extend(set.bindings(ParticleSet::NAMES));
        b.extend(list.named());
        self.kernel.bind(ctx, &b)
    }

    /// Records the forces from the Verlet list (`listed`) over `n` particles.
    pub fn record_listed(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        ctx.record_per_element(pass, &self.listed, bg, n);
    }

    /// Records the cell walk (`main`) over `n` particles: the conformance tests' kernel
    /// twin of the CPU's per-substep search (the solver runs [`Self::record_listed`]).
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
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let set = ParticleSet::new(ctx, "sorted", n);
        set.write(ctx, &super::to_vec4(pos), &super::to_vec4(vel), ent, id);
        let sb = ctx.storage_init("starts", cast_slice(starts));
        let rb = ctx.storage_init("rules", cast_slice(rules));
        let tb = ctx.storage_init("tables", cast_slice(tables));
        let fb = ctx.storage("force", n as u64 * 16);
        let lp = ctx.uniform("list params", bytemuck::bytes_of(params));
        let lq = ctx.uniform("list settings", &[0u8; 16]);
        let ph = ctx.storage("list placeholder", 4);
        let list = ListBindings::placeholders(&lp, &lq, &ph);
        let bg = k.bind(ctx, &pb, &set, &sb, &rb, &tb, &fb, list)?;
        ctx.submit_pass(|pass| k.record(ctx, pass, &bg, n as u32));
        let bytes = ctx.read_back(&fb, n as u64 * 16)?;
        let v: &[[f32; 4]] = cast_slice(&bytes[..n * 16]);
        Ok(v.iter().map(|a| [a[0], a[1], a[2]]).collect())
    }
}
