//! Dynamic rigid bodies on the GPU, the pass above their kernel
//! ([`super::kernels::bodies`]): the body particles are placed from per-body
//! transforms in a kernel and the forces on them are summed per body there; only the
//! per-body sums (32 bytes a body) cross to the CPU, where the [`RigidPass`]
//! integrates the bodies and answers their contacts.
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

use super::buffers::{Buffers, ParticleSet};
use super::context::GpuContext;
use super::kernels::bodies::{BODY_SUM_BYTES, BodiesKernel, BodyRange, BodyTransform, NOT_A_BODY};
use crate::backend::error::GpuError;
use crate::backend::rigid_pass::{ContactCandidates, ForceTorque, RigidPass};
use crate::world::World;
use bytemuck::{Zeroable, cast_slice};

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
