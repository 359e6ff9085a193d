//! The CPU backend: the reference path, parallel with rayon, `f32` or `f64`.
//!
//! Entry point: [`CpuSolver`] (implements [`Solver`]); [`CpuSolver::substep`] is the whole
//! substep, top to bottom:
//!
//! 1. **neighbours** — through the Verlet list ([`crate::backend::verlet`], the default):
//!    reused while no particle has moved half the skin since its build; a rebuild sorts
//!    the state by the list's grid ([`crate::model::grid`]'s passes; the GPU runs the
//!    same four; the state stays in that order while the list lives), then lists the
//!    pairs. Without the list ([`CpuSolver::set_listed`]) every
//!    substep sorts and searches the 27 cells around each particle;
//! 2. **forces** — each pair is evaluated once and applied to both
//!    ([`PairMode::PairOnce`]), or every particle sums the forces of its neighbours
//!    ([`PairMode::Gather`]); [`pair_force`] is the formula. In `f32`, one entity and
//!    sampled tables, on a machine with AVX-512, the listed pass is vectorised
//!    (each pair's force bit for bit the scalar one): pair-once runs over cluster
//!    pairs ([`cluster`]: four sorted neighbours a cluster, a cluster pair's 16 pairs
//!    a vector, the list built as clusters and their partners; [`clusters_apply`]),
//!    gather over 16 of a particle's listed candidates at a time (`simd`);
//! 3. **integrate** — `a = F / m + g`, explicit or semi-implicit Euler, then the walls
//!    ([`integrate_particle`]), for fluid particles; object particles move with their
//!    bodies. In `f32` it runs 16 particles at a time with AVX-512 where the machine has
//!    it (`simd`, bit for bit the scalar pass).
//!
//! With dynamic rigid bodies ([`World::has_dynamic_bodies`]), [`crate::backend::rigid_pass`] adds:
//! before the forces, each body's particles are placed from its transform (their motion
//! counts in the list's rebuild test like any particle's); after the integration, the
//! forces on each body's particles become the body's force and torque, the bodies
//! integrate, then collide with each other (candidates from a grid of the body particles
//! alone, or the world's sort without the list) and with the walls. Those passes visit
//! only the bodies' places ([`RigidPass::refresh_slots`] after every reordering). A scene
//! without dynamic bodies runs none of this.
//!
//! State is kept in sorted order as structure of arrays; `id` maps a sorted place back to
//! the particle's scene order, so outputs never change order.

use crate::backend::rigid_pass::{ContactCandidates, RigidPass};
use crate::backend::state_bytes::{StateReader, StateWriter};
use crate::backend::verlet::{self, NeighbourList};
use crate::model::forces::{
    ForceEval, ForceFunction, NO_FUNCTION, PairRule, coincident_direction, table_lookup,
};
use crate::model::grid::{self, CountingSort, GridParams, NeighbourRanges};

/// Particles per parallel task of the gather pass.
const CHUNK: usize = 512;
/// Particles per parallel task of the AVX-512 integration (a multiple of 16).
const INTEGRATE_CHUNK: usize = 4096;
/// Listed candidates per block of the branch-free distance pass.
const LIST_BLOCK: usize = 64;
use crate::backend::error::SimError;
use crate::backend::solver::{PairMode, Snapshot, Solver, SolverOptions};
use crate::model::real::Real;
use crate::model::walls::Walls;
use crate::world::{Integrator, World};
use rayon::prelude::*;

pub mod cluster;

type V3<T> = [T; 3];

#[inline(always)]
fn sub<T: Real>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
fn dot<T: Real>(a: V3<T>, b: V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
fn f32x3<T: Real>(a: V3<T>) -> [f32; 3] {
    [a[0].f32(), a[1].f32(), a[2].f32()]
}

/// Read-only inputs of the force pass.
struct ForceCtx<'a, T> {
    pos: &'a [V3<T>],
    vel: &'a [V3<T>],
    id: &'a [u32],
    ent: &'a [u32],
    starts: &'a [u32],
    grid: GridParams,
    rules: &'a [PairRule],
    entity_count: u32,
    tables: &'a [f32],
    functions: &'a [ForceFunction],
    analytic: bool,
    max_cutoff2: T,
    /// The Verlet list to walk instead of the grid (built with `HALF` = pair-once).
    list: Option<&'a NeighbourList>,
}

/// The force on particle `i` from neighbour `j` (mass·length/time²), with
/// `d = x_j - x_i`, `r2 = |d|²`, `v = v_j - v_i`: `-f(r) n`, plus the rule's viscosity
/// `viscosity v` and damping `damping (v·n) n`. Exactly antisymmetric: swapping `i`
/// and `j` negates it. `VISC`/`DAMP` drop the terms a scene does not use; `ids` gives
/// the two particles' ids, read only when `r = 0`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn pair_force<T: Real, const VISC: bool, const DAMP: bool>(
    d: V3<T>,
    r2: T,
    dv: V3<T>,
    rule: &PairRule,
    ids: impl FnOnce() -> (u32, u32),
    tables: &[f32],
    functions: &[ForceFunction],
    analytic: bool,
) -> V3<T> {
    let r = r2.sqrt();
    let n = if r > T::zero() {
        let inv = T::one() / r;
        [d[0] * inv, d[1] * inv, d[2] * inv]
    } else {
        // Only particles exactly on top of each other need their ids.
        let (id_i, id_j) = ids();
        let c = coincident_direction(id_i, id_j);
        [T::of32(c[0]), T::of32(c[1]), T::of32(c[2])]
    };
    let f = if analytic {
        T::of(functions[rule.function as usize].eval(r.f64()))
    } else {
        T::of32(table_lookup(tables, rule.table, r.f32()))
    };
    let mut out = [-f * n[0], -f * n[1], -f * n[2]];
    if VISC {
        let c = T::of32(rule.viscosity);
        out = [out[0] + c * dv[0], out[1] + c * dv[1], out[2] + c * dv[2]];
    }
    if DAMP {
        let c = T::of32(rule.damping) * dot(dv, n);
        out = [out[0] + c * n[0], out[1] + c * n[1], out[2] + c * n[2]];
    }
    out
}

