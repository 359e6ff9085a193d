//! The dynamic rigid bodies' kernel (`shaders/bodies.wgsl`): the body particles are
//! placed from per-body transforms (`place`) and the forces on them are summed per
//! body (`invert`, then `reduce`: one workgroup a body); only the per-body sums
//! ([`BODY_SUM_BYTES`] a body) cross to the CPU. The pass that runs it each substep,
//! with the CPU's rigid step, is [`crate::backend::gpu::bodies::GpuBodies`].

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::ParticleSet;
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{Kernel, PerElement, Prelude, Shader, read, read_write, uniform};
use crate::bodies::body::RigidBody;
use bytemuck::{Pod, Zeroable};

/// `shaders/bodies.wgsl`: three entry points over one layout, bound to a particle
/// set (`pos`, `vel`, `ent`, `id`) and the body buffers.
pub const SHADER: Shader = Shader {
    name: "bodies",
    source: include_str!("../../../../shaders/bodies.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read_write("pos"),
        read_write("vel"),
        read("ent"),
        read("id"),
        read("body_of_entity"),
        read("transforms"),
        read("offsets"),
        read_write("place_of"),
        read("force"),
        read("ranges"),
        read_write("sums"),
    ],
    pieces: &[],
    entry_points: &["place", "invert", "reduce"],
};

/// Bytes of one body's force and torque sums (two `vec4<f32>`).
pub const BODY_SUM_BYTES: u64 = 32;

/// Entity table entry of a particle that no dynamic body owns.
pub const NOT_A_BODY: u32 = u32::MAX;

/// A body's transform and velocities, uploaded every substep. Mirrored in WGSL as
/// `BodyTransform`, 96 bytes; every `w` is padding.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BodyTransform {
    /// Columns of the rotation matrix (body to world).
    pub r0: [f32; 4],
    pub r1: [f32; 4],
    pub r2: [f32; 4],
    /// Centre of mass (length).
    pub com: [f32; 4],
    /// Velocity of the centre of mass (length/time).
    pub v: [f32; 4],
    /// Angular velocity, world space (radians/time).
    pub w: [f32; 4],
}

impl BodyTransform {
    /// The transform of `b` (zero for a static body: it is never placed).
    pub fn of(b: &RigidBody) -> BodyTransform {
        if !b.is_dynamic {
            return BodyTransform::zeroed();
        }
        let r = b.rotation();
        let c = |v: glam::DVec3| [v.x as f32, v.y as f32, v.z as f32, 0.0];
        BodyTransform {
            r0: c(r.x_axis),
            r1: c(r.y_axis),
            r2: c(r.z_axis),
            com: c(b.position),
            v: c(b.linear_velocity),
            w: c(b.angular_velocity),
        }
    }
}

/// A body's particle ids `first..first + count` (count 0 for a static body). Mirrored
/// in WGSL as `BodyRange` (same field names), 16 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BodyRange {
    pub first: u32,
    pub count: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// The three pipelines of `shaders/bodies.wgsl`, from one compiled module.
pub struct BodiesKernel {
    pub kernel: Kernel,
    /// Places the dynamic bodies' particles of the bound set (one thread a particle).
    pub place: PerElement,
    /// Inverts the bound (sorted) set's permutation (one thread a particle).
    pub invert: PerElement,
    /// Sums the forces per body (one workgroup a body).
    pub reduce: PerElement,
}

impl BodiesKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let place = kernel.per_element(ctx, "place", &[])?;
        let invert = kernel.per_element(ctx, "invert", &[])?;
        let reduce = kernel.per_element(ctx, "reduce", &[])?;
        Ok(BodiesKernel {
            kernel,
            place,
            invert,
            reduce,
        })
    }

    /// Binds the kernels to particle set `set` and the body buffers `bodies` (every
    /// binding but the set's four, by name).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        set: &ParticleSet,
        bodies: &[(&str, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut b = bodies.to_vec();
        b.extend(set.bindings(ParticleSet::NAMES));
        self.kernel.bind(ctx, &b)
    }

    /// Inverts the bound (sorted) set's permutation, then sums the forces per body
    /// (`bodies` workgroups).
    pub fn record_reduce(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
        bodies: u32,
    ) {
        self.invert.record(ctx, pass, bg, n);
        self.reduce.record_groups(pass, bg, bodies);
    }
}
