//! The CPU's vector kernels in `f32`, written once over [`crate::simd::Lanes`] and run
//! at the solver's SIMD level ([`crate::simd::Level`]: 16 lanes with AVX-512, 8 with
//! AVX2, 4 with NEON):
//!
//! - [`VPair`]: the force of `LANES` pairs at once, each lane bit for bit
//!   [`super::pair::pair_force`] with the one rule of a one-entity scene (table lookup);
//!   shared by the row pass and the cluster pass ([`super::cluster`]);
//! - [`Rows`]: the gather pass over the Verlet list's particle rows, `LANES` listed
//!   candidates a step;
//! - [`Integration`]: [`super::motion::add_fields`] (the fields folded into the
//!   force), [`super::motion::integrate_particle`] and the rebuild test's
//!   displacement, `LANES` records a step.
//!
//! Each lane makes exactly the scalar pass's operations in its order, so every pair's
//! force and every integrated value is bit for bit the scalar one; only the order in
//! which a particle's forces are summed differs (lanes, then a fixed sum of them).
//! Coincident particles (`r = 0`) take their direction from their ids, as in the
//! scalar pass.

use super::motion::{AffineTerm, WallsT, add_fields, apply_walls, integrate_particle};
use crate::backend::verlet;
use crate::model::forces::{PairRule, coincident_direction};
use crate::simd::{Kernel, Lanes};
use crate::world::Integrator;

/// `a · b` of each lane, `(x + y) + z` (the scalar pass's order).
#[inline(always)]
pub fn norm_dot<S: Lanes>(s: S, a: [S::f32s; 3], b: [S::f32s; 3]) -> S::f32s {
    s.add_f32s(
        s.add_f32s(s.mul_f32s(a[0], b[0]), s.mul_f32s(a[1], b[1])),
        s.mul_f32s(a[2], b[2]),
    )
}

/// `a - b`, component by component.
#[inline(always)]
pub fn sub3<S: Lanes>(s: S, a: [S::f32s; 3], b: [S::f32s; 3]) -> [S::f32s; 3] {
    [
        s.sub_f32s(a[0], b[0]),
        s.sub_f32s(a[1], b[1]),
        s.sub_f32s(a[2], b[2]),
    ]
}

/// `a + b`, component by component.
#[inline(always)]
pub fn add3<S: Lanes>(s: S, a: [S::f32s; 3], b: [S::f32s; 3]) -> [S::f32s; 3] {
    [
        s.add_f32s(a[0], b[0]),
        s.add_f32s(a[1], b[1]),
        s.add_f32s(a[2], b[2]),
    ]
}

/// Lanes `m` of the records `base[j3[l]..j3[l] + 3]` as `[x, y, z]` (0 elsewhere).
///
/// # Safety
/// `base.add(j3[l] + 2)` is readable for every lane `l` of `m`.
#[inline(always)]
unsafe fn gather3<S: Lanes>(s: S, base: *const f32, j3: S::u32s, m: S::m32s) -> [S::f32s; 3] {
    // SAFETY: the caller's.
    unsafe {
        [
            s.gather(base, j3, m),
            s.gather(base.add(1), j3, m),
            s.gather(base.add(2), j3, m),
        ]
    }
}

/// Whether any lane of `m` is set.
#[inline(always)]
pub fn any<S: Lanes>(s: S, m: S::m32s) -> bool {
    s.bits(m) != 0
}

/// The mask of the first `len` lanes (`len <= LANES`).
#[inline(always)]
pub fn first_lanes<S: Lanes>(s: S, len: usize) -> S::m32s {
    s.mask_of(if len >= 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    })
}

/// The one rule of a one-entity scene as vectors: the pair force of `LANES` lanes at
/// once, each lane's bit for bit [`super::pair::pair_force`] (sampled table).
#[derive(Clone, Copy)]
pub struct VPair<'a, S: Lanes> {
    s: S,
    zero: S::f32s,
    one: S::f32s,
    maxc2: S::f32s,
    cut2: S::f32s,
    tcut: S::f32s,
    inv_dr: S::f32s,
    last: S::u32s,
    toff: S::u32s,
    visc: S::f32s,
    damp: S::f32s,
    tables: &'a [f32],
}