impl<T: Real> ForceCtx<'_, T> {
    #[inline(always)]
    fn rule(&self, multi: bool, a: u32, b: u32) -> &PairRule {
        if multi {
            &self.rules[(a * self.entity_count + b) as usize]
        } else {
            &self.rules[0]
        }
    }

    /// Calls `f(j, d, r2, rule)` for each neighbour `j` of sorted particle `i` that has
    /// a rule in force and lies within its cut-off; with `HALF`, only `j > i`. `cache`
    /// holds the neighbourhood of the last cell visited: consecutive sorted particles
    /// mostly share a cell, so its 27 buckets are looked up once per cell.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe: a NaN distance takes the "beyond the cut-off" branch
    #[inline(always)]
    fn for_each<const MULTI: bool, const HALF: bool>(
        &self,
        i: usize,
        cache: &mut NeighbourRanges,
        mut f: impl FnMut(usize, V3<T>, T, &PairRule),
    ) {
        let p = self.pos[i];
        let ei = self.ent[i];
        if let Some(list) = self.list {
            // The same tests as the grid scan below, on the listed candidates, in two
            // passes: a branch-free one keeps the candidates within the largest cut-off
            // (about 2/3 of the list), then only those are evaluated.
            let pos = self.pos;
            for row in list.of(i).chunks(LIST_BLOCK) {
                let mut hits = [0u32; LIST_BLOCK];
                let mut m = 0;
                for &j in row {
                    let d = sub(pos[j as usize], p);
                    hits[m] = j;
                    m += (dot(d, d) < self.max_cutoff2) as usize;
                }
                for &j in &hits[..m] {
                    let j = j as usize;
                    let d = sub(pos[j], p);
                    let r2 = dot(d, d);
                    let rule = self.rule(MULTI, ei, if MULTI { self.ent[j] } else { 0 });
                    if rule.function == NO_FUNCTION || !(r2.f32() < rule.cutoff2) {
                        continue;
                    }
                    f(j, d, r2, rule);
                }
            }
            return;
        }
        let c = self.grid.cell_of(f32x3(p));
        grid::for_each_candidate_range::<HALF>(&self.grid, self.starts, cache, i, c, |s, e| {
            for (k, q) in self.pos[s..e].iter().enumerate() {
                let j = s + k;
                if !HALF && j == i {
                    continue;
                }
                let d = sub(*q, p);
                let r2 = dot(d, d);
                if !(r2 < self.max_cutoff2) {
                    continue;
                }
                let rule = self.rule(MULTI, ei, if MULTI { self.ent[j] } else { 0 });
                if rule.function == NO_FUNCTION || !(r2.f32() < rule.cutoff2) {
                    continue;
                }
                f(j, d, r2, rule);
            }
        });
    }

    #[inline(always)]
    fn force<const VISC: bool, const DAMP: bool>(
        &self,
        i: usize,
        j: usize,
        d: V3<T>,
        r2: T,
        rule: &PairRule,
    ) -> V3<T> {
        let dv = if VISC || DAMP {
            sub(self.vel[j], self.vel[i])
        } else {
            [T::zero(); 3]
        };
        pair_force::<T, VISC, DAMP>(
            d,
            r2,
            dv,
            rule,
            || (self.id[i], self.id[j]),
            self.tables,
            self.functions,
            self.analytic,
        )
    }

    fn gather<const MULTI: bool, const VISC: bool, const DAMP: bool>(&self, acc: &mut [V3<T>]) {
        acc.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                let mut cache = NeighbourRanges::empty();
                for (k, a) in chunk.iter_mut().enumerate() {
                    *a = self.row_full::<MULTI, VISC, DAMP>(c * CHUNK + k, &mut cache);
                }
            });
    }

    /// Pair-once: the particles are split into one range per part; part 0 sums into
    /// `acc` itself, part `t > 0` into `buffers[t - 1]` (so `threads - 1` buffers of
    /// `3 × real` bytes a particle), then `acc` adds the buffers in order.
    fn pair_once<const MULTI: bool, const VISC: bool, const DAMP: bool>(
        &self,
        buffers: &mut [Vec<V3<T>>],
        acc: &mut [V3<T>],
    ) {
        let n = self.pos.len();
        let parts = buffers.len() + 1;
        let mut targets: Vec<&mut [V3<T>]> = Vec::with_capacity(parts);
        targets.push(acc);
        targets.extend(buffers.iter_mut().map(|b| {
            b.clear();
            b.resize(n, [T::zero(); 3]);
            &mut b[..]
        }));
        targets.into_par_iter().enumerate().for_each(|(t, buf)| {
            if t == 0 {
                buf.fill([T::zero(); 3]);
            }
            let (lo, hi) = (t * n / parts, (t + 1) * n / parts);
            let mut cache = NeighbourRanges::empty();
            for i in lo..hi {
                self.row_half::<MULTI, VISC, DAMP>(i, &mut cache, buf);
            }
        });
        add_buffers(buffers, acc);
    }

    /// The force on particle `i` from all its neighbours (gather).
    #[inline(always)]
    fn row_full<const MULTI: bool, const VISC: bool, const DAMP: bool>(
        &self,
        i: usize,
        cache: &mut NeighbourRanges,
    ) -> V3<T> {
        let mut sum = [T::zero(); 3];
        self.for_each::<MULTI, false>(i, cache, |j, d, r2, rule| {
            let f = self.force::<VISC, DAMP>(i, j, d, r2, rule);
            sum = [sum[0] + f[0], sum[1] + f[1], sum[2] + f[2]];
        });
        sum
    }

    /// Pair-once: each pair `(i, j > i)` evaluated once, `+f` into `buf[i]`, `-f` into
    /// `buf[j]`.
    #[inline(always)]
    fn row_half<const MULTI: bool, const VISC: bool, const DAMP: bool>(
        &self,
        i: usize,
        cache: &mut NeighbourRanges,
        buf: &mut [V3<T>],
    ) {
        let mut sum = [T::zero(); 3];
        self.for_each::<MULTI, true>(i, cache, |j, d, r2, rule| {
            let f = self.force::<VISC, DAMP>(i, j, d, r2, rule);
            sum = [sum[0] + f[0], sum[1] + f[1], sum[2] + f[2]];
            let b = &mut buf[j];
            *b = [b[0] - f[0], b[1] - f[1], b[2] - f[2]];
        });
        let b = &mut buf[i];
        *b = [b[0] + sum[0], b[1] + sum[1], b[2] + sum[2]];
    }
}

/// Whether a CPU run of `world` with `options` takes the cluster-pair force pass
/// ([`cluster`], where the AVX-512 passes are allowed, the default): pair-once, `f32`,
/// one entity with a sampled function, on a machine with AVX-512F.
pub fn clusters_apply(world: &World, options: &SolverOptions) -> bool {
    options.pair_mode == PairMode::PairOnce
        && options.precision == crate::backend::solver::Precision::F32
        && vectorised(world)
}

/// Whether the listed force pass of `world` can run with AVX-512 (in `f32`): one entity
/// with a sampled function, on a machine with AVX-512F.
fn vectorised(world: &World) -> bool {
    let rules = &world.rules;
    rules.entity_count == 1
        && world.force_eval != ForceEval::Analytic
        && rules
            .rules
            .first()
            .is_some_and(|r| r.function != NO_FUNCTION)
        && avx512()
}

/// Whether this machine has AVX-512F (the `simd` passes and [`cluster`]).
fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        simd::available()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `acc[i] += ` each of pair-once's per-thread buffers in order (`acc` holds the first
/// part's sums).
fn add_buffers<T: Real>(bufs: &[Vec<V3<T>>], acc: &mut [V3<T>]) {
    if bufs.is_empty() {
        return;
    }
    acc.par_iter_mut()
        .enumerate()
        .with_min_len(4096)
        .for_each(|(i, a)| {
            let mut s = *a;
            for b in bufs {
                s = [s[0] + b[i][0], s[1] + b[i][1], s[2] + b[i][2]];
            }
            *a = s;
        });
}

/// Integrates one particle over `dt` (time) from its force `f` and inverse mass, then
/// applies the walls. The CPU twin of `shaders/integrate.wgsl`.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the per-particle kernel: every input is one value
pub fn integrate_particle<T: Real>(
    x: &mut V3<T>,
    v: &mut V3<T>,
    f: V3<T>,
    inv_mass: T,
    gravity: V3<T>,
    dt: T,
    integrator: Integrator,
    walls: Option<&WallsT<T>>,
) {
    let a = [
        f[0] * inv_mass + gravity[0],
        f[1] * inv_mass + gravity[1],
        f[2] * inv_mass + gravity[2],
    ];
    match integrator {
        Integrator::Explicit => {
            for k in 0..3 {
                x[k] = x[k] + v[k] * dt;
                v[k] = v[k] + a[k] * dt;
            }
        }
        Integrator::SemiImplicit => {
            for k in 0..3 {
                v[k] = v[k] + a[k] * dt;
                x[k] = x[k] + v[k] * dt;
            }
        }
    }
    if let Some(w) = walls {
        apply_walls(x, v, w);
    }
}

/// The container in the solver's precision.
#[derive(Debug, Clone, Copy)]
pub struct WallsT<T> {
    pub min: V3<T>,
    pub max: V3<T>,
    pub normal_attenuation: T,
    pub tangent_attenuation: T,
}

impl<T: Real> WallsT<T> {
    pub fn new(w: &Walls) -> Self {
        let c = |a: [f64; 3]| [T::of(a[0]), T::of(a[1]), T::of(a[2])];
        WallsT {
            min: c(w.min),
            max: c(w.max),
            normal_attenuation: T::of(w.normal_attenuation),
            tangent_attenuation: T::of(w.tangent_attenuation),
        }
    }
}

