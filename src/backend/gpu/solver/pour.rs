//! The GPU solver's pouring passes (issue 26), below `solver/mod.rs` (it names none
//! of the solver): [`GpuFields`], the fields' pass ([`crate::backend::gpu::kernels::fields`])
//! bound on the state (set 0) and the force buffer, run between the forces and the
//! bodies' reduction (the CPU adds the fields after its forces and before the bodies
//! and the integration read them: the same place in the substep); and [`GpuPour`],
//! the count's changes (emitters, sinks, lifespans).
//!
//! [`GpuPour::begin`] runs at the start of each substep, where the CPU backend runs
//! its removal then emission, with the same model code deciding (the CPU's
//! [`PourState`]: its removal rule (`PourState::removes_now`, the lifespans from its
//! queue of deaths, [`crate::model::removal::Deaths`]),
//! [`crate::model::emit::Emitters::emit`] with its room test against the current
//! positions, ids from the same counter, birth times kept on the CPU). A substep
//! where nothing can happen reads nothing back: no sink, no lifespan that can end by
//! then (the queue says), no birth
//! due. Otherwise the live particles (40 bytes each) come back through the plan's
//! `pour staging`, the CPU decides; a removal uploads the compacted arrays (the
//! survivors in the device's order), births alone only the appended tail. The
//! solver then sets the live count in the parameters and rebuilds the Verlet list.

use crate::backend::cpu::pour_state::PourState;
use crate::backend::error::{GpuError, SimError};
use crate::backend::gpu::buffers::{Buffers, ParticleSet};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernels::fields::{self, FieldsBuffers, FieldsKernel};
use crate::backend::gpu::plan::POUR_BYTES_PER_PARTICLE;
use crate::bodies::body::RigidBody;
use crate::world::World;
use bytemuck::cast_slice;

/// The count's changes of a pouring run on the device.
pub struct GpuPour {
    /// The CPU backend's pouring state: emitters, removal rules, live counts, births.
    pub state: Box<PourState>,
    /// Particles the buffers hold ([`crate::backend::gpu::layout::capacity`]).
    capacity: u32,
    /// The static bodies, for the emitters on them.
    bodies: Vec<RigidBody>,
    staging: wgpu::Buffer,
    /// What the run has read back and uploaded.
    pub stats: PourStats,
}

/// What [`GpuPour::begin`] has moved between the device and the CPU so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PourStats {
    /// Substeps that read the live particles back.
    pub read_backs: u64,
    /// Bytes read back.
    pub bytes_read: u64,
    /// Substeps whose count changed (an upload each).
    pub changes: u64,
    /// Bytes uploaded.
    pub bytes_written: u64,
}

/// The live particles as read back (the device's order).
struct Live {
    pos: Vec<[f32; 4]>,
    vel: Vec<[f32; 4]>,
    ent: Vec<u32>,
    id: Vec<u32>,
}

impl GpuPour {
    /// The pouring state of `world` (`None` when its count never changes), reading back
    /// through `buffers`' `pour staging`; `capacity` particles fit the buffers.
    pub fn new(
        world: &World,
        buffers: &Buffers,
        capacity: usize,
    ) -> Result<Option<GpuPour>, GpuError> {
        let Some(state) = PourState::of(world).filter(|p| p.changes_count) else {
            return Ok(None);
        };
        Ok(Some(GpuPour {
            state,
            capacity: u32::try_from(capacity).unwrap_or(u32::MAX),
            bodies: world.bodies.iter().map(|b| b.body.clone()).collect(),
            staging: buffers.get("pour staging")?.clone(),
            stats: PourStats::default(),
        }))
    }

    /// Whether an emitter owes a birth by `t_end` (seconds) below its fluid's limit.
    fn births_due(&self, t_end: f64) -> bool {
        let p = &self.state;
        p.emitters.list.iter().any(|e| {
            let f = e.entity as usize;
            let full = p.max[f].is_some_and(|m| p.live[f] >= m);
            !full && e.due(t_end) > e.births
        })
    }

