//! The force pass on the GPU: forces gathered over the Verlet list of
//! [`super::neighbours`] (the solver's path), or over the 27 neighbour cells (the
//! conformance tests' kernel twin of the CPU's per-substep search)
//! (`shaders/forces.wgsl`, entry points `listed` and `main`), with the same sampled
//! tables as the CPU. The pipelines are specialised
//! to the scene: one entity → no rule lookup, no viscosity → no viscosity term, no
//! damping → no damping term.
//!
//! Entry points: [`ForcesKernel`] ([`ForcesKernel::bind`] with [`ListBindings`], its
//! per-element kernels `listed` and `main`), [`ForceSpec`].

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::ParticleSet;
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{Kernel, PerElement, Prelude, Shader, read, read_write, uniform};

/// `shaders/forces.wgsl`: over a sorted set; `force` in sorted order.
pub const SHADER: Shader = Shader {
    name: "forces",
    source: include_str!("../../../../shaders/forces.wgsl"),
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
    pieces: &[],
    entry_points: &["main", "listed"],
};

/// The list's buffers as the force kernel binds them (`L` the list grid's
/// [`crate::backend::gpu::layout::SimParams`], `Q` the
/// [`crate::backend::gpu::layout::ListParams`]); for the cell walk alone,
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
    /// The cell walk over `n` particles: the conformance tests' kernel twin of the
    /// CPU's per-substep search (the solver runs [`Self::listed`]).
    pub main: PerElement,
    /// The forces from the Verlet list over `n` particles.
    pub listed: PerElement,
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
        let main = kernel.per_element(ctx, "main", &constants)?;
        let listed = kernel.per_element(ctx, "listed", &constants)?;
        Ok(ForcesKernel {
            kernel,
            main,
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
}
