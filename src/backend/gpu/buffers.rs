//! The GPU backend's buffer plan: every buffer a scene needs on the device, with its
//! size and usage, listed once.
//!
//! Entry points: [`BufferPlan::of`] (the plan of a world), which is the only source
//! for [`BufferPlan::allocate`] (what [`super::solver::GpuSolver::new`] creates),
//! [`BufferPlan::check_limits`] (the device limits, checked before anything is
//! allocated) and the estimate `softsub check` prints ([`BufferPlan::total_bytes`],
//! [`BufferPlan::bytes_per_particle`], [`BufferPlan::largest`]); [`Buffers`] (the
//! allocated buffers by name); [`Usage`].

use super::GpuError;
use super::context::GpuContext;
use super::kernel::ALL_SHADERS;
use super::layout::SimParams;
use super::prefix_sum;
use crate::world::World;

/// Bytes of one particle in a snapshot's staging buffer (pos 16, vel 16, id 4).
pub const SNAPSHOT_BYTES_PER_PARTICLE: u64 = 36;
/// Bytes of one body's transform (`bodies::BodyTransform`).
const BODY_TRANSFORM_BYTES: u64 = 96;
/// Bytes of one body's particle range (`bodies::BodyRange`).
const BODY_RANGE_BYTES: u64 = 16;
/// Bytes of one body's force and torque sums (two `vec4<f32>`).
pub const BODY_SUM_BYTES: u64 = 32;

/// What a buffer is for, which fixes its wgpu usage and its padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Usage {
    /// Bound as storage; also copied to and from.
    Storage,
    /// Bound as a uniform; written from the CPU.
    Uniform,
    /// Mapped for reading on the CPU; copied into.
    Staging,
    /// Bound as storage (a kernel writes it) and read as indirect dispatch arguments.
    Indirect,
}

