//! The buffers a scene needs on the device, listed once: [`BufferPlan::of`] (the
//! plan of a world), which is the only source for [`BufferPlan::allocate`] (what
//! [`super::solver::GpuSolver::new`] creates), [`BufferPlan::check_limits`] (the
//! device limits, checked before anything is allocated) and the estimate `softsub
//! check` prints. Written here, above the kernels, because it lists their buffers
//! (the Verlet list's [`neighbours::add_to_plan`], the scans' levels, the bodies');
//! the plan type itself is [`super::buffers`]'s.

use super::buffers::{BufferPlan, Usage};
use super::kernels::bodies::{self, BodyRange, BodyTransform};
use super::kernels::{self, neighbours};
use super::layout::{SimParams, capacity};
use crate::backend::error::GpuError;
use crate::model::forces::PairRule;
use crate::world::World;
use std::mem::size_of;

/// Bytes of one particle in a snapshot's staging buffer (pos 16, vel 16, id 4).
pub const SNAPSHOT_BYTES_PER_PARTICLE: u64 = 36;

/// Bytes of one particle a pouring run's birth uploads (pos 16, vel 16, entity 4,
/// id 4).
pub const POUR_BYTES_PER_PARTICLE: u64 = 40;

/// The most bytes of the solver state read back at once (`state staging`, the largest
/// of the state's arrays, 16 bytes a particle, up to this): 4 MiB.
pub const STATE_PIECE_BYTES: u64 = 4 << 20;

impl BufferPlan {
    /// The buffers of `world` on the GPU backend (with the Verlet list's
    /// [`neighbours::list_slots`] for a 128 MiB storage binding where it runs;
    /// the solver sizes the list for its device: [`Self::of_with_slots`]).
    pub fn of(world: &World) -> BufferPlan {
        let slots = if neighbours::uses_list(world) {
            neighbours::list_slots(world, neighbours::LIST_BINDING_BYTES)
        } else {
            0
        };
        BufferPlan::of_with_slots(world, slots)
    }

    /// [`Self::of`] with `slots` slots per particle in the list (where it runs).
    /// Every per-particle buffer holds the run's peak count ([`capacity`]).
    pub fn of_with_slots(world: &World, slots: u32) -> BufferPlan {
        let n = capacity(world) as u64;
        let entities = world.entities.len() as u64;
        let groups = kernels::fields::held_groups(&world.fields).len() as u64;
        let mut p = BufferPlan::default();
        let sim = size_of::<SimParams>() as u64;
        p.add("sim params", "SimParams", Usage::Uniform, n, 0, sim);
        for s in 0..2 {
            let set = |a: &str| format!("set {s} {a}");
            p.add(set("pos"), "16 bytes × particles", Usage::Storage, n, 16, 0);
            p.add(set("vel"), "16 bytes × particles", Usage::Storage, n, 16, 0);
            p.add(set("ent"), "4 bytes × particles", Usage::Storage, n, 4, 0);
            p.add(set("id"), "4 bytes × particles", Usage::Storage, n, 4, 0);
            if groups > 0 {
                p.add(
                    set("held"),
                    "16 bytes × held refreshes × particles",
                    Usage::Storage,
                    n,
                    16 * groups,
                    0,
                );
            }
        }
        p.add("keys", "4 bytes × particles", Usage::Storage, n, 4, 0);
        p.add("slots", "4 bytes × particles", Usage::Storage, n, 4, 0);
        p.add("force", "16 bytes × particles", Usage::Storage, n, 16, 0);
        let rule = size_of::<PairRule>() as u64;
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
        p.add(
            "state staging",
            "16 bytes × particles, at most 4 MiB",
            Usage::Staging,
            n,
            0,
            (16 * n).min(STATE_PIECE_BYTES),
        );
        if world.scene.pours() {
            let emitters: usize = world
                .scene
                .fluids
                .iter()
                .map(|f| f.pour.emitters.len())
                .sum();
            // One more: every particle (a list of deaths longer than the buffers).
            let regions = (world.scene.sinks.len() + emitters + 1) as u64;
            kernels::compact::add_to_plan(&mut p, n);
            kernels::candidates::add_to_plan(&mut p, n, regions, entities);
        }
        if neighbours::uses_list(world) {
            neighbours::add_to_plan(&mut p, world, slots);
        }
        if !world.fields.is_empty() {
            let fields = world.fields.fields.len() as u64;
            kernels::fields::add_to_plan(&mut p, n, fields, entities);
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
                nb * size_of::<BodyTransform>() as u64,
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
                nb * size_of::<BodyRange>() as u64,
            );
            p.add(
                "body sums",
                "32 bytes × bodies",
                Usage::Storage,
                n,
                0,
                nb * bodies::BODY_SUM_BYTES,
            );
            p.add(
                "body sums staging",
                "32 bytes × bodies",
                Usage::Staging,
                n,
                0,
                nb * bodies::BODY_SUM_BYTES,
            );
        }
        p
    }

    /// Whether the particle sets carry held forces (`set 0 held`: a held field).
    pub fn has_held(&self) -> bool {
        self.buffers.iter().any(|b| b.name == "set 0 held")
    }

    /// Refuses a plan that does not fit `limits`, naming the buffer and the limit:
    /// every buffer against `max_buffer_size`, a bound one against its binding limit,
    /// and the widest kernel (in its held variant where the plan has held forces)
    /// against `max_storage_buffers_per_shader_stage`.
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
        let held = self.has_held();
        let widest = kernels::ALL_SHADERS
            .iter()
            .max_by_key(|s| s.storage_bindings(held))
            .map(|s| (s.name, s.storage_bindings(held)));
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
}
