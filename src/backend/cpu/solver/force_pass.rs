//! The force phase of [`CpuSolver`]'s substep: the Verlet list's rebuild test and
//! build, then the force pass (the scalar `ForceCtx`, or the vector kernels at the
//! solver's SIMD level: [`crate::backend::cpu::cluster`] for pair-once, [`crate::backend::cpu::vector::Rows`] for
//! gather).
//!
//! Through the list, fast dynamic bodies (movers, chosen at each build) are left out
//! of it and their particles' pairs searched every substep instead
//! (`CpuSolver::mover_forces`); so are, without dynamic bodies, the fast fluid
//! particles (a stream's, `CpuSolver::fast_places`: placed after the listed ones at
//! the build, out of the sort's buckets, as the births since a build are), so that a
//! fast stream no longer rebuilds the list for every particle.
//!
//! Entry points: [`CpuSolver::compute_forces`], [`CpuSolver::compute_forces_listed`],
//! [`CpuSolver::rebuild_list`].

use super::CpuSolver;
use crate::backend::cpu::cluster;
use crate::backend::cpu::pair::{ForceCtx, dot, f32x3, pair_force, sub};
use crate::backend::cpu::types::{MAX_FAST_UNLISTED, MAX_LIFE, MOVER_LIFE, V3, VECTOR_CHUNK};
use crate::backend::cpu::vector;
use crate::backend::solver::PairMode;
use crate::backend::verlet::{self, NeighbourList};
use crate::model::beyond_cutoff;
use crate::model::forces::{ForceEval, NO_FUNCTION};
use crate::model::grid::{self, NeighbourRanges};
use crate::model::real::Real;
use rayon::prelude::*;

impl<T: Real> CpuSolver<T> {
    /// Pass 5: forces on every particle into `force` by the per-substep search of the
    /// grid. Requires [`Self::sort`] first (it walks the last sort's bucket starts).
    pub fn compute_forces(&mut self) {
        self.forces(false);
    }

    /// Pass 5 through the Verlet list: rebuilds it (sort by the list's grid, then the
    /// list) when it is invalid or some particle it holds has moved half the skin since
    /// its build, then the forces on every particle into `force` — the same pairs as
    /// [`Self::sort`] + [`Self::compute_forces`], summed in another order.
    pub fn compute_forces_listed(&mut self) {
        let limit = 0.5 * self.skin * verlet::REBUILD_MARGIN;
        // Never NaN: a NaN displacement counts as infinite. Measured by the last
        // integration where it could (no dynamic body places particles after it).
        let moved2 = self
            .moved2
            .take()
            .unwrap_or_else(|| self.listed_displacement2());
        if !self.list_valid || moved2 >= limit * limit || self.built_clusters != self.clustered() {
            self.rebuild_list();
        }
        self.list_age = self.list_age.map(|a| a + 1);
        self.forces(true);
    }

