//! Dynamic rigid bodies on the GPU (`shaders/bodies.wgsl`): the body particles are
//! placed from per-body transforms in a kernel and the forces on them are summed per
//! body there; only the per-body sums (32 bytes a body) cross to the CPU, where the
//! [`RigidPass`] integrates the bodies and answers their contacts.
//!
//! Per substep ([`super::solver::GpuSolver`]): [`GpuBodies::write_transforms`] →
//! `place` (on the current set, before the hash) → hash, prefix sum, scatter, forces,
//! integrate (object particles are skipped by their negative inverse mass) →
//! `invert` + `reduce` (on the sorted set) → copy the sums to a staging buffer →
//! submit and wait → [`RigidPass::apply_body_forces`], [`RigidPass::integrate`],
//! [`RigidPass::body_grid`] (before the integration), [`RigidPass::collide_bodies_in`], [`RigidPass::collide_walls`].
//! A scene with no dynamic body creates none of this.

use super::context::GpuContext;
use super::scatter::ParticleSet;
use super::{GpuError, shader_source};
use crate::backend::rigid_pass::{ForceTorque, RigidPass};
use crate::bodies::body::RigidBody;
use crate::world::World;
use bytemuck::{Pod, Zeroable, cast_slice};

pub const SOURCE: &str = include_str!("../../../shaders/bodies.wgsl");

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
/// in WGSL as `BodyRange`, 16 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BodyRange {
    pub first: u32,
    pub count: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// The three pipelines of `shaders/bodies.wgsl` over one layout.
pub struct BodiesKernel {
    pub layout: wgpu::BindGroupLayout,
    place: wgpu::ComputePipeline,
    invert: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
}

/// The buffers a [`BodiesKernel`] binds besides the particle set.
pub struct BodyBuffers<'a> {
    pub params: &'a wgpu::Buffer,
    pub body_of_entity: &'a wgpu::Buffer,
    pub transforms: &'a wgpu::Buffer,
    pub offsets: &'a wgpu::Buffer,
    pub place_of: &'a wgpu::Buffer,
    pub force: &'a wgpu::Buffer,
    pub ranges: &'a wgpu::Buffer,
    pub sums: &'a wgpu::Buffer,
}

impl BodiesKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kinds = [
            None,
            Some(false),
            Some(false),
            Some(true),
            Some(true),
            Some(true),
            Some(true),
            Some(true),
            Some(false),
            Some(true),
            Some(true),
            Some(false),
        ];
        let layout = ctx.layout("bodies", &kinds);
        let src = shader_source(SOURCE);
        let place = ctx.pipeline("bodies place", &src, "place", &layout, &[])?;
        let invert = ctx.pipeline("bodies invert", &src, "invert", &layout, &[])?;
        let reduce = ctx.pipeline("bodies reduce", &src, "reduce", &layout, &[])?;
        Ok(BodiesKernel {
            layout,
            place,
            invert,
            reduce,
        })
    }

    /// Binds the kernels to particle set `set` and the body buffers.
    pub fn bind(&self, ctx: &GpuContext, set: &ParticleSet, b: &BodyBuffers) -> wgpu::BindGroup {
        ctx.bind(
            "bodies",
            &self.layout,
            &[
                b.params,
                &set.pos,
                &set.vel,
                &set.ent,
                &set.id,
                b.body_of_entity,
                b.transforms,
                b.offsets,
                b.place_of,
                b.force,
                b.ranges,
                b.sums,
            ],
        )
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
        let e = wgpu::BufferUsages::empty();
        let pb = ctx.uniform("params", bytemuck::bytes_of(&params));
        let set = ParticleSet::new(ctx, "set", n);
        let zeros = vec![[0f32; 4]; n];
        let ent = vec![0u32; n];
        set.write(ctx, &zeros, &zeros, &ent, id);
        let boe = ctx.storage_init("body of entity", cast_slice(&[NOT_A_BODY]), e);
        let tb = ctx.storage_init("transforms", cast_slice(transforms), e);
        let ob = ctx.storage_init("offsets", cast_slice(&super::to_vec4(offsets)), e);
        let place_of = ctx.storage("place of", n as u64 * 4);
        let fb = ctx.storage_init("force", cast_slice(&super::to_vec4(force)), e);
        let rb = ctx.storage_init("ranges", cast_slice(ranges), e);
        let sb = ctx.storage("sums", nb as u64 * 32);
        let bg = k.bind(
            ctx,
            &set,
            &BodyBuffers {
                params: &pb,
                body_of_entity: &boe,
                transforms: &tb,
                offsets: &ob,
                place_of: &place_of,
                force: &fb,
                ranges: &rb,
                sums: &sb,
            },
        );
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            k.record_reduce(ctx, &mut pass, &bg, n as u32, nb as u32);
        }
        ctx.queue.submit([enc.finish()]);
        let bytes = ctx.read_back(&sb, nb as u64 * 32)?;
        let v: &[[f32; 4]] = cast_slice(&bytes[..nb * 32]);
        Ok((0..nb)
            .map(|b| {
                let (f, t) = (v[2 * b], v[2 * b + 1]);
                [[f[0], f[1], f[2]], [t[0], t[1], t[2]]]
            })
            .collect())
    }
}

