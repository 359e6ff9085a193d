//! The CPU solver (layer 4 of `src/backend/cpu.rs`'s table): [`CpuSolver`], its state
//! (sorted order, structure of arrays), construction, the sort, snapshots and the
//! [`Solver`] implementation whose [`Solver::substep`] runs the phases. The phases are
//! `impl CpuSolver` blocks in the child files, each importing this one, which names none
//! of them: `solver/force_pass.rs` (neighbours and forces), `solver/pour.rs` (removal,
//! emission, fields), `solver/integrate.rs` (the integration).

use crate::backend::error::SimError;
use crate::backend::rigid_pass::{ContactCandidates, RigidPass};
use crate::backend::solver::{PairMode, Snapshot, Solver, SolverOptions};
use crate::backend::state_bytes::{StateReader, StateWriter};
use crate::backend::verlet::{self, NeighbourList};
use crate::model::forces::{ForceEval, NO_FUNCTION};
use crate::model::grid::{CountingSort, GridParams};
use crate::model::real::Real;
use crate::simd::Level;
use crate::world::World;
use rayon::prelude::*;

use super::cluster;
use super::motion::WallsT;
use super::pair::f32x3;
use super::pour_state::PourState;
use super::types::V3;

mod force_pass;
mod integrate;
mod pour;

/// Whether a CPU run of `world` with `options` takes the cluster-pair force pass
/// ([`cluster`]) at the SIMD level `SOFTSUB_SIMD` leaves it ([`crate::simd::chosen`]):
/// pair-once, `f32`, one entity with a sampled function, a vector level.
pub fn clusters_apply(world: &World, options: &SolverOptions) -> bool {
    options.pair_mode == PairMode::PairOnce
        && options.precision == crate::backend::solver::Precision::F32
        && vectorised(world, crate::simd::chosen(), options.pair_mode)
}

/// Whether the listed force pass of `world` can run at `level` (in `f32`) in `mode`:
/// sampled functions, some rule in force, a vector level, and one entity unless
/// pair-once (the cluster pass takes a rule per entity pair; the gather rows one rule).
fn vectorised(world: &World, level: Level, mode: PairMode) -> bool {
    let rules = &world.rules;
    (rules.entity_count == 1 || mode == PairMode::PairOnce)
        && world.force_eval != ForceEval::Analytic
        && rules.rules.iter().any(|r| r.function != NO_FUNCTION)
        && level != Level::Scalar
}

