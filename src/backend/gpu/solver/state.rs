//! The GPU solver's saved state, for `softsub run --resume` (below
//! [`super::GpuSolver`], which owns one [`StateIo`] and hands it the parts of itself a
//! state holds: [`Carried`] to save, [`CarriedMut`] to restore; this file names none of
//! the solver).
//!
//! Entry points: [`StateIo::save`] (streams the state to a sink, read back from the
//! device a piece at a time through the plan's `state staging` buffer, so the state is
//! never held whole on the host), [`parse`] (checks a saved state against this device and
//! scene, touching nothing) and [`StateIo::restore`] (uploads a parsed state),
//! [`saved_state_bytes`] (the size, for `softsub check`).
//!
//! What a substep carries from one frame to the next, and so what is saved: the state
//! (particle set 0: positions, velocities, entities, ids, in the device's order), the
//! Verlet list's counters (rebuilds so far, particles that overflowed at the last build),
//! the rigid bodies' state (the CPU [`RigidPass`]) and the substeps done. The list itself,
//! its reference state (set 1) and bucket starts are not saved: a run that saves its state
//! rebuilds the list at the next substep, as a resumed run does (the rebuild's sort puts
//! each bucket in id order, so the state after it, and every sum's rounding, depends only
//! on the positions and ids, not on the order before it). Everything else a substep reads
//! it writes first (keys, forces, the bodies' inverse permutation, sums and transforms),
//! or it is set once from the scene (parameters, rules, tables, masses, body offsets).
//!
//! # Format (little-endian; the solver-state bytes of [`crate::checkpoint`]'s file)
//! | bytes | what |
//! |---|---|
//! | 8 + 3 | `gpu` ([`GPU_TAG`]: the CPU backend writes its precision, `f32` or `f64`, here) |
//! | 8 + n | the device that wrote it ([`GpuContext::describe`]): a state continues only on it |
//! | 4 | this format's version ([`VERSION`]) |
//! | 8 | substeps done |
//! | 8 | particles `n` on the device |
//! | 16 n, 16 n, 4 n, 4 n | set 0's positions and velocities (`vec4<f32>`), entities, ids (`u32`), as the device holds them |
//! | 4 + 4 w | the list's counters: `w` words (3 with a list: rebuilds, overflowed, unused; 0 without) |
//! | 1 (+ rigid state) | dynamic bodies (0/1), then [`RigidPass::save_state`]'s bytes |
//! | 1 (+ pouring state) | a pouring run (0/1), then [`PourState::save`]'s bytes |
//!
//! A pouring run (emitters, sinks, lifespans) adds its state after the bodies: the
//! substeps its clock counts, each emitter's counters, and every birth's time and
//! entity (so the ids given so far), as the CPU's [`PourState::save`] writes them;
//! `n` is then the live count (at most the buffers' capacity) and the ids unique and
//! below the ids given, each with its entity, not a permutation ([`check_particles`]).

use crate::backend::cpu::pour_state::PourState;
use crate::backend::error::{GpuError, SimError};
use crate::backend::gpu::buffers::{ParticleSet, write_in_pieces};
use crate::backend::gpu::context::GpuContext;
use crate::backend::rigid_pass::RigidPass;
use crate::backend::state_bytes::{GPU_TAG, StateReader, StateWriter, writer_of};
use crate::world::World;

/// The version of the GPU state's format.
pub const VERSION: u32 = 2;

/// Bytes of a particle in the state: position and velocity (16 each), entity and id.
pub const BYTES_PER_PARTICLE: u64 = 40;

/// Words of the list's counters saved (`list flags` 1..4; word 0, the rebuild wanted, is
/// raised by every save and restore instead).
const LIST_WORDS: usize = 3;

/// What a GPU solver carries between frames, borrowed for [`StateIo::save`].
pub(super) struct Carried<'a> {
    /// Set 0, the state.
    pub set: &'a ParticleSet,
    /// Particles on the device.
    pub n: u32,
    /// `list flags` where the Verlet list runs.
    pub flags: Option<&'a wgpu::Buffer>,
    /// The dynamic bodies' CPU pass, with dynamic bodies.
    pub rigid: Option<&'a RigidPass>,
    /// A pouring run's state.
    pub pour: Option<&'a PourState>,
}

