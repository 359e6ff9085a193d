//! The scalar force pass: the reference every vector kernel agrees with.
//!
//! Entry points: [`pair_force`] (the force on particle `i` from neighbour `j`, the
//! formula every backend and kernel evaluates) and `ForceCtx` (the pass over the
//! sorted state, through the Verlet list or the per-substep grid search, gather or
//! pair-once).

use super::types::V3;
use crate::backend::verlet::NeighbourList;
use crate::model::beyond_cutoff;
use crate::model::forces::{
    ForceFunction, NO_FUNCTION, PairRule, coincident_direction, table_lookup,
};
use crate::model::grid::{self, GridParams, NeighbourRanges};
use crate::model::real::Real;
use rayon::prelude::*;

/// Particles per parallel task of the gather pass.
const CHUNK: usize = 512;
/// Listed candidates per block of the branch-free distance pass.
const LIST_BLOCK: usize = 64;

#[inline(always)]
pub(super) fn sub<T: Real>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub(super) fn dot<T: Real>(a: V3<T>, b: V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub(super) fn f32x3<T: Real>(a: V3<T>) -> [f32; 3] {
    [a[0].f32(), a[1].f32(), a[2].f32()]
}

/// Read-only inputs of the force pass.
pub(super) struct ForceCtx<'a, T> {
    pub(super) pos: &'a [V3<T>],
    pub(super) vel: &'a [V3<T>],
    pub(super) id: &'a [u32],
    pub(super) ent: &'a [u32],
    pub(super) starts: &'a [u32],
    pub(super) grid: GridParams,
    pub(super) rules: &'a [PairRule],
    pub(super) entity_count: u32,
    pub(super) tables: &'a [f32],
    pub(super) functions: &'a [ForceFunction],
    pub(super) analytic: bool,
    pub(super) max_cutoff2: T,
    /// The Verlet list to walk instead of the grid (built with `HALF` = pair-once).
    pub(super) list: Option<&'a NeighbourList>,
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
                    if rule.function == NO_FUNCTION || beyond_cutoff(r2.f32(), rule.cutoff2) {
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
                if beyond_cutoff(r2, self.max_cutoff2) {
                    continue;
                }
                let rule = self.rule(MULTI, ei, if MULTI { self.ent[j] } else { 0 });
                if rule.function == NO_FUNCTION || beyond_cutoff(r2.f32(), rule.cutoff2) {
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

    pub(super) fn gather<const MULTI: bool, const VISC: bool, const DAMP: bool>(
        &self,
        acc: &mut [V3<T>],
    ) {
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
    pub(super) fn pair_once<const MULTI: bool, const VISC: bool, const DAMP: bool>(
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
