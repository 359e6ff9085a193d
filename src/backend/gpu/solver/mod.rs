//! [`GpuSolver`]: the GPU backend's [`Solver`]. Owns the device buffers and the
//! kernels; a frame's substeps are recorded into one command encoder and submitted
//! once. The state lives in particle set 0, sorted only at the Verlet list's rebuilds
//! (into set 1, which then keeps the build's state as the list's reference, and copied
//! back); forces and integration run in place on it. A scene without forces never
//! sorts: nothing reads neighbours.
//! Snapshots are copied into one of two staging buffers and mapped asynchronously,
//! so recording never stalls the device (`solver/readback.rs`, below this file: it
//! names none of the solver). The state `--resume` continues from is saved and
//! restored by `solver/state.rs` (below this file too): [`Solver::save_state_to`],
//! [`Solver::restore_state`]. A pouring run (emitters, sinks, lifespans) holds its
//! live count in [`SimParams::n`] under buffers sized for the peak; each substep
//! starts with `solver/pour.rs`'s removal and emission ([`GpuSolver::pour_begin`]),
//! then submits its passes alone (beside dynamic bodies: the bodies' substep, its
//! sums read back; the bodies' particles are the scene's, never removed, and the
//! body passes find them by their ids, which stay below the capacity).
//!
//! The substep is the list of [`Pass`]es built once from the scene
//! ([`Pass::list`]); [`GpuSolver::run_substeps`] (batched) and
//! [`GpuSolver::profile_substep`] (one submission per pass) both walk it. Every buffer
//! comes from the scene's [`BufferPlan`].

use super::bodies::GpuBodies;
use super::buffers::{BufferPlan, Buffers, ParticleSet};
use super::context::GpuContext;
use super::dispatch::{Collect, Direct, Dispatch, Indirect};
use super::kernels::forces::{ForceSpec, ForcesKernel};
use super::kernels::integrate::IntegrateKernel;
use super::kernels::neighbours::{self, Step};
use super::layout::{SimParams, sim_params, to_vec4};
use super::list::GpuList;
use crate::backend::error::{GpuError, SimError};
use crate::backend::solver::{Snapshot, Solver, SolverOptions};
use crate::world::{Integrator, World};
use bytemuck::cast_slice;
use std::collections::VecDeque;

mod pour;
mod readback;
mod state;

pub use state::saved_state_bytes;

/// Frames the CPU may queue ahead of the device.
const MAX_FRAMES_IN_FLIGHT: usize = 2;

/// One pass of a GPU substep, in the order [`Pass::list`] gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    /// Place the dynamic bodies' particles (on the state, set 0).
    BodiesPlace,
    /// The Verlet list: has a particle moved too far? Then the rebuild's indirect
    /// dispatches get their sizes, else zero (on the device).
    ListCheck,
    /// The list's rebuild, first part (indirect): the list grid's counting sort of set 0
    /// into set 1, copied back into set 0.
    ListSort,
    /// The list's rebuild, second part (indirect): the list itself.
    ListBuild,
    /// Forces on the sorted set (from the list where it runs).
    Forces,
    /// The scene's fields added to the forces (`solver/pour.rs`), and the clock's tick.
    Fields,
    /// Euler and the walls, in place on the sorted set.
    Integrate,
    /// The inverse permutation and the per-body sums, copied to their staging buffer.
    BodiesReduce,
}

impl Pass {
    /// The passes of a substep: the body passes only with dynamic bodies; with force
    /// functions the Verlet list's passes and the forces from the list
    /// ([`neighbours::uses_list`]); without them no neighbour search at all
    /// (nothing reads neighbours); the fields' pass after the forces (where the CPU
    /// adds them). The bodies' reduction comes right after, before the integration, so
    /// that its sums can be read back while the integration runs
    /// ([`Pass::ends_read_back`]).
    pub fn list(bodies: bool, forces: bool, fields: bool) -> Vec<Pass> {
        let mut out = Vec::new();
        if bodies {
            out.push(Pass::BodiesPlace);
        }
        if forces {
            out.extend([
                Pass::ListCheck,
                Pass::ListSort,
                Pass::ListBuild,
                Pass::Forces,
            ]);
        }
        if fields {
            out.push(Pass::Fields);
        }
        if bodies {
            out.push(Pass::BodiesReduce);
        }
        out.push(Pass::Integrate);
        out
    }

