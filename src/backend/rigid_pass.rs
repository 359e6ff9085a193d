//! The substep's rigid-body pass, on the CPU for both backends: bodies made of
//! particles, moved by the fluid's forces, gravity and impulses (thesis §2.3.2, §2.3.3.c
//! and the simulation flow of §3.3).
//!
//! Entry point: [`RigidPass`], owned by [`crate::backend::cpu::CpuSolver`] and by the GPU
//! backend's `GpuBodies` (`backend/gpu/bodies.rs`, which reads the bodies' particle
//! forces back and uploads their placed particles). The CPU solver calls it in this
//! order within one substep:
//!
//! 1. [`RigidPass::place_particles`] (before the sort): every particle of a dynamic body
//!    is put where its body is, `x = R·offset + com`, `v = v_body + ω × (x − com)`;
//! 2. (the solver sorts, computes the forces on every particle and integrates the fluid
//!    particles; object particles are not integrated);
//! 3. [`RigidPass::apply_particle_forces`]: the forces on each body's particles (the
//!    fluid's push, equal and opposite to the body's push on the fluid) are summed into
//!    a force and a torque about the centre of mass;
//! 4. [`RigidPass::integrate`]: explicit Euler with gravity ([`RigidBody::integrate`]);
//! 5. [`RigidPass::collide_bodies`]: object particles of different objects closer than
//!    the sum of their radii are contacts; per pair of bodies, one impulse
//!    ([`crate::bodies::contact::collide_bodies`]: restitution and friction are the products
//!    of the two objects' attenuations) at the mean contact point along the mean
//!    contact normal, then the thesis's step 5: the two bodies are moved apart by the
//!    deepest penetration, shared by inverse mass;
//! 6. [`RigidPass::collide_walls`]: each body against the container
//!    ([`crate::bodies::contact::collide_with_walls`]; the wall's and the body's attenuations
//!    multiply).
//!
//! Contact search (step 5) uses the grid the solver sorted by in step 2: for each object
//! particle, the object particles in its 27-cell neighbourhood are the candidates. The
//! World makes the cell at least the largest contact distance
//! ([`crate::world::World::contact_distance`]). The candidates come from the positions
//! of the sort (this substep's start); distance, normal and contact point are evaluated
//! at the bodies' current (integrated) transforms. A pair that comes within contact
//! distance only during this substep's motion (`|v| dt`, a small fraction of a
//! particle) may be picked up one substep later.
//!
//! Static bodies (`IsDynamic="false"`) are never placed, integrated or moved; they are
//! infinitely heavy in collisions. The solver runs none of these passes when no body is
//! dynamic ([`RigidPass::active`]).
//!
//! Units: lengths in the scene's unit, time in seconds, forces mass·length/time²,
//! torques force·length. Body arithmetic is in `f64` whatever the solver's precision.

use crate::bodies::body::RigidBody;
use crate::bodies::contact::{collide_bodies, collide_with_walls};
use crate::model::grid::{CountingSort, GridParams, NeighbourRanges, for_each_candidate_range};
use crate::model::real::Real;
use crate::model::walls::Walls;
use crate::world::World;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// A body's force (mass·length/time²) and torque about its centre of mass
/// (force·length), as the GPU backend sums them.
pub type ForceTorque = ([f64; 3], [f64; 3]);

/// Sorted places per parallel task of the per-particle loops.
const CHUNK: usize = 4096;

/// The per-body facts the passes need besides the body's state.
#[derive(Debug, Clone, Copy)]
struct BodyInfo {
    first: u32,
    radius: f64,
    /// The largest distance (length) of a particle's centre from the centre of mass.
    extent: f64,
}

/// What the contacts between two bodies add up to in one substep.
#[derive(Debug, Clone, Copy)]
struct PairContact {
    /// Sum of the contact points (midpoints of the touching particle pairs), length.
    point: DVec3,
    /// Sum of the unit normals from the first body's particle to the second's.
    normal: DVec3,
    /// Deepest penetration `r_a + r_b − d` (length).
    depth: f64,
    count: u32,
}

/// The body particles sorted by cell ([`RigidPass::body_grid`]): the grid, the
/// bucket starts (`bucket_count + 1`) and the sorted positions, ids and entities.
#[derive(Debug, Clone)]
pub struct BodyGrid {
    grid: GridParams,
    starts: Vec<u32>,
    pos: Vec<[f32; 3]>,
    id: Vec<u32>,
    ent: Vec<u32>,
}

impl Default for BodyGrid {
    fn default() -> Self {
        BodyGrid {
            grid: bytemuck::Zeroable::zeroed(),
            starts: Vec::new(),
            pos: Vec::new(),
            id: Vec::new(),
            ent: Vec::new(),
        }
    }
}