/// The CPU backend. State in sorted order, structure of arrays.
#[derive(Clone)]
pub struct CpuSolver<T: Real> {
    world: World,
    options: SolverOptions,
    /// Positions (length), sorted order.
    pos: Vec<V3<T>>,
    /// Velocities (length/time), sorted order.
    vel: Vec<V3<T>>,
    /// Particle id (scene order index) of each sorted place.
    id: Vec<u32>,
    /// Entity of each sorted place.
    ent: Vec<u32>,
    /// Force on each sorted place (mass·length/time²).
    force: Vec<V3<T>>,
    inv_mass: Vec<T>,
    walls: Option<WallsT<T>>,
    gravity: V3<T>,
    /// Entities `0..fluid_count` are fluids and integrate; the rest are objects.
    fluid_count: u32,
    /// The rigid bodies and their passes.
    bodies: RigidPass,
    // Scratch, reused every substep.
    /// The counting sort's scratch, order and bucket starts.
    sort: CountingSort,
    pos2: Vec<V3<T>>,
    vel2: Vec<V3<T>>,
    id2: Vec<u32>,
    ent2: Vec<u32>,
    buffers: Vec<Vec<V3<T>>>,
    pending: Vec<Snapshot>,
    /// The Verlet list (used when no body is dynamic), see [`crate::backend::verlet`].
    list: NeighbourList,
    /// The cluster-pair list, built instead of `list` where the cluster pass applies
    /// ([`CpuSolver::clustered`]), see [`cluster`].
    clusters: cluster::ClusterList,
    /// Whether the last build made `clusters` (else `list`).
    built_clusters: bool,
    /// The grid the list is built on (cells of the cut-off plus the skin).
    list_grid: GridParams,
    /// Skin (length).
    skin: f64,
    /// Whether `list` matches the current sorted order; `pos2` then holds the
    /// positions at its build.
    list_valid: bool,
    /// Times the list was built.
    rebuilds: u64,
    /// The largest squared displacement (length²) since the list's build as the last
    /// integration measured it on its way (`None`: unknown, the rebuild test measures
    /// it; the integration leaves it unknown where dynamic bodies place particles after
    /// it). Taken by the next rebuild test.
    moved2: Option<f64>,
    /// The SIMD level of the vector kernels ([`vector`], [`cluster`]; see
    /// [`CpuSolver::set_level`]); [`Level::Scalar`] runs the scalar passes.
    level: Level,
    /// Whether substeps run through the Verlet list (default) or sort and search every
    /// substep (see [`CpuSolver::set_listed`]).
    listed: bool,
    /// Whether each entity is a mover at the list's last build: a dynamic body fast
    /// enough to end the list's life within [`MOVER_LIFE`](crate::backend::cpu::MOVER_LIFE) substeps, whose particles
    /// the list leaves out, their pairs searched every substep instead (`solver/force_pass.rs`).
    movers: Vec<bool>,
    /// The movers' places (sorted order), ascending.
    mover_places: Vec<u32>,
    /// With movers, for each place `i` (and `n`), the first place at or after `i`
    /// that the list holds (`n` if none): the movers' search skips their runs at once.
    next_listed: Vec<u32>,
    /// With movers, the box (length; lowest and highest corner) holding every particle
    /// the list holds while it lives, grown by the largest cut-off: the movers'
    /// particles outside it are not searched.
    listed_box: [[f64; 3]; 2],
    /// Emitters, sinks, lifespans and fields (`solver/pour.rs`; [`PourState`]); `None` when the scene has none.
    pour: Option<Box<PourState>>,
    /// Places the Verlet list holds, `0..listed_len` (its build's count): births since
    /// are appended after them and searched every substep, as movers' particles are,
    /// until the next build (`solver/pour.rs`, `CpuSolver::mover_forces`). Before the
    /// first build (and after a saved or restored state) every place; a removal keeps
    /// the count of its survivors, so that the next build knows which places the last
    /// list left out (`solver/force_pass.rs`'s look-ahead).
    listed_len: usize,
    /// Whether a build leaves the fast fluid particles out of the list (default `true`;
    /// [`CpuSolver::set_fast_unlisted`]).
    fast_unlisted: bool,
    /// How many fast fluid particles the last build left out (places `listed_len..`,
    /// before the births since).
    fast_count: usize,
    /// The held fields' forces, in place order (`solver/pour.rs`,
    /// [`crate::model::fields::Held`]): moved with the state by [`Self::reorder`],
    /// removal and births.
    held: crate::model::fields::Held<T>,
    /// The fields' `f32` constants ([`crate::model::fields::FastFields`], built once),
    /// for the pass of the fields evaluated every substep in an `f32` run.
    fast_fields: crate::model::fields::FastFields,
    /// Per entity, the affine fields' `(a, b)` (force, force per velocity) that the
    /// integration folds into the forces (`solver/integrate.rs`): in an `f32` run whose
    /// every field not held is affine (the separate pass then runs not at all), else
    /// `None`.
    fold_affine: Option<Vec<Option<super::motion::AffineTerm<T>>>>,
    /// Whether this substep's `apply_fields` left the folded fields (`fold_affine`, the
    /// held forces) to the integration, which takes the flag.
    fold_now: bool,
    /// Whether `force` holds the last substep's forces (mass·length/time², fields
    /// included) at the places `0..born_from` as they are now: the next build's
    /// look-ahead (`solver/force_pass.rs`) counts each particle's acceleration.
    /// `false` until the first force pass and after a saved or restored state.
    force_known: bool,
    /// The first place born since the last force pass (births are appended): the
    /// look-ahead gives those gravity as their acceleration.
    born_from: usize,
    /// Substeps the current list has served (`None`: unknown, from construction or a
    /// saved or restored state until the next build).
    list_age: Option<u32>,
    /// Substeps the last list served, for the next build's expected life (`None`:
    /// unknown).
    list_life: Option<u32>,
    /// The places the list holds that lay near a sink's box at its build
    /// (`solver/pour.rs`: the removal scan asks only them and the places after the
    /// list's while the list lives); `None` without sinks' boxes.
    sink_near: Option<Vec<u32>>,
    /// Likewise the places near an emitter's reach at the build
    /// ([`crate::model::emit::Emitters::reaches`]): the emitters gather their
    /// neighbours from them and the places after the list's; `None` without emitters
    /// or where one moves with a body.
    emit_near: Option<Vec<u32>>,
}

