//! The world model: one description of what is simulated, built from a scene and shared
//! by every backend.
//!
//! Entry points: [`World::from_scene`] (resolve a [`SceneDesc`] into entities, the
//! interaction rules, the grid, the walls and the initial particle state),
//! [`World::fixed_bytes`] (the particle-count-independent part of what a backend
//! allocates, see [`crate::backend::memory`]), and [`Integrator`]. Backends (`crate::backend::cpu`, `crate::backend::gpu`) own
//! the evolving state; the world is read-only.
//!
//! Particles are numbered in scene order: fluids in file order, each fluid's particles
//! in file order, then the objects in file order, each object's particles in its
//! voxelization's order (x fastest, then y, then z, in object space). That number is a
//! particle's id; it survives every reordering and is the `particleId` of the `.pdc`
//! files. Fluid ids do not depend on the objects. Particles an `<Emitter>` pours
//! (issue 26, [`crate::model::emit`]) take the next ids after all of these, in birth
//! order; an id is never reused.
//!
//! Objects (rigid bodies, thesis §2.2 and §2.3.2): each `<Object>` is filled with
//! particles by [`crate::bodies::body::body_from_object`]; the world keeps, per object, a
//! [`BodyInit`] (the initial [`RigidBody`], whose `points` are the body-space particle
//! offsets from the centre of mass, and the object's mesh for the output's `Geo`
//! folder). An object is an entity of kind [`EntityKind::Object`] whose particles each
//! carry `Mass / particle count`.
//!
//! Grid cell size: the largest cut-off of any interaction rule, and, when bodies can
//! collide with each other (two objects or more, one of them dynamic), at least the
//! largest object `ParticleSize` too: two object particles touch when closer than the
//! sum of their radii (`ParticleSize / 2` each), and the body–body contact search uses
//! the same 27-cell neighbourhood as the forces ([`World::contact_distance`]).

use crate::bodies::body::{RigidBody, RigidBodyError, body_from_object, object_mesh};
use crate::geometry::mesh::Mesh;
use crate::model::forces::EntityKind;
use crate::model::forces::{DEFAULT_TABLE_SAMPLES, ForceEval, InteractionRules};
use crate::model::grid::GridParams;
use crate::model::walls::Walls;
use crate::scene::SceneDesc;
use std::sync::Arc;

/// Explicit time integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Integrator {
    /// The thesis's explicit Euler: `x += v dt` with the old `v`, then `v += a dt`.
    #[default]
    Explicit,
    /// Semi-implicit (symplectic) Euler: `v += a dt`, then `x += v dt` with the new `v`.
    SemiImplicit,
}

impl std::fmt::Display for Integrator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Integrator::Explicit => "explicit",
            Integrator::SemiImplicit => "semi-implicit",
        })
    }
}

impl std::str::FromStr for Integrator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "explicit" => Ok(Integrator::Explicit),
            "semi-implicit" | "semiimplicit" | "symplectic" => Ok(Integrator::SemiImplicit),
            _ => Err(format!(
                "integrator `{s}`: expected `explicit` or `semi-implicit`"
            )),
        }
    }
}

/// Errors building a world from a valid scene.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error(
        "scene `{scene}` needs about {needed} bytes ({particles} particles × {per_particle} bytes + {fixed} bytes of tables and grid) on the {backend} backend, more than the {limit} bytes allowed ({rule})"
    )]
    TooLarge {
        scene: String,
        backend: String,
        particles: usize,
        per_particle: usize,
        fixed: usize,
        needed: u64,
        limit: u64,
        rule: String,
    },
    #[error("scene `{scene}`: {source}")]
    Body {
        scene: String,
        #[source]
        source: RigidBodyError,
    },
    /// A dynamic object whose particles (at its initial transform) start outside the
    /// container: the walls would push it in at the first substep. Static objects are
    /// not checked: the walls never act on them (a post may stand through a wall).
    #[error(
        "scene `{scene}`: object `{object}` (dynamic): {outside}, and would push it in at the first substep; move it inside (InitialPosition, InitialRotation, UniformScale), or widen the <Environment>"
    )]
    OutsideContainer {
        scene: String,
        object: String,
        outside: Box<crate::scene::Outside>,
    },
    #[error("scene `{scene}`: {count} particles is more than the {limit} a particle id can number")]
    TooManyParticles {
        scene: String,
        count: usize,
        limit: usize,
    },
}

