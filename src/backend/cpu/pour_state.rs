//! What the CPU backend's pouring passes (issue 26; `solver/pour.rs`) carry from
//! substep to substep: the emitters, the removal rules (sinks and lifespans), the live
//! counts and every emitted id's birth, with their save and restore. A scene without
//! emitters, sinks, lifespans or fields has no [`PourState`].

use crate::backend::state_bytes::{StateReader, StateWriter};
use crate::bodies::body::RigidBody;
use crate::model::emit::{Birth, Emitters, Pose};
use crate::model::removal::{Deaths, Removal};
use crate::world::World;

/// What the passes carry from substep to substep.
#[derive(Debug, Clone)]
pub(crate) struct PourState {
    pub(crate) emitters: Emitters,
    pub(crate) removal: Removal,
    /// Whether the particle count can change (an emitter, a sink or a lifespan).
    pub(crate) changes_count: bool,
    /// By entity: `MaxParticles` (fluids with a limit).
    pub(crate) max: Vec<Option<u32>>,
    /// By entity: live particles.
    pub(crate) live: Vec<u32>,
    /// Particles of the scene itself (ids below are born at time 0).
    pub(crate) initial: u32,
    /// Birth time (seconds) of each emitted id, `initial + k` at `k`.
    pub(crate) births: Vec<f64>,
    /// Entity of each emitted id, `initial + k` at `k`.
    pub(crate) birth_entity: Vec<u32>,
    /// Substeps run so far (the time is `steps · dt`).
    pub(crate) steps: u64,
    /// Each entity's particle mass (mass), for the fields.
    pub(crate) mass: Vec<f64>,
    pub(crate) scratch: Vec<Birth>,
    /// The lifespans' deaths to come (derived from the live particles: not saved).
    pub(crate) deaths: Deaths,
    /// The ids the lifespans remove at this substep (scratch, ascending).
    pub(crate) dying: Vec<u32>,
}

