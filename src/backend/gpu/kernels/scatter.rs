//! The scatter pass on the GPU: move the particle state into bucket order
//! (`shaders/scatter.wgsl`), the id with it, and the held forces with a held field
//! ([`ScatterKernel::with_held`]).

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::ParticleSet;
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{
    Kernel, PerElement, Prelude, Shader, held, held_constants, read, read_write, uniform,
};

/// `shaders/scatter.wgsl`: from the `_in` set into the `_out` set.
pub const SHADER: Shader = Shader {
    name: "scatter",
    source: include_str!("../../../../shaders/scatter.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("keys"),
        read("slots"),
        read("starts"),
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
    pieces: &[],
    entry_points: &["main"],
};

/// The scatter kernel.
pub struct ScatterKernel {
    pub kernel: Kernel,
    pub main: PerElement,
}

impl ScatterKernel {
    /// Without held forces.
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        ScatterKernel::with_held(ctx, 0)
    }

    /// Moving `groups` held forces a particle too (none for 0: [`Self::new`]).
    pub fn with_held(ctx: &GpuContext, groups: u32) -> Result<Self, GpuError> {
        let kernel = Kernel::new_for(ctx, &SHADER, groups > 0)?;
        let main = kernel.per_element(ctx, "main", &held_constants(groups))?;
        Ok(ScatterKernel { kernel, main })
    }

    /// Binds a scatter from `src` into `dst` (their held forces too, in the held
    /// variant); `sorting` names the other four bindings (`P`, `keys`, `slots`,
    /// `starts`).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        sorting: [(&'static str, &wgpu::Buffer); 4],
        src: &ParticleSet,
        dst: &ParticleSet,
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut b = sorting.to_vec();
        b.extend(src.bindings(["pos_in", "vel_in", "ent_in", "id_in"]));
        b.extend(dst.bindings(["pos_out", "vel_out", "ent_out", "id_out"]));
        if self.kernel.held {
            b.extend(src.held_binding("held_in"));
            b.extend(dst.held_binding("held_out"));
        }
        self.kernel.bind(ctx, &b)
    }
}