    /// Builds the list: sorts the state by the list's grid (cells of the cut-off plus
    /// the skin; the state stays in this order while the list lives, so that rows are
    /// read in order and candidates lie near; the sort's bucket starts are the GPU's at
    /// the same build where no fluid particle is fast), then lists the pairs. The fast
    /// fluid particles (`Self::fast_places`) go after the sorted places, unlisted.
    pub fn rebuild_list(&mut self) {
        let g = self.list_grid;
        // The cluster pass's packed state and forces are made again after the build:
        // freed first, so that they never meet the sort's second buffers.
        self.clusters.free_scratch();
        // The fast fluid particles go after the others, out of the sort's buckets and
        // the list, searched every substep as births are (`Self::fast_places`).
        let fast = self.fast_places();
        let held = self.pos.len() - fast.len();
        self.fast_count = fast.len();
        if !fast.is_empty() {
            let mut order = Vec::with_capacity(self.pos.len());
            let mut next = fast.iter().copied().peekable();
            for i in 0..self.pos.len() as u32 {
                if next.peek() == Some(&i) {
                    next.next();
                } else {
                    order.push(i);
                }
            }
            order.extend_from_slice(&fast);
            self.reorder(&order);
        }
        self.sort_held(g, held);
        // The sorts' second buffers are needed again only at the next rebuild: freed
        // meanwhile (`pos2` becomes the list's reference positions below).
        self.vel2 = Vec::new();
        self.id2 = Vec::new();
        self.ent2 = Vec::new();
        self.find_movers();
        let rules = &self.world.rules;
        let half = self.options.pair_mode == PairMode::PairOnce;
        let pos = &self.pos[..held];
        let ent = &self.ent[..held];
        let movers = &self.movers;
        // The pairs the list holds: a rule in force, neither side a mover.
        let pairs = cluster::EntityPairs::new(rules.entity_count, |a, b| {
            rules.rule(a, b).function != NO_FUNCTION && !movers[a as usize] && !movers[b as usize]
        });
        let keep = |i: usize, j: usize| pairs.listed(ent[i], ent[j]);
        let radius = rules.max_cutoff + self.skin;
        let converted: Vec<[f32; 3]>;
        let positions: &[[f32; 3]] =
            match (&self.pos as &dyn std::any::Any).downcast_ref::<Vec<[f32; 3]>>() {
                Some(p) => &p[..held],
                None => {
                    converted = pos.iter().map(|p| f32x3(*p)).collect();
                    &converted
                }
            };
        self.built_clusters = self.clustered();
        if self.built_clusters {
            self.list = NeighbourList::default();
            self.clusters.build(
                &g,
                self.sort.starts(),
                positions,
                ent,
                &pairs,
                radius,
                self.level,
            );
        } else {
            self.clusters.clear();
            self.list.build(
                &g,
                self.sort.starts(),
                positions,
                radius,
                half,
                keep,
                self.level,
            );
        }
        self.pos2.clear();
        self.pos2.extend_from_slice(&self.pos[..held]);
        self.listed_len = held;
        self.list_life = self.list_age.replace(0);
        self.find_near();
        self.moved2 = None;
        self.list_valid = true;
        self.rebuilds += 1;
    }

    /// The forces on every particle into `force`: the pass over the list (`listed`) or
    /// the search, then, through the list, the pairs of the movers' particles and of
    /// the places after the list's (its build's fast fluid particles, the births since;
    /// [`Self::mover_forces`]).
    fn forces(&mut self, listed: bool) {
        self.pair_forces(listed);
        // What the next build's look-ahead reads (`Self::predicted_reach2`), after
        // the fields and movers' pairs are added below and in `apply_fields`.
        self.force_known = true;
        self.born_from = self.pos.len();
        let searched = !self.mover_places.is_empty() || self.listed_len < self.pos.len();
        if listed && searched && !self.world.rules.functions.is_empty() {
            let rules = &self.world.rules;
            match (rules.any_viscosity(), rules.any_damping()) {
                (false, false) => self.mover_forces::<false, false>(),
                (true, false) => self.mover_forces::<true, false>(),
                (false, true) => self.mover_forces::<false, true>(),
                (true, true) => self.mover_forces::<true, true>(),
            }
        }
    }

