//! Dynamic rigid bodies on the GPU (`shaders/bodies.wgsl`): the body particles are
//! placed from per-body transforms in a kernel and the forces on them are summed per
//! body there; only the per-body sums (32 bytes a body) cross to the CPU, where the
//! [`RigidPass`] integrates the bodies and answers their contacts.
//!
//! Per substep ([`super::solver::GpuSolver`]): [`GpuBodies::write_transforms`] →
//! `place` (on the state, before the Verlet list's rebuild test, which counts the
//! placed particles like any) → the list's test and, when due, its rebuild → forces →
//! `invert` + `reduce` → copy the sums to a staging buffer → integrate (object
//! particles are skipped by their negative inverse mass) → wait for the sums →
//! [`GpuBodies::rigid_step`]: [`RigidPass::apply_body_forces`],
//! [`RigidPass::body_grid`] (before the integration), [`RigidPass::integrate`],
//! [`RigidPass::collide_bodies_in`], [`RigidPass::collide_walls`].
//! A scene with no dynamic body creates none of this (its buffers are in the
//! [`super::buffers::BufferPlan`] only with dynamic bodies).

use super::GpuError;
use super::buffers::{BODY_SUM_BYTES, Buffers};
use super::context::GpuContext;
use super::kernel::{Kernel, Prelude, Shader, read, read_write, uniform};
use super::scatter::ParticleSet;
use crate::backend::rigid_pass::{ContactCandidates, ForceTorque, RigidPass};
use crate::bodies::body::RigidBody;
use crate::world::World;
use bytemuck::{Pod, Zeroable, cast_slice};

/// `shaders/bodies.wgsl`: three entry points over one layout, bound to a particle
/// set (`pos`, `vel`, `ent`, `id`) and the body buffers.
pub const SHADER: Shader = Shader {
    name: "bodies",
    source: include_str!("../../../shaders/bodies.wgsl"),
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
    entry_points: &["place", "invert", "reduce"],
};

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
    place: wgpu::ComputePipeline,
    invert: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
}

impl BodiesKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let place = kernel.pipeline(ctx, "place", &[])?;
        let invert = kernel.pipeline(ctx, "invert", &[])?;
        let reduce = kernel.pipeline(ctx, "reduce", &[])?;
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

    /// Places the dynamic bodies' particles of the bound set (`n` particles).
    pub fn record_place(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        ctx.record_per_element(pass, &self.place, bg, n);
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
        ctx.record_per_element(pass, &self.invert, bg, n);
        if bodies > 0 {
            pass.set_pipeline(&self.reduce);
            pass.dispatch_workgroups(bodies, 1, 1);
        }
    }

    /// For conformance tests: the per-body `(force, torque)` sums of `force` (by
    /// sorted place, whose particle ids are `id`), for bodies with the given ranges
    /// and transforms; `offsets` by particle id.
    pub fn run_alone(
        ctx: &GpuContext,
        force: &[[f32; 3]],
        id: &[u32],
        offsets: &[[f32; 3]],
        ranges: &[BodyRange],
        transforms: &[BodyTransform],
    ) -> Result<Vec<[[f32; 3]; 2]>, GpuError> {
        let k = BodiesKernel::new(ctx)?;
        let n = id.len();
        let nb = ranges.len();
        let params = super::layout::SimParams {
            n: n as u32,
            ..bytemuck::Zeroable::zeroed()
        };
        let pb = ctx.uniform("params", bytemuck::bytes_of(&params));
        let set = ParticleSet::new(ctx, "set", n);
        let zeros = vec![[0f32; 4]; n];
        let ent = vec![0u32; n];
        set.write(ctx, &zeros, &zeros, &ent, id);
        let boe = ctx.storage_init("body of entity", cast_slice(&[NOT_A_BODY]));
        let tb = ctx.storage_init("transforms", cast_slice(transforms));
        let ob = ctx.storage_init("offsets", cast_slice(&super::to_vec4(offsets)));
        let place_of = ctx.storage("place of", n as u64 * 4);
        let fb = ctx.storage_init("force", cast_slice(&super::to_vec4(force)));
        let rb = ctx.storage_init("ranges", cast_slice(ranges));
        let sb = ctx.storage("sums", nb as u64 * BODY_SUM_BYTES);
        let bg = k.bind(
            ctx,
            &set,
            &[
                ("P", &pb),
                ("body_of_entity", &boe),
                ("transforms", &tb),
                ("offsets", &ob),
                ("place_of", &place_of),
                ("force", &fb),
                ("ranges", &rb),
                ("sums", &sb),
            ],
        )?;
        ctx.submit_pass(|pass| k.record_reduce(ctx, pass, &bg, n as u32, nb as u32));
        let bytes = ctx.read_back(&sb, nb as u64 * BODY_SUM_BYTES)?;
        let v: &[[f32; 4]] = cast_slice(&bytes[..nb * 32]);
        Ok((0..nb)
            .map(|b| {
                let (f, t) = (v[2 * b], v[2 * b + 1]);
                [[f[0], f[1], f[2]], [t[0], t[1], t[2]]]
            })
            .collect())
    }
}