impl<T: Real> CpuSolver<T> {
    pub fn new(world: World, options: SolverOptions) -> Self {
        let c = |a: &[f64; 3]| [T::of(a[0]), T::of(a[1]), T::of(a[2])];
        let n = world.particle_count();
        let pos = world.positions.iter().map(c).collect();
        let vel = world.velocities.iter().map(c).collect();
        let inv_mass = world
            .entities
            .iter()
            .map(|e| T::of(1.0 / e.particle_mass))
            .collect();
        let walls = world.walls.as_ref().map(WallsT::new);
        let gravity = c(&world.gravity);
        let threads = rayon::current_num_threads().max(1);
        let mass: Vec<f64> = world.entities.iter().map(|e| e.particle_mass).collect();
        let fast_fields = crate::model::fields::FastFields::of(&world.fields, &mass);
        let f32_run = std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>();
        let fold_affine = fast_fields
            .affine()
            .filter(|_| f32_run && !fast_fields.has_plans())
            .map(|a| {
                a.terms
                    .iter()
                    .map(|t| t.map(|(a, b)| (a.map(|c| T::of32(c)), T::of32(b))))
                    .collect()
            });
        let mut s = CpuSolver {
            pour: PourState::of(&world),
            fluid_count: world.fluid_count as u32,
            bodies: RigidPass::new(&world),
            pos,
            vel,
            id: (0..n as u32).collect(),
            ent: world.entity_of.clone(),
            force: vec![[T::zero(); 3]; n],
            inv_mass,
            walls,
            gravity,
            sort: CountingSort::default(),
            pos2: Vec::new(),
            vel2: Vec::new(),
            id2: Vec::new(),
            ent2: Vec::new(),
            buffers: if options.pair_mode == PairMode::PairOnce {
                (1..threads).map(|_| Vec::new()).collect()
            } else {
                Vec::new()
            },
            pending: Vec::new(),
            list: NeighbourList::default(),
            clusters: cluster::ClusterList::default(),
            built_clusters: false,
            list_grid: verlet::list_grid(&world),
            skin: verlet::skin_of(world.rules.max_cutoff),
            list_valid: false,
            moved2: None,
            rebuilds: 0,
            level: crate::simd::chosen(),
            listed: true,
            movers: Vec::new(),
            mover_places: Vec::new(),
            next_listed: Vec::new(),
            listed_box: [[0.0; 3]; 2],
            listed_len: n,
            fast_unlisted: true,
            fast_count: 0,
            held: crate::model::fields::Held::of(&world.fields, &mass),
            fast_fields,
            fold_affine,
            fold_now: false,
            force_known: false,
            born_from: n,
            list_age: None,
            list_life: None,
            sink_near: None,
            emit_near: None,
            world,
            options,
        };
        s.bodies.refresh_slots(&s.ent);
        s
    }

    /// Sorted-order views, for tests: (positions, velocities, ids, bucket starts), the
    /// starts of the last sort (the substep's own, or the last list build's).
    #[allow(clippy::type_complexity)] // four parallel slices, named in the doc
    pub fn sorted_state(&self) -> (&[V3<T>], &[V3<T>], &[u32], &[u32]) {
        (&self.pos, &self.vel, &self.id, self.sort.starts())
    }

    /// Whether the listed force pass and the integration may use their vector kernels
    /// (default `true`: the level [`crate::simd::chosen`] gives; `false` runs the scalar
    /// passes, for comparisons). Both give the same per-pair forces (the sums' order
    /// differs) and the same integration, bit for bit.
    pub fn set_simd(&mut self, on: bool) {
        self.set_level(if on {
            crate::simd::chosen()
        } else {
            Level::Scalar
        });
    }

