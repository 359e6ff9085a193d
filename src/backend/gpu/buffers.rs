//! The GPU backend's buffers, above the context: [`BufferPlan`] (a list of named
//! buffers with their sizes and usages, allocated at once), [`Buffers`] (the allocated
//! buffers by name) and [`ParticleSet`] (one set of the particle arrays in them);
//! [`Usage`] is the context's.
//!
//! What a scene needs — [`BufferPlan::of`], [`BufferPlan::check_limits`] — is written
//! in [`super::plan`], above the kernels whose buffers it lists; `softsub check`'s
//! estimate reads the plan's [`BufferPlan::total_bytes`],
//! [`BufferPlan::bytes_per_particle`] and [`BufferPlan::largest`]. [`write_in_pieces`]
//! uploads a large array without a second copy of it.

use super::context::GpuContext;
pub use super::context::Usage;
use crate::backend::error::GpuError;
use bytemuck::cast_slice;

/// One buffer of a plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BufferSpec {
    /// The buffer's name (its label on the device, and its key in [`Buffers`]).
    pub name: String,
    /// How its size follows from the scene, for messages (`"16 bytes × particles"`).
    pub rule: &'static str,
    /// Bytes allocated ([`Usage::padded`]).
    pub size: u64,
    /// Bytes per particle of its content (0 when it does not scale with them).
    pub per_particle: u64,
    pub usage: Usage,
}

/// Every buffer one GPU solver allocates, in allocation order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BufferPlan {
    pub buffers: Vec<BufferSpec>,
}

impl BufferPlan {
    /// Adds a buffer of `per_particle × n + fixed` bytes of content.
    pub fn add(
        &mut self,
        name: impl Into<String>,
        rule: &'static str,
        usage: Usage,
        n: u64,
        per_particle: u64,
        fixed: u64,
    ) {
        self.buffers.push(BufferSpec {
            name: name.into(),
            rule,
            size: usage.padded(per_particle * n + fixed),
            per_particle,
            usage,
        });
    }

    /// Bytes of all the buffers.
    pub fn total_bytes(&self) -> u64 {
        self.buffers.iter().map(|b| b.size).sum()
    }

    /// Bytes that scale with the particle count, per particle.
    pub fn bytes_per_particle(&self) -> u64 {
        self.buffers.iter().map(|b| b.per_particle).sum()
    }

    /// The largest buffer (the first of equals).
    pub fn largest(&self) -> Option<&BufferSpec> {
        self.buffers.iter().rev().max_by_key(|b| b.size)
    }

    /// Creates every buffer of the plan (zeroed), in order.
    pub fn allocate(&self, ctx: &GpuContext) -> Buffers {
        Buffers {
            buffers: self
                .buffers
                .iter()
                .map(|b| (b.name.clone(), ctx.buffer(&b.name, b.size, b.usage.flags())))
                .collect(),
        }
    }
}

/// The allocated buffers of a [`BufferPlan`], by name.
pub struct Buffers {
    buffers: Vec<(String, wgpu::Buffer)>,
}

impl Buffers {
    /// The buffer called `name` (an error names a buffer the plan lacks).
    pub fn get(&self, name: &str) -> Result<&wgpu::Buffer, GpuError> {
        self.buffers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b)
            .ok_or_else(|| GpuError::Validation(format!("the buffer plan has no buffer `{name}`")))
    }

    /// The buffer called `name`, where the plan has one.
    pub fn find(&self, name: &str) -> Option<&wgpu::Buffer> {
        self.buffers.iter().find(|(n, _)| n == name).map(|(_, b)| b)
    }

    /// Writes `data` at the start of buffer `name` (queued; nothing for empty data).
    pub fn write(&self, ctx: &GpuContext, name: &str, data: &[u8]) -> Result<(), GpuError> {
        let b = self.get(name)?;
        if !data.is_empty() {
            ctx.queue.write_buffer(b, 0, data);
        }
        Ok(())
    }
}

/// One set of particle arrays (the state is double-buffered: two sets).
#[derive(Clone)]
pub struct ParticleSet {
    pub pos: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub ent: wgpu::Buffer,
    pub id: wgpu::Buffer,
    /// With a held field: the held forces in particle order, `held_groups` `vec4`s a
    /// particle (`held[i · G + g]`: group `g`'s force, `w` 1 where held; see
    /// [`super::kernels::fields`]), carried through every reordering with the rest.
    pub held: Option<wgpu::Buffer>,
    /// The held fields' groups (`G`; 0 without `held`).
    pub held_groups: u32,
}

