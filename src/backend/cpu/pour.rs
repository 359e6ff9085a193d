//! The CPU backend's pouring passes (issue 26): at the start of each substep, removal
//! (sinks and lifespans, [`crate::model::removal`]) then emission
//! ([`crate::model::emit`]), and between the forces and the integration the fields
//! ([`crate::model::fields`]). The rules are the model's; this file only applies them
//! to the solver's sorted arrays.
//!
//! Removal compacts the arrays (positions, velocities, ids, entities) keeping the
//! survivors' order; births are appended at the end with fresh ids. Either change of
//! count invalidates the Verlet list (the next force pass rebuilds it) and refreshes
//! the bodies' slots. A scene without emitters, sinks, lifespans or fields has no
//! [`PourState`] and runs none of this.

use super::{CpuSolver, V3};
use crate::backend::solver::LiveParticles;
use crate::backend::state_bytes::{StateReader, StateWriter};
use crate::model::emit::{Birth, Emitters};
use crate::model::real::Real;
use crate::model::removal::Removal;
use crate::world::World;

/// What the passes carry from substep to substep.
#[derive(Debug, Clone)]
pub(super) struct PourState {
    pub(super) emitters: Emitters,
    pub(super) removal: Removal,
    /// Whether the particle count can change (an emitter, a sink or a lifespan).
    pub(super) changes_count: bool,
    /// By entity: `MaxParticles` (fluids with a limit).
    max: Vec<Option<u32>>,
    /// By entity: live particles.
    live: Vec<u32>,
    /// Particles of the scene itself (ids below are born at time 0).
    initial: u32,
    /// Birth time (seconds) of each emitted id, `initial + k` at `k`.
    births: Vec<f64>,
    /// Entity of each emitted id, `initial + k` at `k`.
    birth_entity: Vec<u32>,
    /// Substeps run so far (the time is `steps · dt`).
    pub(super) steps: u64,
    /// Each entity's particle mass (mass), for the fields.
    mass: Vec<f64>,
    scratch: Vec<Birth>,
}

impl PourState {
    /// The state of a world at time 0; `None` when it neither pours nor has fields.
    pub(super) fn of(world: &World) -> Option<Box<PourState>> {
        let emitters = Emitters::of(&world.scene);
        let removal = Removal::of(&world.scene, world.entities.len());
        if emitters.is_empty() && removal.is_empty() && world.fields.is_empty() {
            return None;
        }
        Some(Box::new(PourState {
            changes_count: !emitters.is_empty() || !removal.is_empty(),
            emitters,
            removal,
            max: world
                .entities
                .iter()
                .enumerate()
                .map(|(e, _)| world.scene.fluids.get(e).and_then(|f| f.pour.max_particles))
                .collect(),
            live: world.entities.iter().map(|e| e.count).collect(),
            initial: world.particle_count() as u32,
            births: Vec::new(),
            birth_entity: Vec::new(),
            steps: 0,
            mass: world.entities.iter().map(|e| e.particle_mass).collect(),
            scratch: Vec::new(),
        }))
    }

    fn birth_of(&self, id: u32) -> f64 {
        id.checked_sub(self.initial)
            .and_then(|k| self.births.get(k as usize).copied())
            .unwrap_or(0.0)
    }

    /// The entity of particle `id` (any id ever given).
    pub(super) fn entity_of(&self, world: &World, id: u32) -> u32 {
        match id.checked_sub(self.initial) {
            Some(k) => self.birth_entity[k as usize],
            None => world.entity_of[id as usize],
        }
    }

    /// Appends the state a resumed run needs (after the solver's own).
    pub(super) fn save(&self, w: &mut StateWriter) {
        w.u64(self.steps);
        for e in &self.emitters.list {
            w.u64(e.births);
        }
        w.u64(self.births.len() as u64);
        for (&t, &e) in self.births.iter().zip(&self.birth_entity) {
            w.f64(t);
            w.u32(e);
        }
    }

    /// Reads what [`Self::save`] wrote; `live` from the restored entities.
    pub(super) fn restore(&mut self, r: &mut StateReader, ent: &[u32]) -> Result<(), String> {
        let steps = r.u64("the substep count")?;
        let mut emitted = Vec::with_capacity(self.emitters.list.len());
        for _ in &self.emitters.list {
            emitted.push(r.u64("an emitter's births")?);
        }
        let n = r.u64("the births")? as usize;
        if n > u32::MAX as usize - self.initial as usize {
            return Err(format!("{n} births is more than ids can number"));
        }
        let mut births = Vec::with_capacity(n);
        let mut birth_entity = Vec::with_capacity(n);
        for _ in 0..n {
            births.push(r.f64("a birth time")?);
            let e = r.u32("a birth's entity")?;
            if e as usize >= self.live.len() {
                return Err(format!("entity {e} out of range"));
            }
            birth_entity.push(e);
        }
        self.steps = steps;
        for (e, b) in self.emitters.list.iter_mut().zip(emitted) {
            e.births = b;
        }
        self.births = births;
        self.birth_entity = birth_entity;
        self.live.iter_mut().for_each(|c| *c = 0);
        for &e in ent {
            self.live[e as usize] += 1;
        }
        Ok(())
    }

