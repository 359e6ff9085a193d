//! [`GpuSolver`]: the GPU backend's [`Solver`]. Owns the device buffers and the
//! kernels; a frame's substeps are recorded into one command encoder and submitted
//! once. The particle arrays are double-buffered (the scatter writes the other set;
//! forces and integration run in place on it), so nothing is copied back.
//! Snapshots are copied into one of two staging buffers and mapped asynchronously,
//! so recording never stalls the device.

use super::bodies::GpuBodies;
use super::context::{GpuContext, check_size};
use super::forces::{ForceSpec, ForcesKernel};
use super::hash::HashKernel;
use super::integrate::IntegrateKernel;
use super::layout::SimParams;
use super::prefix_sum::{PrefixSum, ScanPlan};
use super::scatter::{ParticleSet, ScatterKernel};
use super::{GpuError, sim_params, to_vec4};
use crate::backend::error::SimError;
use crate::backend::solver::{Snapshot, Solver, SolverOptions};
use crate::world::{Integrator, World};
use bytemuck::cast_slice;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Bytes of one particle in a snapshot's staging buffer (pos 16, vel 16, id 4).
pub const SNAPSHOT_BYTES_PER_PARTICLE: usize = 36;
/// Frames the CPU may queue ahead of the device.
const MAX_FRAMES_IN_FLIGHT: usize = 2;
/// Storage buffers the widest kernel (the scatter) binds.
const STORAGE_BUFFERS_NEEDED: u32 = 11;

type MapResult = Arc<Mutex<Option<Result<(), wgpu::BufferAsyncError>>>>;

struct Pending {
    slot: usize,
    frame: u32,
    bodies: BodySnapshot,
    done: MapResult,
    submission: wgpu::SubmissionIndex,
}

/// A dynamic body's first particle id and its particles' positions and velocities.
type BodyParticles = (usize, Vec<[f64; 3]>, Vec<[f64; 3]>);

/// The bodies at the moment a snapshot was requested: their states and, per dynamic
/// body, its particles where the body is then (the device holds them where they were
/// placed at the start of the last substep).
#[derive(Default)]
struct BodySnapshot {
    states: Vec<crate::backend::rigid_pass::BodyState>,
    particles: Vec<BodyParticles>,
}

/// The GPU backend.
pub struct GpuSolver {
    world: World,
    options: SolverOptions,
    ctx: GpuContext,
    params: SimParams,
    n: u32,
    _params_buf: wgpu::Buffer,
    sets: [ParticleSet; 2],
    _keys: wgpu::Buffer,
    _slots: wgpu::Buffer,
    starts: wgpu::Buffer,
    force: wgpu::Buffer,
    _rules: wgpu::Buffer,
    _tables: wgpu::Buffer,
    _inv_mass: wgpu::Buffer,
    hash: HashKernel,
    scan: PrefixSum,
    scan_plan: ScanPlan,
    scatter: ScatterKernel,
    forces: Option<ForcesKernel>,
    integrate: IntegrateKernel,
    bg_hash: [wgpu::BindGroup; 2],
    bg_scatter: [wgpu::BindGroup; 2],
    bg_forces: Option<[wgpu::BindGroup; 2]>,
    bg_integrate: [wgpu::BindGroup; 2],
    /// The dynamic bodies (`None` without: then nothing of them runs).
    bodies: Option<GpuBodies>,
    /// Which set holds the current state.
    cur: usize,
    staging: [wgpu::Buffer; 2],
    busy: [bool; 2],
    pending: VecDeque<Pending>,
    ready: Vec<Snapshot>,
    in_flight: VecDeque<wgpu::SubmissionIndex>,
}