/// What [`StateIo::restore`] replaces.
pub(super) struct CarriedMut<'a> {
    pub set: &'a ParticleSet,
    pub flags: Option<&'a wgpu::Buffer>,
    pub rigid: Option<&'a mut RigidPass>,
}

/// The state's read-back buffer and the substeps done.
pub(super) struct StateIo {
    /// The plan's `state staging` (at most [`crate::backend::gpu::plan::STATE_PIECE_BYTES`]).
    staging: wgpu::Buffer,
    /// Substeps run since the scene's start (restored with the state).
    pub substeps: u64,
}

/// A saved state read and checked by [`parse`], ready for [`StateIo::restore`].
pub(super) struct Parsed<'a> {
    substeps: u64,
    /// Live particles saved.
    pub n: u32,
    /// A pouring run's state, as saved.
    pub pour: Option<Box<PourState>>,
    /// Set 0's four arrays, as saved.
    arrays: [&'a [u8]; 4],
    list_words: Vec<u32>,
    rigid: Option<RigidPass>,
}

/// Bytes of a GPU state for `n` particles and `bodies` rigid bodies (dynamic ones among
/// them: `dynamic`), written on a device whose [`GpuContext::describe`] is
/// `device_len` bytes long.
pub fn saved_state_bytes(n: u64, list: bool, bodies: u64, dynamic: bool, device_len: u64) -> u64 {
    let words = if list { LIST_WORDS as u64 } else { 0 };
    let rigid = if dynamic { 8 + 152 * bodies } else { 0 };
    8 + GPU_TAG.len() as u64
        + 8
        + device_len
        + 4
        + 8
        + 8
        + BYTES_PER_PARTICLE * n
        + 4
        + 4 * words
        + 1
        + rigid
        + 1
}

impl StateIo {
    pub(super) fn new(staging: wgpu::Buffer) -> StateIo {
        StateIo {
            staging,
            substeps: 0,
        }
    }

    /// Streams the state of `c` to `sink` (module docs' format), reading the device back
    /// a piece at a time (blocking: waits for the work queued before), and raises the
    /// list's rebuild flag. Two calls with no substep between give the same bytes.
    pub(super) fn save(
        &self,
        ctx: &GpuContext,
        c: &Carried<'_>,
        sink: &mut dyn FnMut(&[u8]),
    ) -> Result<(), GpuError> {
        let n = c.n as u64;
        let mut w = StateWriter::default();
        w.str(GPU_TAG);
        w.str(&ctx.describe());
        w.u32(VERSION);
        w.u64(self.substeps);
        w.u64(n);
        sink(&w.bytes);
        for (buf, each) in [
            (&c.set.pos, 16),
            (&c.set.vel, 16),
            (&c.set.ent, 4),
            (&c.set.id, 4),
        ] {
            self.stream(ctx, buf, each * n, sink)?;
        }
        let mut w = StateWriter::default();
        match c.flags {
            Some(flags) => {
                let mut bytes = Vec::new();
                self.stream(
                    ctx,
                    flags,
                    4 * (1 + LIST_WORDS as u64),
                    &mut |b: &[u8]| bytes.extend_from_slice(b),
                )?;
                w.u32(LIST_WORDS as u32);
                w.bytes.extend_from_slice(&bytes[4..]);
            }
            None => w.u32(0),
        }
        match c.rigid {
            Some(r) => {
                w.bytes.push(1);
                r.save_state(&mut w);
            }
            None => w.bytes.push(0),
        }
        match c.pour {
            Some(p) => {
                w.bytes.push(1);
                p.save(&mut w);
            }
            None => w.bytes.push(0),
        }
        sink(&w.bytes);
        // The next substep rebuilds the list, as a resumed run's first does.
        if let Some(flags) = c.flags {
            ctx.queue.write_buffer(flags, 0, bytemuck::bytes_of(&1u32));
        }
        ctx.check()
    }