    /// Ids given so far (the scene's own and every birth).
    pub(super) fn ids_given(&self) -> u64 {
        self.initial as u64 + self.births.len() as u64
    }
}

impl<T: Real> CpuSolver<T> {
    /// Removal, then emission, at the start of a substep (time `steps · dt`).
    pub(super) fn pour_begin(&mut self) -> Result<(), crate::backend::error::SimError> {
        let Some(p) = self.pour.as_mut() else {
            return Ok(());
        };
        if !p.changes_count {
            return Ok(());
        }
        let t = p.steps as f64 * self.world.dt;
        let mut changed = false;
        if !p.removal.is_empty() {
            let n = self.pos.len();
            let mut w = 0;
            for k in 0..n {
                let x = self.pos[k].map(|c| c.f64());
                let (id, e) = (self.id[k], self.ent[k]);
                if p.removal.removes(e, id, x, p.birth_of(id), t) {
                    p.live[e as usize] -= 1;
                    continue;
                }
                if w != k {
                    self.pos[w] = self.pos[k];
                    self.vel[w] = self.vel[k];
                    self.id[w] = id;
                    self.ent[w] = e;
                }
                w += 1;
            }
            if w != n {
                self.pos.truncate(w);
                self.vel.truncate(w);
                self.id.truncate(w);
                self.ent.truncate(w);
                changed = true;
            }
        }
        if !p.emitters.is_empty() {
            let mut out = std::mem::take(&mut p.scratch);
            out.clear();
            let t_end = t + self.world.dt;
            // One more than the ids left: a run that would need it stops with an error.
            let budget = (u32::MAX as u64).saturating_sub(p.ids_given());
            p.emitters
                .emit(t_end, &self.pos, &mut p.live, &p.max, budget, &mut out);
            if (p.ids_given() + out.len() as u64) >= u32::MAX as u64 {
                return Err(crate::backend::error::SimError::Unsupported(format!(
                    "the emitters have given {} particle ids, the most a u32 id can number",
                    p.ids_given()
                )));
            }
            let c = |a: &[f64; 3]| -> V3<T> { [T::of(a[0]), T::of(a[1]), T::of(a[2])] };
            for b in &out {
                let id = p.ids_given() as u32;
                p.births.push(t_end);
                p.birth_entity.push(b.entity);
                self.pos.push(c(&b.position));
                self.vel.push(c(&b.velocity));
                self.id.push(id);
                self.ent.push(b.entity);
            }
            changed |= !out.is_empty();
            p.scratch = out;
        }
        if changed {
            self.list_valid = false;
            self.moved2 = None;
            self.pos2.clear();
            self.bodies.refresh_slots(&self.ent);
        }
        Ok(())
    }

    /// Adds the fields' forces (at the substep's start time) to `force`.
    pub(super) fn apply_fields(&mut self) {
        let Some(p) = self.pour.as_ref() else {
            return;
        };
        let t = p.steps as f64 * self.world.dt;
        self.world
            .fields
            .apply(t, &self.pos, &self.vel, &self.ent, &p.mass, &mut self.force);
    }

    /// The end of a substep: the clock.
    pub(super) fn pour_end(&mut self) {
        if let Some(p) = self.pour.as_mut() {
            p.steps += 1;
        }
    }

    /// The live particles, by ascending id, for a snapshot of a pouring run: the
    /// places in that order, and each one's id and entity.
    pub(super) fn live_order(&self) -> Option<(Vec<u32>, LiveParticles)> {
        let p = self.pour.as_ref().filter(|p| p.changes_count)?;
        let mut order: Vec<u32> = (0..self.id.len() as u32).collect();
        order.sort_unstable_by_key(|&k| self.id[k as usize]);
        let ids: Vec<u32> = order.iter().map(|&k| self.id[k as usize]).collect();
        let entities = ids.iter().map(|&i| p.entity_of(&self.world, i)).collect();
        Some((order, LiveParticles { ids, entities }))
    }
}