/// Every buffer the solver creates for `world`: `(what, bytes, bound as storage)`.
pub fn buffer_plan(world: &World) -> Vec<(String, u64, bool)> {
    let n = world.particle_count() as u64;
    let b = world.grid.bucket_count as u64;
    let mut plan = vec![
        ("positions (16 bytes × particles)".into(), n * 16, true),
        ("velocities (16 bytes × particles)".into(), n * 16, true),
        ("forces (16 bytes × particles)".into(), n * 16, true),
        (
            "entity/id/key/slot arrays (4 bytes × particles)".into(),
            n * 4,
            true,
        ),
        (
            "bucket starts (4 bytes × (buckets + 1))".into(),
            (b + 1) * 4,
            true,
        ),
        (
            "force tables".into(),
            world.rules.tables.values.len() as u64 * 4,
            true,
        ),
        (
            "pair rules".into(),
            world.rules.rules.len() as u64
                * std::mem::size_of::<crate::model::forces::PairRule>() as u64,
            true,
        ),
        (
            "snapshot staging (36 bytes × particles)".into(),
            n * SNAPSHOT_BYTES_PER_PARTICLE as u64,
            false,
        ),
    ];
    if world.has_dynamic_bodies() {
        let nb = world.bodies.len() as u64;
        plan.push(("body offsets (16 bytes × particles)".into(), n * 16, true));
        plan.push(("place of id (4 bytes × particles)".into(), n * 4, true));
        plan.push(("body transforms (96 bytes × bodies)".into(), nb * 96, true));
    }
    plan
}

/// Refuses a world that does not fit `limits`, naming the limit, before anything is
/// allocated.
pub fn check_limits(world: &World, limits: &wgpu::Limits) -> Result<(), GpuError> {
    for (what, size, storage) in buffer_plan(world) {
        check_size(limits, &what, size, storage)?;
    }
    if limits.max_storage_buffers_per_shader_stage < STORAGE_BUFFERS_NEEDED {
        return Err(GpuError::Unsupported(format!(
            "the device's max_storage_buffers_per_shader_stage is {}, the scatter kernel binds {STORAGE_BUFFERS_NEEDED}",
            limits.max_storage_buffers_per_shader_stage
        )));
    }
    Ok(())
}