    /// The start of the substep at time `steps · dt` (`dt` seconds), on the `n` live
    /// particles of `set`: removal, then emission, as the CPU backend does them. The
    /// new live count when it changed (uploaded; the caller sets the parameters and
    /// rebuilds the list), else `None`.
    pub fn begin(
        &mut self,
        ctx: &GpuContext,
        world: &World,
        set: &ParticleSet,
        n: u32,
        dt: f64,
    ) -> Result<Option<u32>, SimError> {
        let t = self.state.steps as f64 * dt;
        let t_end = t + dt;
        if self.state.emitters.tracks() {
            self.state.track(t_end, &self.bodies);
        }
        // A substep where no sink acts, no lifespan ends and no birth is due reads
        // nothing back.
        let asks = self.state.removal_begins(t);
        if !asks && !self.births_due(t_end) {
            return Ok(None);
        }
        let mut live = self.read(ctx, set, n)?;
        let p = &mut self.state;
        // Removal, keeping the survivors' order.
        let mut w = 0;
        for k in 0..live.id.len() {
            let x = [0, 1, 2].map(|c| live.pos[k][c] as f64);
            let (id, e) = (live.id[k], live.ent[k]);
            if asks && p.removes_now(id, e, x) {
                p.live[e as usize] = p.live[e as usize].saturating_sub(1);
                continue;
            }
            live.pos[w] = live.pos[k];
            live.vel[w] = live.vel[k];
            live.ent[w] = e;
            live.id[w] = id;
            w += 1;
        }
        let removed = w != live.id.len();
        if removed {
            for a in [&mut live.ent, &mut live.id] {
                a.truncate(w);
            }
            live.pos.truncate(w);
            live.vel.truncate(w);
        }
        // Emission, against the survivors.
        let mut born = Vec::new();
        if !p.emitters.is_empty() {
            let budget = (u32::MAX as u64).saturating_sub(p.ids_given());
            let xyz: Vec<[f32; 3]> = live.pos.iter().map(|q| [q[0], q[1], q[2]]).collect();
            p.emitters
                .emit(t_end, &xyz, &mut p.live, &p.max, budget, &mut born);
            if p.ids_given() + born.len() as u64 >= u32::MAX as u64 {
                return Err(SimError::Unsupported(format!(
                    "the emitters have given {} particle ids, the most a u32 id can number",
                    p.ids_given()
                )));
            }
        }
        let total = live.id.len() + born.len();
        if total > self.capacity as usize {
            return Err(SimError::Unsupported(format!(
                "the GPU's buffers hold {} particles (the peak `softsub check` gives over the scene's {} frames, from its emitters and MaxParticles); this substep would have {total}: run fewer frames, set MaxParticles, or use --backend cpu",
                self.capacity, world.scene.frames
            )));
        }
        let tail = live.id.len();
        let f4 = |a: &[f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32, 0.0];
        for b in &born {
            let id = p.record_birth(b.entity, t_end);
            live.pos.push(f4(&b.position));
            live.vel.push(f4(&b.velocity));
            live.ent.push(b.entity);
            live.id.push(id);
        }
        if !removed && born.is_empty() {
            return Ok(None);
        }
        // A removal rewrites the arrays, births alone only their tail.
        let from = if removed { 0 } else { tail };
        let write = |buf: &wgpu::Buffer, each: usize, bytes: &[u8]| {
            ctx.queue
                .write_buffer(buf, (from * each) as u64, &bytes[from * each..]);
        };
        write(&set.pos, 16, cast_slice(&live.pos));
        write(&set.vel, 16, cast_slice(&live.vel));
        write(&set.ent, 4, cast_slice(&live.ent));
        write(&set.id, 4, cast_slice(&live.id));
        self.stats.changes += 1;
        self.stats.bytes_written += POUR_BYTES_PER_PARTICLE * (live.id.len() - from) as u64;
        Ok(Some(total as u32))
    }

    /// The end of a substep: the clock.
    pub fn end(&mut self) {
        self.state.steps += 1;
    }

