//! Pass 6 on the GPU: explicit or semi-implicit Euler, then the container's walls
//! (`shaders/integrate.wgsl`), specialised by override constants.

use super::GpuError;
use super::context::GpuContext;
use super::kernel::{Kernel, Prelude, Shader, read, read_write, uniform};
use super::layout::SimParams;
use bytemuck::cast_slice;

/// `shaders/integrate.wgsl`: in place on a set; `inv_mass` per entity (negative for
/// object particles, which never integrate here).
pub const SHADER: Shader = Shader {
    name: "integrate",
    source: include_str!("../../../shaders/integrate.wgsl"),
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
    entry_points: &["main"],
};

/// What [`IntegrateKernel::run_alone`] returns: `(positions, velocities)`.
pub type PosVel = (Vec<[f32; 3]>, Vec<[f32; 3]>);

/// The integration kernel.
pub struct IntegrateKernel {
    pub kernel: Kernel,
    pipeline: wgpu::ComputePipeline,
}

impl IntegrateKernel {
    pub fn new(ctx: &GpuContext, semi_implicit: bool, walls: bool) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let constants = [("SEMI_IMPLICIT", b(semi_implicit)), ("WALLS", b(walls))];
        let pipeline = kernel.pipeline(ctx, "main", &constants)?;
        Ok(IntegrateKernel { kernel, pipeline })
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

    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        ctx.record_per_element(pass, &self.pipeline, bg, n);
    }

    /// For conformance tests: integrates one step, returns `(pos, vel)`.
    #[allow(clippy::too_many_arguments)]
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        semi_implicit: bool,
        walls: bool,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        force: &[[f32; 3]],
        inv_mass: &[f32],
    ) -> Result<PosVel, GpuError> {
        let k = IntegrateKernel::new(ctx, semi_implicit, walls)?;
        let n = pos.len();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let p = ctx.storage_init("pos", cast_slice(&super::to_vec4(pos)));
        let v = ctx.storage_init("vel", cast_slice(&super::to_vec4(vel)));
        let eb = ctx.storage_init("ent", cast_slice(ent));
        let fb = ctx.storage_init("force", cast_slice(&super::to_vec4(force)));
        let mb = ctx.storage_init("inv mass", cast_slice(inv_mass));
        let bg = k.bind(ctx, &pb, &p, &v, &eb, &fb, &mb)?;
        ctx.submit_pass(|pass| k.record(ctx, pass, &bg, n as u32));
        let conv = |b: Vec<u8>| -> Vec<[f32; 3]> {
            let v: &[[f32; 4]] = cast_slice(&b[..n * 16]);
            v.iter().map(|a| [a[0], a[1], a[2]]).collect()
        };
        Ok((
            conv(ctx.read_back(&p, n as u64 * 16)?),
            conv(ctx.read_back(&v, n as u64 * 16)?),
        ))
    }
}
