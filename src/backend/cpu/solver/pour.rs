//! The CPU backend's pouring phases (issue 26): at the start of each substep, removal
//! (sinks and lifespans, [`crate::model::removal`]) then emission
//! ([`crate::model::emit`]), and between the forces and the integration the fields
//! ([`crate::model::fields`]; the held ones, and the affine ones where no other field
//! is evaluated every substep, are added by the integration, `solver/integrate.rs`). The rules are the model's; this file only applies them
//! to the solver's sorted arrays; what they carry is `pour_state.rs`'s `PourState`.
//!
//! Removal asks every particle only at a substep where a sink acts or a lifespan ends
//! (the queue of deaths to come, [`crate::model::removal::Deaths`]), and compacts the
//! arrays (positions, velocities, ids, entities) keeping the survivors' order, in place; births are appended at the end with fresh ids. A
//! removal invalidates the Verlet list (the next force pass rebuilds it) and refreshes
//! the bodies' slots; births keep it, joining it as movers' particles do (searched
//! every substep until the next build) while the places after the list's (the
//! build's fast fluid particles, `solver/force_pass.rs`, then the births) are at most
//! `types.rs`'s `MAX_UNLISTED` and no body is dynamic, else they too invalidate it. A scene without emitters, sinks, lifespans or fields has no
//! `PourState` and runs none of this.
//!
//! While a list lives and bounds its places' motion ([`CpuSolver::near_bounded`]),
//! the sinks' scan and the emitters' neighbour gathering ask only the places the list
//! held near a sink's box or an emitter's reach at its build ([`CpuSolver::find_near`])
//! and the places after the list's; else every place.

use super::CpuSolver;
use crate::backend::cpu::types::{MAX_UNLISTED, V3};
use crate::backend::solver::LiveParticles;
use crate::backend::verlet;
use crate::model::real::Real;
use crate::model::{SCAN_BLOCK, any_in_boxes};

impl<T: Real> CpuSolver<T> {
    /// Removal, then emission, at the start of a substep (time `steps · dt`).
    pub(super) fn pour_begin(&mut self) -> Result<(), crate::backend::error::SimError> {
        let bounded = self.near_bounded();
        let Some(p) = self.pour.as_mut() else {
            return Ok(());
        };
        if !p.changes_count {
            return Ok(());
        }
        let t = p.steps as f64 * self.world.dt;
        let (mut removed, mut born) = (false, false);
        let asks = p.removal_begins(t);
        if asks {
            let n = self.pos.len();
            // The first place that may be removed: from a lifespan, the start; from the
            // sinks alone, the first block of places with one in a sink's box.
            let first = if !p.dying.is_empty() {
                Some(0)
            } else {
                match &p.removal.reach {
                    None => Some(0),
                    Some(boxes) => {
                        let scan = |from: usize| {
                            self.pos[from..]
                                .chunks(SCAN_BLOCK)
                                .position(|b| any_in_boxes(boxes, b))
                                .map(|c| from + c * SCAN_BLOCK)
                        };
                        match self.sink_near.as_deref().filter(|_| bounded) {
                            // The list's places near a sink at its build, then the
                            // places after the list's.
                            Some(near) => near
                                .iter()
                                .map(|&k| k as usize)
                                .find(|&k| any_in_boxes(boxes, &self.pos[k..=k]))
                                .or_else(|| scan(self.listed_len)),
                            None => scan(0),
                        }
                    }
                }
            };
            if let Some(first) = first {
                let mut w = first;
                // The survivors born before the last force pass (their forces kept).
                let mut known = self.born_from.min(first);
                // And those the list held.
                let mut held = self.listed_len.min(first);
                for k in first..n {
                    let (id, e) = (self.id[k], self.ent[k]);
                    let dies = p.removes_now(id, e, self.pos[k].map(|c| c.f64()));
                    if dies {
                        p.live[e as usize] -= 1;
                        continue;
                    }
                    if w != k {
                        self.pos[w] = self.pos[k];
                        self.vel[w] = self.vel[k];
                        self.id[w] = id;
                        self.ent[w] = e;
                        // The last forces follow their places, for the next build's
                        // look-ahead (`solver/force_pass.rs`).
                        if k < self.force.len() {
                            self.force[w] = self.force[k];
                        }
                        self.held.move_place(w, k);
                    }
                    w += 1;
                    if k < self.born_from {
                        known = w;
                    }
                    if k < self.listed_len {
                        held = w;
                    }
                }
                if w != n {
                    self.born_from = known;
                    self.listed_len = held;
                    self.pos.truncate(w);
                    self.vel.truncate(w);
                    self.id.truncate(w);
                    self.ent.truncate(w);
                    self.held.truncate(first, w);
                    removed = true;
                }
            }
        }
        if !p.emitters.is_empty() {
            let mut out = std::mem::take(&mut p.scratch);
            out.clear();
            let t_end = t + self.world.dt;
            // One more than the ids left: a run that would need it stops with an error.
            let budget = (u32::MAX as u64).saturating_sub(p.ids_given());
            p.track(t_end, self.bodies.bodies());
            // Their neighbours: the places near their reach at the list's build and
            // those after the list's, while the list bounds them; else every place.
            let near: Option<Vec<V3<T>>> = self
                .emit_near
                .as_deref()
                .filter(|_| bounded && !removed)
                .map(|near| {
                    let after = &self.pos[self.listed_len..];
                    let mut few = Vec::with_capacity(near.len() + after.len());
                    few.extend(near.iter().map(|&k| self.pos[k as usize]));
                    few.extend_from_slice(after);
                    few
                });
            let pos = near.as_deref().unwrap_or(&self.pos);
            p.emitters
                .emit(t_end, pos, &mut p.live, &p.max, budget, &mut out);
            if (p.ids_given() + out.len() as u64) >= u32::MAX as u64 {
                return Err(crate::backend::error::SimError::Unsupported(format!(
                    "the emitters have given {} particle ids, the most a u32 id can number",
                    p.ids_given()
                )));
            }
            let c = |a: &[f64; 3]| -> V3<T> { [T::of(a[0]), T::of(a[1]), T::of(a[2])] };
            for b in &out {
                let id = p.record_birth(b.entity, t_end);
                self.pos.push(c(&b.position));
                self.vel.push(c(&b.velocity));
                self.id.push(id);
                self.ent.push(b.entity);
            }
            self.held.born(out.len());
            born = !out.is_empty();
            p.scratch = out;
        }
        // Births alone keep a valid list: they join it as movers' particles do
        // (searched every substep, `mover_forces`) until the next build, while they
        // are few and no body is dynamic (no mover, no body slot moves).
        let joined = !removed
            && self.listed
            && self.list_valid
            && !self.bodies.active()
            && self.mover_places.is_empty()
            && self.pos.len() - self.listed_len.min(self.pos.len()) <= MAX_UNLISTED;
        if (removed || born) && !joined {
            self.list_valid = false;
            self.moved2 = None;
            self.pos2.clear();
            self.bodies.refresh_slots(&self.ent);
        }
        Ok(())
    }

