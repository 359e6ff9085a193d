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
//! [`crate::model::emit::Emitters::emit`] with its room test, ids from the same
//! counter, birth times kept on the CPU). A substep where nothing can happen reads
//! nothing back: no sink, no lifespan that can end by then (the queue says), no birth
//! due. Otherwise the device marks the candidates
//! ([`crate::backend::gpu::kernels::candidates`]: near a sink, dying now, or in the
//! room box of an emitter that may give birth) and gathers them; only their count and
//! records come back (32 bytes each; the count's read-back takes as many records as
//! the last substep had, a second one the rest). The CPU decides on them exactly as on
//! every particle (the others can neither be removed nor bear on a room test), uploads
//! the dropped indices, and the device compacts the state
//! ([`crate::backend::gpu::kernels::compact`], into set 1, copied back: survivors in
//! their order); births are written after the survivors. The solver then sets the
//! live count in the parameters and rebuilds the Verlet list.

use crate::backend::cpu::pour_state::PourState;
use crate::backend::error::{GpuError, SimError};
use crate::backend::gpu::buffers::{Buffers, ParticleSet};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernels::candidates::{
    self, BoundCandidates, CandidatesBuffers, CandidatesKernel,
};
use crate::backend::gpu::kernels::compact::{self, BoundCompaction, CompactBuffers, CompactKernel};
use crate::backend::gpu::kernels::fields::{self, FieldsBuffers, FieldsKernel};
use crate::backend::gpu::kernels::prefix_sum::Scan;
use crate::backend::gpu::layout::{PourCandidate, PourParams, PourRegion};
use crate::backend::gpu::plan::POUR_BYTES_PER_PARTICLE;
use crate::bodies::body::RigidBody;
use crate::world::World;
use bytemuck::cast_slice;

/// Bytes of one candidate's record ([`PourCandidate`]).
const RECORD_BYTES: u64 = std::mem::size_of::<PourCandidate>() as u64;
/// Where the records start in `pour staging` (after the count).
const RECORDS_AT: u64 = 16;

/// The count's changes of a pouring run on the device.
pub struct GpuPour {
    /// The CPU backend's pouring state: emitters, removal rules, live counts, births.
    pub state: Box<PourState>,
    /// Particles the buffers hold ([`crate::backend::gpu::layout::capacity`]).
    capacity: u32,
    /// The bodies as the scene places them, for the emitters on them where no body
    /// moves ([`Self::begin`] takes the moving ones).
    bodies: Vec<RigidBody>,
    /// The state (set 0) and the set the compaction writes (set 1).
    sets: [ParticleSet; 2],
    /// The sinks' regions (for the candidates' pass at a substep where removal asks).
    sink_regions: Vec<PourRegion>,
    candidates: CandidatesKernel,
    bound_candidates: BoundCandidates,
    compact: CompactKernel,
    bound_compact: BoundCompaction,
    /// The scan of `pour scan` both passes share.
    scan: Scan,
    params: wgpu::Buffer,
    list: wgpu::Buffer,
    regions: wgpu::Buffer,
    records: wgpu::Buffer,
    count: wgpu::Buffer,
    staging: wgpu::Buffer,
    /// Records the next count's read-back takes along (the last substep's count).
    guess: u32,
    /// What the run has read back and uploaded.
    pub stats: PourStats,
}

/// What [`GpuPour::begin`] has moved between the device and the CPU so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PourStats {
    /// Substeps that read candidates back.
    pub read_backs: u64,
    /// Round trips (maps of `pour staging`): one or two per read-back.
    pub maps: u64,
    /// Candidates read back.
    pub candidates: u64,
    /// Bytes read back (the counts and the records copied to `pour staging`).
    pub bytes_read: u64,
    /// Substeps whose count changed.
    pub changes: u64,
    /// Bytes uploaded (the lists, parameters and regions of both passes, the births).
    pub bytes_written: u64,
}