/// Pushes a particle that left the box back onto the wall it crossed; if it was moving
/// outwards its normal velocity is reversed and scaled by `NormalAttenuation`, its
/// tangential velocity scaled by `TangentAttenuation`.
#[inline(always)]
pub fn apply_walls<T: Real>(x: &mut V3<T>, v: &mut V3<T>, w: &WallsT<T>) {
    for k in 0..3 {
        let outward = if x[k] < w.min[k] {
            x[k] = w.min[k];
            v[k] < T::zero()
        } else if x[k] > w.max[k] {
            x[k] = w.max[k];
            v[k] > T::zero()
        } else {
            false
        };
        if outward {
            v[k] = -v[k] * w.normal_attenuation;
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            v[a] = v[a] * w.tangent_attenuation;
            v[b] = v[b] * w.tangent_attenuation;
        }
    }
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
    acc: Vec<V3<T>>,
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
    /// Whether the listed force pass may take [`simd`] (see [`CpuSolver::set_simd`]).
    simd: bool,
    /// Whether substeps run through the Verlet list (default) or sort and search every
    /// substep (see [`CpuSolver::set_listed`]).
    listed: bool,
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
        let mut s = CpuSolver {
            fluid_count: world.fluid_count as u32,
            bodies: RigidPass::new(&world),
            pos,
            vel,
            id: (0..n as u32).collect(),
            ent: world.entity_of.clone(),
            acc: vec![[T::zero(); 3]; n],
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
            simd: true,
            listed: true,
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

    /// Whether the listed force pass and the integration may use their AVX-512 kernels
    /// where the machine has them (default `true`; `false` runs the scalar passes, for
    /// comparisons). Both give the same per-pair forces (the sums' order differs) and
    /// the same integration, bit for bit.
    pub fn set_simd(&mut self, on: bool) {
        self.simd = on;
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
    /// particle since the list's build (infinite for a NaN position).
    pub fn max_displacement2(&self) -> f64 {
        verlet::max_displacement2(&self.pos, &self.pos2)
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
            ("acc", b(&self.acc)),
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
    /// [`clusters_apply`] to the world and options, and the AVX-512 passes allowed
    /// ([`Self::set_simd`]). The list is then built as clusters and their partners
    /// instead of particle rows.
    pub fn clustered(&self) -> bool {
        self.options.pair_mode == PairMode::PairOnce && self.vectorised()
    }

    /// Whether the listed force pass runs with AVX-512: [`vectorised`], the AVX-512
    /// passes allowed, and this solver in `f32` (its own real type decides: a caller
    /// may pair `f64` with options left at their default precision).
    fn vectorised(&self) -> bool {
        self.simd
            && std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
            && vectorised(&self.world)
    }

    /// The forces of the last substep by particle id (mass·length/time²), computed
    /// from the state before that substep's integration.
    pub fn forces_by_id(&self) -> Vec<[f64; 3]> {
        let mut out = vec![[0.0; 3]; self.pos.len()];
        for (k, &id) in self.id.iter().enumerate() {
            let a = self.acc[k];
            out[id as usize] = [a[0].f64(), a[1].f64(), a[2].f64()];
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
        self.list_valid = false;
        let n = self.pos.len();
        let pos = &self.pos;
        self.sort.sort(&g, n, |i| f32x3(pos[i]));
        let order = self.sort.order();
        permute(&self.pos, order, &mut self.pos2);
        permute(&self.vel, order, &mut self.vel2);
        permute(&self.id, order, &mut self.id2);
        permute(&self.ent, order, &mut self.ent2);
        std::mem::swap(&mut self.pos, &mut self.pos2);
        std::mem::swap(&mut self.vel, &mut self.vel2);
        std::mem::swap(&mut self.id, &mut self.id2);
        std::mem::swap(&mut self.ent, &mut self.ent2);
        self.bodies.refresh_slots(&self.ent);
    }

    /// Pass 5: forces on every particle into `acc` by the per-substep search of the
    /// grid. Requires [`Self::sort`] first (it walks the last sort's bucket starts).
    pub fn compute_forces(&mut self) {
        self.forces(false);
    }

    /// Pass 5 through the Verlet list: rebuilds it (sort by the list's grid, then the
    /// list) when it is invalid or some particle has moved half the skin since its
    /// build, then the forces on every particle into `acc` — the same pairs as
    /// [`Self::sort`] + [`Self::compute_forces`], summed in another order.
    pub fn compute_forces_listed(&mut self) {
        let limit = 0.5 * self.skin * verlet::REBUILD_MARGIN;
        // Never NaN: a NaN displacement counts as infinite. Measured by the last
        // integration where it could (no dynamic body places particles after it).
        let moved2 = self
            .moved2
            .take()
            .unwrap_or_else(|| verlet::max_displacement2(&self.pos, &self.pos2));
        if !self.list_valid || moved2 >= limit * limit || self.built_clusters != self.clustered() {
            self.rebuild_list();
        }
        self.forces(true);
    }

    /// Builds the list: sorts the state by the list's grid (cells of the cut-off plus
    /// the skin; the state stays in this order while the list lives, so that rows are
    /// read in order and candidates lie near; the sort's bucket starts are the GPU's at
    /// the same build), then lists the pairs.
    pub fn rebuild_list(&mut self) {
        let g = self.list_grid;
        // The cluster pass's packed state and forces are made again after the build:
        // freed first, so that they never meet the sort's second buffers.
        self.clusters.free_scratch();
        self.sort_by(g);
        // The sorts' second buffers are needed again only at the next rebuild: freed
        // meanwhile (`pos2` becomes the list's reference positions below).
        self.vel2 = Vec::new();
        self.id2 = Vec::new();
        self.ent2 = Vec::new();
        let rules = &self.world.rules;
        let half = self.options.pair_mode == PairMode::PairOnce;
        let pos = &self.pos;
        let ent = &self.ent;
        let multi = rules.entity_count > 1;
        let keep = |i: usize, j: usize| {
            let r = if multi {
                &rules.rules[(ent[i] * rules.entity_count + ent[j]) as usize]
            } else {
                &rules.rules[0]
            };
            r.function != NO_FUNCTION
        };
        let radius = rules.max_cutoff + self.skin;
        let converted: Vec<[f32; 3]>;
        let positions: &[[f32; 3]] =
            match (pos as &dyn std::any::Any).downcast_ref::<Vec<[f32; 3]>>() {
                Some(p) => p,
                None => {
                    converted = pos.iter().map(|p| f32x3(*p)).collect();
                    &converted
                }
            };
        self.built_clusters = self.clustered();
        if self.built_clusters {
            self.list = NeighbourList::default();
            self.clusters
                .build(&g, self.sort.starts(), positions, radius);
        } else {
            self.clusters.clear();
            self.list
                .build(&g, self.sort.starts(), positions, radius, half, keep);
        }
        self.pos2.clone_from(&self.pos);
        self.moved2 = None;
        self.list_valid = true;
        self.rebuilds += 1;
    }

    fn forces(&mut self, listed: bool) {
        let n = self.pos.len();
        self.acc.resize(n, [T::zero(); 3]);
        if self.world.rules.functions.is_empty() {
            self.acc.iter_mut().for_each(|a| *a = [T::zero(); 3]);
            return;
        }
        let visc = self.world.rules.any_viscosity();
        let damp = self.world.rules.any_damping();
        if listed && self.simd_forces(visc, damp) {
            return;
        }
        let rules = &self.world.rules;
        let multi = rules.entity_count > 1;
        let ctx = ForceCtx {
            pos: &self.pos,
            vel: &self.vel,
            id: &self.id,
            ent: &self.ent,
            starts: self.sort.starts(),
            grid: self.world.grid,
            rules: &rules.rules,
            entity_count: rules.entity_count,
            tables: &rules.tables.values,
            functions: &rules.functions,
            analytic: self.world.force_eval == ForceEval::Analytic,
            max_cutoff2: T::of(rules.max_cutoff * rules.max_cutoff),
            list: if listed { Some(&self.list) } else { None },
        };
        let acc = &mut self.acc;
        macro_rules! dispatch {
            ($m:literal, $v:literal, $d:literal) => {
                match self.options.pair_mode {
                    PairMode::Gather => ctx.gather::<$m, $v, $d>(acc),
                    PairMode::PairOnce => ctx.pair_once::<$m, $v, $d>(&mut self.buffers, acc),
                }
            };
        }
        match (multi, visc, damp) {
            (false, false, false) => dispatch!(false, false, false),
            (false, true, false) => dispatch!(false, true, false),
            (false, _, true) => dispatch!(false, true, true),
            (true, false, false) => dispatch!(true, false, false),
            (true, true, false) => dispatch!(true, true, false),
            (true, false, true) => dispatch!(true, false, true),
            (true, true, true) => dispatch!(true, true, true),
        }
    }

    /// The listed force pass with AVX-512 when it applies (`f32`, one entity, sampled
    /// tables, a machine with AVX-512): pair-once over the cluster pairs of
    /// [`cluster`], gather over the particle rows ([`simd::Rows`]); `false` where it
    /// does not (the scalar pass runs instead).
    #[cfg(target_arch = "x86_64")]
    fn simd_forces(&mut self, visc: bool, damp: bool) -> bool {
        use std::any::Any;
        let rules = &self.world.rules;
        if !self.vectorised()
            || (self.options.pair_mode == PairMode::PairOnce && !self.built_clusters)
        {
            return false;
        }
        let (Some(pos), Some(vel), Some(acc)) = (
            (&self.pos as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (&self.vel as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (&mut self.acc as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>(),
        ) else {
            return false;
        };
        let max_cutoff2 = (rules.max_cutoff * rules.max_cutoff) as f32;
        // SAFETY: `vectorised` checked AVX-512F above (`avx512`).
        let pair = unsafe { simd::Pair::new(&rules.rules[0], max_cutoff2, &rules.tables.values) };
        let id = &self.id;
        match self.options.pair_mode {
            PairMode::PairOnce => {
                let (c, parts) = (&mut self.clusters, self.buffers.len() + 1);
                // SAFETY: as above.
                unsafe {
                    match (visc, damp) {
                        (false, false) => c.forces::<false, false>(pos, vel, id, &pair, parts, acc),
                        (true, false) => c.forces::<true, false>(pos, vel, id, &pair, parts, acc),
                        (false, true) => c.forces::<false, true>(pos, vel, id, &pair, parts, acc),
                        (true, true) => c.forces::<true, true>(pos, vel, id, &pair, parts, acc),
                    }
                }
            }
            PairMode::Gather => {
                let rows = simd::Rows {
                    pos,
                    vel,
                    id,
                    offsets: self.list.offsets(),
                    neighbours: self.list.neighbours(),
                    pair: &pair,
                };
                acc.par_chunks_mut(CHUNK)
                    .enumerate()
                    .for_each(|(c, chunk)| {
                        let lo = c * CHUNK;
                        let hi = lo + chunk.len();
                        // SAFETY: as above.
                        unsafe {
                            match (visc, damp) {
                                (false, false) => rows.run::<false, false>(lo, hi, chunk),
                                (true, false) => rows.run::<true, false>(lo, hi, chunk),
                                (false, true) => rows.run::<false, true>(lo, hi, chunk),
                                (true, true) => rows.run::<true, true>(lo, hi, chunk),
                            }
                        }
                    });
            }
        }
        true
    }

    #[cfg(not(target_arch = "x86_64"))]
    fn simd_forces(&mut self, _visc: bool, _damp: bool) -> bool {
        false
    }

    /// The rigid bodies (their current state), in scene order.
    pub fn bodies(&self) -> &[crate::bodies::body::RigidBody] {
        self.bodies.bodies()
    }

    /// Pass 6: integrate every fluid particle and apply the walls (object particles
    /// move with their bodies). Through a valid Verlet list it also measures, on the
    /// way, the largest displacement since the list's build for the next substep's
    /// rebuild test (one pass over the state instead of two).
    pub fn integrate(&mut self) {
        let measure = self.listed
            && self.list_valid
            && !self.bodies.active()
            && self.pos2.len() == self.ent.len();
        #[cfg(target_arch = "x86_64")]
        if let Some(moved2) = self.simd_integrate(measure) {
            self.moved2 = moved2;
            return;
        }
        let fluids = self.fluid_count;
        let dt = T::of(self.world.dt);
        let g = self.gravity;
        let integ = self.options.integrator;
        let walls = self.walls;
        let inv_mass = &self.inv_mass;
        let ent = &self.ent;
        let acc = &self.acc;
        let step = |i: usize, x: &mut V3<T>, v: &mut V3<T>| {
            if ent[i] < fluids {
                integrate_particle(
                    x,
                    v,
                    acc[i],
                    inv_mass[ent[i] as usize],
                    g,
                    dt,
                    integ,
                    walls.as_ref(),
                );
            }
        };
        let states = self
            .pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .enumerate()
            .with_min_len(4096);
        let at_build = &self.pos2;
        self.moved2 = if measure {
            Some(
                states
                    .map(|(i, (x, v))| {
                        step(i, x, v);
                        verlet::displacement2(x, &at_build[i])
                    })
                    .reduce(|| 0.0, f64::max),
            )
        } else {
            states.for_each(|(i, (x, v))| step(i, x, v));
            None
        };
    }

    /// [`Self::integrate`] through [`simd::Integration`] where it applies (`f32`, a
    /// machine with AVX-512, [`Self::set_simd`] on): the integration's measure (see
    /// [`Self::measured_displacement2`]) when it ran, `None` where it did not.
    #[cfg(target_arch = "x86_64")]
    fn simd_integrate(&mut self, measure: bool) -> Option<Option<f64>> {
        use std::any::Any;
        if !self.simd || !simd::available() {
            return None;
        }
        fn any<X: 'static>(v: &X) -> Option<&Vec<[f32; 3]>> {
            (v as &dyn Any).downcast_ref::<Vec<[f32; 3]>>()
        }
        let (acc, at_build) = (any(&self.acc)?, any(&self.pos2)?);
        let inv_mass = (&self.inv_mass as &dyn Any).downcast_ref::<Vec<f32>>()?;
        let walls = (&self.walls as &dyn Any).downcast_ref::<Option<WallsT<f32>>>()?;
        let it = simd::Integration {
            acc,
            ent: &self.ent,
            inv_mass,
            fluids: self.fluid_count,
            gravity: f32x3(self.gravity),
            dt: self.world.dt as f32,
            integrator: self.options.integrator,
            walls: walls.as_ref(),
            at_build: measure.then_some(&at_build[..]),
        };
        let pos = (&mut self.pos as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let vel = (&mut self.vel as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let semi = it.integrator == Integrator::SemiImplicit;
        let moved2 = pos
            .par_chunks_mut(INTEGRATE_CHUNK)
            .zip(vel.par_chunks_mut(INTEGRATE_CHUNK))
            .enumerate()
            .map(|(c, (p, v))| {
                // SAFETY: simd::available() checked AVX-512F above.
                unsafe {
                    if semi {
                        it.chunk::<true>(c * INTEGRATE_CHUNK, p, v)
                    } else {
                        it.chunk::<false>(c * INTEGRATE_CHUNK, p, v)
                    }
                }
            })
            .reduce(|| 0.0, f64::max);
        Some(measure.then_some(moved2))
    }

    /// The rigid-body passes of one substep, after the fluid integration: forces into
    /// the bodies, body integration, body–body contacts, walls. See [`crate::backend::rigid_pass`].
    fn rigid_body_pass(&mut self, listed: bool) {
        let b = &mut self.bodies;
        b.apply_particle_forces(&self.acc, &self.id, &self.ent);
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
        }
    }
}

fn permute<X: Copy + Send + Sync>(src: &[X], order: &[u32], dst: &mut Vec<X>) {
    dst.clear();
    dst.par_extend(
        order
            .par_iter()
            .with_min_len(4096)
            .map(|&o| src[o as usize]),
    );
}

impl<T: Real> Solver for CpuSolver<T> {
    fn describe(&self) -> String {
        format!(
            "cpu ({}, {:?}, {} integrator, {}, {} threads)",
            T::NAME,
            self.options.pair_mode,
            self.options.integrator,
            crate::backend::solver::describe_eval(self.world.force_eval),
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
        self.integrate();
        if bodies {
            self.rigid_body_pass(self.listed);
        }
        Ok(())
    }

    /// Precision, particle count, the sorted arrays (positions, velocities, ids,
    /// entities: the sort is stable, so the order a substep starts from changes the
    /// sums' rounding) and the bodies' state. Everything else a substep reads is
    /// rebuilt by the substep itself (keys, bucket starts, forces, per-thread buffers).
    fn save_state_to(&mut self, sink: &mut dyn FnMut(&[u8])) -> Result<bool, SimError> {
        // The Verlet list's order and build time shape the sums' rounding: a run that
        // saves its state rebuilds the list at the next substep, as a resumed run
        // does, so that resuming stays bit for bit.
        self.list_valid = false;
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
        flush(&mut w, sink, true);
        Ok(true)
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), SimError> {
        let bad = |m: String| SimError::Unsupported(format!("cannot restore the CPU state: {m}"));
        let mut r = StateReader::new(state);
        let name = r.str("the precision").map_err(bad)?;
        if name != T::NAME {
            return Err(bad(format!(
                "it was saved at {name} precision, this run is {}",
                T::NAME
            )));
        }
        let n = r.u64("the particle count").map_err(bad)?;
        if n != self.pos.len() as u64 {
            return Err(bad(format!(
                "it holds {n} particles, the scene {}",
                self.pos.len()
            )));
        }
        let n = self.pos.len();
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
        let id = read_u32(&mut r, n).map_err(bad)?;
        let ent = read_u32(&mut r, self.world.entities.len()).map_err(bad)?;
        let mut seen = vec![false; n];
        for &i in &id {
            if std::mem::replace(&mut seen[i as usize], true) {
                return Err(bad(format!("particle id {i} appears twice")));
            }
        }
        let mut bodies = self.bodies.clone();
        bodies.restore_state(&mut r).map_err(bad)?;
        r.finish().map_err(bad)?;
        self.pos = pos;
        self.vel = vel;
        self.id = id;
        self.ent = ent;
        self.bodies = bodies;
        self.pending.clear();
        self.list_valid = false;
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

/// The listed force pass in `f32` with AVX-512 (x86-64 machines that have it, detected
/// at run time; others take the scalar pass): [`Pair`](simd::Pair), the force of 16
/// pairs at once, shared with [`cluster`]; the gather pass over one row of the Verlet
/// list, up to 16 candidates, per step of 16 lanes; the integration. Each lane makes
/// exactly the scalar pass's operations ([`pair_force`] with the one rule of a
/// one-entity scene, table lookup), so every pair's force is bit for bit the scalar
/// one; only the order in which the forces are summed differs (lanes, then a fixed
/// horizontal sum). Coincident particles (`r = 0`) take their direction from their ids,
/// as in the scalar pass.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{PairRule, WallsT, coincident_direction, verlet};
    use crate::world::Integrator;
    use std::arch::x86_64::*;

    /// Whether this machine runs the AVX-512 pass.
    pub(super) fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
    }

    /// For a test of an AVX-512 pass: whether this machine can run it. Without
    /// AVX-512F it prints a SKIP line and says no, except in CI (`CI` set), where the
    /// passes must be tested and it fails instead.
    #[cfg(test)]
    pub(super) fn testable(test: &str) -> bool {
        if available() {
            return true;
        }
        assert!(
            std::env::var_os("CI").is_none(),
            "{test}: CI must test the AVX-512 passes, and this machine has no AVX-512F"
        );
        eprintln!("SKIP {test}: this machine has no AVX-512F");
        false
    }

    /// The inputs of the gather pass (sorted state, the list's rows, the one rule).
    pub(super) struct Rows<'a> {
        pub pos: &'a [[f32; 3]],
        pub vel: &'a [[f32; 3]],
        pub id: &'a [u32],
        pub offsets: &'a [u32],
        pub neighbours: &'a [u32],
        pub pair: &'a Pair<'a>,
    }

    /// Lanes `m` of `record[j] - own`, component by component, for the 3-float records
    /// at `base` (`j3` = 3 j per lane); masked-off lanes give `0 - own`. `x` and `y` come
    /// in one 8-byte load a lane ([`gathered_pairs`]), `z` in a 4-byte one: 24 loads for
    /// 16 lanes where three 4-byte gathers make 48.
    ///
    /// # Safety
    /// The machine has AVX-512F, and `base + 3 j + 2` is inside the records for every
    /// lane in `m`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn gathered_minus(
        m: __mmask16,
        j3: __m512i,
        base: *const f32,
        own: [__m512; 3],
    ) -> [__m512; 3] {
        // SAFETY: the caller's; `x, y` of record j are `base[3 j]` and `base[3 j + 1]`.
        unsafe {
            let [x, y] = gathered_pairs(m, j3, base);
            let z = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m, j3, base.add(2));
            [
                _mm512_sub_ps(x, own[0]),
                _mm512_sub_ps(y, own[1]),
                _mm512_sub_ps(z, own[2]),
            ]
        }
    }

    /// Lanes `m` of `(base[at], base[at + 1])` as two vectors (the first floats, the
    /// second floats; masked-off lanes give 0): one 8-byte gather per 8 lanes instead of
    /// a 4-byte gather per float, then the pairs split apart (the same values loaded).
    ///
    /// # Safety
    /// The machine has AVX-512F, and `base + at + 1` is readable for every lane in `m`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn gathered_pairs(m: __mmask16, at: __m512i, base: *const f32) -> [__m512; 2] {
        let zero = _mm512_setzero_pd();
        let base = base as *const f64;
        // SAFETY: the caller's; lanes 0–7 of `at` with mask bits 0–7, lanes 8–15 with
        // bits 8–15 (the scale 4 counts `at` in floats).
        let (lo, hi) = unsafe {
            (
                _mm512_mask_i32gather_pd::<4>(zero, m as u8, _mm512_castsi512_si256(at), base),
                _mm512_mask_i32gather_pd::<4>(
                    zero,
                    (m >> 8) as u8,
                    _mm512_extracti64x4_epi64::<1>(at),
                    base,
                ),
            )
        };
        let (lo, hi) = (_mm512_castpd_ps(lo), _mm512_castpd_ps(hi));
        let first = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        let second = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        [
            _mm512_permutex2var_ps(lo, first, hi),
            _mm512_permutex2var_ps(lo, second, hi),
        ]
    }

    /// The three sums `[Σ x, Σ y, Σ z]` of the lanes, each summed in the tree order of
    /// `_mm512_reduce_add_ps` (halves of 8, of 4, then `(s0 + s2) + (s1 + s3)`), the
    /// three reductions sharing their last steps.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn reduce3(x: __m512, y: __m512, z: __m512) -> [f32; 3] {
        let h8 = |a: __m512| {
            _mm256_add_ps(
                _mm512_castps512_ps256(a),
                _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(a))),
            )
        };
        let h4 = |a: __m256| _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps::<1>(a));
        let (x, y, z) = (h4(h8(x)), h4(h8(y)), h4(h8(z)));
        // [x0 + x2, x1 + x3, y0 + y2, y1 + y3] and [z0 + z2, z1 + z3, ..]
        let xy = _mm_add_ps(_mm_movelh_ps(x, y), _mm_movehl_ps(y, x));
        let z = _mm_add_ps(z, _mm_movehl_ps(z, z));
        let s = _mm_hadd_ps(xy, z);
        let mut out = [0f32; 4];
        // SAFETY: a 4-lane store into 4 floats.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), s) };
        [out[0], out[1], out[2]]
    }

    /// The integration's inputs (sorted `f32` state) for [`Integration::chunk`]: the
    /// AVX-512 twin of [`super::integrate_particle`] and [`verlet::displacement2`].
    pub(super) struct Integration<'a> {
        pub acc: &'a [[f32; 3]],
        pub ent: &'a [u32],
        /// Per entity (1/mass).
        pub inv_mass: &'a [f32],
        /// Entities below this are fluids and integrate.
        pub fluids: u32,
        pub gravity: [f32; 3],
        /// The substep (time).
        pub dt: f32,
        pub integrator: Integrator,
        pub walls: Option<&'a WallsT<f32>>,
        /// The positions at the list's build, where the displacement is measured.
        pub at_build: Option<&'a [[f32; 3]]>,
    }

    /// The permutations that split three vectors of 16 records of 3 (48 floats) into
    /// one vector per component ([`Split3::apply`]); built once per chunk, outside the
    /// per-block loop.
    struct Split3 {
        /// Per component: the lanes taken from the first two vectors, then the ones
        /// from the third.
        first: [__m512i; 3],
        second: [__m512i; 3],
    }

    impl Split3 {
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn new() -> Self {
            // Component c of record l is float 3 l + c: the floats below 32 come from
            // the first two vectors, the rest from the third.
            let pick = |c: usize, from_third: bool| {
                let lanes: [i32; 16] = std::array::from_fn(|l| {
                    let e = 3 * l + c;
                    match (e < 32, from_third) {
                        (true, false) => e as i32,
                        (false, false) => 0,
                        (true, true) => l as i32,
                        (false, true) => (16 + e - 32) as i32,
                    }
                });
                // SAFETY: a 16-lane load from 16 ints.
                unsafe { _mm512_loadu_si512(lanes.as_ptr() as *const _) }
            };
            Split3 {
                first: [0, 1, 2].map(|c| pick(c, false)),
                second: [0, 1, 2].map(|c| pick(c, true)),
            }
        }

        /// `a`'s records as `[x, y, z]`, lane `l` of each from record `l`.
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn apply(&self, a: [__m512; 3]) -> [__m512; 3] {
            [0, 1, 2].map(|c| {
                let two = _mm512_permutex2var_ps(a[0], self.first[c], a[1]);
                _mm512_permutex2var_ps(two, self.second[c], a[2])
            })
        }
    }

    /// `v` laid out like three vectors of 16 records of 3: the vector `k` whose lane `l`
    /// holds `v[(16 k + l) % 3]`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn records3(v: [f32; 3]) -> [__m512; 3] {
        [0, 1, 2].map(|k| {
            let lanes: [f32; 16] = std::array::from_fn(|l| v[(16 * k + l) % 3]);
            // SAFETY: a 16-lane load from 16 floats.
            unsafe { _mm512_loadu_ps(lanes.as_ptr()) }
        })
    }

    impl Integration<'_> {
        /// Integrates the sorted places `lo..lo + pos.len()` (`pos`, `vel` theirs) and
        /// returns the largest squared displacement since the list's build among them
        /// (length², NaN as infinite; 0 where not measured). Every value is bit for bit
        /// the scalar pass's: 16 records at a time in their own layout (`a = F / m + g`
        /// and both Euler updates are per component); a block holding an object
        /// particle, or one that crossed a wall, takes the scalar code for its walls and
        /// its measure; the measure splits the components apart to sum them in `f64`.
        ///
        /// # Safety
        /// The machine has AVX-512F ([`available`]).
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn chunk<const SEMI: bool>(
            &self,
            lo: usize,
            pos: &mut [[f32; 3]],
            vel: &mut [[f32; 3]],
        ) -> f64 {
            let n = pos.len();
            assert!(
                vel.len() == n
                    && lo + n <= self.acc.len()
                    && lo + n <= self.ent.len()
                    && self.at_build.is_none_or(|b| lo + n <= b.len())
                    && self.fluids as usize <= self.inv_mass.len()
            );
            let scalar = |i: usize, x: &mut [f32; 3], v: &mut [f32; 3], walls_only: bool| {
                let e = self.ent[lo + i];
                if walls_only {
                    if let Some(w) = self.walls
                        && e < self.fluids
                    {
                        super::apply_walls(x, v, w);
                    }
                } else if e < self.fluids {
                    super::integrate_particle(
                        x,
                        v,
                        self.acc[lo + i],
                        self.inv_mass[e as usize],
                        self.gravity,
                        self.dt,
                        self.integrator,
                        self.walls,
                    );
                }
                self.at_build
                    .map_or(0.0, |b| verlet::displacement2(x, &b[lo + i]))
            };
            let dt = _mm512_set1_ps(self.dt);
            let g = records3(self.gravity);
            let (lo_wall, hi_wall) = match self.walls {
                Some(w) => (records3(w.min), records3(w.max)),
                None => {
                    let inf = [f32::INFINITY; 3];
                    (records3(inf.map(|x| -x)), records3(inf))
                }
            };
            let fluids = _mm512_set1_epi32(self.fluids as i32);
            // Lane l of vector k belongs to record (16 k + l) / 3.
            let owner: [__m512i; 3] = [0, 1, 2].map(|k| {
                let lanes: [i32; 16] = std::array::from_fn(|l| ((16 * k + l) / 3) as i32);
                // SAFETY: a 16-lane load from 16 ints.
                unsafe { _mm512_loadu_si512(lanes.as_ptr() as *const _) }
            });
            let split = Split3::new();
            let mut moved = _mm512_setzero_pd();
            let mut moved_scalar = 0.0f64;
            let blocks = n / 16;
            for b in 0..blocks {
                let at = lo + 16 * b;
                // SAFETY: at + 16 <= lo + n <= ent.len().
                let e = unsafe { _mm512_loadu_si512(self.ent.as_ptr().add(at) as *const _) };
                if _mm512_cmplt_epu32_mask(e, fluids) != 0xffff {
                    // An object particle among them.
                    for i in 16 * b..16 * b + 16 {
                        let (x, v) = (&mut pos[i], &mut vel[i]);
                        moved_scalar = moved_scalar.max(scalar(i, x, v, false));
                    }
                    continue;
                }
                // SAFETY: every lane's entity is below fluids <= inv_mass.len().
                let im = unsafe { _mm512_i32gather_ps::<4>(e, self.inv_mass.as_ptr()) };
                // SAFETY: records at..at + 16 of each array (48 floats from float 3 at,
                // in bounds by the assertion above); p and v are this chunk's.
                unsafe {
                    let p = pos.as_mut_ptr().add(16 * b) as *mut f32;
                    let v = vel.as_mut_ptr().add(16 * b) as *mut f32;
                    let f = self.acc.as_ptr().add(at) as *const f32;
                    let mut hit = 0u16;
                    for k in 0..3 {
                        let (pk, vk) = (p.add(16 * k), v.add(16 * k));
                        let a = _mm512_add_ps(
                            _mm512_mul_ps(
                                _mm512_loadu_ps(f.add(16 * k)),
                                _mm512_permutexvar_ps(owner[k], im),
                            ),
                            g[k],
                        );
                        let (mut x, mut w) = (_mm512_loadu_ps(pk), _mm512_loadu_ps(vk));
                        if SEMI {
                            w = _mm512_add_ps(w, _mm512_mul_ps(a, dt));
                            x = _mm512_add_ps(x, _mm512_mul_ps(w, dt));
                        } else {
                            x = _mm512_add_ps(x, _mm512_mul_ps(w, dt));
                            w = _mm512_add_ps(w, _mm512_mul_ps(a, dt));
                        }
                        hit |= _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, lo_wall[k])
                            | _mm512_cmp_ps_mask::<_CMP_GT_OQ>(x, hi_wall[k]);
                        _mm512_storeu_ps(pk, x);
                        _mm512_storeu_ps(vk, w);
                    }
                    if hit != 0 {
                        // Some particle crossed a wall: the walls and the measure as the
                        // scalar pass has them, on the integrated records.
                        for i in 16 * b..16 * b + 16 {
                            let (x, v) = (&mut pos[i], &mut vel[i]);
                            moved_scalar = moved_scalar.max(scalar(i, x, v, true));
                        }
                        continue;
                    }
                    let Some(build) = self.at_build else {
                        continue;
                    };
                    let q = build.as_ptr().add(at) as *const f32;
                    let d = [0, 1, 2].map(|k| {
                        _mm512_sub_ps(
                            _mm512_loadu_ps(p.add(16 * k)),
                            _mm512_loadu_ps(q.add(16 * k)),
                        )
                    });
                    let [dx, dy, dz] = split.apply(d);
                    let wide = |c: __m512, upper: bool| {
                        let c = _mm512_castps_pd(c);
                        let h = if upper {
                            _mm512_extractf64x4_pd::<1>(c)
                        } else {
                            _mm512_castpd512_pd256(c)
                        };
                        _mm512_cvtps_pd(_mm256_castpd_ps(h))
                    };
                    for upper in [false, true] {
                        let (x, y, z) = (wide(dx, upper), wide(dy, upper), wide(dz, upper));
                        let r2 = _mm512_add_pd(
                            _mm512_add_pd(_mm512_mul_pd(x, x), _mm512_mul_pd(y, y)),
                            _mm512_mul_pd(z, z),
                        );
                        let nan = _mm512_cmp_pd_mask::<_CMP_UNORD_Q>(r2, r2);
                        let r2 = _mm512_mask_mov_pd(r2, nan, _mm512_set1_pd(f64::INFINITY));
                        moved = _mm512_max_pd(moved, r2);
                    }
                }
            }
            for i in 16 * blocks..n {
                let (x, v) = (&mut pos[i], &mut vel[i]);
                moved_scalar = moved_scalar.max(scalar(i, x, v, false));
            }
            moved_scalar.max(_mm512_reduce_max_pd(moved))
        }
    }

    /// `|d|²` of each lane, `(x² + y²) + z²` (the scalar pass's order).
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn norm2(d: [__m512; 3]) -> __m512 {
        norm_dot(d, d)
    }

    /// The one rule of a one-entity scene as vectors: the pair force of 16 lanes at
    /// once, each lane's bit for bit [`super::pair_force`] (sampled table). Shared by
    /// the row pass ([`Rows::run`]) and the cluster-pair pass ([`super::cluster`]).
    pub(super) struct Pair<'a> {
        one: __m512,
        sign: __m512i,
        maxc2: __m512,
        cut2: __m512,
        tcut: __m512,
        inv_dr: __m512,
        last: __m512i,
        toff: __m512i,
        visc: __m512,
        damp: __m512,
        tables: &'a [f32],
        /// The rule itself, for the scalar pass over coincident pairs.
        pub rule: PairRule,
    }

    impl<'a> Pair<'a> {
        /// The vectors of `rule` (its table inside `tables`: asserted, what makes the
        /// table gathers of [`Pair::force`] in bounds) and the largest cut-off squared
        /// (length²).
        #[target_feature(enable = "avx512f")]
        pub(super) fn new(rule: &PairRule, max_cutoff2: f32, tables: &'a [f32]) -> Pair<'a> {
            let t = rule.table;
            assert!(t.len >= 2 && (t.offset + t.len) as usize <= tables.len());
            Pair {
                one: _mm512_set1_ps(1.0),
                sign: _mm512_set1_epi32(i32::MIN),
                maxc2: _mm512_set1_ps(max_cutoff2),
                cut2: _mm512_set1_ps(rule.cutoff2),
                tcut: _mm512_set1_ps(t.cutoff),
                inv_dr: _mm512_set1_ps(t.inv_dr),
                last: _mm512_set1_epi32((t.len - 2) as i32),
                toff: _mm512_set1_epi32(t.offset as i32),
                visc: _mm512_set1_ps(rule.viscosity),
                damp: _mm512_set1_ps(rule.damping),
                tables,
                rule: *rule,
            }
        }

        /// The table array the rule's table is in.
        pub(super) fn tables(&self) -> &'a [f32] {
            self.tables
        }

        /// The lanes of `m` whose squared distance `r2` is within the cut-offs.
        #[inline]
        #[target_feature(enable = "avx512f")]
        pub(super) fn in_range(&self, m: __mmask16, r2: __m512) -> __mmask16 {
            m & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, self.maxc2)
                & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, self.cut2)
        }

        /// The lanes of `mk` where the pair is coincident (`r2 == 0`): [`Pair::force`]
        /// needs their direction from the particles' ids.
        #[inline]
        #[target_feature(enable = "avx512f")]
        pub(super) fn coincident(&self, mk: __mmask16, r2: __m512) -> __mmask16 {
            mk & _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(r2, _mm512_setzero_ps())
        }

        /// The distance `r` (length) and the direction `n = d / r` of each lane, from
        /// `d = x_j - x_i` and `r2 = |d|²` (a coincident lane's `n` is not finite).
        #[inline]
        #[target_feature(enable = "avx512f")]
        pub(super) fn direction(&self, d: [__m512; 3], r2: __m512) -> (__m512, [__m512; 3]) {
            let r = _mm512_sqrt_ps(r2);
            let inv = _mm512_div_ps(self.one, r);
            let n = [
                _mm512_mul_ps(d[0], inv),
                _mm512_mul_ps(d[1], inv),
                _mm512_mul_ps(d[2], inv),
            ];
            (r, n)
        }

        /// The force on `i` from `j` in the lanes of `mk` (`+0` elsewhere), from the
        /// distance `r` and direction `n` of [`Pair::direction`] (coincident lanes' `n`
        /// set from their ids, or those lanes left out of `mk`) and `dv = v_j - v_i`
        /// (length/time; read only with `VISC` or `DAMP`).
        ///
        /// # Safety
        /// The machine has AVX-512F.
        #[inline]
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn force<const VISC: bool, const DAMP: bool>(
            &self,
            mk: __mmask16,
            r: __m512,
            n: [__m512; 3],
            dv: [__m512; 3],
        ) -> [__m512; 3] {
            // table_lookup: zero at and beyond the table's cut-off.
            let mt = mk & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r, self.tcut);
            let x = _mm512_mul_ps(r, self.inv_dr);
            let k = _mm512_min_epu32(_mm512_cvttps_epu32(x), self.last);
            let frac = _mm512_sub_ps(x, _mm512_cvtepu32_ps(k));
            let at = _mm512_add_epi32(self.toff, k);
            // SAFETY: offset + k + 1 < offset + len, inside the table array (`new`).
            let [a, b] = unsafe { gathered_pairs(mt, at, self.tables.as_ptr()) };
            let f = _mm512_add_ps(a, _mm512_mul_ps(_mm512_sub_ps(b, a), frac));
            let negf = _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(f), self.sign));
            let mut o = [
                _mm512_mul_ps(negf, n[0]),
                _mm512_mul_ps(negf, n[1]),
                _mm512_mul_ps(negf, n[2]),
            ];
            if VISC {
                for c in 0..3 {
                    o[c] = _mm512_add_ps(o[c], _mm512_mul_ps(self.visc, dv[c]));
                }
            }
            if DAMP {
                let dn = norm_dot(dv, n);
                let c = _mm512_mul_ps(self.damp, dn);
                for (o, n) in o.iter_mut().zip(n) {
                    *o = _mm512_add_ps(*o, _mm512_mul_ps(c, n));
                }
            }
            [
                _mm512_maskz_mov_ps(mk, o[0]),
                _mm512_maskz_mov_ps(mk, o[1]),
                _mm512_maskz_mov_ps(mk, o[2]),
            ]
        }
    }

    /// Particles on top of each other: the direction of each lane of `same` is
    /// `direction(lane)` ([`coincident_direction`] of its ids).
    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx512f")]
    fn set_coincident(
        n: &mut [__m512; 3],
        same: __mmask16,
        mut direction: impl FnMut(usize) -> [f32; 3],
    ) {
        let mut u = [[0f32; 16]; 3];
        for (c, u) in u.iter_mut().enumerate() {
            // SAFETY: a 16-lane store into 16 floats.
            unsafe { _mm512_storeu_ps(u.as_mut_ptr(), n[c]) };
        }
        let mut lanes = same as u32;
        while lanes != 0 {
            let l = lanes.trailing_zeros() as usize;
            let c = direction(l);
            (u[0][l], u[1][l], u[2][l]) = (c[0], c[1], c[2]);
            lanes &= lanes - 1;
        }
        for (c, u) in u.iter().enumerate() {
            // SAFETY: a 16-lane load from 16 floats.
            n[c] = unsafe { _mm512_loadu_ps(u.as_ptr()) };
        }
    }

    /// `a · b` of each lane, `(x + y) + z`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn norm_dot(a: [__m512; 3], b: [__m512; 3]) -> __m512 {
        _mm512_add_ps(
            _mm512_add_ps(_mm512_mul_ps(a[0], b[0]), _mm512_mul_ps(a[1], b[1])),
            _mm512_mul_ps(a[2], b[2]),
        )
    }

    impl Rows<'_> {
        /// Rows `lo..hi` of a full list (gather): `out[i - lo]` is set to row `i`'s sum.
        /// (Pair-once takes [`super::cluster`].)
        ///
        /// # Safety
        /// The machine has AVX-512F ([`available`]).
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn run<const VISC: bool, const DAMP: bool>(
            &self,
            lo: usize,
            hi: usize,
            out: &mut [[f32; 3]],
        ) {
            let n = self.pos.len();
            // What makes every gather below in bounds: the list's entries are below n
            // (checked at its build), the table refs inside their array (`Pair::new`).
            assert!(
                self.vel.len() == n
                    && self.id.len() == n
                    && self.offsets.len() == n + 1
                    && hi <= n
                    && lo <= hi
                    && out.len() == hi - lo
            );
            let pair = self.pair;
            let pos = self.pos.as_ptr() as *const f32;
            let vel = self.vel.as_ptr() as *const f32;
            let zero = _mm512_setzero_ps();
            for i in lo..hi {
                let (s, e) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
                let row = &self.neighbours[s..e];
                let p = self.pos[i];
                let (px, py, pz) = (
                    _mm512_set1_ps(p[0]),
                    _mm512_set1_ps(p[1]),
                    _mm512_set1_ps(p[2]),
                );
                let v = self.vel[i];
                let (vx, vy, vz) = (
                    _mm512_set1_ps(v[0]),
                    _mm512_set1_ps(v[1]),
                    _mm512_set1_ps(v[2]),
                );
                let (mut ax, mut ay, mut az) = (zero, zero, zero);
                for block in row.chunks(16) {
                    let m: __mmask16 = ((1u32 << block.len()) - 1) as u16;
                    // SAFETY: lanes beyond the block are masked off.
                    let j = unsafe { _mm512_maskz_loadu_epi32(m, block.as_ptr() as *const i32) };
                    let j3 = _mm512_add_epi32(j, _mm512_slli_epi32::<1>(j));
                    // SAFETY: 3 j + 2 < 3 n for every listed j < n.
                    let [dx, dy, dz] = unsafe { gathered_minus(m, j3, pos, [px, py, pz]) };
                    let r2 = norm2([dx, dy, dz]);
                    let mk = pair.in_range(m, r2);
                    if mk == 0 {
                        continue;
                    }
                    let dv = if VISC || DAMP {
                        // SAFETY: as the positions.
                        unsafe { gathered_minus(mk, j3, vel, [vx, vy, vz]) }
                    } else {
                        [zero; 3]
                    };
                    let (r, mut n) = pair.direction([dx, dy, dz], r2);
                    let same = pair.coincident(mk, r2);
                    if same != 0 {
                        set_coincident(&mut n, same, |l| {
                            coincident_direction(self.id[i], self.id[block[l] as usize])
                        });
                    }
                    // SAFETY: AVX-512F (this function's).
                    let [ox, oy, oz] = unsafe { pair.force::<VISC, DAMP>(mk, r, n, dv) };
                    ax = _mm512_mask_add_ps(ax, mk, ax, ox);
                    ay = _mm512_mask_add_ps(ay, mk, ay, oy);
                    az = _mm512_mask_add_ps(az, mk, az, oz);
                }
                out[i - lo] = reduce3(ax, ay, az);
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        /// A few thousand floats of mixed signs and magnitudes, signed zeros among them.
        fn values(seed: u64, n: usize) -> Vec<f32> {
            let mut x = seed;
            (0..n)
                .map(|k| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let u = (x >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                    match k % 7 {
                        0 => 0.0,
                        1 => -0.0,
                        2 => u * 1e-6,
                        3 => u * 1e6,
                        _ => u,
                    }
                })
                .collect()
        }

        #[test]
        fn reduce3_sums_as_reduce_add_ps_bit_for_bit() {
            if !testable("reduce3_sums_as_reduce_add_ps_bit_for_bit") {
                return;
            }
            let v = values(3, 48 * 200);
            for c in v.chunks_exact(48) {
                // SAFETY: AVX-512F checked; 16-float loads from 48 floats.
                let (got, want) = unsafe {
                    let (x, y, z) = (
                        _mm512_loadu_ps(c.as_ptr()),
                        _mm512_loadu_ps(c.as_ptr().add(16)),
                        _mm512_loadu_ps(c.as_ptr().add(32)),
                    );
                    (
                        reduce3(x, y, z),
                        [
                            _mm512_reduce_add_ps(x),
                            _mm512_reduce_add_ps(y),
                            _mm512_reduce_add_ps(z),
                        ],
                    )
                };
                assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits), "{c:?}");
            }
        }

        #[test]
        fn integration_is_the_scalar_one_bit_for_bit() {
            if !testable("integration_is_the_scalar_one_bit_for_bit") {
                return;
            }
            // 16 blocks and a tail; objects in some blocks; particles leaving the box
            // on every side, moving in and out; a NaN; with and without walls and the
            // measure, both integrators.
            let n = 16 * 16 + 7;
            let v = values(21, 12 * n);
            let rec = |k: usize| -> Vec<[f32; 3]> {
                (0..n)
                    .map(|i| std::array::from_fn(|c| v[(3 * n) * k + 3 * i + c]))
                    .collect()
            };
            let mut pos: Vec<[f32; 3]> = rec(0).iter().map(|p| p.map(|x| 4.0 * x)).collect();
            let vel: Vec<[f32; 3]> = rec(1)
                .iter()
                .map(|p| p.map(|x| (x * 1e3).clamp(-50.0, 50.0)))
                .collect();
            let acc = rec(2);
            let at_build = rec(3);
            pos[40][1] = f32::NAN;
            let ent: Vec<u32> = (0..n as u32)
                .map(|i| if i % 97 == 5 { 3 } else { i % 3 })
                .collect();
            let inv_mass = [1.0, 0.5, 3.0, 2.0];
            let w = WallsT {
                min: [-1.0, -1.5, -1.0],
                max: [1.0, 1.2, 1.5],
                normal_attenuation: 0.3,
                tangent_attenuation: 0.0,
            };
            for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
                for walls in [Some(&w), None] {
                    for measure in [true, false] {
                        let it = Integration {
                            acc: &acc,
                            ent: &ent,
                            inv_mass: &inv_mass,
                            fluids: 3,
                            gravity: [0.0, -9.81, 0.25],
                            dt: 1.0 / 192.0,
                            integrator,
                            walls,
                            at_build: measure.then_some(&at_build[..]),
                        };
                        let (mut p, mut q) = (pos.clone(), vel.clone());
                        let (lo, hi) = (32, n);
                        // SAFETY: AVX-512F checked.
                        let got = unsafe {
                            if integrator == Integrator::SemiImplicit {
                                it.chunk::<true>(lo, &mut p[lo..hi], &mut q[lo..hi])
                            } else {
                                it.chunk::<false>(lo, &mut p[lo..hi], &mut q[lo..hi])
                            }
                        };
                        let (mut pw, mut qw) = (pos.clone(), vel.clone());
                        let mut want = 0.0f64;
                        for i in lo..hi {
                            if ent[i] < 3 {
                                super::super::integrate_particle(
                                    &mut pw[i],
                                    &mut qw[i],
                                    acc[i],
                                    inv_mass[ent[i] as usize],
                                    it.gravity,
                                    it.dt,
                                    integrator,
                                    walls,
                                );
                            }
                            if measure {
                                want = want.max(verlet::displacement2(&pw[i], &at_build[i]));
                            }
                        }
                        let case = format!(
                            "{integrator:?}, walls {}, measure {measure}",
                            walls.is_some()
                        );
                        assert_eq!(got.to_bits(), want.to_bits(), "{case}: {got} vs {want}");
                        let bits = |a: &[[f32; 3]]| -> Vec<u32> {
                            a.iter().flatten().map(|x| x.to_bits()).collect()
                        };
                        for i in 0..n {
                            assert_eq!(
                                bits(&p[i..=i]),
                                bits(&pw[i..=i]),
                                "{case}: position {i}: {:?} vs {:?}",
                                p[i],
                                pw[i]
                            );
                            assert_eq!(
                                bits(&q[i..=i]),
                                bits(&qw[i..=i]),
                                "{case}: velocity {i}: {:?} vs {:?}",
                                q[i],
                                qw[i]
                            );
                        }
                    }
                }
            }
        }

        #[test]
        fn pair_gathers_load_what_single_gathers_load() {
            if !testable("pair_gathers_load_what_single_gathers_load") {
                return;
            }
            let table = values(9, 301);
            let records = values(11, 3 * 97);
            for (k, m) in [
                0xffffu16, 0x0001, 0x8000, 0x00ff, 0xff00, 0x5a5a, 0x0000, 0x7ffe,
            ]
            .into_iter()
            .enumerate()
            {
                // Lane l reads pair at[l] (any place but the last) and record j[l].
                let at: Vec<i32> = (0..16).map(|l| ((l * 37 + k * 11) % 300) as i32).collect();
                let j: Vec<i32> = (0..16).map(|l| ((l * 13 + k * 5) % 97) as i32).collect();
                let own = [0.25f32, -1.5, 3.0];
                // SAFETY: AVX-512F checked; every index reads inside its array.
                let (pairs, minus, want_pairs, want_minus) = unsafe {
                    let at = _mm512_loadu_si512(at.as_ptr() as *const _);
                    let j = _mm512_loadu_si512(j.as_ptr() as *const _);
                    let j3 = _mm512_add_epi32(j, _mm512_slli_epi32::<1>(j));
                    let zero = _mm512_setzero_ps();
                    let ownv = own.map(|x| _mm512_set1_ps(x));
                    let t = table.as_ptr();
                    let r = records.as_ptr();
                    let want_minus = [0, 1, 2].map(|c| {
                        _mm512_sub_ps(
                            _mm512_mask_i32gather_ps::<4>(zero, m, j3, r.add(c)),
                            ownv[c],
                        )
                    });
                    (
                        gathered_pairs(m, at, t),
                        gathered_minus(m, j3, r, ownv),
                        [
                            _mm512_mask_i32gather_ps::<4>(zero, m, at, t),
                            _mm512_mask_i32gather_ps::<4>(zero, m, at, t.add(1)),
                        ],
                        want_minus,
                    )
                };
                let bits = |v: &[__m512]| -> Vec<u32> {
                    v.iter()
                        .flat_map(|x| {
                            let mut a = [0f32; 16];
                            // SAFETY: a 16-lane store into 16 floats.
                            unsafe { _mm512_storeu_ps(a.as_mut_ptr(), *x) };
                            a.map(f32::to_bits)
                        })
                        .collect()
                };
                assert_eq!(bits(&pairs), bits(&want_pairs), "mask {m:#x}, at {at:?}");
                assert_eq!(bits(&minus), bits(&want_minus), "mask {m:#x}, j {j:?}");
            }
        }
    }
}