    /// The SIMD level of the vector kernels (a level this machine does not run
    /// falls back to [`crate::simd::detected`]; [`Level::Scalar`]: the scalar passes).
    pub fn set_level(&mut self, level: Level) {
        self.level = if level.supported() {
            level
        } else {
            crate::simd::detected()
        };
    }

    /// The SIMD level the vector kernels run at.
    pub fn level(&self) -> Level {
        self.level
    }

    /// Whether [`Solver::substep`] runs the force pass through the Verlet list (default
    /// `true`) or sorts and searches the grid every substep (`false`, the reference it
    /// replaced, for comparisons). Bodies' contacts then take the body particles' own
    /// grid or the world's sort respectively.
    pub fn set_listed(&mut self, on: bool) {
        self.listed = on;
    }

    /// How many times the Verlet list was built.
    pub fn list_rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// The rebuild test's measure: the largest squared displacement (length²) of any
    /// particle the list holds since the list's build (infinite for a NaN position;
    /// movers' particles, searched every substep, left out).
    pub fn max_displacement2(&self) -> f64 {
        self.listed_displacement2()
    }

    /// How many particles the last build left out of the list as movers' (their pairs
    /// searched every substep; see [`MOVER_LIFE`](crate::backend::cpu::MOVER_LIFE)).
    pub fn mover_particles(&self) -> usize {
        self.mover_places.len()
    }

    /// Whether a Verlet list build leaves the fast fluid particles out of the list
    /// (default `true`: those that would cross half the skin within
    /// [`MOVER_LIFE`](crate::backend::cpu::MOVER_LIFE) substeps at their speed, where
    /// searching them every substep costs less than the builds they would force;
    /// `solver/force_pass.rs`), for comparisons. Takes effect at the next build.
    pub fn set_fast_unlisted(&mut self, on: bool) {
        self.fast_unlisted = on;
    }

    /// How many fast fluid particles the last build left out of the list (their pairs
    /// searched every substep; see [`Self::set_fast_unlisted`]).
    pub fn fast_particles(&self) -> usize {
        self.fast_count
    }

    /// What the last integration measured of [`Self::max_displacement2`] on its way
    /// (`None` where it did not: no valid list, or dynamic bodies), for the next
    /// substep's rebuild test.
    pub fn measured_displacement2(&self) -> Option<f64> {
        self.moved2
    }

    /// Every persistent array the solver holds, by name, in bytes (capacities): the
    /// state, the list, the scratch. Per-substep temporaries (the build's chunks, the
    /// list grid's sort, a snapshot) are not held and not counted.
    pub fn memory_breakdown(&self) -> Vec<(&'static str, usize)> {
        fn b<X>(v: &Vec<X>) -> usize {
            v.capacity() * std::mem::size_of::<X>()
        }
        vec![
            ("pos", b(&self.pos)),
            ("vel", b(&self.vel)),
            ("id", b(&self.id)),
            ("ent", b(&self.ent)),
            ("force", b(&self.force)),
            ("inv_mass", b(&self.inv_mass)),
            ("sort (keys, starts, cursor, order)", self.sort.heap_bytes()),
            ("pos2 (positions at the list's build)", b(&self.pos2)),
            ("vel2", b(&self.vel2)),
            ("id2", b(&self.id2)),
            ("ent2", b(&self.ent2)),
            ("pair-once buffers", self.buffers.iter().map(b).sum()),
            ("list (offsets, neighbours)", self.list.heap_bytes()),
            (
                "cluster list (starts, offsets, partners)",
                self.clusters.list_bytes(),
            ),
            (
                "cluster pass scratch (packed positions, velocities, forces)",
                self.clusters.scratch_bytes(),
            ),
            ("body slots", self.bodies.heap_bytes()),
            (
                "mover places and skips",
                b(&self.mover_places) + b(&self.next_listed),
            ),
            (
                "places near sinks and emitters",
                self.sink_near.as_ref().map_or(0, b) + self.emit_near.as_ref().map_or(0, b),
            ),
            ("held fields' forces", self.held.heap_bytes()),
        ]
    }

    /// Bytes held by every persistent array ([`Self::memory_breakdown`]'s sum).
    pub fn heap_bytes(&self) -> usize {
        self.memory_breakdown().iter().map(|(_, n)| n).sum()
    }