impl GpuPour {
    /// The pouring state of `world` (`None` when its count never changes), on the
    /// state `sets[0]` (`sets[1]` takes the compaction) and the pouring buffers of
    /// `buffers`; `capacity` particles fit the buffers.
    pub fn new(
        ctx: &GpuContext,
        world: &World,
        buffers: &Buffers,
        sets: &[ParticleSet; 2],
        capacity: usize,
    ) -> Result<Option<GpuPour>, GpuError> {
        let Some(state) = PourState::of(world).filter(|p| p.changes_count) else {
            return Ok(None);
        };
        let capacity = u32::try_from(capacity).unwrap_or(u32::MAX);
        let b = |name: &str| buffers.get(name);
        let has_sink: Vec<u32> = (0..world.entities.len() as u32)
            .map(|e| u32::from(state.removal.has_sinks(e)))
            .collect();
        buffers.write(ctx, "pour has sink", cast_slice(&has_sink))?;
        let sink_regions = world
            .scene
            .sinks
            .iter()
            .filter(|s| !s.fluids.is_empty())
            .map(candidates::sink_region)
            .collect();
        let (params, flags, scan_buf) = (b("sim params")?, b("pour flags")?, b("pour scan")?);
        let scan = Scan::new(ctx, scan_buf, capacity, buffers, compact::SCAN_PREFIX)?;
        let cand = CandidatesKernel::new(ctx)?;
        let bound_candidates = cand.bind(
            ctx,
            &CandidatesBuffers {
                params,
                pour: b("pour params")?,
                set: &sets[0],
                dying: b("pour list")?,
                regions: b("pour regions")?,
                has_sink: b("pour has sink")?,
                flags,
                scan: scan_buf,
                records: b("pour records")?,
                count: b("pour count")?,
            },
            capacity,
        )?;
        let comp = CompactKernel::with_held(ctx, sets[0].held_groups)?;
        let bound_compact = comp.bind(
            ctx,
            &CompactBuffers {
                params,
                pour: b("pour params")?,
                drops: b("pour list")?,
                flags,
                scan: scan_buf,
                src: &sets[0],
                dst: &sets[1],
            },
            capacity,
        )?;
        Ok(Some(GpuPour {
            state,
            capacity,
            bodies: world.bodies.iter().map(|b| b.body.clone()).collect(),
            sets: sets.clone(),
            sink_regions,
            candidates: cand,
            bound_candidates,
            compact: comp,
            bound_compact,
            scan,
            params: b("pour params")?.clone(),
            list: b("pour list")?.clone(),
            regions: b("pour regions")?.clone(),
            records: b("pour records")?.clone(),
            count: b("pour count")?.clone(),
            staging: b("pour staging")?.clone(),
            guess: 0,
            stats: PourStats::default(),
        }))
    }

