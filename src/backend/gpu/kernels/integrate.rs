//! The integration pass on the GPU: explicit or semi-implicit Euler, then the
//! container's walls (`shaders/integrate.wgsl`), specialised by override constants.

use crate::backend::error::GpuError;
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{Kernel, PerElement, Prelude, Shader, read, read_write, uniform};

/// `shaders/integrate.wgsl`: in place on a set; `inv_mass` per entity (negative for
/// object particles, which never integrate here).
pub const SHADER: Shader = Shader {
    name: "integrate",
    source: include_str!("../../../../shaders/integrate.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read_write("pos"),
        read_write("vel"),
        read("ent"),
        read("force"),
        read("inv_mass"),
    ],
    pieces: &[],
    entry_points: &["main"],
};

/// The integration kernel.
pub struct IntegrateKernel {
    pub kernel: Kernel,
    pub main: PerElement,
}

impl IntegrateKernel {
    pub fn new(ctx: &GpuContext, semi_implicit: bool, walls: bool) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let constants = [("SEMI_IMPLICIT", b(semi_implicit)), ("WALLS", b(walls))];
        let main = kernel.per_element(ctx, "main", &constants)?;
        Ok(IntegrateKernel { kernel, main })
    }

    /// Binds `(params, pos, vel, ent, force, inv_mass)`.
    #[allow(clippy::too_many_arguments)]
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        pos: &wgpu::Buffer,
        vel: &wgpu::Buffer,
        ent: &wgpu::Buffer,
        force: &wgpu::Buffer,
        inv_mass: &wgpu::Buffer,
    ) -> Result<wgpu::BindGroup, GpuError> {
        self.kernel.bind(
            ctx,
            &[
                ("P", params),
                ("pos", pos),
                ("vel", vel),
                ("ent", ent),
                ("force", force),
                ("inv_mass", inv_mass),
            ],
        )
    }
}