    /// Bytes the Verlet list holds now.
    pub fn list_bytes(&self) -> usize {
        self.list.heap_bytes() + self.clusters.heap_bytes()
    }

    /// Whether the listed force pass runs over cluster pairs ([`cluster`]):
    /// [`clusters_apply`] to the world and options, at this solver's level
    /// ([`Self::set_level`]). The list is then built as clusters and their partners
    /// instead of particle rows.
    pub fn clustered(&self) -> bool {
        self.options.pair_mode == PairMode::PairOnce && self.vectorised()
    }

    /// Whether the listed force pass runs its vector kernels: [`vectorised`] at this
    /// solver's level, and this solver in `f32` (its own real type decides: a caller
    /// may pair `f64` with options left at their default precision).
    fn vectorised(&self) -> bool {
        std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
            && vectorised(&self.world, self.level, self.options.pair_mode)
    }

    /// The forces of the last substep by particle id (mass·length/time²), computed
    /// from the state before that substep's integration: one entry an id up to the
    /// highest live one (0 for the ids a pour has removed), as the GPU's
    /// `forces_by_id` gives them.
    pub fn forces_by_id(&self) -> Vec<[f64; 3]> {
        let n = self.pos.len();
        let len = self.id.iter().max().map_or(0, |&m| m as usize + 1).max(n);
        let mut out = vec![[0.0; 3]; len];
        for (k, &id) in self.id.iter().enumerate() {
            let a = self.force[k];
            out[id as usize] = [a[0].f64(), a[1].f64(), a[2].f64()];
        }
        out
    }

    /// The held fields' forces (mass·length/time²) the last substep added to each
    /// place's force ([`crate::model::fields::Held`]), by place in sorted order (as
    /// [`Self::sorted_state`]'s), summed in field order in `f64`; zeros where no field
    /// is held. For tests.
    pub fn held_forces(&self) -> Vec<[f64; 3]> {
        let mut out = vec![[0.0; 3]; self.pos.len()];
        for h in self.held.forces() {
            for (o, f) in out.iter_mut().zip(h) {
                for c in 0..3 {
                    o[c] += f[c].f64();
                }
            }
        }
        out
    }

    /// Pass 1–4: sort the state into bucket order and build the bucket starts (the
    /// world's grid). Invalidates the Verlet list.
    pub fn sort(&mut self) {
        self.sort_by(self.world.grid);
    }

    /// Sorts the state into bucket order on `g` (the sort's starts are `g`'s).
    /// Invalidates the Verlet list.
    fn sort_by(&mut self, g: GridParams) {
        self.sort_held(g, self.pos.len());
    }

    /// Sorts the places `0..held` into bucket order on `g` (the sort's starts are
    /// `g`'s, over those places alone) and leaves the places after them where they are.
    /// Invalidates the Verlet list.
    fn sort_held(&mut self, g: GridParams, held: usize) {
        self.list_valid = false;
        let pos = &self.pos;
        self.sort.sort(&g, held, |i| f32x3(pos[i]));
        let sort = std::mem::take(&mut self.sort);
        self.reorder(sort.order());
        self.sort = sort;
    }

    /// Puts the state in `order` (`order[s]`: the place now of the particle that goes
    /// to place `s`; the places after `order`'s length stay where they are) through
    /// the sort's second buffers, then refreshes the bodies' slots.
    fn reorder(&mut self, order: &[u32]) {
        permute(&self.pos, order, &mut self.pos2);
        permute(&self.vel, order, &mut self.vel2);
        permute(&self.id, order, &mut self.id2);
        permute(&self.ent, order, &mut self.ent2);
        std::mem::swap(&mut self.pos, &mut self.pos2);
        std::mem::swap(&mut self.vel, &mut self.vel2);
        std::mem::swap(&mut self.id, &mut self.id2);
        std::mem::swap(&mut self.ent, &mut self.ent2);
        self.held.permute(order);
        self.bodies.refresh_slots(&self.ent);
    }

    /// Forgets what the next build's look-ahead would learn from the past (the last
    /// forces, the list's life, which places the last list left out), as a freshly
    /// restored solver knows none of it. Only while the list is invalid.
    fn forget_history(&mut self) {
        self.listed_len = self.pos.len();
        self.force_known = false;
        self.born_from = self.pos.len();
        self.list_age = None;
        self.list_life = None;
    }