    /// Hands `len` bytes of `buf` to `sink`, copied through the staging buffer a piece at
    /// a time.
    fn stream(
        &self,
        ctx: &GpuContext,
        buf: &wgpu::Buffer,
        len: u64,
        sink: &mut dyn FnMut(&[u8]),
    ) -> Result<(), GpuError> {
        let piece = self.staging.size();
        let mut at = 0;
        while at < len {
            let m = (len - at).min(piece);
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("state read-back"),
                });
            enc.copy_buffer_to_buffer(buf, at, &self.staging, 0, m);
            ctx.queue.submit([enc.finish()]);
            ctx.map_blocking(&self.staging, "reading the solver state back", |b| {
                sink(&b[..m as usize])
            })?;
            at += m;
        }
        Ok(())
    }

    /// Uploads `p` (from [`parse`]) over `c`, and raises the list's rebuild flag.
    pub(super) fn restore(
        &mut self,
        ctx: &GpuContext,
        c: CarriedMut<'_>,
        p: Parsed<'_>,
    ) -> Result<(), GpuError> {
        let set = c.set;
        for (buf, bytes) in [&set.pos, &set.vel, &set.ent, &set.id]
            .into_iter()
            .zip(p.arrays)
        {
            write_in_pieces(ctx, buf, bytes);
        }
        if let Some(flags) = c.flags {
            let mut words = vec![1u32];
            words.extend_from_slice(&p.list_words);
            ctx.queue
                .write_buffer(flags, 0, bytemuck::cast_slice(&words));
        }
        if let (Some(dst), Some(src)) = (c.rigid, p.rigid) {
            *dst = src;
        }
        self.substeps = p.substeps;
        ctx.queue.submit([]);
        ctx.wait()
    }
}

impl Parsed<'_> {
    /// The saved ids, in the saved order.
    pub(super) fn ids(&self) -> Vec<u32> {
        self.arrays[3]
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }
}