impl<'a, S: Lanes> VPair<'a, S> {
    /// The vectors of `rule` (its table inside `tables`: asserted, what makes the
    /// table gathers of [`VPair::force`] in bounds) and the largest cut-off squared
    /// (length²).
    #[inline(always)]
    pub fn new(s: S, rule: &PairRule, max_cutoff2: f32, tables: &'a [f32]) -> Self {
        let t = rule.table;
        assert!(t.len >= 2 && (t.offset + t.len) as usize <= tables.len());
        VPair {
            s,
            zero: s.splat_f32s(0.0),
            one: s.splat_f32s(1.0),
            maxc2: s.splat_f32s(max_cutoff2),
            cut2: s.splat_f32s(rule.cutoff2),
            tcut: s.splat_f32s(t.cutoff),
            inv_dr: s.splat_f32s(t.inv_dr),
            last: s.splat_u32s(t.len - 2),
            toff: s.splat_u32s(t.offset),
            visc: s.splat_f32s(rule.viscosity),
            damp: s.splat_f32s(rule.damping),
            tables,
        }
    }

    /// The lanes of `m` whose squared distance `r2` is within the cut-offs.
    #[inline(always)]
    pub fn in_range(&self, m: S::m32s, r2: S::f32s) -> S::m32s {
        let s = self.s;
        s.and_m32s(
            m,
            s.and_m32s(
                s.less_than_f32s(r2, self.maxc2),
                s.less_than_f32s(r2, self.cut2),
            ),
        )
    }

    /// The lanes of `mk` where the pair is coincident (`r2 == 0`): [`VPair::force`]
    /// needs their direction from the particles' ids.
    #[inline(always)]
    pub fn coincident(&self, mk: S::m32s, r2: S::f32s) -> S::m32s {
        self.s.and_m32s(mk, self.s.equal_f32s(r2, self.zero))
    }

    /// The distance `r` (length) and the direction `n = d / r` of each lane, from
    /// `d = x_j - x_i` and `r2 = |d|²` (a coincident lane's `n` is not finite).
    #[inline(always)]
    pub fn direction(&self, d: [S::f32s; 3], r2: S::f32s) -> (S::f32s, [S::f32s; 3]) {
        let s = self.s;
        let r = s.sqrt_f32s(r2);
        let inv = s.div_f32s(self.one, r);
        (
            r,
            [
                s.mul_f32s(d[0], inv),
                s.mul_f32s(d[1], inv),
                s.mul_f32s(d[2], inv),
            ],
        )
    }

    /// The force on `i` from `j` in the lanes of `mk` (`+0` elsewhere), from the
    /// distance `r` and direction `n` of [`VPair::direction`] (coincident lanes' `n`
    /// set from their ids, or those lanes left out of `mk`) and `dv = v_j - v_i`
    /// (length/time; read only with `VISC` or `DAMP`).
    #[inline(always)]
    pub fn force<const VISC: bool, const DAMP: bool>(
        &self,
        mk: S::m32s,
        r: S::f32s,
        n: [S::f32s; 3],
        dv: [S::f32s; 3],
    ) -> [S::f32s; 3] {
        let s = self.s;
        // table_lookup: zero at and beyond the table's cut-off.
        let mt = s.and_m32s(mk, s.less_than_f32s(r, self.tcut));
        let x = s.mul_f32s(r, self.inv_dr);
        let k = s.min_u32s(s.trunc_index(x), self.last);
        let frac = s.sub_f32s(x, s.index_f32(k));
        let at = s.add_u32s(self.toff, k);
        let base = self.tables.as_ptr();
        // SAFETY: offset + k + 1 < offset + len <= tables.len() (`new`), for every
        // lane of `mt`.
        let [a, b] = unsafe { s.gather_pairs(base, at, mt) };
        let f = s.add_f32s(a, s.mul_f32s(s.sub_f32s(b, a), frac));
        let negf = s.neg_f32s(f);
        let mut o = [
            s.mul_f32s(negf, n[0]),
            s.mul_f32s(negf, n[1]),
            s.mul_f32s(negf, n[2]),
        ];
        if VISC {
            for c in 0..3 {
                o[c] = s.add_f32s(o[c], s.mul_f32s(self.visc, dv[c]));
            }
        }
        if DAMP {
            let c = s.mul_f32s(self.damp, norm_dot(s, dv, n));
            for (o, n) in o.iter_mut().zip(n) {
                *o = s.add_f32s(*o, s.mul_f32s(c, n));
            }
        }
        [
            s.select_f32s(mk, o[0], self.zero),
            s.select_f32s(mk, o[1], self.zero),
            s.select_f32s(mk, o[2], self.zero),
        ]
    }
}