impl Usage {
    /// The wgpu usage flags.
    pub fn flags(self) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as B;
        match self {
            Usage::Storage => B::STORAGE | B::COPY_DST | B::COPY_SRC,
            Usage::Uniform => B::UNIFORM | B::COPY_DST,
            Usage::Staging => B::MAP_READ | B::COPY_DST,
            Usage::Indirect => B::STORAGE | B::INDIRECT | B::COPY_DST | B::COPY_SRC,
        }
    }

    /// The bytes allocated for `raw` bytes of content: at least one 4-byte word
    /// (16 bytes for a uniform), a multiple of that.
    pub fn padded(self, raw: u64) -> u64 {
        let unit = match self {
            Usage::Uniform => 16,
            Usage::Storage | Usage::Staging | Usage::Indirect => 4,
        };
        raw.max(unit).next_multiple_of(unit)
    }
}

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

    /// Adds the per-level parameters and block sums of a prefix sum over `n` elements
    /// (`scan params {k}`, `scan block sums {k}`, level 0 first).
    pub fn add_scan(&mut self, n: u32) {
        self.add_scan_named("scan", n);
    }

    /// [`Self::add_scan`] with the buffers named `{prefix} params {k}` and
    /// `{prefix} block sums {k}` (a second scan of another length).
    pub fn add_scan_named(&mut self, prefix: &str, n: u32) {
        for (k, len) in prefix_sum::level_lengths(n).into_iter().enumerate() {
            let blocks = prefix_sum::blocks_for(len) as u64;
            let params = std::mem::size_of::<super::layout::ScanParams>() as u64;
            self.add(
                format!("{prefix} params {k}"),
                "16 bytes",
                Usage::Uniform,
                0,
                0,
                params,
            );
            self.add(
                format!("{prefix} block sums {k}"),
                "4 bytes × blocks of the level",
                Usage::Storage,
                0,
                0,
                blocks * 4,
            );
        }
    }

    /// The buffers of `world` on the GPU backend (with the Verlet list's
    /// [`super::neighbours::list_slots`] for a 128 MiB storage binding where it runs;
    /// the solver sizes the list for its device: [`Self::of_with_slots`]).
    pub fn of(world: &World) -> BufferPlan {
        let slots = if super::neighbours::uses_list(world) {
            super::neighbours::list_slots(world, super::neighbours::LIST_BINDING_BYTES)
        } else {
            0
        };
        BufferPlan::of_with_slots(world, slots)
    }

    /// [`Self::of`] with `slots` slots per particle in the list (where it runs).
    pub fn of_with_slots(world: &World, slots: u32) -> BufferPlan {
        let n = world.particle_count() as u64;
        let entities = world.entities.len() as u64;
        let mut p = BufferPlan::default();
        let sim = std::mem::size_of::<SimParams>() as u64;
        p.add("sim params", "SimParams", Usage::Uniform, n, 0, sim);
        for s in 0..2 {
            let set = |a: &str| format!("set {s} {a}");
            p.add(set("pos"), "16 bytes × particles", Usage::Storage, n, 16, 0);
            p.add(set("vel"), "16 bytes × particles", Usage::Storage, n, 16, 0);
            p.add(set("ent"), "4 bytes × particles", Usage::Storage, n, 4, 0);
            p.add(set("id"), "4 bytes × particles", Usage::Storage, n, 4, 0);
        }
        p.add("keys", "4 bytes × particles", Usage::Storage, n, 4, 0);
        p.add("slots", "4 bytes × particles", Usage::Storage, n, 4, 0);
        p.add("force", "16 bytes × particles", Usage::Storage, n, 16, 0);
        let rule = std::mem::size_of::<crate::model::forces::PairRule>() as u64;
        p.add(
            "rules",
            "32 bytes × entities²",
            Usage::Storage,
            n,
            0,
            world.rules.rules.len() as u64 * rule,
        );
        p.add(
            "tables",
            "4 bytes × table samples",
            Usage::Storage,
            n,
            0,
            world.rules.tables.values.len() as u64 * 4,
        );
        p.add(
            "inverse masses",
            "4 bytes × entities",
            Usage::Storage,
            n,
            0,
            entities * 4,
        );
        for k in 0..2 {
            p.add(
                format!("snapshot staging {k}"),
                "36 bytes × particles",
                Usage::Staging,
                n,
                SNAPSHOT_BYTES_PER_PARTICLE,
                0,
            );
        }
        if super::neighbours::uses_list(world) {
            super::neighbours::add_to_plan(&mut p, world, slots);
        }
        if world.has_dynamic_bodies() {
            let nb = world.bodies.len() as u64;
            p.add(
                "body of entity",
                "4 bytes × entities",
                Usage::Storage,
                n,
                0,
                entities * 4,
            );
            p.add(
                "body transforms",
                "96 bytes × bodies",
                Usage::Storage,
                n,
                0,
                nb * BODY_TRANSFORM_BYTES,
            );
            p.add(
                "body offsets",
                "16 bytes × particles",
                Usage::Storage,
                n,
                16,
                0,
            );
            p.add(
                "place of id",
                "4 bytes × particles",
                Usage::Storage,
                n,
                4,
                0,
            );
            p.add(
                "body ranges",
                "16 bytes × bodies",
                Usage::Storage,
                n,
                0,
                nb * BODY_RANGE_BYTES,
            );
            p.add(
                "body sums",
                "32 bytes × bodies",
                Usage::Storage,
                n,
                0,
                nb * BODY_SUM_BYTES,
            );
            p.add(
                "body sums staging",
                "32 bytes × bodies",
                Usage::Staging,
                n,
                0,
                nb * BODY_SUM_BYTES,
            );
        }
        p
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

    /// Refuses a plan that does not fit `limits`, naming the buffer and the limit:
    /// every buffer against `max_buffer_size`, a bound one against its binding limit,
    /// and the widest kernel against `max_storage_buffers_per_shader_stage`.
    pub fn check_limits(&self, limits: &wgpu::Limits) -> Result<(), GpuError> {
        for b in &self.buffers {
            let what = format!("`{}` ({})", b.name, b.rule);
            let binding = match b.usage {
                Usage::Storage | Usage::Indirect => Some((
                    limits.max_storage_buffer_binding_size,
                    "max_storage_buffer_binding_size",
                )),
                Usage::Uniform => Some((
                    limits.max_uniform_buffer_binding_size,
                    "max_uniform_buffer_binding_size",
                )),
                Usage::Staging => None,
            };
            let too_large = |limit: u64, name: &'static str| GpuError::TooLarge {
                what: what.clone(),
                size: b.size,
                limit,
                name,
            };
            if b.size > limits.max_buffer_size {
                return Err(too_large(limits.max_buffer_size, "max_buffer_size"));
            }
            if let Some((limit, name)) = binding
                && b.size > limit
            {
                return Err(too_large(limit, name));
            }
        }
        let widest = ALL_SHADERS
            .iter()
            .max_by_key(|s| s.storage_bindings())
            .map(|s| (s.name, s.storage_bindings()));
        if let Some((name, needed)) = widest
            && limits.max_storage_buffers_per_shader_stage < needed
        {
            return Err(GpuError::Unsupported(format!(
                "the device's max_storage_buffers_per_shader_stage is {}, the {name} kernel binds {needed}",
                limits.max_storage_buffers_per_shader_stage
            )));
        }
        Ok(())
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

    /// Writes `data` at the start of buffer `name` (queued; nothing for empty data).
    pub fn write(&self, ctx: &GpuContext, name: &str, data: &[u8]) -> Result<(), GpuError> {
        let b = self.get(name)?;
        if !data.is_empty() {
            ctx.queue.write_buffer(b, 0, data);
        }
        Ok(())
    }
}