impl PourState {
    /// The state of a world at time 0; `None` when it neither pours nor has fields.
    pub(crate) fn of(world: &World) -> Option<Box<PourState>> {
        let mut emitters = Emitters::of(&world.scene);
        emitters.dt = world.dt;
        for (k, b) in world.bodies.iter().enumerate() {
            emitters.attach_body(
                k,
                &b.mesh,
                b.uniform_scale,
                b.body.origin_offset.to_array(),
                pose(&b.body),
            );
        }
        let removal = Removal::of(&world.scene, world.entities.len());
        if emitters.is_empty() && removal.is_empty() && world.fields.is_empty() {
            return None;
        }
        let deaths = Deaths::of_live(
            &removal,
            world
                .entity_of
                .iter()
                .enumerate()
                .map(|(id, &e)| (id as u32, e, 0.0)),
        );
        Some(Box::new(PourState {
            deaths,
            dying: Vec::new(),
            changes_count: world.count_changes(),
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

    /// Birth time (seconds) of particle `id` (0 for the scene's own).
    pub(crate) fn birth_of(&self, id: u32) -> f64 {
        id.checked_sub(self.initial)
            .and_then(|k| self.births.get(k as usize).copied())
            .unwrap_or(0.0)
    }

    /// The entity of particle `id` (any id ever given).
    pub(crate) fn entity_of(&self, world: &World, id: u32) -> u32 {
        match id.checked_sub(self.initial) {
            Some(k) => self.birth_entity[k as usize],
            None => world.entity_of[id as usize],
        }
    }

    /// Appends the state a resumed run needs (after the solver's own).
    pub(crate) fn save(&self, w: &mut StateWriter) {
        w.u64(self.steps);
        for e in &self.emitters.list {
            w.u64(e.births);
            if e.tracks() {
                w.f64(e.distance);
                e.last.iter().for_each(|&x| w.f64(x));
            }
        }
        w.u64(self.births.len() as u64);
        for (&t, &e) in self.births.iter().zip(&self.birth_entity) {
            w.f64(t);
            w.u32(e);
        }
    }

    /// Reads what [`Self::save`] wrote; `live` from the restored entities.
    pub(crate) fn restore(&mut self, r: &mut StateReader, ent: &[u32]) -> Result<(), String> {
        let steps = r.u64("the substep count")?;
        let mut emitted = Vec::with_capacity(self.emitters.list.len());
        for e in &self.emitters.list {
            let b = r.u64("an emitter's births")?;
            let moved = if e.tracks() {
                let d = r.f64("an emitter's distance moved")?;
                let mut last = [0.0; 3];
                for x in &mut last {
                    *x = r.f64("an emitter's body place")?;
                }
                Some((d, last))
            } else {
                None
            };
            emitted.push((b, moved));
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
        for (e, (b, moved)) in self.emitters.list.iter_mut().zip(emitted) {
            e.births = b;
            if let Some((d, last)) = moved {
                e.distance = d;
                e.last = last;
            }
        }
        self.births = births;
        self.birth_entity = birth_entity;
        self.live.iter_mut().for_each(|c| *c = 0);
        for &e in ent {
            self.live[e as usize] += 1;
        }
        Ok(())
    }

    /// The deaths to come of the live particles `id` (entities `ent`): after
    /// [`Self::restore`].
    pub(crate) fn requeue(&mut self, id: &[u32], ent: &[u32]) {
        let births: Vec<f64> = id.iter().map(|&i| self.birth_of(i)).collect();
        self.deaths = Deaths::of_live(
            &self.removal,
            id.iter()
                .zip(ent)
                .zip(births)
                .map(|((&i, &e), b)| (i, e, b)),
        );
    }

    /// The emitters on bodies take the bodies' poses at the start of the substep that
    /// ends at `t` (seconds).
    pub(crate) fn track(&mut self, t: f64, bodies: &[RigidBody]) {
        if self.emitters.tracks() {
            let poses: Vec<Pose> = bodies.iter().map(pose).collect();
            self.emitters.track(t, &poses);
        }
    }

    /// The start of removal at the substep starting at `t` (seconds): the lifespans'
    /// deaths due then, from the queue, into [`Self::dying`]. Whether any particle must
    /// be asked ([`Self::removes_now`]): a sink acts or a lifespan ends.
    pub(crate) fn removal_begins(&mut self, t: f64) -> bool {
        self.dying.clear();
        if self.removal.is_empty() {
            return false;
        }
        self.deaths.due(&self.removal, t, &mut self.dying);
        !self.dying.is_empty() || self.removal.any_sinks()
    }

    /// Whether particle `id` of entity `entity` at `x` (length) is removed at the
    /// substep [`Self::removal_begins`] began: [`Removal::removes`], its lifespan
    /// part from the queue.
    #[inline]
    pub(crate) fn removes_now(&self, id: u32, entity: u32, x: [f64; 3]) -> bool {
        (!self.dying.is_empty() && self.dying.binary_search(&id).is_ok())
            || (self.removal.near_sinks(x) && self.removal.in_sinks(entity, x))
    }

    /// Records a birth of `entity` at `t` (seconds): its birth time, its entity and
    /// its death to come. Its id (the next one given).
    pub(crate) fn record_birth(&mut self, entity: u32, t: f64) -> u32 {
        let id = self.ids_given() as u32;
        self.births.push(t);
        self.birth_entity.push(entity);
        self.deaths.push(&self.removal, id, entity, t);
        id
    }

    /// Ids given so far (the scene's own and every birth).
    pub(crate) fn ids_given(&self) -> u64 {
        self.initial as u64 + self.births.len() as u64
    }
}

/// A body's pose and velocity, for the emitters on it.
fn pose(b: &RigidBody) -> Pose {
    Pose {
        position: b.position,
        orientation: b.orientation,
        linear_velocity: b.linear_velocity,
        angular_velocity: b.angular_velocity,
    }
}