impl WorldError {
    /// The error with where the scene file at `path` declares what it is about, for an
    /// object's error (its mesh, voxelization or inertia: `Filename` or `Shape`; its
    /// start outside the container: `InitialPosition`): `file:line:column: <Object
    /// Name="…"> attribute `…` = "…": …`. Other errors, or a file that no longer parses,
    /// as they are.
    pub fn located(self, path: &std::path::Path) -> LocatedWorldError {
        let at = match &self {
            WorldError::Body { source, .. } => {
                crate::scene::parse::object_context(path, source.object_name())
            }
            WorldError::OutsideContainer { object, .. } => {
                crate::scene::parse::object_attr_context(path, object, &["InitialPosition"])
            }
            _ => None,
        };
        match (at, &self) {
            (Some(at), WorldError::OutsideContainer { .. }) => {
                LocatedWorldError::OneLine { at, error: self }
            }
            (Some(at), _) => LocatedWorldError::At { at, source: self },
            (None, _) => LocatedWorldError::Unplaced(self),
        }
    }
}

/// A [`WorldError`] with where the scene file declares what it is about
/// ([`WorldError::located`]).
#[derive(Debug, thiserror::Error)]
pub enum LocatedWorldError {
    /// No place to give: the error as it is.
    #[error(transparent)]
    Unplaced(WorldError),
    /// The place (`file:line:column: <Object …> attribute …`), caused by the error.
    #[error("{at}")]
    At {
        at: String,
        #[source]
        source: WorldError,
    },
    /// The place and the error as one message (no cause of its own).
    #[error("{at}: {error}")]
    OneLine { at: String, error: WorldError },
}

/// One entity: a fluid or an object.
#[derive(Debug, Clone, PartialEq)]
pub struct Entity {
    pub name: String,
    pub kind: EntityKind,
    /// Id of the entity's first particle; its particles are `first..first + count`.
    pub first: u32,
    pub count: u32,
    /// Mass of each of its particles (mass).
    pub particle_mass: f64,
}

/// One object's rigid body as the scene starts, and what the output needs of it.
#[derive(Debug, Clone)]
pub struct BodyInit {
    /// The initial state: centre of mass, orientation, velocities, mass, inertia,
    /// attenuations; its `points` are the particles' body-space offsets from the centre
    /// of mass (length), in particle-id order.
    pub body: RigidBody,
    /// The object's entity index (fluids come first).
    pub entity: u32,
    /// Id of the body's first particle; its particles are `first..first + count`.
    pub first: u32,
    pub count: u32,
    /// Contact radius of each particle (length): `ParticleSize / 2`. The fill spaces
    /// the *scaled* particles `ParticleSize` apart, so this is a world-space radius.
    pub radius: f64,
    /// `UniformScale` (dimensionless), as the `.sim` files report it.
    pub uniform_scale: f64,
    /// The object's mesh, object space, unscaled (a primitive's or the OBJ file's):
    /// written once to `<SceneName>Geo/<ObjectName>.obj`.
    pub mesh: Arc<Mesh>,
}

/// Settings that shape the world (not the scene's physics).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldOptions {
    /// Substeps per frame; `None` keeps the scene's `Substeps`.
    pub substeps: Option<u32>,
    /// How forces are evaluated. An analytic world still carries tables (the GPU and
    /// `check` use them), sampled at [`DEFAULT_TABLE_SAMPLES`].
    pub force_eval: ForceEval,
}