/// Particles on top of each other: the direction of each lane of `same` is
/// `direction(lane)` ([`coincident_direction`] of its ids).
#[cold]
#[inline(never)]
fn coincident_lanes(
    same: u64,
    mut direction: impl FnMut(usize) -> [f32; 3],
    u: &mut [[f32; 16]; 3],
) {
    let mut lanes = same;
    while lanes != 0 {
        let l = lanes.trailing_zeros() as usize;
        let c = direction(l);
        (u[0][l], u[1][l], u[2][l]) = (c[0], c[1], c[2]);
        lanes &= lanes - 1;
    }
}

/// The inputs of the gather pass (sorted state, the list's rows, the one rule).
pub struct Rows<'a> {
    pub pos: &'a [[f32; 3]],
    pub vel: &'a [[f32; 3]],
    pub id: &'a [u32],
    pub offsets: &'a [u32],
    pub neighbours: &'a [u32],
    pub rule: &'a PairRule,
    /// The largest cut-off squared (length²).
    pub max_cutoff2: f32,
    pub tables: &'a [f32],
}

/// [`Rows`] over rows `lo..lo + out.len()` of a full list (gather): `out[i - lo]` is
/// set to row `i`'s sum.
pub struct RowsRun<'a, 'b, const VISC: bool, const DAMP: bool> {
    pub rows: &'b Rows<'a>,
    pub lo: usize,
    pub out: &'b mut [[f32; 3]],
}

impl<const VISC: bool, const DAMP: bool> Kernel for RowsRun<'_, '_, VISC, DAMP> {
    type Output = ();