impl GpuSolver {
    /// Uploads `world` to the device of `ctx`.
    pub fn new(ctx: GpuContext, world: World, options: SolverOptions) -> Result<Self, GpuError> {
        check_limits(&world, &ctx.limits)?;
        let n = world.particle_count();
        let params = sim_params(&world);
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let e = wgpu::BufferUsages::empty();
        let params_buf = ctx.uniform("sim params", bytemuck::bytes_of(&params));
        let sets = [
            ParticleSet::new(&ctx, "set 0", n),
            ParticleSet::new(&ctx, "set 1", n),
        ];
        let c = |a: &[f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32];
        let pos: Vec<[f32; 3]> = world.positions.iter().map(c).collect();
        let vel: Vec<[f32; 3]> = world.velocities.iter().map(c).collect();
        let ids: Vec<u32> = (0..n as u32).collect();
        sets[0].write(&ctx, &to_vec4(&pos), &to_vec4(&vel), &world.entity_of, &ids);
        let keys = ctx.storage("keys", n as u64 * 4);
        let slots = ctx.storage("slots", n as u64 * 4);
        let starts = ctx.storage("bucket starts", (params.bucket_count as u64 + 1) * 4);
        let force = ctx.storage("force", n as u64 * 16);
        let rules = ctx.storage_init("rules", cast_slice(&world.rules.rules), e);
        let tables = ctx.storage_init("tables", cast_slice(&world.rules.tables.values), e);
        // Object particles never integrate here (-1 marks them): static bodies never
        // move, dynamic bodies' particles are placed by `shaders/bodies.wgsl`.
        let inv_mass: Vec<f32> = world
            .entities
            .iter()
            .map(|e| match e.kind {
                crate::model::forces::EntityKind::Fluid => (1.0 / e.particle_mass) as f32,
                crate::model::forces::EntityKind::Object => -1.0,
            })
            .collect();
        let inv_mass_buf = ctx.storage_init("inverse masses", cast_slice(&inv_mass), e);
        let staging_size = (n as u64 * SNAPSHOT_BYTES_PER_PARTICLE as u64).max(4);
        let mk_staging = |k: usize| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("snapshot staging {k}")),
                size: staging_size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let staging = [mk_staging(0), mk_staging(1)];
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Device(format!(
                "allocating the scene's buffers: {err}"
            )));
        }

        let hash = HashKernel::new(&ctx)?;
        let scan = PrefixSum::new(&ctx)?;
        let scan_plan = scan.plan(&ctx, &starts, params.bucket_count + 1);
        let scatter = ScatterKernel::new(&ctx)?;
        let forces = if world.rules.functions.is_empty() {
            None
        } else {
            Some(ForcesKernel::new(&ctx, ForceSpec::of(&world.rules))?)
        };
        let integrate = IntegrateKernel::new(
            &ctx,
            options.integrator == Integrator::SemiImplicit,
            world.walls.is_some(),
        )?;
        let bg_hash =
            [0, 1].map(|s| hash.bind(&ctx, &params_buf, &sets[s].pos, &keys, &slots, &starts));
        let bg_scatter = [0, 1].map(|s| {
            scatter.bind(
                &ctx,
                &params_buf,
                &keys,
                &slots,
                &starts,
                &sets[s],
                &sets[1 - s],
            )
        });
        let bg_forces = forces.as_ref().map(|k| {
            [0, 1].map(|s| {
                k.bind(
                    &ctx,
                    &params_buf,
                    &sets[s],
                    &starts,
                    &rules,
                    &tables,
                    &force,
                )
            })
        });
        let bg_integrate = [0, 1].map(|s| {
            let set = &sets[s];
            integrate.bind(
                &ctx,
                &params_buf,
                &set.pos,
                &set.vel,
                &set.ent,
                &force,
                &inv_mass_buf,
            )
        });
        let bodies = if world.has_dynamic_bodies() {
            Some(GpuBodies::new(&ctx, &world, &params_buf, &force, &sets)?)
        } else {
            None
        };
        ctx.check()?;
        Ok(GpuSolver {
            world,
            options,
            params,
            n: n as u32,
            _params_buf: params_buf,
            sets,
            _keys: keys,
            _slots: slots,
            starts,
            force,
            _rules: rules,
            _tables: tables,
            _inv_mass: inv_mass_buf,
            hash,
            scan,
            scan_plan,
            scatter,
            forces,
            integrate,
            bg_hash,
            bg_scatter,
            bg_forces,
            bg_integrate,
            bodies,
            cur: 0,
            staging,
            busy: [false; 2],
            pending: VecDeque::new(),
            ready: Vec::new(),
            in_flight: VecDeque::new(),
            ctx,
        })
    }

    /// The device context.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The uploaded simulation parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Levels of the bucket prefix sum.
    pub fn scan_levels(&self) -> usize {
        self.scan_plan.level_count()
    }

    /// Records one substep from set `cur` into `enc` (the result lands in `1 - cur`).
    fn encode_substep(&self, enc: &mut wgpu::CommandEncoder, cur: usize) {
        if self.n == 0 {
            return;
        }
        let ctx = &self.ctx;
        enc.clear_buffer(&self.starts, 0, None);
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("substep"),
            timestamp_writes: None,
        });
        if let Some(b) = &self.bodies {
            b.kernel.record_place(ctx, &mut pass, &b.bg[cur], self.n);
        }
        self.hash.record(ctx, &mut pass, &self.bg_hash[cur], self.n);
        self.scan.record(ctx, &mut pass, &self.scan_plan);
        self.scatter
            .record(ctx, &mut pass, &self.bg_scatter[cur], self.n);
        let next = 1 - cur;
        if let (Some(k), Some(bg)) = (&self.forces, &self.bg_forces) {
            k.record(ctx, &mut pass, &bg[next], self.n);
        }
        self.integrate
            .record(ctx, &mut pass, &self.bg_integrate[next], self.n);
        if let Some(b) = &self.bodies {
            b.kernel
                .record_reduce(ctx, &mut pass, &b.bg[next], self.n, b.count());
        }
    }

    /// One substep with dynamic bodies: upload the transforms, run the device passes,
    /// read the per-body sums back (blocking) and run the CPU rigid-body pass.
    fn body_substep(&mut self) -> Result<(), GpuError> {
        let Some(b) = &self.bodies else {
            return Ok(());
        };
        b.write_transforms(&self.ctx);
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("body substep"),
            });
        self.encode_substep(&mut enc, self.cur);
        b.record_copy(&mut enc);
        self.ctx.queue.submit([enc.finish()]);
        let sums = b.read_sums(&self.ctx)?;
        if self.n > 0 {
            self.cur = 1 - self.cur;
        }
        self.rigid_pass(&sums);
        Ok(())
    }

    /// True when the scene has dynamic bodies and the body passes run (one
    /// submission and one read-back per substep).
    pub fn runs_body_passes(&self) -> bool {
        self.bodies.is_some()
    }

    /// The rigid bodies (their current state), in scene order; static objects only
    /// when the scene has no dynamic body.
    pub fn bodies(&self) -> Vec<crate::bodies::body::RigidBody> {
        match &self.bodies {
            Some(b) => b.rigid.bodies().to_vec(),
            None => self.world.bodies.iter().map(|b| b.body.clone()).collect(),
        }
    }

    fn body_snapshot(&self) -> BodySnapshot {
        let Some(b) = &self.bodies else {
            return BodySnapshot {
                states: self
                    .world
                    .bodies
                    .iter()
                    .map(|b| crate::backend::rigid_pass::BodyState::of(&b.body))
                    .collect(),
                particles: Vec::new(),
            };
        };
        let particles = self
            .world
            .bodies
            .iter()
            .zip(b.rigid.bodies())
            .filter(|(_, body)| body.is_dynamic)
            .map(|(init, body)| {
                let pts = body.world_points();
                let vel = pts
                    .iter()
                    .map(|p| body.velocity_at(*p).to_array())
                    .collect();
                (
                    init.first as usize,
                    pts.iter().map(|p| p.to_array()).collect(),
                    vel,
                )
            })
            .collect();
        BodySnapshot {
            states: b.rigid.states(),
            particles,
        }
    }

    /// Runs one substep pass by pass, each pass in its own submission waited on, and
    /// returns each pass's wall time (for profiling; slower than [`Self::run_substeps`]).
    /// With dynamic bodies it adds their placement, their reduction with the read-back
    /// of the sums, and the CPU rigid-body pass.
    pub fn profile_substep(
        &mut self,
    ) -> Result<Vec<(&'static str, std::time::Duration)>, GpuError> {
        let mut out = Vec::new();
        if self.n == 0 {
            return Ok(out);
        }
        let (cur, next) = (self.cur, 1 - self.cur);
        self.ctx.wait()?;
        if let Some(b) = &self.bodies {
            b.write_transforms(&self.ctx);
        }
        let has_bodies = self.bodies.is_some();
        let mut sums = Vec::new();
        for pass_index in 0..7 {
            if !has_bodies && (pass_index == 0 || pass_index == 6) {
                continue;
            }
            let ctx = &self.ctx;
            let t = std::time::Instant::now();
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            if pass_index == 1 {
                enc.clear_buffer(&self.starts, 0, None);
            }
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                match (pass_index, &self.bodies) {
                    (0, Some(b)) => b.kernel.record_place(ctx, &mut pass, &b.bg[cur], self.n),
                    (1, _) => self.hash.record(ctx, &mut pass, &self.bg_hash[cur], self.n),
                    (2, _) => self.scan.record(ctx, &mut pass, &self.scan_plan),
                    (3, _) => self
                        .scatter
                        .record(ctx, &mut pass, &self.bg_scatter[cur], self.n),
                    (4, _) => {
                        if let (Some(k), Some(bg)) = (&self.forces, &self.bg_forces) {
                            k.record(ctx, &mut pass, &bg[next], self.n);
                        }
                    }
                    (5, _) => {
                        self.integrate
                            .record(ctx, &mut pass, &self.bg_integrate[next], self.n)
                    }
                    (6, Some(b)) => {
                        b.kernel
                            .record_reduce(ctx, &mut pass, &b.bg[next], self.n, b.count())
                    }
                    _ => {}
                }
            }
            if let (6, Some(b)) = (pass_index, &self.bodies) {
                b.record_copy(&mut enc);
            }
            ctx.queue.submit([enc.finish()]);
            if let (6, Some(b)) = (pass_index, &self.bodies) {
                sums = b.read_sums(ctx)?;
            } else {
                ctx.wait()?;
            }
            let name = [
                "bodies place",
                "hash+count",
                "prefix sum",
                "scatter",
                "forces",
                "integrate",
                "bodies reduce+read",
            ][pass_index];
            out.push((name, t.elapsed()));
        }
        self.cur = next;
        let t = std::time::Instant::now();
        if self.rigid_pass(&sums) {
            out.push(("rigid pass (cpu)", t.elapsed()));
        }
        Ok(out)
    }

    /// The CPU half of a substep with dynamic bodies, given the per-body sums of the
    /// device: forces into the bodies, integration, body–body contacts, walls. False
    /// without dynamic bodies.
    fn rigid_pass(&mut self, sums: &[crate::backend::rigid_pass::ForceTorque]) -> bool {
        let (dt, g) = (self.world.dt, self.world.gravity);
        let Some(b) = self.bodies.as_mut() else {
            return false;
        };
        let r = &mut b.rigid;
        r.apply_body_forces(sums);
        // Contact candidates from the transforms of the substep's start, as the CPU
        // solver's sort has them.
        let grid = r.body_grid();
        r.integrate(dt, g);
        r.collide_bodies_in(&grid);
        if let Some(w) = self.world.walls.as_ref() {
            r.collide_walls(w);
        }
        true
    }

    /// Records and submits `count` substeps in one submission.
    pub fn run_substeps(&mut self, count: u32) -> Result<(), GpuError> {
        if self.bodies.is_some() {
            while let Some(old) = self.in_flight.pop_front() {
                self.wait_for(old)?;
            }
            for _ in 0..count {
                self.body_substep()?;
            }
            return self.ctx.check();
        }
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("substeps"),
            });
        for _ in 0..count {
            self.encode_substep(&mut enc, self.cur);
            if self.n > 0 {
                self.cur = 1 - self.cur;
            }
        }
        let idx = self.ctx.queue.submit([enc.finish()]);
        self.in_flight.push_back(idx);
        while self.in_flight.len() > MAX_FRAMES_IN_FLIGHT {
            if let Some(old) = self.in_flight.pop_front() {
                self.wait_for(old)?;
            }
        }
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        self.ctx.check()
    }

    fn wait_for(&self, idx: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(idx),
                timeout: None,
            })
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        self.ctx.check()
    }

    /// Reads the forces of the last substep, by particle id (blocking; for tests).
    pub fn forces_by_id(&self) -> Result<Vec<[f64; 3]>, GpuError> {
        let n = self.n as usize;
        let f = self.ctx.read_back(&self.force, n as u64 * 16)?;
        let ids = super::read_u32(&self.ctx, &self.sets[self.cur].id, n)?;
        let f: &[[f32; 4]] = cast_slice(&f[..n * 16]);
        let mut out = vec![[0.0; 3]; n];
        for (k, &id) in ids.iter().enumerate() {
            out[id as usize] = [f[k][0] as f64, f[k][1] as f64, f[k][2] as f64];
        }
        Ok(out)
    }

    /// The current bucket starts (`bucket_count + 1` entries) and ids in sorted order
    /// (blocking; for tests).
    pub fn sorted_ids_and_starts(&self) -> Result<(Vec<u32>, Vec<u32>), GpuError> {
        let n = self.n as usize;
        let ids = super::read_u32(&self.ctx, &self.sets[self.cur].id, n)?;
        let starts = super::read_u32(
            &self.ctx,
            &self.starts,
            self.params.bucket_count as usize + 1,
        )?;
        Ok((ids, starts))
    }

    /// Waits for the oldest pending snapshot and moves it to `ready`.
    fn finish_oldest(&mut self) -> Result<(), GpuError> {
        let Some(p) = self.pending.pop_front() else {
            return Ok(());
        };
        let mut state = p.done.lock().ok().and_then(|mut d| d.take());
        if state.is_none() {
            self.wait_for(p.submission.clone())?;
            state = p.done.lock().ok().and_then(|mut d| d.take());
        }
        match state {
            Some(Ok(())) => {}
            Some(Err(e)) => {
                return Err(GpuError::DeviceLost(format!(
                    "reading a snapshot back: {e}"
                )));
            }
            None => {
                return Err(GpuError::DeviceLost(
                    "a snapshot's read-back never completed".into(),
                ));
            }
        }
        let s = self.convert(p.slot, p.frame, p.bodies)?;
        self.busy[p.slot] = false;
        self.ready.push(s);
        Ok(())
    }

    fn convert(&self, slot: usize, frame: u32, bodies: BodySnapshot) -> Result<Snapshot, GpuError> {
        let n = self.n as usize;
        let buf = &self.staging[slot];
        let mut positions = vec![[0.0; 3]; n];
        let mut velocities = vec![[0.0; 3]; n];
        {
            let view = buf
                .slice(..)
                .get_mapped_range()
                .map_err(|e| GpuError::Validation(e.to_string()))?;
            let bytes: &[u8] = &view;
            let pos: &[[f32; 4]] = cast_slice(&bytes[..n * 16]);
            let vel: &[[f32; 4]] = cast_slice(&bytes[n * 16..n * 32]);
            let id: &[u32] = cast_slice(&bytes[n * 32..n * 36]);
            for k in 0..n {
                let i = id[k] as usize;
                if i >= n {
                    return Err(GpuError::Validation(format!(
                        "snapshot: particle id {i} out of range (corrupt device state)"
                    )));
                }
                positions[i] = [pos[k][0] as f64, pos[k][1] as f64, pos[k][2] as f64];
                velocities[i] = [vel[k][0] as f64, vel[k][1] as f64, vel[k][2] as f64];
            }
        }
        buf.unmap();
        // Dynamic bodies' particles where their bodies are now.
        for (first, p, v) in bodies.particles {
            for (k, (p, v)) in p.into_iter().zip(v).enumerate() {
                if let (Some(x), Some(u)) =
                    (positions.get_mut(first + k), velocities.get_mut(first + k))
                {
                    *x = p;
                    *u = v;
                }
            }
        }
        Ok(Snapshot {
            frame,
            positions,
            velocities,
            bodies: bodies.states,
        })
    }

    fn request(&mut self, frame: u32) -> Result<(), GpuError> {
        let slot = match self.busy.iter().position(|b| !b) {
            Some(s) => s,
            None => {
                self.finish_oldest()?;
                match self.busy.iter().position(|b| !b) {
                    Some(s) => s,
                    None => return Err(GpuError::Validation("no free staging buffer".into())),
                }
            }
        };
        let n = self.n as u64;
        let set = &self.sets[self.cur];
        let dst = &self.staging[slot];
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("snapshot"),
            });
        if n > 0 {
            enc.copy_buffer_to_buffer(&set.pos, 0, dst, 0, n * 16);
            enc.copy_buffer_to_buffer(&set.vel, 0, dst, n * 16, n * 16);
            enc.copy_buffer_to_buffer(&set.id, 0, dst, n * 32, n * 4);
        }
        let submission = self.ctx.queue.submit([enc.finish()]);
        let done: MapResult = Arc::new(Mutex::new(None));
        let d = done.clone();
        dst.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            if let Ok(mut g) = d.lock() {
                *g = Some(r);
            }
        });
        self.busy[slot] = true;
        let bodies = self.body_snapshot();
        self.pending.push_back(Pending {
            slot,
            frame,
            bodies,
            done,
            submission,
        });
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        self.ctx.check()
    }

    fn take(&mut self, wait: bool) -> Result<Vec<Snapshot>, GpuError> {
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        while let Some(p) = self.pending.front() {
            let ready = p.done.lock().map(|d| d.is_some()).unwrap_or(true);
            if !ready && !wait {
                break;
            }
            self.finish_oldest()?;
        }
        self.ctx.check()?;
        Ok(std::mem::take(&mut self.ready))
    }
}