    fn pair_forces(&mut self, listed: bool) {
        let n = self.pos.len();
        self.force.resize(n, [T::zero(); 3]);
        if self.world.rules.functions.is_empty() {
            self.force.iter_mut().for_each(|a| *a = [T::zero(); 3]);
            return;
        }
        // Through the list, the places it holds; the births since its build (after
        // them) start from 0 and take their pairs in `mover_forces`.
        let listed_n = if listed { self.listed_len.min(n) } else { n };
        self.force[listed_n..].fill([T::zero(); 3]);
        let visc = self.world.rules.any_viscosity();
        let damp = self.world.rules.any_damping();
        if listed && self.simd_forces(visc, damp, listed_n) {
            return;
        }
        let rules = &self.world.rules;
        let multi = rules.entity_count > 1;
        let ctx = ForceCtx {
            pos: &self.pos[..listed_n],
            vel: &self.vel[..listed_n],
            id: &self.id[..listed_n],
            ent: &self.ent[..listed_n],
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
        let acc = &mut self.force[..listed_n];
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

    /// The listed force pass with the vector kernels when it applies (`f32`, sampled
    /// tables, a vector level; pair-once over the cluster pairs of [`cluster`], any
    /// number of entities, or gather over the particle rows ([`vector::Rows`]), one
    /// entity); `false` where it does not (the scalar pass runs instead). Over the
    /// places `0..listed_n` the list holds.
    fn simd_forces(&mut self, visc: bool, damp: bool, listed_n: usize) -> bool {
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
            (&mut self.force as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>(),
        ) else {
            return false;
        };
        let (pos, vel, acc) = (&pos[..listed_n], &vel[..listed_n], &mut acc[..listed_n]);
        let max_cutoff2 = (rules.max_cutoff * rules.max_cutoff) as f32;
        let rule = &rules.rules[0];
        let tables = &rules.tables.values;
        let (id, level) = (&self.id[..listed_n], self.level);
        match self.options.pair_mode {
            PairMode::PairOnce => {
                let pass = cluster::Pass {
                    rules: &rules.rules,
                    entity_count: rules.entity_count,
                    max_cutoff2,
                    tables,
                    level,
                };
                let (c, parts) = (&mut self.clusters, self.buffers.len() + 1);
                match (visc, damp) {
                    (false, false) => c.forces::<false, false>(pos, vel, id, &pass, parts, acc),
                    (true, false) => c.forces::<true, false>(pos, vel, id, &pass, parts, acc),
                    (false, true) => c.forces::<false, true>(pos, vel, id, &pass, parts, acc),
                    (true, true) => c.forces::<true, true>(pos, vel, id, &pass, parts, acc),
                }
            }
            PairMode::Gather => {
                let rows = vector::Rows {
                    pos,
                    vel,
                    id,
                    offsets: self.list.offsets(),
                    neighbours: self.list.neighbours(),
                    rule,
                    max_cutoff2,
                    tables,
                };
                acc.par_chunks_mut(VECTOR_CHUNK)
                    .enumerate()
                    .for_each(|(c, out)| {
                        let lo = c * VECTOR_CHUNK;
                        let ran = match (visc, damp) {
                            (false, false) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<false, false> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (true, false) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<true, false> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (false, true) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<false, true> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (true, true) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<true, true> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                        };
                        ran.expect("set_level keeps a level this machine runs");
                    });
            }
        }
        true
    }
}

impl<T: Real> CpuSolver<T> {
    /// The rebuild test's measure through the list: the largest squared displacement
    /// (length²) since the build of any particle the list holds (movers' are searched
    /// every substep, [`Self::mover_forces`], and left out).
    pub(super) fn listed_displacement2(&self) -> f64 {
        if self.mover_places.is_empty() {
            return verlet::max_displacement2(&self.pos, &self.pos2);
        }
        let (movers, ent) = (&self.movers, &self.ent);
        self.pos
            .par_iter()
            .zip(self.pos2.par_iter())
            .enumerate()
            .with_min_len(8192)
            .map(|(i, (a, b))| {
                if movers[ent[i] as usize] {
                    0.0
                } else {
                    verlet::displacement2(a, b)
                }
            })
            .reduce(|| 0.0, f64::max)
    }

    /// At a build: the places (ascending) of the fluid particles the list leaves out,
    /// searched every substep instead as the births since a build are
    /// (`Self::mover_forces`); none where a body is dynamic (a mover's pairs with them
    /// would be searched from neither side), where no rule is in force, or where
    /// [`CpuSolver::set_fast_unlisted`] turned it off.
    ///
    /// A fluid particle is fast when it would end the list's life early, judged by
    /// its rate: the builds a substep it would force, listed (at most 1). A particle the
    /// last list held: at its speed now, `v · dt / half` (half the skin); fast when it
    /// would cross half the skin in fewer than [`MOVER_LIFE`] substeps (a mover's test).
    /// One the last list left out (a fast one, or a birth since; `listed_len..`, all of
    /// them before the first build): by the look-ahead, its predicted displacement `D`
    /// over the list's expected life ([`Self::expected_life`], `L` substeps) with its
    /// acceleration counted ([`Self::predicted_reach2`]), `D / (L · half)`; fast when
    /// `D` crosses half the skin. So a newborn poured slowly that would then fall under
    /// gravity through half the skin stays out at the build instead of ending the
    /// list's life, while the listed bulk is judged by its speed alone (its forces, a
    /// substep's, do not last a list's life). Of the fast ones, at most
    /// [`MAX_FAST_UNLISTED`], the `k` of highest rate are left out for the `k` that
    /// costs least a substep, counted in grid searches: `k` (each one's search every
    /// substep) plus `n` (a build: about a search a particle, the sort's and the
    /// scan's) times the rate of the highest-rate particle still listed. `k = 0`
    /// unless a larger `k` costs strictly less: a scene without fast particles is
    /// built as before, bit for bit.
    fn fast_places(&self) -> Vec<u32> {
        if !self.fast_unlisted || self.bodies.active() || self.world.rules.functions.is_empty() {
            return Vec::new();
        }
        let (fluids, n) = (self.fluid_count, self.pos.len());
        let dt = self.world.dt;
        let half = 0.5 * self.skin * verlet::REBUILD_MARGIN;
        let fast2 = (half / MOVER_LIFE / dt).powi(2);
        // The last list's places (the rest are judged by the look-ahead).
        let held = self.listed_len.min(n);
        // Squared speed (length²/time²; NaN never fast: it rebuilds the list as it
        // always did).
        let speed2 = |v: &V3<T>| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).f64();
        // Mostly none is fast: first a pass without branches (it vectorises) over the
        // last list's places, object particles' too (the next pass asks only the
        // fluids').
        if held == n && !self.vel.iter().fold(false, |a, v| a | (speed2(v) > fast2)) {
            return Vec::new();
        }
        let life = self.expected_life();
        // The fast ones (rate, place), and the highest rate of the others.
        let mut fast: Vec<(f64, u32)> = Vec::new();
        let mut slow = 0.0f64;
        for (i, (v, &e)) in self.vel.iter().zip(&self.ent).enumerate() {
            if e < fluids {
                let (is_fast, rate) = if i < held {
                    let s = speed2(v);
                    (s > fast2, s.sqrt() * dt / half)
                } else {
                    let r2 = self.predicted_reach2(i, life);
                    (r2 > half * half, r2.sqrt() / (life * half))
                };
                if is_fast {
                    fast.push((rate, i as u32));
                } else {
                    slow = slow.max(rate);
                }
            }
        }
        if fast.is_empty() {
            return Vec::new();
        }
        // Highest rate first (ties by place): the candidates for `k`, and the rate of
        // the highest-rate particle left in the list with `k` out.
        let by_rate = |a: &(f64, u32), b: &(f64, u32)| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1));
        if fast.len() > MAX_FAST_UNLISTED + 1 {
            fast.select_nth_unstable_by(MAX_FAST_UNLISTED, by_rate);
            fast.truncate(MAX_FAST_UNLISTED + 1);
        }
        fast.sort_unstable_by(by_rate);
        let cost = |k: usize| {
            let listed = fast.get(k).map_or(slow, |f| f.0);
            k as f64 + n as f64 * listed.min(1.0)
        };
        let (mut best, mut best_cost) = (0, cost(0));
        for k in 1..=fast.len().min(MAX_FAST_UNLISTED) {
            let c = cost(k);
            if c < best_cost {
                (best, best_cost) = (k, c);
            }
        }
        let mut places: Vec<u32> = fast[..best].iter().map(|f| f.1).collect();
        places.sort_unstable();
        places
    }

    /// The life (substeps) a build expects of the list it builds: the last list's,
    /// between [`MOVER_LIFE`] and [`MAX_LIFE`]; [`MAX_LIFE`] where none is known (the
    /// first build, the first after a saved or restored state).
    fn expected_life(&self) -> f64 {
        self.list_life
            .map_or(MAX_LIFE, |l| (l as f64).clamp(MOVER_LIFE, MAX_LIFE))
    }

    /// The squared displacement (length²) that place `i` is predicted to make over
    /// `life` substeps, `v t + a t² / 2` (`t = life · dt`), each axis held inside the
    /// container's walls (a particle resting on a wall does not cross it): `a` the
    /// acceleration of its last substep (its force over its mass plus gravity; the
    /// force holds the fields' too), gravity alone for a birth since that substep, none
    /// where the forces are not known (before the first force pass, after a restored
    /// state: its speed alone, as a mover's test). NaN for a NaN state (never fast).
    fn predicted_reach2(&self, i: usize, life: f64) -> f64 {
        let t = life * self.world.dt;
        let (x, v) = (&self.pos[i], &self.vel[i]);
        let g = |c: usize| self.gravity[c].f64();
        let a: [f64; 3] = if i >= self.born_from {
            std::array::from_fn(g)
        } else if self.force_known && i < self.force.len() {
            let (f, m) = (&self.force[i], self.inv_mass[self.ent[i] as usize].f64());
            std::array::from_fn(|c| f[c].f64() * m + g(c))
        } else {
            [0.0; 3]
        };
        let mut r2 = 0.0;
        for c in 0..3 {
            let mut d = v[c].f64() * t + 0.5 * a[c] * t * t;
            if let Some(w) = self.walls.as_ref().filter(|_| !d.is_nan()) {
                let x = x[c].f64();
                d = d.max(w.min[c].f64() - x).min(w.max[c].f64() - x);
            }
            r2 += d * d;
        }
        r2
    }

    /// At a build: which entities are movers (see [`CpuSolver::movers`]) and their
    /// places. A dynamic body is a mover when its fastest particle (by the velocities
    /// its transform gave them) would cross half the skin in fewer than
    /// [`MOVER_LIFE`] substeps: it would end the list's life early, and searching its
    /// particles' fluid neighbours every substep costs less than rebuilding the list for
    /// every particle. Only objects are movers (objects exert no force on each other, so
    /// a mover's pairs are all with particles the list holds).
    fn find_movers(&mut self) {
        let e = self.world.rules.entity_count as usize;
        self.movers.clear();
        self.movers.resize(e, false);
        self.mover_places.clear();
        if !self.bodies.active() {
            return;
        }
        let fluids = self.fluid_count as usize;
        let mut speed2 = vec![0.0f64; e];
        for (v, &k) in self.vel.iter().zip(&self.ent) {
            let k = k as usize;
            if k >= fluids {
                let s = v[0].f64() * v[0].f64() + v[1].f64() * v[1].f64() + v[2].f64() * v[2].f64();
                speed2[k] = speed2[k].max(if s.is_nan() { f64::INFINITY } else { s });
            }
        }
        let reach = 0.5 * self.skin * verlet::REBUILD_MARGIN / MOVER_LIFE;
        let dt = self.world.dt;
        for (k, body) in self.bodies.bodies().iter().enumerate() {
            let ent = fluids + k;
            if body.is_dynamic && ent < e && speed2[ent].sqrt() * dt > reach {
                self.movers[ent] = true;
            }
        }
        let movers = &self.movers;
        self.mover_places.extend(
            self.ent
                .iter()
                .enumerate()
                .filter(|(_, k)| movers[**k as usize])
                .map(|(i, _)| i as u32),
        );
        // The skips past runs of movers' places (a bucket holds a body's particles in
        // one run, after the fluids'), so that the search steps over them at once.
        let n = self.ent.len();
        self.next_listed.clear();
        // The box the list's particles stay in while the list lives (their places now,
        // half the skin around), grown by the largest cut-off: a mover's particle
        // outside it has no pair in force.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (p, &k) in self.pos.iter().zip(&self.ent) {
            if !movers[k as usize] {
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c].f64());
                    hi[c] = hi[c].max(p[c].f64());
                }
            }
        }
        let grow = self.world.rules.max_cutoff + 0.5 * self.skin;
        self.listed_box = [lo.map(|x| x - grow), hi.map(|x| x + grow)];
        if !self.mover_places.is_empty() {
            self.next_listed.resize(n + 1, n as u32);
            for i in (0..n).rev() {
                self.next_listed[i] = if movers[self.ent[i] as usize] {
                    self.next_listed[i + 1]
                } else {
                    i as u32
                };
            }
        }
    }

    /// The forces between the movers' particles and the particles the list holds, by a
    /// search of the list grid's buckets around each mover particle's place now (the
    /// list's particles have moved less than half the skin since the build, so those
    /// within the cut-off of it lie in the 27 cells of the list grid around it), each
    /// pair once: `+f` into the mover's particle, `-f` into the other ([`pair_force`] is
    /// exactly antisymmetric). Added to `force` after the listed pass. The places after
    /// the list's (`listed_len..`, in no bucket; only where there is no mover: the
    /// build's fast fluid particles, [`Self::fast_places`], then the births since,
    /// `solver/pour.rs`) take the same search, and their pairs among themselves.
    fn mover_forces<const VISC: bool, const DAMP: bool>(&mut self) {
        let rules = &self.world.rules;
        let g = self.list_grid;
        let starts = self.sort.starts();
        let (pos, vel, id, ent) = (&self.pos, &self.vel, &self.id, &self.ent);
        let next_listed = &self.next_listed;
        let (n, movers) = (pos.len(), !self.mover_places.is_empty());
        let born = self.listed_len.min(n);
        let [lo, hi] = self.listed_box;
        let outside = |p: &[T; 3]| (0..3).any(|c| p[c].f64() < lo[c] || p[c].f64() > hi[c]);
        let max_cutoff2 = T::of(rules.max_cutoff * rules.max_cutoff);
        let analytic = self.world.force_eval == ForceEval::Analytic;
        let (tables, functions) = (&rules.tables.values[..], &rules.functions[..]);
        // The force on `i` from `j`, where their pair is in force.
        let pair = |i: usize, j: usize| -> Option<[T; 3]> {
            let d = sub(pos[j], pos[i]);
            let r2 = dot(d, d);
            if beyond_cutoff(r2, max_cutoff2) {
                return None;
            }
            let rule = rules.rule(ent[i], ent[j]);
            if rule.function == NO_FUNCTION || beyond_cutoff(r2.f32(), rule.cutoff2) {
                return None;
            }
            let dv = if VISC || DAMP {
                sub(vel[j], vel[i])
            } else {
                [T::zero(); 3]
            };
            Some(pair_force::<T, VISC, DAMP>(
                d,
                r2,
                dv,
                rule,
                || (id[i], id[j]),
                tables,
                functions,
                analytic,
            ))
        };
        let force = &mut self.force;
        let mut cache = NeighbourRanges::empty();
        let places = self.mover_places.iter().map(|&i| i as usize);
        for i in places.chain(born..n) {
            let p = pos[i];
            if i < born && outside(&p) {
                continue;
            }
            let mut sum = [T::zero(); 3];
            let mut add = |j: usize, f: [T; 3], force: &mut [[T; 3]]| {
                sum = [sum[0] + f[0], sum[1] + f[1], sum[2] + f[2]];
                let b = &mut force[j];
                *b = [b[0] - f[0], b[1] - f[1], b[2] - f[2]];
            };
            let cell = g.cell_of(f32x3(p));
            grid::for_each_candidate_range::<false>(&g, starts, &mut cache, i, cell, |s, e| {
                let mut at = s;
                while at < e {
                    // The next place the list holds (movers' skipped).
                    let j = if movers { next_listed[at] as usize } else { at };
                    if j >= e {
                        break;
                    }
                    at = j + 1;
                    if let Some(f) = pair(i, j) {
                        add(j, f, force);
                    }
                }
            });
            if i >= born {
                for j in i + 1..n {
                    if let Some(f) = pair(i, j) {
                        add(j, f, force);
                    }
                }
            }
            let b = &mut force[i];
            *b = [b[0] + sum[0], b[1] + sum[1], b[2] + sum[2]];
        }
    }
}