/// A body's state at one moment, for snapshots and output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// World position of the object's origin (the point `InitialPosition` placed), length.
    pub origin: [f64; 3],
    /// Centre of mass (length).
    pub centre_of_mass: [f64; 3],
    /// Unit quaternion `x y z w`, body to world.
    pub rotation: [f64; 4],
    /// Velocity of the centre of mass (length/time).
    pub linear_velocity: [f64; 3],
    /// Angular velocity, world space (radians/time).
    pub angular_velocity: [f64; 3],
}

impl BodyState {
    /// The state of `b`.
    pub fn of(b: &RigidBody) -> BodyState {
        let q = b.orientation;
        BodyState {
            origin: b.origin().to_array(),
            centre_of_mass: b.position.to_array(),
            rotation: [q.x, q.y, q.z, q.w],
            linear_velocity: b.linear_velocity.to_array(),
            angular_velocity: b.angular_velocity.to_array(),
        }
    }
}

/// The rigid bodies of a world and the passes that move them.
#[derive(Debug, Clone)]
pub struct RigidPass {
    bodies: Vec<RigidBody>,
    info: Vec<BodyInfo>,
    /// Entities `0..fluid_count` are fluids; entity `fluid_count + k` is body `k`.
    fluid_count: u32,
    /// Some body is dynamic: the passes run.
    active: bool,
    /// Two bodies or more, one dynamic: the body–body contact search runs.
    contacts: bool,
    grid: GridParams,
    /// The solver's places (sorted order) that hold a dynamic body's particle, in
    /// increasing order ([`RigidPass::refresh_slots`], after every reordering): the
    /// per-particle passes visit only these.
    slots: Vec<u32>,
}

impl RigidPass {
    /// The bodies of `world` in their initial state.
    pub fn new(world: &World) -> RigidPass {
        RigidPass {
            bodies: world.bodies.iter().map(|b| b.body.clone()).collect(),
            info: world
                .bodies
                .iter()
                .map(|b| BodyInfo {
                    first: b.first,
                    radius: b.radius,
                    extent: b.body.points.iter().map(|p| p.length()).fold(0.0, f64::max),
                })
                .collect(),
            fluid_count: world.fluid_count as u32,
            active: world.has_dynamic_bodies(),
            contacts: world.contact_distance() > 0.0,
            grid: world.grid,
            slots: Vec::new(),
        }
    }

    /// Finds the places of the dynamic bodies' particles in the solver's arrays: `ent`
    /// is the entity of each place. Call after every reordering of those arrays.
    pub fn refresh_slots(&mut self, ent: &[u32]) {
        self.slots.clear();
        if !self.active {
            return;
        }
        let dynamic: Vec<bool> = self.bodies.iter().map(|b| b.is_dynamic).collect();
        let fluids = self.fluid_count;
        self.slots.extend(
            ent.iter()
                .enumerate()
                .filter(|(_, e)| {
                    e.checked_sub(fluids)
                        .is_some_and(|k| dynamic.get(k as usize) == Some(&true))
                })
                .map(|(i, _)| i as u32),
        );
    }

    /// Bytes held by the slots (capacity).
    pub fn heap_bytes(&self) -> usize {
        self.slots.capacity() * 4
    }

    /// True when some body is dynamic (otherwise the solver skips every pass).
    pub fn active(&self) -> bool {
        self.active
    }

    /// The bodies, in scene order.
    pub fn bodies(&self) -> &[RigidBody] {
        &self.bodies
    }

    /// The bodies' states, in scene order.
    pub fn states(&self) -> Vec<BodyState> {
        self.bodies.iter().map(BodyState::of).collect()
    }

    /// Appends every body's moving state (centre of mass, orientation, velocities, the
    /// force and torque accumulated so far) for a checkpoint, bit for bit.
    pub fn save_state(&self, w: &mut crate::backend::state_bytes::StateWriter) {
        w.u64(self.bodies.len() as u64);
        for b in &self.bodies {
            let q = b.orientation;
            let values = [
                b.position.to_array(),
                b.linear_velocity.to_array(),
                b.angular_velocity.to_array(),
                b.force.to_array(),
                b.torque.to_array(),
            ];
            for v in values.iter().flatten().chain(&[q.x, q.y, q.z, q.w]) {
                w.f64(*v);
            }
        }
    }