/// Everything a backend needs to simulate a scene.
#[derive(Debug, Clone)]
pub struct World {
    /// The scene as parsed, less its fluids' particle arrays (`positions` empty: the
    /// world's [`World::positions`] holds them, by particle id).
    pub scene: SceneDesc,
    /// Fluids in file order, then objects in file order.
    pub entities: Vec<Entity>,
    /// The resolved interaction dictionary with its sampled tables.
    pub rules: InteractionRules,
    /// How forces are evaluated (table size or analytic).
    pub force_eval: ForceEval,
    /// The hashed grid's parameters.
    pub grid: GridParams,
    /// The container, if the scene has an `<Environment>`.
    pub walls: Option<Walls>,
    /// Gravity (length/time²).
    pub gravity: [f64; 3],
    /// Substeps per frame.
    pub substeps: u32,
    /// Time step of one substep (seconds).
    pub dt: f64,
    /// Initial positions (length), by particle id. Empty once a solver has copied
    /// them and [`World::release_initial_state`] ran (a run does not keep them).
    pub positions: Vec<[f64; 3]>,
    /// Initial velocities (length/time), by particle id; released like `positions`.
    pub velocities: Vec<[f64; 3]>,
    /// Entity index of each particle, by particle id.
    pub entity_of: Vec<u32>,
    /// Number of fluid entities: entities `0..fluid_count` are fluids, the rest objects.
    pub fluid_count: usize,
    /// One per object, in scene order (object `k` is entity `fluid_count + k`).
    pub bodies: Vec<BodyInit>,
    /// The scene's `<Field>`s, resolved against the entities.
    pub fields: crate::model::fields::Fields,
}