/// The GPU solver's body state: the CPU [`RigidPass`], the kernels, the buffers they
/// use each substep and one bind group per particle set.
pub struct GpuBodies {
    pub rigid: RigidPass,
    pub kernel: BodiesKernel,
    /// The bind group on the state (set 0).
    pub bg: wgpu::BindGroup,
    transforms: wgpu::Buffer,
    sums: wgpu::Buffer,
    staging: wgpu::Buffer,
    count: u32,
}

impl GpuBodies {
    /// The body state of `world` (which has dynamic bodies) on the body buffers of
    /// `buffers` (its plan's), bound to the state's particle set `state`; uploads their
    /// initial contents.
    pub fn new(
        ctx: &GpuContext,
        world: &World,
        buffers: &Buffers,
        state: &ParticleSet,
    ) -> Result<Self, GpuError> {
        let nb = world.bodies.len();
        let max_groups = ctx.limits.max_compute_workgroups_per_dimension;
        if nb as u64 > max_groups as u64 {
            return Err(GpuError::Unsupported(format!(
                "{nb} objects: the body reduction runs one workgroup per object, at most {max_groups}; use `--backend cpu`"
            )));
        }
        let kernel = BodiesKernel::new(ctx)?;
        let rigid = RigidPass::new(world);
        let n = world.particle_count();
        let mut body_of_entity = vec![NOT_A_BODY; world.entities.len()];
        let mut offsets = vec![[0f32; 4]; n];
        let mut ranges = vec![BodyRange::zeroed(); nb];
        for (k, b) in world.bodies.iter().enumerate() {
            if !b.body.is_dynamic {
                continue;
            }
            if let Some(slot) = body_of_entity.get_mut(b.entity as usize) {
                *slot = k as u32;
            }
            ranges[k] = BodyRange {
                first: b.first,
                count: b.body.points.len() as u32,
                _pad0: 0,
                _pad1: 0,
            };
            for (j, p) in b.body.points.iter().enumerate() {
                offsets[b.first as usize + j] = [p.x as f32, p.y as f32, p.z as f32, 0.0];
            }
        }
        let transforms_init: Vec<BodyTransform> =
            rigid.bodies().iter().map(BodyTransform::of).collect();
        buffers.write(ctx, "body of entity", cast_slice(&body_of_entity))?;
        buffers.write(ctx, "body transforms", cast_slice(&transforms_init))?;
        buffers.write(ctx, "body offsets", cast_slice(&offsets))?;
        buffers.write(ctx, "body ranges", cast_slice(&ranges))?;
        let named = [
            ("P", buffers.get("sim params")?),
            ("body_of_entity", buffers.get("body of entity")?),
            ("transforms", buffers.get("body transforms")?),
            ("offsets", buffers.get("body offsets")?),
            ("place_of", buffers.get("place of id")?),
            ("force", buffers.get("force")?),
            ("ranges", buffers.get("body ranges")?),
            ("sums", buffers.get("body sums")?),
        ];
        let bg = kernel.bind(ctx, state, &named)?;
        Ok(GpuBodies {
            rigid,
            kernel,
            bg,
            transforms: buffers.get("body transforms")?.clone(),
            sums: buffers.get("body sums")?.clone(),
            staging: buffers.get("body sums staging")?.clone(),
            count: nb as u32,
        })
    }

    /// Number of bodies (static ones included).
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Uploads the bodies' current transforms (queued before the next submission).
    pub fn write_transforms(&self, ctx: &GpuContext) {
        let t: Vec<BodyTransform> = self.rigid.bodies().iter().map(BodyTransform::of).collect();
        if !t.is_empty() {
            ctx.queue.write_buffer(&self.transforms, 0, cast_slice(&t));
        }
    }

    /// Records the copy of the per-body sums into the staging buffer.
    pub fn record_copy(&self, enc: &mut wgpu::CommandEncoder) {
        if self.count > 0 {
            enc.copy_buffer_to_buffer(
                &self.sums,
                0,
                &self.staging,
                0,
                self.count as u64 * BODY_SUM_BYTES,
            );
        }
    }

    /// Maps the staging buffer after the submission that copied into it and returns
    /// the per-body `(force, torque)` sums (blocking): waiting for submission `copied`
    /// only where given (the one that copied the sums: later ones keep running), else
    /// for every submission.
    pub fn read_sums(
        &self,
        ctx: &GpuContext,
        copied: Option<wgpu::SubmissionIndex>,
    ) -> Result<Vec<ForceTorque>, GpuError> {
        let nb = self.count as usize;
        if nb == 0 {
            return Ok(Vec::new());
        }
        ctx.map_blocking_after(&self.staging, copied, "reading the body sums", |bytes| {
            let v: &[[f32; 4]] = cast_slice(&bytes[..nb * 32]);
            let d = |a: [f32; 4]| [a[0] as f64, a[1] as f64, a[2] as f64];
            (0..nb).map(|b| (d(v[2 * b]), d(v[2 * b + 1]))).collect()
        })
    }

    /// The CPU half of a substep, given the device's per-body sums: forces into the
    /// bodies, integration, body–body contacts (candidates from the transforms of the
    /// substep's start, as the CPU solver's sort has them), walls.
    pub fn rigid_step(&mut self, sums: &[ForceTorque], world: &World) {
        let r = &mut self.rigid;
        r.apply_body_forces(sums);
        let grid = r.body_grid();
        r.step::<f32>(world, ContactCandidates::Bodies(grid));
    }
}