    /// Particles the buffers hold.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// The `n` live particles of `set`, read back through `pour staging` (blocking).
    fn read(&mut self, ctx: &GpuContext, set: &ParticleSet, n: u32) -> Result<Live, GpuError> {
        let n = n as u64;
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pour read-back"),
            });
        if n > 0 {
            enc.copy_buffer_to_buffer(&set.pos, 0, &self.staging, 0, 16 * n);
            enc.copy_buffer_to_buffer(&set.vel, 0, &self.staging, 16 * n, 16 * n);
            enc.copy_buffer_to_buffer(&set.ent, 0, &self.staging, 32 * n, 4 * n);
            enc.copy_buffer_to_buffer(&set.id, 0, &self.staging, 36 * n, 4 * n);
        }
        ctx.queue.submit([enc.finish()]);
        let n = n as usize;
        let live = ctx.map_blocking(&self.staging, "reading a pouring substep back", |b| Live {
            pos: cast_slice(&b[..16 * n]).to_vec(),
            vel: cast_slice(&b[16 * n..32 * n]).to_vec(),
            ent: cast_slice(&b[32 * n..36 * n]).to_vec(),
            id: cast_slice(&b[36 * n..40 * n]).to_vec(),
        })?;
        self.stats.read_backs += 1;
        self.stats.bytes_read += POUR_BYTES_PER_PARTICLE * n as u64;
        Ok(live)
    }

    /// After a restore: the live ids (any order) of the restored state, whose deaths
    /// to come the queue takes again.
    pub fn restored(&mut self, world: &World, ids: &[u32]) {
        let ent: Vec<u32> = ids
            .iter()
            .map(|&i| self.state.entity_of(world, i))
            .collect();
        self.state.requeue(ids, &ent);
    }
}

/// The fields' pass of one solver.
pub struct GpuFields {
    kernel: FieldsKernel,
    bg: wgpu::BindGroup,
    clock: wgpu::Buffer,
}

impl GpuFields {
    /// The pass of `world`'s fields (`None` without fields) on `set` and `force`
    /// (from `buffers`, the solver's plan); `accumulate`: a force pass runs before it.
    pub fn new(
        ctx: &GpuContext,
        world: &World,
        buffers: &Buffers,
        set: &ParticleSet,
        accumulate: bool,
    ) -> Result<Option<GpuFields>, GpuError> {
        if world.fields.is_empty() {
            return Ok(None);
        }
        let masses: Vec<f64> = world.entities.iter().map(|e| e.particle_mass).collect();
        let (gf, affects, mass) = fields::pack(&world.fields, &masses);
        buffers.write(ctx, "fields", cast_slice(&gf))?;
        buffers.write(ctx, "field affects", cast_slice(&affects))?;
        buffers.write(ctx, "field masses", cast_slice(&mass))?;
        let kernel = FieldsKernel::new(ctx, accumulate)?;
        let clock = buffers.get("field clock")?.clone();
        let bg = kernel.bind(
            ctx,
            &FieldsBuffers {
                params: buffers.get("sim params")?,
                pos: &set.pos,
                vel: &set.vel,
                ent: &set.ent,
                force: buffers.get("force")?,
                fields: buffers.get("fields")?,
                affects: buffers.get("field affects")?,
                mass: buffers.get("field masses")?,
                clock: &clock,
            },
        )?;
        Ok(Some(GpuFields { kernel, bg, clock }))
    }

    /// Records the pass over `n` particles (and the clock's tick).
    pub fn record(&self, ctx: &GpuContext, cp: &mut wgpu::ComputePass<'_>, n: u32) {
        self.kernel.record(ctx, cp, &self.bg, n);
    }

    /// Sets the device clock to `steps` substeps run (queued; a resumed run's time).
    pub fn set_clock(&self, ctx: &GpuContext, steps: u32) {
        ctx.queue
            .write_buffer(&self.clock, 0, bytemuck::bytes_of(&steps));
    }

    /// The substeps the device clock counts (blocking).
    pub fn clock(&self, ctx: &GpuContext) -> Result<u32, GpuError> {
        Ok(ctx.read_u32(&self.clock, 1)?[0])
    }
}