impl ParticleSet {
    /// Zeroed arrays for `n` particles (tests).
    pub fn new(ctx: &GpuContext, label: &str, n: usize) -> ParticleSet {
        ParticleSet::with_held(ctx, label, n, 0)
    }

    /// Zeroed arrays for `n` particles with `groups` held groups (tests; none for 0).
    pub fn with_held(ctx: &GpuContext, label: &str, n: usize, groups: u32) -> ParticleSet {
        let n = n as u64;
        ParticleSet {
            pos: ctx.storage(&format!("{label} pos"), n * 16),
            vel: ctx.storage(&format!("{label} vel"), n * 16),
            ent: ctx.storage(&format!("{label} ent"), n * 4),
            id: ctx.storage(&format!("{label} id"), n * 4),
            held: (groups > 0)
                .then(|| ctx.storage(&format!("{label} held"), n * 16 * groups as u64)),
            held_groups: groups,
        }
    }

    /// The set `name` of a buffer plan (`{name} pos`, `{name} vel`, …, `{name} held`
    /// where it has one, of `groups` held groups).
    pub fn of(buffers: &Buffers, name: &str, groups: u32) -> Result<ParticleSet, GpuError> {
        let get = |a: &str| buffers.get(&format!("{name} {a}")).cloned();
        Ok(ParticleSet {
            pos: get("pos")?,
            vel: get("vel")?,
            ent: get("ent")?,
            id: get("id")?,
            held: if groups > 0 { Some(get("held")?) } else { None },
            held_groups: groups,
        })
    }

    /// Bytes of the held forces a particle (`16 · G`; 0 without).
    pub fn held_bytes(&self) -> u64 {
        16 * self.held_groups as u64
    }

    /// Records the copy of the first `m` particles' arrays (their held forces too)
    /// into the same places of `dst`.
    pub fn copy_prefix(&self, enc: &mut wgpu::CommandEncoder, dst: &ParticleSet, m: u64) {
        if m == 0 {
            return;
        }
        enc.copy_buffer_to_buffer(&self.pos, 0, &dst.pos, 0, 16 * m);
        enc.copy_buffer_to_buffer(&self.vel, 0, &dst.vel, 0, 16 * m);
        enc.copy_buffer_to_buffer(&self.ent, 0, &dst.ent, 0, 4 * m);
        enc.copy_buffer_to_buffer(&self.id, 0, &dst.id, 0, 4 * m);
        if let (Some(a), Some(b)) = (&self.held, &dst.held) {
            enc.copy_buffer_to_buffer(a, 0, b, 0, self.held_bytes() * m);
        }
    }

    /// The held forces bound as the WGSL variable `name` (none without).
    pub fn held_binding(&self, name: &'static str) -> Option<(&'static str, &wgpu::Buffer)> {
        self.held.as_ref().map(|h| (name, h))
    }

    /// The four arrays bound as the WGSL variables `names` (pos, vel, ent, id).
    pub fn bindings(&self, names: [&'static str; 4]) -> [(&'static str, &wgpu::Buffer); 4] {
        [
            (names[0], &self.pos),
            (names[1], &self.vel),
            (names[2], &self.ent),
            (names[3], &self.id),
        ]
    }

    /// The names most kernels bind a set under.
    pub const NAMES: [&'static str; 4] = ["pos", "vel", "ent", "id"];

    /// Uploads a state.
    pub fn write(
        &self,
        ctx: &GpuContext,
        pos: &[[f32; 4]],
        vel: &[[f32; 4]],
        ent: &[u32],
        id: &[u32],
    ) {
        write_in_pieces(ctx, &self.pos, cast_slice(pos));
        write_in_pieces(ctx, &self.vel, cast_slice(vel));
        write_in_pieces(ctx, &self.ent, cast_slice(ent));
        write_in_pieces(ctx, &self.id, cast_slice(id));
    }
}

/// Writes `data` (a multiple of 4 bytes) at the start of `buffer` in pieces of
/// `UPLOAD_PIECE`, each submitted and waited for: wgpu stages a write in memory of its
/// own until the submission that uses it is done, so one write of a whole state would
/// hold a second copy of it (40 bytes a particle).
pub fn write_in_pieces(ctx: &GpuContext, buffer: &wgpu::Buffer, data: &[u8]) {
    for (k, piece) in data.chunks(UPLOAD_PIECE).enumerate() {
        ctx.queue
            .write_buffer(buffer, (k * UPLOAD_PIECE) as u64, piece);
        ctx.queue.submit([]);
        let _ = ctx.device.poll(wgpu::PollType::wait_indefinitely());
    }
}

/// Bytes of the initial state written to the device at once (a multiple of 4): 4 MiB.
const UPLOAD_PIECE: usize = 4 << 20;