    /// Reads back what [`Self::save_state`] wrote. Errors if the body count differs.
    pub fn restore_state(
        &mut self,
        r: &mut crate::backend::state_bytes::StateReader,
    ) -> Result<(), String> {
        let n = r.u64("the body count")?;
        if n != self.bodies.len() as u64 {
            return Err(format!(
                "the state has {n} rigid bodies, the scene {}",
                self.bodies.len()
            ));
        }
        for b in &mut self.bodies {
            let mut v = [0.0; 19];
            for x in &mut v {
                *x = r.f64("a rigid body's state")?;
            }
            let d = |k: usize| glam::DVec3::new(v[k], v[k + 1], v[k + 2]);
            b.position = d(0);
            b.linear_velocity = d(3);
            b.angular_velocity = d(6);
            b.force = d(9);
            b.torque = d(12);
            b.orientation = glam::DQuat::from_xyzw(v[15], v[16], v[17], v[18]);
        }
        Ok(())
    }

    /// The body of entity `e`, if `e` is an object.
    #[inline(always)]
    fn body_of(&self, e: u32) -> Option<usize> {
        e.checked_sub(self.fluid_count).map(|k| k as usize)
    }

    /// World position (length) of particle `id` of body `k`.
    #[inline(always)]
    fn particle_position(&self, k: usize, id: u32) -> DVec3 {
        let b = &self.bodies[k];
        b.world_point(b.points[(id - self.info[k].first) as usize])
    }

    /// Step 1: positions and velocities of every dynamic body's particles from its
    /// transform. `pos`, `vel`, `id`, `ent` are the solver's arrays (any order, the
    /// slots refreshed for it: [`RigidPass::refresh_slots`]); only the slots are visited.
    pub fn place_particles<T: Real>(
        &self,
        pos: &mut [[T; 3]],
        vel: &mut [[T; 3]],
        id: &[u32],
        ent: &[u32],
    ) {
        let c = |v: DVec3| [T::of(v.x), T::of(v.y), T::of(v.z)];
        for &i in &self.slots {
            let i = i as usize;
            let Some(k) = self.body_of(ent[i]) else {
                continue;
            };
            let p = self.particle_position(k, id[i]);
            pos[i] = c(p);
            vel[i] = c(self.bodies[k].velocity_at(p));
        }
    }