    /// The rigid bodies (their current state), in scene order.
    pub fn bodies(&self) -> &[crate::bodies::body::RigidBody] {
        self.bodies.bodies()
    }

    /// The rigid-body passes of one substep, after the fluid integration: forces into
    /// the bodies, body integration, body–body contacts, walls. See [`crate::backend::rigid_pass`].
    fn rigid_body_pass(&mut self, listed: bool) {
        let b = &mut self.bodies;
        b.apply_particle_forces(&self.force, &self.id, &self.ent);
        let candidates = if listed {
            // No world-grid sort this substep: a grid of the body particles alone.
            ContactCandidates::Bodies(b.body_grid())
        } else {
            ContactCandidates::Sorted {
                starts: self.sort.starts(),
                pos: &self.pos,
                id: &self.id,
                ent: &self.ent,
            }
        };
        b.step(&self.world, candidates);
    }

    fn snapshot(&self, frame: u32) -> Snapshot {
        if let Some((order, live)) = self.live_order() {
            return self.live_snapshot(frame, &order, live);
        }
        let n = self.pos.len();
        let mut positions = vec![[0.0; 3]; n];
        let mut velocities = vec![[0.0; 3]; n];
        for (k, &id) in self.id.iter().enumerate() {
            let (p, v) = (self.pos[k], self.vel[k]);
            positions[id as usize] = [p[0].f64(), p[1].f64(), p[2].f64()];
            velocities[id as usize] = [v[0].f64(), v[1].f64(), v[2].f64()];
        }
        // Object particles where their bodies are now (the sorted arrays hold them
        // where they were placed at the start of the last substep).
        for (init, body) in self.world.bodies.iter().zip(self.bodies.bodies()) {
            if !body.is_dynamic {
                continue;
            }
            for (k, local) in body.points.iter().enumerate() {
                let p = body.world_point(*local);
                positions[init.first as usize + k] = p.to_array();
                velocities[init.first as usize + k] = body.velocity_at(p).to_array();
            }
        }
        Snapshot {
            frame,
            positions,
            velocities,
            bodies: self.bodies.states(),
            live: None,
        }
    }

    /// A pouring run's snapshot: the live particles by ascending id (`order`: their
    /// places), object particles where their bodies are now.
    fn live_snapshot(
        &self,
        frame: u32,
        order: &[u32],
        live: crate::backend::solver::LiveParticles,
    ) -> Snapshot {
        let f = |a: &V3<T>| [a[0].f64(), a[1].f64(), a[2].f64()];
        let mut positions: Vec<[f64; 3]> =
            order.iter().map(|&k| f(&self.pos[k as usize])).collect();
        let mut velocities: Vec<[f64; 3]> =
            order.iter().map(|&k| f(&self.vel[k as usize])).collect();
        for (init, body) in self.world.bodies.iter().zip(self.bodies.bodies()) {
            if !body.is_dynamic {
                continue;
            }
            // Object particles are never removed: a run of ids from `first`.
            let base = live.ids.partition_point(|&i| i < init.first);
            for (k, local) in body.points.iter().enumerate() {
                let p = body.world_point(*local);
                positions[base + k] = p.to_array();
                velocities[base + k] = body.velocity_at(p).to_array();
            }
        }
        Snapshot {
            frame,
            positions,
            velocities,
            bodies: self.bodies.states(),
            live: Some(live),
        }
    }
}

/// `dst[s] = src[order[s]]`, then the places of `src` after `order`'s length as they are.
fn permute<X: Copy + Send + Sync>(src: &[X], order: &[u32], dst: &mut Vec<X>) {
    dst.clear();
    dst.par_extend(
        order
            .par_iter()
            .with_min_len(4096)
            .map(|&o| src[o as usize]),
    );
    dst.extend_from_slice(&src[order.len().min(src.len())..]);
}