    #[inline(always)]
    fn run<S: Lanes>(self, s: S) {
        let w = S::LEVEL.lanes();
        let r = self.rows;
        let n = r.pos.len();
        let (lo, hi) = (self.lo, self.lo + self.out.len());
        // What makes every gather below in bounds: the list's entries are below n
        // (checked at its build), the table inside its array (`VPair::new`).
        assert!(r.vel.len() == n && r.id.len() == n && r.offsets.len() == n + 1 && hi <= n);
        let pair = VPair::new(s, r.rule, r.max_cutoff2, r.tables);
        let pos = r.pos.as_ptr() as *const f32;
        let vel = r.vel.as_ptr() as *const f32;
        let zero = s.splat_f32s(0.0);
        let three = s.splat_u32s(3);
        let mut idx = [0u32; 16];
        for i in lo..hi {
            let (a, e) = (r.offsets[i] as usize, r.offsets[i + 1] as usize);
            let row = &r.neighbours[a..e];
            let splat3 = |x: [f32; 3]| [s.splat_f32s(x[0]), s.splat_f32s(x[1]), s.splat_f32s(x[2])];
            let (p, v) = (splat3(r.pos[i]), splat3(r.vel[i]));
            let mut acc = [zero; 3];
            for block in row.chunks(w) {
                let m = first_lanes(s, block.len());
                idx[..block.len()].copy_from_slice(block);
                idx[block.len()..].fill(0);
                // SAFETY: 16 >= LANES u32s.
                let j = unsafe { s.load_u32(idx.as_ptr()) };
                let j3 = s.mul_u32s(j, three);
                // SAFETY: 3 j + 2 < 3 n for every listed j < n (masked-off lanes read
                // nothing), for the positions here and the velocities below.
                let d = sub3(s, unsafe { gather3(s, pos, j3, m) }, p);
                let r2 = norm_dot(s, d, d);
                let mk = pair.in_range(m, r2);
                if !any(s, mk) {
                    continue;
                }
                let dv = if VISC || DAMP {
                    // SAFETY: as above.
                    sub3(s, unsafe { gather3(s, vel, j3, mk) }, v)
                } else {
                    [zero; 3]
                };
                let (dist, mut nrm) = pair.direction(d, r2);
                let same = s.bits(pair.coincident(mk, r2));
                if same != 0 {
                    let mut u = [[0f32; 16]; 3];
                    for c in 0..3 {
                        // SAFETY: LANES <= 16 floats.
                        unsafe { s.store(u[c].as_mut_ptr(), nrm[c]) };
                    }
                    coincident_lanes(
                        same,
                        |l| coincident_direction(r.id[i], r.id[block[l] as usize]),
                        &mut u,
                    );
                    // SAFETY: as above.
                    // SAFETY: as above.
                    nrm = unsafe {
                        [
                            s.load(u[0].as_ptr()),
                            s.load(u[1].as_ptr()),
                            s.load(u[2].as_ptr()),
                        ]
                    };
                }
                acc = add3(s, acc, pair.force::<VISC, DAMP>(mk, dist, nrm, dv));
            }
            self.out[i - lo] = [
                s.reduce_sum_f32s(acc[0]),
                s.reduce_sum_f32s(acc[1]),
                s.reduce_sum_f32s(acc[2]),
            ];
        }
    }
}

/// The integration's inputs (sorted `f32` state) for [`IntegrateChunk`]: the vector
/// twin of [`add_fields`], [`integrate_particle`] and [`verlet::displacement2`].
pub struct Integration<'a> {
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
    /// Per entity, the affine fields' `(a, b)` folded into the force
    /// ([`add_fields`]; `None` in it: none acts on that entity), where they are folded.
    pub affine: Option<&'a [Option<AffineTerm<f32>>]>,
    /// The held fields' forces by place (whole arrays: place `lo + i` of a chunk),
    /// folded into the force after the affine term ([`add_fields`]).
    pub held: &'a [&'a [[f32; 3]]],
}

impl Integration<'_> {
    /// Whether some field's term is folded into the forces (which are then written
    /// back, fields included, as the separate passes left them).
    #[inline(always)]
    fn folds(&self) -> bool {
        self.affine.is_some() || !self.held.is_empty()
    }

    /// Entity `e`'s folded affine term.
    #[inline(always)]
    fn affine_of(&self, e: u32) -> Option<AffineTerm<f32>> {
        self.affine
            .and_then(|a| a.get(e as usize).copied().flatten())
    }

    /// One place's scalar pass (its walls alone with `walls_only`, the force `f` then
    /// already folded), and its measure (0 where not measured).
    #[inline(always)]
    fn scalar(
        &self,
        at: usize,
        x: &mut [f32; 3],
        v: &mut [f32; 3],
        f: &mut [f32; 3],
        walls_only: bool,
    ) -> f64 {
        let e = self.ent[at];
        if walls_only {
            if let Some(w) = self.walls
                && e < self.fluids
            {
                apply_walls(x, v, w);
            }
        } else {
            if self.folds() {
                add_fields(f, v, self.affine_of(e), self.held, at);
            }
            if e < self.fluids {
                integrate_particle(
                    x,
                    v,
                    *f,
                    self.inv_mass[e as usize],
                    self.gravity,
                    self.dt,
                    self.integrator,
                    self.walls,
                );
            }
        }
        self.at_build
            .map_or(0.0, |b| verlet::displacement2(x, &b[at]))
    }
}