impl World {
    /// Resolves a validated scene: fluids' particles first, then each object's
    /// voxelization (see the module documentation). Errors name the scene and, for an
    /// object that cannot be built, the object, the value and the rule.
    pub fn from_scene(mut scene: SceneDesc, options: WorldOptions) -> Result<World, WorldError> {
        let mut built = Vec::with_capacity(scene.objects.len());
        for o in &scene.objects {
            let wrap = |source| WorldError::Body {
                scene: scene.name.clone(),
                source,
            };
            let (body, vox) = body_from_object(o).map_err(wrap)?;
            for w in &vox.warnings {
                log::warn!("object `{}`: {w}", o.name);
            }
            // The mesh again, for the output's Geo folder (an OBJ is read a second time;
            // body_from_object keeps only the fill).
            let mesh = object_mesh(&o.shape).map_err(|source| {
                wrap(RigidBodyError::Mesh {
                    name: o.name.clone(),
                    source,
                })
            })?;
            if o.is_dynamic
                && let Some(env) = &scene.environment
                && let Some(outside) = env.outside(body.world_points().iter().map(|p| p.to_array()))
            {
                return Err(WorldError::OutsideContainer {
                    scene: scene.name.clone(),
                    object: o.name.clone(),
                    outside: Box::new(outside),
                });
            }
            built.push((body, mesh));
        }
        let total =
            scene.fluid_particle_count() + built.iter().map(|(b, _)| b.points.len()).sum::<usize>();
        if total >= u32::MAX as usize {
            return Err(WorldError::TooManyParticles {
                scene: scene.name.clone(),
                count: total,
                limit: u32::MAX as usize - 1,
            });
        }
        let fluid_count = scene.fluids.len();
        let mut entities = Vec::with_capacity(fluid_count + built.len());
        let mut positions = Vec::with_capacity(total);
        let mut velocities = Vec::with_capacity(total);
        let mut entity_of = Vec::with_capacity(total);
        for (e, f) in scene.fluids.iter_mut().enumerate() {
            entities.push(Entity {
                name: f.name.clone(),
                kind: EntityKind::Fluid,
                first: positions.len() as u32,
                count: f.positions.len() as u32,
                particle_mass: f.particle_mass,
            });
            velocities.extend(std::iter::repeat_n(f.initial_speed, f.positions.len()));
            entity_of.extend(std::iter::repeat_n(e as u32, f.positions.len()));
            // The world keeps the only copy: the scene's own array is freed here
            // (`World::scene`'s fluids have empty `positions`).
            positions.extend_from_slice(&std::mem::take(&mut f.positions));
        }
        let mut bodies = Vec::with_capacity(built.len());
        for ((body, mesh), o) in built.into_iter().zip(&scene.objects) {
            let e = entities.len() as u32;
            let first = positions.len() as u32;
            let count = body.points.len() as u32;
            entities.push(Entity {
                name: o.name.clone(),
                kind: EntityKind::Object,
                first,
                count,
                particle_mass: body.mass / count as f64,
            });
            for p in body.world_points() {
                positions.push(p.to_array());
                velocities.push(body.velocity_at(p).to_array());
                entity_of.push(e);
            }
            bodies.push(BodyInit {
                body,
                entity: e,
                first,
                count,
                radius: 0.5 * o.particle_size,
                uniform_scale: o.uniform_scale,
                mesh: Arc::new(mesh),
            });
        }
        // A fluid that starts empty but has an emitter interacts once it pours.
        let counts: Vec<usize> = entities
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let pours = scene
                    .fluids
                    .get(k)
                    .is_some_and(|f| !f.pour.emitters.is_empty());
                (e.count as usize).max(pours as usize)
            })
            .collect();
        let samples = match options.force_eval {
            ForceEval::Table(n) => n,
            ForceEval::Analytic => DEFAULT_TABLE_SAMPLES,
        };
        let rules = InteractionRules::from_scene(&scene, &counts, samples);
        let (lo, hi) = match scene.environment.as_ref() {
            Some(env) => (env.min(), env.max()),
            None => bounding_box(&positions),
        };
        let contact = contact_distance(&bodies);
        let grid = GridParams::new(rules.max_cutoff.max(contact), total, lo, hi);
        let walls = scene.environment.as_ref().map(|env| Walls {
            min: env.min(),
            max: env.max(),
            normal_attenuation: env.normal_attenuation,
            tangent_attenuation: env.tangent_attenuation,
        });
        let names: Vec<&str> = entities.iter().map(|e| e.name.as_str()).collect();
        let substeps = options.substeps.unwrap_or(scene.substeps).max(1);
        let fields =
            crate::model::fields::Fields::of(&scene.fields, &names).with_substeps(substeps);
        let dt = 1.0 / (scene.frames_per_second * substeps as f64);
        Ok(World {
            gravity: scene.gravity,
            scene,
            entities,
            rules,
            force_eval: options.force_eval,
            grid,
            walls,
            substeps,
            dt,
            positions,
            velocities,
            entity_of,
            fluid_count,
            bodies,
            fields,
        })
    }

    /// True when some object is dynamic: only then does a backend run the rigid-body
    /// passes (a scene with static objects only runs the fluid substep unchanged).
    pub fn has_dynamic_bodies(&self) -> bool {
        self.bodies.iter().any(|b| b.body.is_dynamic)
    }

    /// Whether the particle count can change over the run: some fluid has an emitter,
    /// or a sink or a lifespan removes particles ([`crate::model::removal::Removal`]).
    /// The backends then keep a pouring state (each particle's id and birth), and
    /// `check` counts it in the run's state: both ask here.
    pub fn count_changes(&self) -> bool {
        self.scene
            .fluids
            .iter()
            .any(|f| !f.pour.emitters.is_empty())
            || !crate::model::removal::Removal::of(&self.scene, self.entities.len()).is_empty()
    }

    /// The largest distance (length) at which two particles of different objects touch
    /// (the sum of their radii), or 0 when no two bodies can collide (fewer than two
    /// objects, or none dynamic). The grid's cell covers it.
    pub fn contact_distance(&self) -> f64 {
        contact_distance(&self.bodies)
    }

    /// Number of particles (still known after [`World::release_initial_state`]).
    pub fn particle_count(&self) -> usize {
        self.entity_of.len()
    }

    /// The most particles alive at once over a run of `frames` frames (issue 26): each
    /// fluid's own particles plus every birth its emitters owe by the run's end
    /// ([`crate::model::emit::most_due`]), at most its `MaxParticles` (or its own count, if
    /// more), and the objects' particles. An upper bound: sinks and lifespans are not
    /// counted. Without emitters, [`Self::particle_count`].
    pub fn peak_particle_count(&self, frames: u32) -> usize {
        let end = frames as f64 / self.scene.frames_per_second;
        let mut n = self.particle_count();
        for (f, fluid) in self.scene.fluids.iter().enumerate() {
            let own = self.entities[f].count as u64;
            let peak = fluid_peak(fluid, own, end);
            n = n.saturating_add((peak - own) as usize);
        }
        n
    }

    /// The most ids the emitters give over a run of `frames` frames (issue 26): what a
    /// pouring run's state records a birth for. A fluid nothing removes (no lifespan, no
    /// sink acting on it) is born into at most up to its peak ([`fluid_peak`]); one
    /// with removal, every birth its emitters owe by the run's end
    /// ([`crate::model::emit::most_due`]). `None` when that has no bound known before
    /// the run: a speed-driven emitter on a fluid something removes.
    pub fn births_bound(&self, frames: u32) -> Option<u64> {
        let end = frames as f64 / self.scene.frames_per_second;
        let removal = crate::model::removal::Removal::of(&self.scene, self.entities.len());
        let mut total = 0u64;
        for (f, fluid) in self.scene.fluids.iter().enumerate() {
            if fluid.pour.emitters.is_empty() {
                continue;
            }
            let removed = removal.lifespans[f].is_some() || !removal.sinks[f].is_empty();
            let births = if removed {
                let mut b = 0u64;
                for e in &fluid.pour.emitters {
                    b = b.checked_add(crate::model::emit::most_due(e, end))?;
                }
                if b == u64::MAX {
                    return None;
                }
                b
            } else {
                let own = self.entities[f].count as u64;
                fluid_peak(fluid, own, end) - own
            };
            total = total.saturating_add(births);
        }
        Some(total)
    }

    /// Initial positions (length) of fluid `i` (scene order), a slice of
    /// [`World::positions`] (the scene's own arrays moved there); empty for no such fluid
    /// or once released.
    pub fn fluid_positions(&self, i: usize) -> &[[f64; 3]] {
        let Some(e) = self.entities.get(i).filter(|e| e.kind == EntityKind::Fluid) else {
            return &[];
        };
        let (a, b) = (e.first as usize, (e.first + e.count) as usize);
        self.positions.get(a..b).unwrap_or(&[])
    }

    /// Frees the initial positions and velocities (48 bytes a particle): a backend
    /// that has copied them into its own state calls this so that a run does not keep
    /// a second copy of the state (see [`crate::backend::memory`]).
    pub fn release_initial_state(&mut self) {
        self.positions = Vec::new();
        self.velocities = Vec::new();
    }

    /// Frame duration (seconds).
    pub fn frame_time(&self) -> f64 {
        1.0 / self.scene.frames_per_second
    }

    /// Bytes of tables and grid that do not scale with the particle count.
    pub fn fixed_bytes(&self) -> usize {
        self.rules.tables.values.len() * 4
            + self.rules.rules.len() * std::mem::size_of::<crate::model::forces::PairRule>()
            + (self.grid.bucket_count as usize + 1) * 4 * 2
    }
}