/// The GPU solver's body state: the CPU [`RigidPass`], the kernels, their buffers and
/// one bind group per particle set.
pub struct GpuBodies {
    pub rigid: RigidPass,
    pub kernel: BodiesKernel,
    pub bg: [wgpu::BindGroup; 2],
    transforms: wgpu::Buffer,
    sums: wgpu::Buffer,
    staging: wgpu::Buffer,
    _buffers: Vec<wgpu::Buffer>,
    count: u32,
}

impl GpuBodies {
    /// The body buffers of `world` (which has dynamic bodies), bound to both sets.
    pub fn new(
        ctx: &GpuContext,
        world: &World,
        params: &wgpu::Buffer,
        force: &wgpu::Buffer,
        sets: &[ParticleSet; 2],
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
        let e = wgpu::BufferUsages::empty();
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
        let boe = ctx.storage_init("body of entity", cast_slice(&body_of_entity), e);
        let transforms = ctx.storage_init("body transforms", cast_slice(&transforms_init), e);
        let ob = ctx.storage_init("body offsets", cast_slice(&offsets), e);
        let place_of = ctx.storage("place of id", n as u64 * 4);
        let rb = ctx.storage_init("body ranges", cast_slice(&ranges), e);
        let sums = ctx.storage("body sums", nb as u64 * 32);
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("body sums staging"),
            size: (nb as u64 * 32).max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bufs = BodyBuffers {
            params,
            body_of_entity: &boe,
            transforms: &transforms,
            offsets: &ob,
            place_of: &place_of,
            force,
            ranges: &rb,
            sums: &sums,
        };
        let bg = [0, 1].map(|s| kernel.bind(ctx, &sets[s], &bufs));
        Ok(GpuBodies {
            rigid,
            kernel,
            bg,
            transforms,
            sums,
            staging,
            _buffers: vec![boe, ob, place_of, rb],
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
            enc.copy_buffer_to_buffer(&self.sums, 0, &self.staging, 0, self.count as u64 * 32);
        }
    }

    /// Maps the staging buffer after the submission that copied into it and returns
    /// the per-body `(force, torque)` sums (blocking).
    pub fn read_sums(&self, ctx: &GpuContext) -> Result<Vec<ForceTorque>, GpuError> {
        let nb = self.count as usize;
        if nb == 0 {
            return Ok(Vec::new());
        }
        let slice = self.staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        ctx.wait()?;
        rx.recv()
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?
            .map_err(|e| GpuError::DeviceLost(format!("reading the body sums: {e}")))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Validation(e.to_string()))?;
            let v: &[[f32; 4]] = cast_slice(&view[..nb * 32]);
            let d = |a: [f32; 4]| [a[0] as f64, a[1] as f64, a[2] as f64];
            (0..nb).map(|b| (d(v[2 * b]), d(v[2 * b + 1]))).collect()
        };
        self.staging.unmap();
        Ok(out)
    }
}