/// Integrates the sorted places `lo..lo + pos.len()` (`pos`, `vel`, `force` theirs)
/// and returns the largest squared displacement since the list's build among them
/// (length², NaN as infinite; 0 where not measured). Every value is bit for bit the
/// scalar pass's: `LANES` records at a time in their own layout (three vectors of
/// `LANES` floats; the folded fields' terms, `a = F / m + g` and both Euler updates
/// are per component); a block of several entities or an object particle, or one
/// that crossed a wall, takes the scalar code (for its walls alone, after the vector
/// update, in the second case). Where fields are folded ([`Integration::affine`],
/// [`Integration::held`]), `force` is left holding each place's force with them.
pub struct IntegrateChunk<'a, 'b> {
    pub it: &'b Integration<'a>,
    pub lo: usize,
    pub pos: &'b mut [[f32; 3]],
    pub vel: &'b mut [[f32; 3]],
    pub force: &'b mut [[f32; 3]],
}

impl Kernel for IntegrateChunk<'_, '_> {
    type Output = f64;

    #[inline(always)]
    fn run<S: Lanes>(self, s: S) -> f64 {
        if self.it.folds() {
            self.go::<S, true>(s)
        } else {
            self.go::<S, false>(s)
        }
    }
}

impl IntegrateChunk<'_, '_> {
    /// [`Kernel::run`], with the fields' terms folded (`FOLDS`) or none to fold.
    #[inline(always)]
    fn go<S: Lanes, const FOLDS: bool>(self, s: S) -> f64 {
        let w = S::LEVEL.lanes();
        let (it, lo, pos, vel, force) = (self.it, self.lo, self.pos, self.vel, self.force);
        let n = pos.len();
        assert!(
            vel.len() == n
                && force.len() == n
                && lo + n <= it.ent.len()
                && it.at_build.is_none_or(|b| lo + n <= b.len())
                && it.held.iter().all(|h| lo + n <= h.len())
                && it.fluids as usize <= it.inv_mass.len()
        );
        // Lane l of vector k of a block is component (LANES k + l) % 3.
        let pattern = |v: [f32; 3]| -> [S::f32s; 3] {
            let mut a = [0f32; 48];
            for (e, x) in a.iter_mut().enumerate() {
                *x = v[e % 3];
            }
            // SAFETY: 3 LANES <= 48 floats.
            [0, 1, 2].map(|k| unsafe { s.load(a.as_ptr().add(k * w)) })
        };
        let dt = s.splat_f32s(it.dt);
        let g = pattern(it.gravity);
        let (lo_wall, hi_wall) = match it.walls {
            Some(wl) => (pattern(wl.min), pattern(wl.max)),
            None => (pattern([f32::NEG_INFINITY; 3]), pattern([f32::INFINITY; 3])),
        };
        let semi = it.integrator == Integrator::SemiImplicit;
        // The held arrays: the first (most often the only one) apart, without a loop.
        let (held_first, held_rest) = match it.held.split_first() {
            Some((h, rest)) => (Some(h.as_ptr()), rest),
            None => (None, &[][..]),
        };
        // The last block's entity and its affine term as vectors.
        let mut term_of: Option<u32> = None;
        let mut term: Option<([S::f32s; 3], S::f32s)> = None;
        let mut moved = 0.0f64;
        let blocks = n / w;
        for b in 0..blocks {
            let (first, at) = (w * b, lo + w * b);
            let e = it.ent[at];
            if e >= it.fluids || it.ent[at..at + w].iter().any(|&x| x != e) {
                for i in first..first + w {
                    moved = moved.max(it.scalar(
                        lo + i,
                        &mut pos[i],
                        &mut vel[i],
                        &mut force[i],
                        false,
                    ));
                }
                continue;
            }
            if FOLDS && term_of != Some(e) {
                term = it.affine_of(e).map(|(a, b)| (pattern(a), s.splat_f32s(b)));
                term_of = Some(e);
            }
            let affine = term;
            let im = s.splat_f32s(it.inv_mass[e as usize]);
            // SAFETY: records first..first + LANES of pos, vel and force, at..at +
            // LANES of the held arrays (3 LANES floats each, in bounds by the assertion
            // above).
            let hit = unsafe {
                let p = pos.as_mut_ptr().add(first) as *mut f32;
                let v = vel.as_mut_ptr().add(first) as *mut f32;
                let f = force.as_mut_ptr().add(first) as *mut f32;
                let mut hit = false;
                for k in 0..3 {
                    let (pk, vk, fk) = (p.add(k * w), v.add(k * w), f.add(k * w));
                    let (mut x, mut u) = (s.load(pk), s.load(vk));
                    let mut fv = s.load(fk);
                    if FOLDS {
                        if let Some((ta, tb)) = affine {
                            fv = s.add_f32s(fv, s.add_f32s(ta[k], s.mul_f32s(tb, u)));
                        }
                        if let Some(h) = held_first {
                            fv = s.add_f32s(fv, s.load((h.add(at) as *const f32).add(k * w)));
                        }
                        for h in held_rest {
                            let hk = (h.as_ptr().add(at) as *const f32).add(k * w);
                            fv = s.add_f32s(fv, s.load(hk));
                        }
                        s.store(fk, fv);
                    }
                    let a = s.add_f32s(s.mul_f32s(fv, im), g[k]);
                    if semi {
                        u = s.add_f32s(u, s.mul_f32s(a, dt));
                        x = s.add_f32s(x, s.mul_f32s(u, dt));
                    } else {
                        x = s.add_f32s(x, s.mul_f32s(u, dt));
                        u = s.add_f32s(u, s.mul_f32s(a, dt));
                    }
                    hit |= any(
                        s,
                        s.or_m32s(
                            s.less_than_f32s(x, lo_wall[k]),
                            s.greater_than_f32s(x, hi_wall[k]),
                        ),
                    );
                    s.store(pk, x);
                    s.store(vk, u);
                }
                hit
            };
            if hit {
                // Some particle crossed a wall: the walls and the measure as the scalar
                // pass has them, on the integrated records.
                for i in first..first + w {
                    moved =
                        moved.max(it.scalar(lo + i, &mut pos[i], &mut vel[i], &mut force[i], true));
                }
                continue;
            }
            if let Some(build) = it.at_build {
                for i in first..first + w {
                    moved = moved.max(verlet::displacement2(&pos[i], &build[lo + i]));
                }
            }
        }
        for i in w * blocks..n {
            moved = moved.max(it.scalar(lo + i, &mut pos[i], &mut vel[i], &mut force[i], false));
        }
        moved
    }
}