    /// The last pass of a substep's first submission when the scene has dynamic
    /// bodies: what follows it (the integration) runs while the CPU reads the sums.
    pub fn ends_read_back(self) -> bool {
        self == Pass::BodiesReduce
    }

    /// The name [`GpuSolver::profile_substep`] reports.
    pub fn name(self) -> &'static str {
        match self {
            Pass::BodiesPlace => "bodies place",
            Pass::ListCheck => "list check",
            Pass::ListSort => "list sorts",
            Pass::ListBuild => "list build",
            Pass::Forces => "forces",
            Pass::Fields => "fields",
            Pass::Integrate => "integrate",
            Pass::BodiesReduce => "bodies reduce+read",
        }
    }
}

/// The GPU backend.
pub struct GpuSolver {
    world: World,
    options: SolverOptions,
    ctx: GpuContext,
    params: SimParams,
    n: u32,
    /// The passes of a substep, built once from the scene.
    passes: Vec<Pass>,
    /// Every buffer of the scene's plan (the fields below are handles into it).
    _buffers: Buffers,
    /// Set 0 holds the state; set 1 the Verlet list's reference (the state at its last
    /// build: a rebuild's sort writes it, then copies it back into set 0).
    sets: [ParticleSet; 2],
    force: wgpu::Buffer,
    forces: Option<ForcesKernel>,
    integrate: IntegrateKernel,
    bg_integrate: wgpu::BindGroup,
    /// The dynamic bodies (`None` without: then nothing of them runs).
    bodies: Option<GpuBodies>,
    /// The Verlet list (`None` where it does not run: a scene without forces).
    list: Option<GpuList>,
    /// The fields' pass (`None` without fields).
    fields: Option<pour::GpuFields>,
    /// A pouring run's count changes (`None` when the count never changes).
    pour: Option<pour::GpuPour>,
    /// The next substep's removal and emission have run ([`Self::pour_begin`]).
    pour_begun: bool,
    /// The snapshots' read-back.
    readback: readback::Readback,
    /// The saved state's read-back and upload, and the substeps done.
    state: state::StateIo,
    in_flight: VecDeque<wgpu::SubmissionIndex>,
    /// With dynamic bodies: submit a substep in two parts and read the bodies' sums
    /// back after the first while the device integrates ([`Self::set_overlap`]).
    overlap: bool,
}

/// The list as read back ([`GpuSolver::read_list`]): `(slots, list, counts)`.
pub type ListContents = (u32, Vec<u32>, Vec<u32>);

/// What the Verlet list has done so far ([`GpuSolver::list_stats`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ListStats {
    /// Slots per particle.
    pub slots: u32,
    /// Rebuilds so far (the first substep's included).
    pub rebuilds: u32,
    /// Particles with more candidates than slots at the last build.
    pub overflowed: u32,
}

impl GpuSolver {
    /// Uploads `world` to the device of `ctx`: checks its [`BufferPlan`] against the
    /// device's limits, allocates it, uploads the state and builds the passes.
    pub fn new(ctx: GpuContext, world: World, options: SolverOptions) -> Result<Self, GpuError> {
        let slots = if neighbours::uses_list(&world) {
            let l = &ctx.limits;
            let binding = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
            neighbours::list_slots(&world, binding)
        } else {
            0
        };
        GpuSolver::with_list_slots(ctx, world, options, slots)
    }