/// See [`World::contact_distance`].
fn contact_distance(bodies: &[BodyInit]) -> f64 {
    if bodies.len() < 2 || !bodies.iter().any(|b| b.body.is_dynamic) {
        return 0.0;
    }
    2.0 * bodies.iter().map(|b| b.radius).fold(0.0, f64::max)
}

/// The bounding box of points (length); a unit box at the origin for none.
pub fn bounding_box(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    if points.is_empty() {
        return ([0.0; 3], [1.0; 3]);
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The most particles `fluid` has at once up to time `end` (seconds) of a run: its
/// `own` initial particles plus every birth its emitters owe by then
/// ([`crate::model::emit::most_due`]: unbounded for a speed-driven one), at most its `MaxParticles` (or `own`, if more). An
/// upper bound: sinks and lifespans are not counted. [`World::peak_particle_count`]
/// sums it; [`crate::recorded`] bounds a recorded pouring frame's count with it.
pub fn fluid_peak(fluid: &crate::scene::FluidDesc, own: u64, end: f64) -> u64 {
    let births: u64 = fluid
        .pour
        .emitters
        .iter()
        .map(|e| crate::model::emit::most_due(e, end))
        .fold(0u64, u64::saturating_add);
    if births == 0 {
        return own;
    }
    match fluid.pour.max_particles {
        Some(m) => own.saturating_add(births).min((m as u64).max(own)),
        None => own.saturating_add(births),
    }
}