#[cfg(test)]
pub(in crate::backend::cpu) mod tests {
    use super::*;
    use crate::backend::cpu::pair_force;
    use crate::model::forces::TableRef;
    use crate::simd::{Level, dispatch, vector_levels_for_test};

    /// Floats of mixed signs and magnitudes, signed zeros among them.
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

    /// A rule with viscosity and damping whose sampled table is the second of two (its
    /// offset not 0), for the vector kernels' tests here and in `cluster`.
    pub(in crate::backend::cpu) fn rule_and_table() -> (PairRule, Vec<f32>) {
        let cutoff = 1.1f32;
        let len = 64u32;
        // Two tables: the rule's is the second, so its offset is not 0.
        let tables: Vec<f32> = (0..2 * len)
            .map(|k| {
                let r = (k % len) as f32 * cutoff / (len - 1) as f32;
                (1.0 - r).powi(3) * 5.0 - 0.5
            })
            .collect();
        let rule = PairRule {
            function: 0,
            viscosity: 0.3,
            damping: 0.7,
            cutoff2: cutoff * cutoff,
            table: TableRef {
                offset: len,
                len,
                inv_dr: (len - 1) as f32 / cutoff,
                cutoff,
            },
        };
        (rule, tables)
    }

    /// The forces of `pairs` (`d`, `dv` each) at a level, lane by lane, with the
    /// cut-off mask; coincident lanes left out (their direction comes from ids).
    struct Forces<'a> {
        rule: &'a PairRule,
        tables: &'a [f32],
        pairs: &'a [([f32; 3], [f32; 3])],
    }

    impl Kernel for Forces<'_> {
        type Output = Vec<Option<[f32; 3]>>;
        #[inline(always)]
        fn run<S: Lanes>(self, s: S) -> Self::Output {
            let w = S::LEVEL.lanes();
            let pair = VPair::new(s, self.rule, self.rule.cutoff2, self.tables);
            let mut out = Vec::new();
            for chunk in self.pairs.chunks(w) {
                let mut lanes = [[[0f32; 16]; 3]; 2];
                for (l, (d, dv)) in chunk.iter().enumerate() {
                    for c in 0..3 {
                        lanes[0][c][l] = d[c];
                        lanes[1][c][l] = dv[c];
                    }
                }
                // SAFETY: 16 >= LANES floats each.
                let load = |k: usize| [0, 1, 2].map(|c| unsafe { s.load(lanes[k][c].as_ptr()) });
                let (d, dv) = (load(0), load(1));
                let r2 = norm_dot(s, d, d);
                let m = first_lanes(s, chunk.len());
                let mk = pair.in_range(m, r2);
                let mk = s.and_m32s(mk, s.not_m32s(pair.coincident(mk, r2)));
                let (r, n) = pair.direction(d, r2);
                let f = pair.force::<true, true>(mk, r, n, dv);
                let mut o = [[0f32; 16]; 3];
                for c in 0..3 {
                    // SAFETY: as above.
                    unsafe { s.store(o[c].as_mut_ptr(), f[c]) };
                }
                let bits = s.bits(mk);
                out.extend((0..chunk.len()).map(|l| (bits >> l & 1 == 1).then(|| o.map(|c| c[l]))));
            }
            out
        }
    }

    /// Every lane's force is the scalar `pair_force`'s bit for bit, at every level,
    /// on odd counts, within and beyond the cut-off, at the table's end and past it.
    #[test]
    fn pair_forces_are_the_scalar_ones_bit_for_bit() {
        let levels = vector_levels_for_test("pair_forces_are_the_scalar_ones_bit_for_bit");
        let (rule, tables) = rule_and_table();
        for (seed, n) in [(1u64, 1usize), (2, 7), (3, 33), (4, 1001)] {
            let v = values(seed, 6 * n);
            let pairs: Vec<([f32; 3], [f32; 3])> = (0..n)
                .map(|k| {
                    let d = [0, 1, 2].map(|c| (v[6 * k + c] * 2.5).clamp(-1.2, 1.2));
                    let dv = [0, 1, 2].map(|c| v[6 * k + 3 + c]);
                    match k % 11 {
                        // exactly at the cut-off, on an axis
                        5 => ([rule.table.cutoff, 0.0, 0.0], dv),
                        // just inside the table's end
                        6 => ([0.0, rule.table.cutoff * 0.99999, 0.0], dv),
                        _ => (d, dv),
                    }
                })
                .collect();
            for &level in &levels {
                let got = dispatch(
                    level,
                    Forces {
                        rule: &rule,
                        tables: &tables,
                        pairs: &pairs,
                    },
                )
                .expect("a level this machine runs");
                for (k, ((d, dv), g)) in pairs.iter().zip(&got).enumerate() {
                    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    let within = r2 < rule.cutoff2 && r2 != 0.0;
                    assert_eq!(g.is_some(), within, "{level} pair {k}: d {d:?}, r2 {r2}");
                    if let Some(g) = g {
                        let want = pair_force::<f32, true, true>(
                            *d,
                            r2,
                            *dv,
                            &rule,
                            || (0, 1),
                            &tables,
                            &[],
                            false,
                        );
                        assert_eq!(
                            g.map(f32::to_bits),
                            want.map(f32::to_bits),
                            "{level} pair {k}: d {d:?}, dv {dv:?}: {g:?} against {want:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn integration_is_the_scalar_one_bit_for_bit() {
        let levels = vector_levels_for_test("integration_is_the_scalar_one_bit_for_bit");
        // 16 blocks and a tail; objects and several entities in some blocks; particles
        // leaving the box on every side, moving in and out; a NaN; with and without
        // walls and the measure, both integrators.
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
        // Mostly fluid 0 in runs, so that most blocks are uniform; some mixed blocks.
        let ent: Vec<u32> = (0..n as u32)
            .map(|i| match i {
                _ if i % 97 == 5 => 3,
                0..=63 => 0,
                64..=127 => 1,
                _ => i % 3,
            })
            .collect();
        let inv_mass = [1.0, 0.5, 3.0, 2.0];
        // Folded fields: an affine term on entities 0, 2 and the object 3 (none on 1),
        // two held arrays.
        let affine = [
            Some(([0.5, -0.25, 1e-3], -0.7)),
            None,
            Some(([0.0, 0.0, 0.0], -2.5)),
            Some(([1.0, 2.0, -3.0], 0.0)),
        ];
        let held =
            [rec(3), rec(2)].map(|r| r.iter().map(|h| h.map(|x| 0.3 * x)).collect::<Vec<_>>());
        let w = WallsT {
            min: [-1.0, -1.5, -1.0],
            max: [1.0, 1.2, 1.5],
            normal_attenuation: 0.3,
            tangent_attenuation: 0.0,
        };
        for &level in &levels {
            for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
                for walls in [Some(&w), None] {
                    for (measure, fold) in
                        [(true, false), (false, false), (true, true), (false, true)]
                    {
                        let held_arrays = [&held[0][..], &held[1][..]];
                        let it = Integration {
                            ent: &ent,
                            inv_mass: &inv_mass,
                            fluids: 3,
                            gravity: [0.0, -9.81, 0.25],
                            dt: 1.0 / 192.0,
                            integrator,
                            walls,
                            at_build: measure.then_some(&at_build[..]),
                            affine: fold.then_some(&affine[..]),
                            held: if fold { &held_arrays[..] } else { &[] },
                        };
                        let (mut p, mut q, mut f) = (pos.clone(), vel.clone(), acc.clone());
                        let lo = 32;
                        let chunk = IntegrateChunk {
                            it: &it,
                            lo,
                            pos: &mut p[lo..],
                            vel: &mut q[lo..],
                            force: &mut f[lo..],
                        };
                        let got = dispatch(level, chunk).expect("a level this machine runs");
                        let (mut pw, mut qw, mut fw) = (pos.clone(), vel.clone(), acc.clone());
                        let mut want = 0.0f64;
                        for i in lo..n {
                            if fold {
                                let term = affine[ent[i] as usize];
                                add_fields(&mut fw[i], &qw[i], term, it.held, i);
                            }
                            if ent[i] < 3 {
                                integrate_particle(
                                    &mut pw[i],
                                    &mut qw[i],
                                    fw[i],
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
                            "{level}, {integrator:?}, walls {}, measure {measure}, fold {fold}",
                            walls.is_some()
                        );
                        assert_eq!(got.to_bits(), want.to_bits(), "{case}: {got} vs {want}");
                        if fold {
                            assert_ne!(fw, acc, "{case}: the fields fold into the forces");
                        }
                        for i in 0..n {
                            assert_eq!(
                                (
                                    p[i].map(f32::to_bits),
                                    q[i].map(f32::to_bits),
                                    f[i].map(f32::to_bits)
                                ),
                                (
                                    pw[i].map(f32::to_bits),
                                    qw[i].map(f32::to_bits),
                                    fw[i].map(f32::to_bits)
                                ),
                                "{case}: place {i}: {:?} {:?} {:?} vs {:?} {:?} {:?}",
                                p[i],
                                q[i],
                                f[i],
                                pw[i],
                                qw[i],
                                fw[i]
                            );
                        }
                    }
                }
            }
        }
        assert!(levels.iter().all(|l| *l != Level::Scalar));
    }
}