    /// Step 3: the force (mass·length/time²) on each object particle, `force[i]` for
    /// sorted place `i`, summed per body into its force and its torque about the centre
    /// of mass. Only the slots are visited ([`RigidPass::refresh_slots`]); the sum is
    /// deterministic (fixed chunks of slots, merged in order).
    pub fn apply_particle_forces<T: Real>(&mut self, force: &[[T; 3]], id: &[u32], ent: &[u32]) {
        let nb = self.bodies.len();
        let this = &*self;
        let partial: Vec<Vec<(DVec3, DVec3)>> = self
            .slots
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut sums = vec![(DVec3::ZERO, DVec3::ZERO); nb];
                for &i in chunk {
                    let i = i as usize;
                    let Some(b) = this.body_of(ent[i]) else {
                        continue;
                    };
                    let f = force[i];
                    let f = DVec3::new(f[0].f64(), f[1].f64(), f[2].f64());
                    let body = &this.bodies[b];
                    let r = body.orientation * body.points[(id[i] - this.info[b].first) as usize];
                    sums[b].0 += f;
                    sums[b].1 += r.cross(f);
                }
                sums
            })
            .collect();
        for sums in partial {
            for (body, (f, t)) in self.bodies.iter_mut().zip(sums) {
                body.force += f;
                body.torque += t;
            }
        }
    }

    /// Step 4: one explicit Euler step of `dt` (seconds) of every dynamic body under
    /// its accumulated force and torque and `gravity` (length/time²).
    pub fn integrate(&mut self, dt: f64, gravity: [f64; 3]) {
        let g = DVec3::from_array(gravity);
        for b in &mut self.bodies {
            b.integrate(dt, g);
        }
    }

    /// Step 5: contacts between bodies, found through the sorted grid (`starts`: the
    /// bucket starts of the sort, `pos`, `id`, `ent`: the sorted arrays), answered by one
    /// impulse and one positional correction per touching pair of bodies. Returns the
    /// number of body pairs in contact.
    pub fn collide_bodies<T: Real>(
        &mut self,
        starts: &[u32],
        pos: &[[T; 3]],
        id: &[u32],
        ent: &[u32],
    ) -> usize {
        if !self.contacts {
            return 0;
        }
        let pairs = self.find_contacts(starts, pos, id, ent);
        self.resolve_contacts(pairs)
    }

    /// The body particles alone, sorted into a small grid for step 5 without the
    /// solver's grid (the GPU backend, where the sorted arrays stay on the device):
    /// every body particle where its body is now, the world's cells, buckets sized to
    /// the body particles. Built before [`RigidPass::integrate`], it holds the same
    /// candidates as the solver's sort at the substep's start. Empty when no two bodies
    /// can touch.
    pub fn body_grid(&self) -> BodyGrid {
        if !self.contacts || !self.bounds_meet() {
            return BodyGrid::default();
        }
        let total: usize = self.bodies.iter().map(|b| b.points.len()).sum();
        let grid = self.grid.with_budget_for(total);
        let mut pos: Vec<[f32; 3]> = Vec::with_capacity(total);
        let mut id: Vec<u32> = Vec::with_capacity(total);
        let mut ent: Vec<u32> = Vec::with_capacity(total);
        for (k, b) in self.bodies.iter().enumerate() {
            for (j, p) in b.points.iter().enumerate() {
                let x = b.world_point(*p);
                pos.push([x.x as f32, x.y as f32, x.z as f32]);
                id.push(self.info[k].first + j as u32);
                ent.push(self.fluid_count + k as u32);
            }
        }
        let mut sort = CountingSort::default();
        sort.sort(&grid, total, |i| pos[i]);
        BodyGrid {
            grid,
            pos: sort.permute(&pos),
            id: sort.permute(&id),
            ent: sort.permute(&ent),
            starts: sort.starts().to_vec(),
        }
    }

    /// Whether the bounding spheres (each particle's centre within its extent of the
    /// centre of mass, plus the particle's radius) of two bodies, one dynamic, meet:
    /// else no particle pair of theirs can touch and the contact search is skipped.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe: a NaN distance meets
    fn bounds_meet(&self) -> bool {
        let n = self.bodies.len();
        (0..n).any(|a| {
            (a + 1..n).any(|b| {
                let (p, q) = (&self.bodies[a], &self.bodies[b]);
                let (i, j) = (&self.info[a], &self.info[b]);
                let reach = i.extent + j.extent + i.radius + j.radius;
                (p.is_dynamic || q.is_dynamic) && !(p.position.distance(q.position) >= reach)
            })
        })
    }

    /// Step 5 through a [`RigidPass::body_grid`] instead of the solver's grid: the
    /// contacts are found and answered as in [`RigidPass::collide_bodies`]. Returns
    /// the number of body pairs in contact.
    pub fn collide_bodies_in(&mut self, g: &BodyGrid) -> usize {
        if !self.contacts || g.pos.is_empty() {
            return 0;
        }
        let pairs = self.find_contacts_in(g.grid, &g.starts, &g.pos, &g.id, &g.ent);
        self.resolve_contacts(pairs)
    }

    /// Step 3 with the sums already made (the GPU backend): `sums[k]` is the force
    /// (mass·length/time²) on body `k`'s particles and its torque about the centre of
    /// mass (force·length). Static bodies ignore theirs.
    pub fn apply_body_forces(&mut self, sums: &[ForceTorque]) {
        for (body, (f, t)) in self.bodies.iter_mut().zip(sums) {
            if body.is_dynamic {
                body.force += DVec3::from_array(*f);
                body.torque += DVec3::from_array(*t);
            }
        }
    }

    /// One impulse and one positional correction per touching pair of bodies.
    fn resolve_contacts(&mut self, pairs: BTreeMap<(u32, u32), PairContact>) -> usize {
        let count = pairs.len();
        for ((a, b), c) in pairs {
            let (a, b) = (a as usize, b as usize);
            let n = c.normal.try_normalize().unwrap_or_else(|| {
                (self.bodies[b].position - self.bodies[a].position)
                    .try_normalize()
                    .unwrap_or(DVec3::Y)
            });
            let point = c.point / c.count as f64;
            let (lo, hi) = self.bodies.split_at_mut(b);
            let (ba, bb) = (&mut lo[a], &mut hi[0]);
            collide_bodies(ba, bb, point, n);
            // Step 5: separate by the deepest penetration, shared by inverse mass.
            let w = ba.inv_mass + bb.inv_mass;
            if w > 0.0 && c.depth > 0.0 {
                ba.translate(-n * (c.depth * ba.inv_mass / w));
                bb.translate(n * (c.depth * bb.inv_mass / w));
            }
        }
        count
    }

    /// The touching particle pairs, summed per pair of bodies `(a, b)`, `a < b`.
    fn find_contacts<T: Real>(
        &self,
        starts: &[u32],
        pos: &[[T; 3]],
        id: &[u32],
        ent: &[u32],
    ) -> BTreeMap<(u32, u32), PairContact> {
        self.find_contacts_in(self.grid, starts, pos, id, ent)
    }

    /// [`Self::find_contacts`] over arrays sorted by `grid`.
    fn find_contacts_in<T: Real>(
        &self,
        grid: GridParams,
        starts: &[u32],
        pos: &[[T; 3]],
        id: &[u32],
        ent: &[u32],
    ) -> BTreeMap<(u32, u32), PairContact> {
        let partial: Vec<BTreeMap<(u32, u32), PairContact>> = (0..pos.len())
            .into_par_iter()
            .chunks(CHUNK)
            .map(|places| {
                let mut out: BTreeMap<(u32, u32), PairContact> = BTreeMap::new();
                let mut cache = NeighbourRanges::empty();
                for i in places {
                    let Some(a) = self.body_of(ent[i]) else {
                        continue;
                    };
                    let p = pos[i];
                    let cell = grid.cell_of([p[0].f32(), p[1].f32(), p[2].f32()]);
                    let xa = self.particle_position(a, id[i]);
                    for_each_candidate_range::<false>(
                        &grid,
                        starts,
                        &mut cache,
                        i,
                        cell,
                        |s, e| {
                            for j in s..e {
                                let Some(b) = self.body_of(ent[j]) else {
                                    continue;
                                };
                                // Each unordered pair of bodies once, from its lower body.
                                if b <= a
                                    || !(self.bodies[a].is_dynamic || self.bodies[b].is_dynamic)
                                {
                                    continue;
                                }
                                let reach = self.info[a].radius + self.info[b].radius;
                                let xb = self.particle_position(b, id[j]);
                                let d = xb - xa;
                                let r = d.length();
                                if r.is_nan() || r >= reach {
                                    continue;
                                }
                                let entry =
                                    out.entry((a as u32, b as u32)).or_insert(PairContact {
                                        point: DVec3::ZERO,
                                        normal: DVec3::ZERO,
                                        depth: 0.0,
                                        count: 0,
                                    });
                                entry.point += 0.5 * (xa + xb);
                                if r > 0.0 {
                                    entry.normal += d / r;
                                }
                                entry.depth = entry.depth.max(reach - r);
                                entry.count += 1;
                            }
                        },
                    );
                }
                out
            })
            .collect();
        let mut all: BTreeMap<(u32, u32), PairContact> = BTreeMap::new();
        for m in partial {
            for (k, c) in m {
                match all.get_mut(&k) {
                    Some(e) => {
                        e.point += c.point;
                        e.normal += c.normal;
                        e.depth = e.depth.max(c.depth);
                        e.count += c.count;
                    }
                    None => {
                        all.insert(k, c);
                    }
                }
            }
        }
        all
    }

    /// Steps 4–6, the sequence both backends run once the forces on the bodies are in
    /// (summed from the particles on the CPU, [`RigidPass::apply_particle_forces`]; sent
    /// back by the device on the GPU, [`RigidPass::apply_body_forces`]): the bodies
    /// integrate, touching bodies collide (candidates found at the substep's start, in
    /// the solver's sorted arrays or a [`RigidPass::body_grid`] built before this), then
    /// every dynamic body meets the walls.
    pub fn step<T: Real>(&mut self, world: &World, candidates: ContactCandidates<'_, T>) {
        self.integrate(world.dt, world.gravity);
        match candidates {
            ContactCandidates::Sorted {
                starts,
                pos,
                id,
                ent,
            } => {
                self.collide_bodies(starts, pos, id, ent);
            }
            ContactCandidates::Bodies(grid) => {
                self.collide_bodies_in(&grid);
            }
        }
        if let Some(w) = world.walls.as_ref() {
            self.collide_walls(w);
        }
    }

    /// Step 6: every dynamic body against the container's walls.
    pub fn collide_walls(&mut self, walls: &Walls) {
        for b in &mut self.bodies {
            if b.is_dynamic {
                let particles = b.world_points();
                collide_with_walls(b, &particles, walls);
            }
        }
    }
}

/// Where [`RigidPass::step`] finds body–body contact candidates: both hold every body
/// particle where its body was at the substep's start.
pub enum ContactCandidates<'a, T> {
    /// The solver's own sort: bucket starts and the sorted positions, ids, entities.
    Sorted {
        /// Bucket starts (`bucket_count + 1`).
        starts: &'a [u32],
        /// Sorted positions (length).
        pos: &'a [[T; 3]],
        /// Sorted particle ids.
        id: &'a [u32],
        /// Sorted entity indices.
        ent: &'a [u32],
    },
    /// A grid over the body particles alone ([`RigidPass::body_grid`]).
    Bodies(BodyGrid),
}