    /// [`Self::new`] with `slots` slots per particle in the Verlet list (where it runs;
    /// fewer than a scene needs makes the overflowing particles walk their cells).
    pub fn with_list_slots(
        ctx: GpuContext,
        world: World,
        options: SolverOptions,
        list_slots: u32,
    ) -> Result<Self, GpuError> {
        let plan = BufferPlan::of_with_slots(&world, list_slots);
        plan.check_limits(&ctx.limits)?;
        let n = world.particle_count();
        let capacity = super::layout::capacity(&world);
        let params = sim_params(&world);
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffers = plan.allocate(&ctx);
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Device(format!(
                "allocating the scene's buffers: {err}"
            )));
        }
        let b = |name: &str| buffers.get(name);
        buffers.write(&ctx, "sim params", bytemuck::bytes_of(&params))?;
        let groups = super::kernels::fields::held_groups(&world.fields).len() as u32;
        let sets = [
            ParticleSet::of(&buffers, "set 0", groups)?,
            ParticleSet::of(&buffers, "set 1", groups)?,
        ];
        let c = |a: &[f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32];
        let pos: Vec<[f32; 3]> = world.positions.iter().map(c).collect();
        let vel: Vec<[f32; 3]> = world.velocities.iter().map(c).collect();
        let ids: Vec<u32> = (0..n as u32).collect();
        sets[0].write(&ctx, &to_vec4(&pos), &to_vec4(&vel), &world.entity_of, &ids);
        buffers.write(&ctx, "rules", cast_slice(&world.rules.rules))?;
        buffers.write(&ctx, "tables", cast_slice(&world.rules.tables.values))?;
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
        buffers.write(&ctx, "inverse masses", cast_slice(&inv_mass))?;
        let staging = [
            b("snapshot staging 0")?.clone(),
            b("snapshot staging 1")?.clone(),
        ];
        let state_staging = b("state staging")?.clone();
        let (params_buf, force) = (b("sim params")?, b("force")?);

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
        let inv_mass_buf = b("inverse masses")?;
        let bg_integrate = integrate.bind(
            &ctx,
            params_buf,
            &sets[0].pos,
            &sets[0].vel,
            &sets[0].ent,
            force,
            inv_mass_buf,
        )?;
        let bodies = if world.has_dynamic_bodies() {
            Some(GpuBodies::new(&ctx, &world, &buffers, &sets[0])?)
        } else {
            None
        };
        let fields = pour::GpuFields::new(&ctx, &world, &buffers, &sets[0], forces.is_some())?;
        let pour = pour::GpuPour::new(&ctx, &world, &buffers, &sets, capacity)?;
        let passes = Pass::list(bodies.is_some(), forces.is_some(), fields.is_some());
        let list = match &forces {
            Some(k) => Some(GpuList::new(&ctx, &world, &buffers, &sets, k, list_slots)?),
            _ => None,
        };
        let force = force.clone();
        ctx.check()?;
        let solver = GpuSolver {
            world,
            options,
            params,
            n: n as u32,
            passes,
            sets,
            force,
            forces,
            integrate,
            bg_integrate,
            bodies,
            list,
            fields,
            pour,
            pour_begun: false,
            readback: readback::Readback::new(staging),
            state: state::StateIo::new(state_staging),
            in_flight: VecDeque::new(),
            // A software device runs on the CPU's own cores: nothing to overlap
            // (measured no faster on lavapipe, one more submission a substep).
            overlap: ctx.info.device_type != wgpu::DeviceType::Cpu,
            _buffers: buffers,
            ctx,
        };
        solver.plan_list_dispatches()?;
        solver.ctx.check()?;
        Ok(solver)
    }

    /// The device context.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The uploaded simulation parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The passes of a substep, in order.
    pub fn passes(&self) -> &[Pass] {
        &self.passes
    }

    /// Substeps run since the scene's start (a restored state's count included).
    pub fn substeps_done(&self) -> u64 {
        self.state.substeps
    }

    /// What a pouring run has read back and uploaded so far (`None` when the count
    /// never changes).
    pub fn pour_stats(&self) -> Option<pour::PourStats> {
        self.pour.as_ref().map(|p| p.stats)
    }

    /// Live particles on the device.
    pub fn live_count(&self) -> u32 {
        self.n
    }

    /// Sets the live count to `n` (the parameters every kernel bounds its threads by,
    /// the list's stride and its rebuild's dispatch sizes) and makes the next substep
    /// rebuild the Verlet list.
    fn set_live_count(&mut self, n: u32) -> Result<(), GpuError> {
        self.n = n;
        self.params.n = n;
        self._buffers
            .write(&self.ctx, "sim params", bytemuck::bytes_of(&self.params))?;
        if self.list.is_some() {
            // `list params` (a `SimParams`) and `list settings` (a `ListParams`) both
            // begin with the count.
            self._buffers
                .write(&self.ctx, "list params", bytemuck::bytes_of(&n))?;
            self._buffers
                .write(&self.ctx, "list settings", bytemuck::bytes_of(&n))?;
            self.force_rebuild();
            self.plan_list_dispatches()?;
        }
        Ok(())
    }

    /// One substep of a pouring run: removal and emission ([`pour::GpuPour::begin`]:
    /// a read-back only where something can happen), then the substep's passes in
    /// their own submission.
    fn pour_substep(&mut self) -> Result<(), SimError> {
        self.pour_begin()?;
        self.pour_begun = false;
        if self.bodies.is_some() {
            // The bodies' substep waits for its sums: nothing else stays in flight.
            while let Some(old) = self.in_flight.pop_front() {
                self.ctx.wait_for(old)?;
            }
            self.body_substep()?;
            self.state.substeps += 1;
            if let Some(p) = self.pour.as_mut() {
                p.end();
            }
            return Ok(());
        }
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pouring substep"),
            });
        self.encode_substep(&mut enc);
        self.submit_queued(enc)?;
        self.state.substeps += 1;
        if let Some(p) = self.pour.as_mut() {
            p.end();
        }
        Ok(())
    }

    /// The next substep's removal and emission alone (nothing without emitters, sinks
    /// or lifespans; once: the substep then runs its passes only): for tests, which
    /// read the state between them.
    pub fn pour_begin(&mut self) -> Result<(), SimError> {
        let Some(p) = self.pour.as_mut().filter(|_| !self.pour_begun) else {
            return Ok(());
        };
        self.pour_begun = true;
        let moving = self.bodies.as_ref().map(|b| b.rigid.bodies());
        if let Some(n) = p.begin(&self.ctx, &self.world, moving, self.n, self.world.dt)? {
            self.set_live_count(n)?;
        }
        Ok(())
    }

    /// Records `pass` of a substep (on the state, set 0) into the compute pass `cp`.
    fn record(&self, pass: Pass, cp: &mut wgpu::ComputePass<'_>) {
        let (ctx, n) = (&self.ctx, self.n);
        match pass {
            Pass::BodiesPlace => {
                if let Some(b) = &self.bodies {
                    b.kernel.place.record(ctx, cp, &b.bg, n);
                }
            }
            Pass::ListCheck | Pass::ListSort | Pass::ListBuild => {
                if let Some(l) = &self.list {
                    self.record_list(l, pass, cp);
                }
            }
            Pass::Forces => {
                if let (Some(k), Some(l)) = (&self.forces, &self.list) {
                    k.listed.record(ctx, cp, &l.bg_forces, n);
                }
            }
            Pass::Fields => {
                if let Some(f) = &self.fields {
                    f.record(ctx, cp, n);
                }
            }
            Pass::Integrate => self.integrate.main.record(ctx, cp, &self.bg_integrate, n),
            Pass::BodiesReduce => {
                if let Some(b) = &self.bodies {
                    b.kernel.record_reduce(ctx, cp, &b.bg, n, b.count());
                }
            }
        }
    }

    /// Records the list's `pass` ([`Pass::ListCheck`], [`Pass::ListSort`],
    /// [`Pass::ListBuild`]); the rebuild's dispatches read their sizes from the
    /// indirect arguments `decide` wrote.
    fn record_list(&self, l: &GpuList, pass: Pass, cp: &mut wgpu::ComputePass<'_>) {
        let ctx = &self.ctx;
        match pass {
            Pass::ListCheck => {
                l.kernel
                    .record(ctx, cp, &l.bg, Step::Check, self.n, &mut Direct);
                l.kernel.record_decide(cp, &l.bg_decide);
            }
            Pass::ListSort => {
                let mut d = Indirect {
                    args: &l.args,
                    next: 0,
                };
                self.record_list_sort(l, cp, &mut d);
            }
            Pass::ListBuild => {
                let mut d = Indirect {
                    args: &l.args,
                    next: 12 * (l.dispatches - 1),
                };
                l.kernel.record(ctx, cp, &l.bg, Step::Build, self.n, &mut d);
            }
            _ => {}
        }
    }

    /// The rebuild's sort through `d`: the list grid's counting sort of set 0 (clear,
    /// hash, scan, scatter into set 1), each bucket put in id order (so that runs
    /// repeat bit for bit), copied back into set 0.
    fn record_list_sort(&self, l: &GpuList, cp: &mut wgpu::ComputePass<'_>, d: &mut impl Dispatch) {
        let (ctx, n) = (&self.ctx, self.n);
        let k = &l.kernel;
        k.record(
            ctx,
            cp,
            &l.bg_clear_list,
            Step::Clear,
            l.list_buckets + 1,
            d,
        );
        l.hash.main.record_with(ctx, cp, &l.bg_hash, n, d);
        l.scan.record_with(ctx, cp, &l.scan_plan, d);
        l.scatter.main.record_with(ctx, cp, &l.bg_scatter, n, d);
        k.record(ctx, cp, &l.bg, Step::Settle, l.list_buckets, d);
        k.record(ctx, cp, &l.bg, Step::CopyBack, n, d);
    }

    /// Fills the list's `list args full` with the rebuild's dispatch sizes, listed by
    /// recording it once (never submitted) through [`Collect`].
    fn plan_list_dispatches(&self) -> Result<(), GpuError> {
        let Some(l) = &self.list else {
            return Ok(());
        };
        let mut c = Collect::default();
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut cp = enc.begin_compute_pass(&Default::default());
            self.record_list_sort(l, &mut cp, &mut c);
            l.kernel
                .record(&self.ctx, &mut cp, &l.bg, Step::Build, self.n, &mut c);
        }
        drop(enc);
        if c.0.len() as u64 != 3 * l.dispatches {
            return Err(GpuError::Validation(format!(
                "the list's rebuild records {} dispatches, its plan {}",
                c.0.len() / 3,
                l.dispatches
            )));
        }
        self._buffers
            .write(&self.ctx, "list args full", bytemuck::cast_slice(&c.0))
    }

    /// Sets the fields' clock to `steps` substeps run (their time is `steps · dt`;
    /// nothing without fields): a resumed run's.
    pub fn set_field_clock(&self, steps: u32) {
        if let Some(f) = &self.fields {
            f.set_clock(&self.ctx, steps);
        }
    }

    /// The substeps the fields' clock counts (blocking; `None` without fields).
    pub fn field_clock(&self) -> Result<Option<u32>, GpuError> {
        self.fields.as_ref().map(|f| f.clock(&self.ctx)).transpose()
    }

    /// Makes the next substep rebuild the Verlet list (nothing without one).
    pub fn force_rebuild(&self) {
        if let Some(l) = &self.list {
            self.ctx
                .queue
                .write_buffer(&l.flags, 0, bytemuck::bytes_of(&1u32));
        }
    }

    /// The list's counters (blocking; `None` where no list runs).
    pub fn list_stats(&self) -> Result<Option<ListStats>, GpuError> {
        let Some(l) = &self.list else {
            return Ok(None);
        };
        let f = self.ctx.read_u32(&l.flags, 3)?;
        Ok(Some(ListStats {
            slots: l.slots,
            rebuilds: f[1],
            overflowed: f[2],
        }))
    }

    /// The list as built (blocking; for tests): `(slots, list, counts)`, slot `s` of
    /// row `i` (the state's order) at `list[s * n + i]`, `counts[i]` candidates in all
    /// (more than `slots` when it overflowed). `None` where no list runs.
    pub fn read_list(&self) -> Result<Option<ListContents>, GpuError> {
        let Some(l) = &self.list else {
            return Ok(None);
        };
        let n = self.n as usize;
        let list = self.ctx.read_u32(&l.list, n * l.slots as usize)?;
        let count = self.ctx.read_u32(&l.count, n)?;
        Ok(Some((l.slots, list, count)))
    }

    /// Records what `pass` needs on the encoder after its compute pass.
    fn encode_after(&self, pass: Pass, enc: &mut wgpu::CommandEncoder) {
        if let (Pass::BodiesReduce, Some(b)) = (pass, &self.bodies) {
            b.record_copy(enc);
        }
    }

    /// Records one substep into `enc`: the pass list in one compute pass, with what
    /// the passes need after it.
    fn encode_substep(&self, enc: &mut wgpu::CommandEncoder) {
        self.encode_passes(enc, &self.passes);
    }

    /// Records `passes` (a run of the substep's pass list) into `enc`, in one compute
    /// pass.
    fn encode_passes(&self, enc: &mut wgpu::CommandEncoder, passes: &[Pass]) {
        if self.n == 0 {
            return;
        }
        {
            let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("substep"),
                timestamp_writes: None,
            });
            for &p in passes {
                self.record(p, &mut cp);
            }
        }
        for &p in passes {
            self.encode_after(p, enc);
        }
    }

    /// Before a substep's submission: the bodies' transforms (with dynamic bodies).
    fn begin_substep(&self) {
        if let Some(b) = &self.bodies {
            b.write_transforms(&self.ctx);
        }
    }

    /// After a substep's last submission (and, with bodies, the read-back of their
    /// sums): the CPU rigid step runs. True when it ran.
    fn end_substep(&mut self, sums: &[crate::backend::rigid_pass::ForceTorque]) -> bool {
        match self.bodies.as_mut() {
            Some(b) => {
                b.rigid_step(sums, &self.world);
                true
            }
            None => false,
        }
    }

    /// One substep with dynamic bodies: the transforms up, the passes in one
    /// submission, or with [`Self::set_overlap`] in two (up to the bodies' reduction
    /// and its copy, then the rest: the integration), the per-body sums back as soon as
    /// the submission holding their copy is done (blocking; with the overlap, while the
    /// device integrates), the CPU rigid step.
    fn body_substep(&mut self) -> Result<(), GpuError> {
        self.begin_substep();
        let split = self
            .passes
            .iter()
            .position(|p| self.overlap && p.ends_read_back())
            .map_or(self.passes.len(), |k| k + 1);
        let (first, rest) = self.passes.split_at(split);
        let submit = |passes: &[Pass], label: &str| {
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            self.encode_passes(&mut enc, passes);
            self.ctx.queue.submit([enc.finish()])
        };
        let reduced = submit(first, "body substep");
        if !rest.is_empty() {
            submit(rest, "body substep, after the read-back");
        }
        let sums = match &self.bodies {
            Some(b) => b.read_sums(&self.ctx, Some(reduced))?,
            None => Vec::new(),
        };
        self.end_substep(&sums);
        Ok(())
    }

    /// Whether a substep with dynamic bodies overlaps the read-back of the bodies'
    /// sums and the CPU rigid step with the device's integration (two submissions a
    /// substep). On by default on hardware devices, off on software ones (lavapipe:
    /// the device's threads are the CPU's cores). The results are the same either way.
    pub fn set_overlap(&mut self, on: bool) {
        self.overlap = on;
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

    /// Runs one substep pass by pass (the same [`Pass`] list), each pass in its own
    /// submission waited on, and returns each pass's wall time (for profiling; slower
    /// than [`Self::run_substeps`]). With dynamic bodies the reduction's time includes
    /// the read-back of the sums, and the CPU rigid step is timed last. A pouring
    /// run's removal and emission ([`Self::pour_begin`]) are not part of it.
    pub fn profile_substep(
        &mut self,
    ) -> Result<Vec<(&'static str, std::time::Duration)>, GpuError> {
        let mut out = Vec::new();
        if self.n == 0 {
            return Ok(out);
        }
        self.ctx.wait()?;
        self.state.substeps += 1;
        self.begin_substep();
        let mut sums = Vec::new();
        for &p in &self.passes {
            let t = std::time::Instant::now();
            let mut enc = self.ctx.device.create_command_encoder(&Default::default());
            {
                let mut cp = enc.begin_compute_pass(&Default::default());
                self.record(p, &mut cp);
            }
            self.encode_after(p, &mut enc);
            self.ctx.queue.submit([enc.finish()]);
            match (p, &self.bodies) {
                (Pass::BodiesReduce, Some(b)) => sums = b.read_sums(&self.ctx, None)?,
                _ => self.ctx.wait()?,
            }
            out.push((p.name(), t.elapsed()));
        }
        let t = std::time::Instant::now();
        if self.end_substep(&sums) {
            out.push(("rigid pass (cpu)", t.elapsed()));
        }
        Ok(out)
    }

    /// Records and submits `count` substeps in one submission (a pouring run: one
    /// submission a substep, with [`Self::pour_begin`] first).
    pub fn run_substeps(&mut self, count: u32) -> Result<(), SimError> {
        if self.pour.is_some() {
            for _ in 0..count {
                self.pour_substep()?;
            }
            let _ = self.ctx.device.poll(wgpu::PollType::Poll);
            return Ok(self.ctx.check()?);
        }
        self.state.substeps += u64::from(count);
        if self.bodies.is_some() {
            while let Some(old) = self.in_flight.pop_front() {
                self.ctx.wait_for(old)?;
            }
            for _ in 0..count {
                self.body_substep()?;
            }
            return Ok(self.ctx.check()?);
        }
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("substeps"),
            });
        for _ in 0..count {
            self.encode_substep(&mut enc);
        }
        self.submit_queued(enc)?;
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        Ok(self.ctx.check()?)
    }

    /// Submits `enc`, keeping at most [`MAX_FRAMES_IN_FLIGHT`] submissions queued
    /// (waiting for the oldest beyond).
    fn submit_queued(&mut self, enc: wgpu::CommandEncoder) -> Result<(), GpuError> {
        let idx = self.ctx.queue.submit([enc.finish()]);
        self.in_flight.push_back(idx);
        while self.in_flight.len() > MAX_FRAMES_IN_FLIGHT {
            if let Some(old) = self.in_flight.pop_front() {
                self.ctx.wait_for(old)?;
            }
        }
        Ok(())
    }

    /// Reads the forces of the last substep, by particle id (blocking; for tests).
    pub fn forces_by_id(&self) -> Result<Vec<[f64; 3]>, GpuError> {
        let n = self.n as usize;
        let f = self.ctx.read_back(&self.force, n as u64 * 16)?;
        let ids = self.ctx.read_u32(&self.sets[0].id, n)?;
        let f: &[[f32; 4]] = cast_slice(&f[..n * 16]);
        let len = ids.iter().max().map_or(0, |&m| m as usize + 1).max(n);
        let mut out = vec![[0.0; 3]; len];
        for (k, &id) in ids.iter().enumerate() {
            out[id as usize] = [f[k][0] as f64, f[k][1] as f64, f[k][2] as f64];
        }
        Ok(out)
    }

    /// The ids in the current order and the bucket starts of the last sort (blocking;
    /// for tests): the list grid's at the Verlet list's last build (`list buckets + 1`
    /// entries: the state is in that order); none without the list (a scene without
    /// forces never sorts).
    pub fn sorted_ids_and_starts(&self) -> Result<(Vec<u32>, Vec<u32>), GpuError> {
        let n = self.n as usize;
        let ids = self.ctx.read_u32(&self.sets[0].id, n)?;
        let starts = match &self.list {
            Some(l) => self.ctx.read_u32(&l.starts, l.list_buckets as usize + 1)?,
            None => Vec::new(),
        };
        Ok((ids, starts))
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
        self.run_substeps(1)
    }

    fn step_frame(&mut self, _frame: u32) -> Result<(), SimError> {
        let s = self.world.substeps;
        self.run_substeps(s)
    }

    fn release_initial_state(&mut self) {
        self.world.release_initial_state();
    }

    fn request_snapshot(&mut self, frame: u32) -> Result<(), SimError> {
        let bodies = readback::body_snapshot(&self.world, self.bodies.as_ref());
        let set = &self.sets[0];
        let live = self.pour.is_some();
        Ok(self
            .readback
            .request(&self.ctx, set, self.n, live, frame, bodies)?)
    }

    /// A pouring run's snapshot holds the live particles by ascending id, each with
    /// its entity (from the ids given: the scene's or a birth's).
    fn take_snapshot(&mut self, wait: bool) -> Result<Option<Snapshot>, SimError> {
        let mut s = self.readback.take_one(&self.ctx, wait)?;
        if let (Some(s), Some(p)) = (s.as_mut(), &self.pour)
            && let Some(l) = s.live.as_mut()
        {
            l.entities = l
                .ids
                .iter()
                .map(|&i| p.state.entity_of(&self.world, i))
                .collect();
        }
        Ok(s)
    }

    /// `solver/state.rs`: set 0, the list's counters, the bodies, the substeps done; the
    /// next substep rebuilds the list.
    fn save_state_to(&mut self, sink: &mut dyn FnMut(&[u8])) -> Result<bool, SimError> {
        let carried = state::Carried {
            set: &self.sets[0],
            n: self.n,
            flags: self.list.as_ref().map(|l| &l.flags),
            rigid: self.bodies.as_ref().map(|b| &b.rigid),
            pour: self.pour.as_ref().map(|p| &*p.state),
        };
        self.state.save(&self.ctx, &carried, sink)?;
        Ok(true)
    }

    /// Refused, naming both, for a state of another backend or device.
    fn restore_state(&mut self, blob: &[u8]) -> Result<(), SimError> {
        let rigid = self.bodies.as_ref().map(|b| &b.rigid);
        let list = self.list.is_some();
        let pour = self.pour.as_ref().map(|p| &*p.state);
        let n = self.pour.as_ref().map_or(self.n, |p| p.capacity());
        let mut parsed = state::parse(&self.ctx, &self.world, blob, n, list, rigid, pour)?;
        let (n, poured, ids) = (parsed.n, parsed.pour.take(), parsed.ids());
        let into = state::CarriedMut {
            set: &self.sets[0],
            flags: self.list.as_ref().map(|l| &l.flags),
            rigid: self.bodies.as_mut().map(|b| &mut b.rigid),
        };
        self.state.restore(&self.ctx, into, parsed)?;
        // No force held (the first substep, a frame's first, refreshes every one).
        if let Some(h) = &self.sets[0].held {
            self.ctx.submit_encoder(|enc| enc.clear_buffer(h, 0, None));
        }
        if let (Some(p), Some(state)) = (self.pour.as_mut(), poured) {
            p.state = state;
            p.restored(&self.world, &ids);
            self.set_live_count(n)?;
        }
        // The fields' device clock counts the substeps run: the time they act at.
        self.set_field_clock(u32::try_from(self.state.substeps).unwrap_or(u32::MAX));
        Ok(())
    }
}