    /// At a list's build (its places `0..listed_len` as they are now): those near a
    /// sink's box ([`crate::model::removal::Removal::reach`]) and those near an
    /// emitter's reach ([`crate::model::emit::Emitters::reaches`]), each box grown by
    /// half the skin, for [`Self::near_bounded`]; `None` where there are no such boxes.
    pub(super) fn find_near(&mut self) {
        let pour = self.pour.as_ref().filter(|p| p.changes_count);
        let sinks = pour.and_then(|p| p.removal.reach.clone());
        let emitters = pour
            .filter(|p| !p.emitters.is_empty())
            .and_then(|p| p.emitters.reaches());
        self.sink_near = sinks.map(|b| self.near(&b));
        self.emit_near = emitters.map(|b| self.near(&b));
    }

    /// The places `0..listed_len` within half the skin of one of `boxes` (lower and
    /// upper corners, length).
    fn near(&self, boxes: &[[[f64; 3]; 2]]) -> Vec<u32> {
        // Past the rebuild test's limit (half the skin, less its margin) and the
        // rounding of its measure.
        let grow = 0.5 * self.skin;
        let grown: Vec<[[f64; 3]; 2]> = boxes
            .iter()
            .map(|[lo, hi]| [lo.map(|x| x - grow), hi.map(|x| x + grow)])
            .collect();
        let mut near = Vec::new();
        for (b, block) in self.pos[..self.listed_len].chunks(SCAN_BLOCK).enumerate() {
            if any_in_boxes(&grown, block) {
                let lo = b * SCAN_BLOCK;
                near.extend(
                    (lo..lo + block.len())
                        .filter(|&k| any_in_boxes(&grown, &self.pos[k..=k]))
                        .map(|k| k as u32),
                );
            }
        }
        near
    }

    /// Whether the places the list holds that may lie in a sink's box or an emitter's
    /// reach now are those [`Self::find_near`] found at its build (`sink_near`,
    /// `emit_near`): the last integration
    /// measured every listed place closer than the rebuild test's limit to its place
    /// at the build (each coordinate then within half the skin of it). Where not,
    /// every place is scanned.
    fn near_bounded(&self) -> bool {
        let limit = 0.5 * self.skin * verlet::REBUILD_MARGIN;
        let measured = self.moved2.is_some_and(|m| m < limit * limit);
        let held = self.list_valid && self.pos2.len() == self.listed_len;
        self.listed && held && measured && self.listed_len <= self.pos.len()
    }

    /// The fields' forces at the substep's start time: those evaluated every substep
    /// added to `force` (in `f32` with the run's constants, `fast_fields`), the held
    /// ones readied ([`crate::model::fields::Held::update`]); the held forces, and the
    /// affine sum where it is all the every-substep pass would add (`fold_affine`), are
    /// left to the integration (`solver/integrate.rs`), which folds them into each
    /// force in the same order.
    pub(super) fn apply_fields(&mut self) {
        let Some(p) = self.pour.as_ref() else {
            return;
        };
        let t = p.steps as f64 * self.world.dt;
        let fields = &self.world.fields;
        let every = fields.fields.iter().any(|f| !fields.holds(&f.desc));
        if every && self.fold_affine.is_none() {
            fields.apply_with(
                &self.fast_fields,
                t,
                &self.pos,
                &self.vel,
                &self.ent,
                &p.mass,
                &mut self.force,
                self.level,
            );
        }
        self.held
            .update(p.steps, t, &self.pos, &self.vel, &self.ent, self.level);
        self.fold_now = true;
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