impl<T: Real> Solver for CpuSolver<T> {
    fn describe(&self) -> String {
        format!(
            "cpu ({}, {:?}, {} integrator, {}, SIMD {}, {} threads)",
            T::NAME,
            self.options.pair_mode,
            self.options.integrator,
            crate::backend::solver::describe_eval(self.world.force_eval),
            if self.vectorised() || self.level == Level::Scalar {
                self.level.name().to_string()
            } else {
                format!("{} (this scene's forces take the scalar pass)", self.level)
            },
            rayon::current_num_threads()
        )
    }

    fn world(&self) -> &World {
        &self.world
    }

    /// The frame's substeps, run from inside the thread pool: the caller's thread hands
    /// the frame to a worker once, instead of every parallel pass of every substep being
    /// handed over and waited for (a wake-up each; on one thread, the whole frame then
    /// runs on the one worker without any).
    fn step_frame(&mut self, frame: u32) -> Result<(), SimError> {
        let _ = frame;
        let substeps = self.world.substeps;
        rayon::scope(|_| (0..substeps).try_for_each(|_| self.substep()))
    }

    /// One substep: (place the bodies' particles), forces through the list (rebuilt when
    /// due) or sort + search, integrate the fluids, (the rigid-body pass). The bracketed
    /// steps run only with dynamic bodies.
    fn substep(&mut self) -> Result<(), SimError> {
        self.pour_begin()?;
        let bodies = self.bodies.active();
        if bodies {
            self.bodies
                .place_particles(&mut self.pos, &mut self.vel, &self.id, &self.ent);
        }
        if self.listed {
            // Object particles moved with their bodies are in the rebuild test like any.
            self.compute_forces_listed();
        } else {
            self.sort();
            self.compute_forces();
        }
        self.apply_fields();
        self.integrate();
        if bodies {
            self.rigid_body_pass(self.listed);
        }
        self.pour_end();
        Ok(())
    }