/// Reads `state` (a [`StateIo::save`] of a run of `world`) for a solver on `ctx` with
/// `n` particles (a pouring run, `pour`: at most `n`, its capacity), a list or not
/// (`list`) and the dynamic bodies' pass `rigid`: refused,
/// naming both, when another backend or device wrote it; every array's length, every
/// id and entity checked. Nothing is changed.
pub(super) fn parse<'a>(
    ctx: &GpuContext,
    world: &World,
    state: &'a [u8],
    n: u32,
    list: bool,
    rigid: Option<&RigidPass>,
    pour: Option<&PourState>,
) -> Result<Parsed<'a>, SimError> {
    let here = ctx.describe();
    let bad = |m: String| SimError::Unsupported(format!("cannot restore the GPU state: {m}"));
    let mut r = StateReader::new(state);
    let tag = r.str("the backend").map_err(bad)?;
    if tag != GPU_TAG {
        return Err(SimError::Unsupported(format!(
            "the run state was written by {}; this run is on the GPU backend ({here}): a saved solver state continues only on the backend that wrote it (resume with --backend cpu, or rerun without --resume)",
            writer_of(state)
        )));
    }
    let device = r.str("the device").map_err(bad)?;
    if device != here {
        return Err(SimError::Unsupported(format!(
            "the run state was written by the GPU backend on {device}; this run's GPU is {here}: a saved GPU state continues bit for bit only on the device that wrote it (resume on that device, or rerun without --resume)"
        )));
    }
    let version = r.u32("the GPU state's version").map_err(bad)?;
    if version != VERSION {
        return Err(bad(format!(
            "its format version is {version}, this softsub reads {VERSION}"
        )));
    }
    let substeps = r.u64("the substeps done").map_err(bad)?;
    let saved = r.u64("the particle count").map_err(bad)?;
    match pour {
        None if saved != n as u64 => {
            return Err(bad(format!("it holds {saved} particles, the scene {n}")));
        }
        Some(_) if saved > n as u64 => {
            return Err(bad(format!(
                "it holds {saved} particles, more than this run's buffers ({n})"
            )));
        }
        _ => {}
    }
    let n = saved as usize;
    let mut arrays: [&[u8]; 4] = [&[]; 4];
    for (a, (each, what)) in arrays.iter_mut().zip([
        (16, "the positions"),
        (16, "the velocities"),
        (4, "the entities"),
        (4, "the ids"),
    ]) {
        *a = r.bytes(each * n, what).map_err(bad)?;
    }
    let words = r.u32("the list's counter count").map_err(bad)? as usize;
    let want = if list { LIST_WORDS } else { 0 };
    if words != want {
        return Err(bad(format!(
            "it holds {words} list counters, this scene's run {want}"
        )));
    }
    let mut list_words = Vec::with_capacity(words);
    for _ in 0..words {
        list_words.push(r.u32("the list's counters").map_err(bad)?);
    }
    let has = r.byte("the dynamic bodies' flag").map_err(bad)?;
    let rigid = match (has, rigid) {
        (0, None) => None,
        (1, Some(now)) => {
            let mut b = now.clone();
            b.restore_state(&mut r).map_err(bad)?;
            Some(b)
        }
        (0 | 1, _) => {
            return Err(bad(format!(
                "it was saved {} dynamic bodies, this scene has {}",
                if has == 1 { "with" } else { "without" },
                if rigid.is_some() { "some" } else { "none" }
            )));
        }
        (other, _) => return Err(bad(format!("bad dynamic bodies' flag {other}"))),
    };
    let has = r.byte("the pouring flag").map_err(bad)?;
    let pour = match (has, pour) {
        (0, None) => None,
        (1, Some(now)) => {
            let ent: Vec<u32> = arrays[2]
                .chunks_exact(4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if let Some(&e) = ent.iter().find(|&&e| e as usize >= now.live.len()) {
                return Err(bad(format!("entity {e} out of range")));
            }
            let mut p = Box::new(now.clone());
            p.restore(&mut r, &ent).map_err(bad)?;
            if p.steps != substeps {
                return Err(bad(format!(
                    "its pouring clock counts {} substeps, the run {substeps}",
                    p.steps
                )));
            }
            Some(p)
        }
        (0 | 1, _) => {
            return Err(bad(format!(
                "it was saved {} emitters, sinks or lifespans, this scene has {}",
                if has == 1 { "with" } else { "without" },
                if pour.is_some() { "some" } else { "none" }
            )));
        }
        (other, _) => return Err(bad(format!("bad pouring flag {other}"))),
    };
    check_particles(world, pour.as_deref(), arrays[2], arrays[3]).map_err(bad)?;
    r.finish().map_err(bad)?;
    Ok(Parsed {
        substeps,
        n: n as u32,
        pour,
        arrays,
        list_words,
        rigid,
    })
}

/// The saved entities and ids (`u32` each, little-endian) of a run of `world`: whose
/// count never changes, the ids a permutation of the scene's, each with its own
/// entity; a pouring run's (`pour`), ids unique and below the ids given, each with the
/// entity it was given.
fn check_particles(
    world: &World,
    pour: Option<&PourState>,
    ent: &[u8],
    id: &[u8],
) -> Result<(), String> {
    let word = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let n = match pour {
        Some(p) => usize::try_from(p.ids_given()).unwrap_or(usize::MAX),
        None => id.len() / 4,
    };
    let mut seen = vec![false; n];
    for (k, (e, i)) in ent.chunks_exact(4).zip(id.chunks_exact(4)).enumerate() {
        let (e, i) = (word(e), word(i));
        let slot = seen
            .get_mut(i as usize)
            .ok_or_else(|| format!("place {k}: particle id {i} out of range (< {n})"))?;
        if std::mem::replace(slot, true) {
            return Err(format!("particle id {i} appears twice"));
        }
        let want = match pour {
            Some(p) => Some(p.entity_of(world, i)),
            None => world.entity_of.get(i as usize).copied(),
        };
        match want {
            Some(want) if want == e => {}
            want => {
                return Err(format!(
                    "particle {i} has entity {e}, the scene's {}",
                    want.map_or("none".to_string(), |w| w.to_string())
                ));
            }
        }
    }
    Ok(())
}