    /// The start of the substep at time `steps · dt` (`dt` seconds), on the `n` live
    /// particles of the state, the dynamic bodies where `moving` has them (`None`:
    /// the scene's, static): removal, then emission, as the CPU backend does them.
    /// The new live count when it changed (the state compacted and the births
    /// written, queued before the next submission; the caller sets the parameters and
    /// rebuilds the list), else `None`.
    pub fn begin(
        &mut self,
        ctx: &GpuContext,
        world: &World,
        moving: Option<&[RigidBody]>,
        n: u32,
        dt: f64,
    ) -> Result<Option<u32>, SimError> {
        let t = self.state.steps as f64 * dt;
        let t_end = t + dt;
        if self.state.emitters.tracks() {
            self.state.track(t_end, moving.unwrap_or(&self.bodies));
        }
        let asks = self.state.removal_begins(t);
        // The emitters whose room test may read positions: those that may give birth
        // (below their fluid's limit, or at a substep whose removal may make room).
        let p = &self.state;
        let room: Vec<PourRegion> = p
            .emitters
            .list
            .iter()
            .filter(|e| {
                let f = e.entity as usize;
                let full = p.max[f].is_some_and(|m| p.live[f] >= m);
                (asks || !full) && e.may_emit(t_end, p.emitters.dt)
            })
            .map(|e| {
                let (lo, hi) = e.room();
                candidates::box_region(lo, hi, false)
            })
            .collect();
        // A substep where no sink acts, no lifespan ends and no birth is due reads
        // nothing back.
        if !asks && room.is_empty() {
            return Ok(None);
        }
        let mut regions = if asks {
            self.sink_regions.clone()
        } else {
            Vec::new()
        };
        regions.extend(room);
        let dying = std::mem::take(&mut self.state.dying);
        // A list longer than the buffer holds (deaths named in vain: a sink took them
        // first) makes every particle a candidate; the CPU's own list then decides.
        let list = if dying.len() > self.capacity as usize {
            regions.push(candidates::box_region(
                [f64::NEG_INFINITY; 3],
                [f64::INFINITY; 3],
                false,
            ));
            &[][..]
        } else {
            &dying[..]
        };
        let found = self.read_candidates(ctx, n, list, &regions);
        self.state.dying = dying;
        let found = found?;
        let p = &mut self.state;
        // Removal, on the candidates (no other particle can be removed).
        let mut drops = Vec::new();
        let mut xyz = Vec::with_capacity(found.len());
        for c in &found {
            let x = [0, 1, 2].map(|k| c.pos[k] as f64);
            if asks && p.removes_now(c.id, c.ent, x) {
                p.live[c.ent as usize] = p.live[c.ent as usize].saturating_sub(1);
                drops.push(c.index);
            } else {
                xyz.push([c.pos[0], c.pos[1], c.pos[2]]);
            }
        }
        // Emission, against the surviving candidates (no other particle is in an
        // emitter's room box).
        let mut born = Vec::new();
        if !p.emitters.is_empty() {
            let budget = (u32::MAX as u64).saturating_sub(p.ids_given());
            p.emitters
                .emit(t_end, &xyz, &mut p.live, &p.max, budget, &mut born);
            if p.ids_given() + born.len() as u64 >= u32::MAX as u64 {
                return Err(SimError::Unsupported(format!(
                    "the emitters have given {} particle ids, the most a u32 id can number",
                    p.ids_given()
                )));
            }
        }
        let kept = n as usize - drops.len();
        let total = kept + born.len();
        if total > self.capacity as usize {
            return Err(SimError::Unsupported(format!(
                "the GPU's buffers hold {} particles (the peak `softsub check` gives over the scene's {} frames, from its emitters and MaxParticles); this substep would have {total}: run fewer frames, set MaxParticles, or use --backend cpu",
                self.capacity, world.scene.frames
            )));
        }
        if drops.is_empty() && born.is_empty() {
            return Ok(None);
        }
        if !drops.is_empty() {
            self.compact(ctx, n, &drops);
        }
        // The births, after the survivors (written before the next submission, after
        // the compaction's).
        if !born.is_empty() {
            let p = &mut self.state;
            let f4 = |a: &[f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32, 0.0];
            let pos: Vec<[f32; 4]> = born.iter().map(|b| f4(&b.position)).collect();
            let vel: Vec<[f32; 4]> = born.iter().map(|b| f4(&b.velocity)).collect();
            let ent: Vec<u32> = born.iter().map(|b| b.entity).collect();
            let id: Vec<u32> = born
                .iter()
                .map(|b| p.record_birth(b.entity, t_end))
                .collect();
            let at = kept as u64;
            let q = &ctx.queue;
            q.write_buffer(&self.sets[0].pos, 16 * at, cast_slice(&pos));
            q.write_buffer(&self.sets[0].vel, 16 * at, cast_slice(&vel));
            q.write_buffer(&self.sets[0].ent, 4 * at, cast_slice(&ent));
            q.write_buffer(&self.sets[0].id, 4 * at, cast_slice(&id));
            // No force held yet (`w` 0): a birth gets it afresh until the next refresh.
            let held = self.sets[0].held_bytes();
            if let Some(h) = &self.sets[0].held {
                q.write_buffer(h, held * at, &vec![0; (held * born.len() as u64) as usize]);
            }
            self.stats.bytes_written += (POUR_BYTES_PER_PARTICLE + held) * born.len() as u64;
        }
        self.stats.changes += 1;
        Ok(Some(total as u32))
    }

    /// Writes the passes' parameters: `list` entries in the list, `regions` regions.
    fn write_params(&mut self, ctx: &GpuContext, list: &[u32], regions: &[PourRegion]) {
        let params = PourParams {
            len: self.capacity,
            list: list.len() as u32,
            regions: regions.len() as u32,
            _pad0: 0,
        };
        let q = &ctx.queue;
        q.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        if !list.is_empty() {
            q.write_buffer(&self.list, 0, cast_slice(list));
        }
        if !regions.is_empty() {
            q.write_buffer(&self.regions, 0, cast_slice(regions));
        }
        self.stats.bytes_written += (std::mem::size_of::<PourParams>()
            + 4 * list.len()
            + std::mem::size_of_val(regions)) as u64;
    }