    /// Precision, particle count, the sorted arrays (positions, velocities, ids,
    /// entities: the sort is stable, so the order a substep starts from changes the
    /// sums' rounding) and the bodies' state. Everything else a substep reads is
    /// rebuilt by the substep itself (keys, bucket starts, forces, per-thread buffers).
    fn save_state_to(&mut self, sink: &mut dyn FnMut(&[u8])) -> Result<bool, SimError> {
        // The Verlet list's order and build time shape the sums' rounding: a run that
        // saves its state rebuilds the list at the next substep, as a resumed run
        // does, so that resuming stays bit for bit; so does what the next build's
        // look-ahead knows (the forces, the list's life, the places left out), as a
        // resumed run knows none.
        self.list_valid = false;
        self.forget_history();
        // Handed over a piece at a time.
        const PIECE: usize = 1 << 20;
        let mut w = StateWriter::default();
        let flush = |w: &mut StateWriter, sink: &mut dyn FnMut(&[u8]), force: bool| {
            if force || w.bytes.len() >= PIECE {
                sink(&w.bytes);
                w.bytes.clear();
            }
        };
        w.str(T::NAME);
        w.u64(self.pos.len() as u64);
        let f32_state = T::NAME == "f32";
        for a in self.pos.iter().chain(&self.vel) {
            for x in a {
                if f32_state {
                    w.f32(x.f32());
                } else {
                    w.f64(x.f64());
                }
            }
            flush(&mut w, sink, false);
        }
        for &i in self.id.iter().chain(&self.ent) {
            w.u32(i);
            flush(&mut w, sink, false);
        }
        self.bodies.save_state(&mut w);
        if let Some(p) = &self.pour {
            p.save(&mut w);
        }
        flush(&mut w, sink, true);
        Ok(true)
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), SimError> {
        let bad = |m: String| SimError::Unsupported(format!("cannot restore the CPU state: {m}"));
        let mut r = StateReader::new(state);
        let name = r.str("the precision").map_err(bad)?;
        if name == crate::backend::state_bytes::GPU_TAG {
            return Err(SimError::Unsupported(format!(
                "the run state was written by {}; this run is on the CPU backend at {} precision: a saved solver state continues only on the backend that wrote it (resume with --backend gpu on that device, or rerun without --resume)",
                crate::backend::state_bytes::writer_of(state),
                T::NAME
            )));
        }
        if name != T::NAME {
            return Err(bad(format!(
                "it was saved at {name} precision, this run is {}",
                T::NAME
            )));
        }
        let n = r.u64("the particle count").map_err(bad)?;
        let pours = self.pour.as_ref().is_some_and(|p| p.changes_count);
        if pours && n >= u32::MAX as u64 {
            return Err(bad(format!(
                "it holds {n} particles, more than ids can number"
            )));
        }
        if !pours && n != self.pos.len() as u64 {
            return Err(bad(format!(
                "it holds {n} particles, the scene {}",
                self.pos.len()
            )));
        }
        let n = if pours { n as usize } else { self.pos.len() };
        let f32_state = T::NAME == "f32";
        let read_v3 = |r: &mut StateReader| -> Result<Vec<V3<T>>, String> {
            let mut out = Vec::with_capacity(n);
            for _ in 0..n {
                let mut a = [T::zero(); 3];
                for x in &mut a {
                    *x = if f32_state {
                        T::of32(r.f32("positions and velocities")?)
                    } else {
                        T::of(r.f64("positions and velocities")?)
                    };
                }
                out.push(a);
            }
            Ok(out)
        };
        let pos = read_v3(&mut r).map_err(bad)?;
        let vel = read_v3(&mut r).map_err(bad)?;
        let read_u32 = |r: &mut StateReader, limit: usize| -> Result<Vec<u32>, String> {
            let mut out = Vec::with_capacity(n);
            for _ in 0..n {
                let x = r.u32("ids and entities")?;
                if x as usize >= limit {
                    return Err(format!("index {x} out of range (< {limit})"));
                }
                out.push(x);
            }
            Ok(out)
        };
        let id_limit = if pours { u32::MAX as usize } else { n };
        let id = read_u32(&mut r, id_limit).map_err(bad)?;
        let ent = read_u32(&mut r, self.world.entities.len()).map_err(bad)?;
        let mut seen = vec![false; id.iter().map(|&i| i as usize + 1).max().unwrap_or(0)];
        for &i in &id {
            if std::mem::replace(&mut seen[i as usize], true) {
                return Err(bad(format!("particle id {i} appears twice")));
            }
        }
        let mut bodies = self.bodies.clone();
        bodies.restore_state(&mut r).map_err(bad)?;
        let mut pour = self.pour.clone();
        if let Some(p) = pour.as_mut() {
            p.restore(&mut r, &ent).map_err(bad)?;
            p.requeue(&id, &ent);
            if id.iter().any(|&i| i as u64 >= p.ids_given()) {
                return Err(bad("a particle id beyond the ids given".into()));
            }
        }
        r.finish().map_err(bad)?;
        self.pour = pour;
        self.pos = pos;
        self.vel = vel;
        self.id = id;
        self.ent = ent;
        self.bodies = bodies;
        self.pending.clear();
        self.list_valid = false;
        self.forget_history();
        self.held.reset();
        self.bodies.refresh_slots(&self.ent);
        Ok(())
    }

    fn release_initial_state(&mut self) {
        self.world.release_initial_state();
    }

    /// Frees the substep's scratch (the sort's second buffers and pair-once's
    /// per-thread force buffers, 32 + 12 × threads bytes a particle at `f32`, or the
    /// cluster pass's packed forces; the next substep allocates them again) before
    /// building the snapshot, so that a snapshot and the frame being written do not add
    /// to the substep's peak (see [`crate::backend::memory`]). The Verlet list's
    /// reference positions (`pos2` while the list is valid) and the cluster pass's
    /// packed state stay: the next substep overwrites the packed state in place
    /// instead of faulting its pages in again (a quarter of a one-thread run's page
    /// faults), and with it a frame's end still holds less than a substep from two
    /// threads on.
    fn request_snapshot(&mut self, frame: u32) -> Result<(), SimError> {
        if !self.list_valid {
            self.pos2 = Vec::new();
        }
        self.vel2 = Vec::new();
        self.id2 = Vec::new();
        self.ent2 = Vec::new();
        for b in &mut self.buffers {
            *b = Vec::new();
        }
        self.clusters.free_forces();
        let s = self.snapshot(frame);
        self.pending.push(s);
        Ok(())
    }

    fn take_snapshot(&mut self, _wait: bool) -> Result<Option<Snapshot>, SimError> {
        Ok((!self.pending.is_empty()).then(|| self.pending.remove(0)))
    }
}