impl Solver for GpuSolver {
    fn describe(&self) -> String {
        let spec = self
            .forces
            .as_ref()
            .map(|k| {
                format!(
                    "{}{}{}",
                    if k.spec.multi {
                        "rule lookup"
                    } else {
                        "one entity"
                    },
                    if k.spec.viscosity { ", viscosity" } else { "" },
                    if k.spec.damping { ", damping" } else { "" }
                )
            })
            .unwrap_or_else(|| "no forces".into());
        let eval = crate::backend::solver::describe_eval(self.world.force_eval);
        format!(
            "gpu ({}, f32, {} integrator, {eval}, {spec})",
            self.ctx.describe(),
            self.options.integrator
        )
    }

    fn world(&self) -> &World {
        &self.world
    }

    fn substep(&mut self) -> Result<(), SimError> {
        Ok(self.run_substeps(1)?)
    }

    fn step_frame(&mut self, _frame: u32) -> Result<(), SimError> {
        let s = self.world.substeps;
        Ok(self.run_substeps(s)?)
    }

    fn request_snapshot(&mut self, frame: u32) -> Result<(), SimError> {
        Ok(self.request(frame)?)
    }

    fn take_snapshots(&mut self, wait: bool) -> Result<Vec<Snapshot>, SimError> {
        Ok(self.take(wait)?)
    }
}