    /// The candidates among the `n` live particles (their indices ascending): ids in
    /// `dying` (ascending), positions in `regions`; read back through `pour staging`
    /// (blocking).
    fn read_candidates(
        &mut self,
        ctx: &GpuContext,
        n: u32,
        dying: &[u32],
        regions: &[PourRegion],
    ) -> Result<Vec<PourCandidate>, GpuError> {
        if n == 0 {
            return Ok(Vec::new());
        }
        self.write_params(ctx, dying, regions);
        let guess = self.guess.min(n) as u64;
        let (records, count, staging) = (&self.records, &self.count, &self.staging);
        ctx.submit_pass_then(
            "pour candidates",
            |cp| {
                self.candidates
                    .record(ctx, cp, &self.bound_candidates, &self.scan, n)
            },
            |enc| {
                enc.copy_buffer_to_buffer(count, 0, staging, 0, 4);
                if guess > 0 {
                    let bytes = RECORD_BYTES * guess;
                    enc.copy_buffer_to_buffer(records, 0, staging, RECORDS_AT, bytes);
                }
            },
        );
        let (count, mut out) = ctx.map_blocking(
            &self.staging,
            "reading a pouring substep's candidates back",
            |b| {
                let count = bytemuck::pod_read_unaligned::<u32>(&b[..4]);
                let take = (count as u64).min(guess) as usize;
                let at = RECORDS_AT as usize;
                let recs: Vec<PourCandidate> =
                    bytemuck::pod_collect_to_vec(&b[at..at + take * RECORD_BYTES as usize]);
                (count, recs)
            },
        )?;
        self.stats.read_backs += 1;
        self.stats.maps += 1;
        self.stats.bytes_read += 4 + RECORD_BYTES * guess;
        if count > n {
            return Err(GpuError::Validation(format!(
                "the candidates' pass counted {count} of {n} particles"
            )));
        }
        if count as u64 > guess {
            let rest = count as u64 - guess;
            ctx.submit_encoder(|enc| {
                enc.copy_buffer_to_buffer(
                    &self.records,
                    RECORD_BYTES * guess,
                    &self.staging,
                    RECORDS_AT,
                    RECORD_BYTES * rest,
                )
            });
            let more: Vec<PourCandidate> = ctx.map_blocking(
                &self.staging,
                "reading a pouring substep's candidates back",
                |b| {
                    let at = RECORDS_AT as usize;
                    bytemuck::pod_collect_to_vec(&b[at..at + (rest * RECORD_BYTES) as usize])
                },
            )?;
            out.extend(more);
            self.stats.maps += 1;
            self.stats.bytes_read += RECORD_BYTES * rest;
        }
        self.stats.candidates += count as u64;
        self.guess = count + count / 4;
        Ok(out)
    }

    /// Compacts the `n` live particles of the state without those at `drops`
    /// (indices, ascending): the keep flags, the scan and the scatter into set 1, then
    /// set 1's survivors copied back into set 0 (submitted).
    fn compact(&mut self, ctx: &GpuContext, n: u32, drops: &[u32]) {
        self.write_params(ctx, drops, &[]);
        let m = (n as usize - drops.len()) as u64;
        let (s, d) = (&self.sets[1], &self.sets[0]);
        ctx.submit_pass_then(
            "pour compaction",
            |cp| {
                self.compact
                    .record(ctx, cp, &self.bound_compact, &self.scan, n)
            },
            |enc| s.copy_prefix(enc, d, m),
        );
    }

    /// The end of a substep: the clock.
    pub fn end(&mut self) {
        self.state.steps += 1;
    }

    /// Particles the buffers hold.
    pub fn capacity(&self) -> u32 {
        self.capacity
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
    /// The pass of `world`'s fields (`None` without fields) on `set` (the state, its
    /// held forces with them) and `force` (from `buffers`, the solver's plan);
    /// `accumulate`: a force pass runs before it.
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
        let groups = fields::held_groups(&world.fields).len() as u32;
        if groups != set.held_groups {
            return Err(GpuError::Validation(format!(
                "the fields have {groups} held groups, the particle sets carry {}",
                set.held_groups
            )));
        }
        buffers.write(ctx, "fields", cast_slice(&gf))?;
        buffers.write(ctx, "field affects", cast_slice(&affects))?;
        buffers.write(ctx, "field masses", cast_slice(&mass))?;
        let kernel = FieldsKernel::new(ctx, accumulate, groups)?;
        let clock = buffers.get("field clock")?.clone();
        let bg = kernel.bind(
            ctx,
            &FieldsBuffers {
                params: buffers.get("sim params")?,
                set,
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
