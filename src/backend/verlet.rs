//! The CPU solver's Verlet neighbour list: candidate pairs within the cut-off plus a
//! skin, built from the counting sort ([`crate::model::grid::CountingSort`] and
//! [`crate::model::grid::for_each_candidate_range`], the one neighbour iterator) and
//! reused across substeps while no particle has moved more than half the skin.
//!
//! Where the CPU's cluster pass applies ([`crate::backend::cpu::clusters_apply`]) the
//! list is built as clusters of sorted neighbours and their partners instead
//! ([`crate::backend::cpu::cluster::ClusterList`]), on the same grid, with the same
//! skin and rebuild test.
//!
//! Entry points: [`NeighbourList::build`] (the list, compressed rows), [`NeighbourList::of`]
//! (one particle's candidates), [`list_grid`] (the grid the list is built on: cells of
//! the cut-off plus the skin), [`skin_of`] and [`max_displacement2`] (the rebuild test).
//!
//! Why the forces stay exactly those of the cut-off: a pair within the cut-off `rc` now
//! was within `rc + 2 d` when the list was built, where `d` is the largest displacement
//! since; while `d < skin / 2` that is inside `rc + skin`, so the pair is in the list.
//! Each substep still tests every listed pair against the cut-off, so the set of pairs
//! is the per-substep search's (only the order of summation differs).

use crate::model::grid::{self, GridParams, NeighbourRanges};
use crate::world::World;
use rayon::prelude::*;

/// The skin as a fraction of the largest cut-off (LAMMPS's 0.3 at a cut-off of 1.6 is
/// 0.19; measured, README "Performance").
pub const SKIN_FRACTION: f64 = 0.2;
/// The rebuild test fires at this fraction of half the skin (rounding margin: the build's
/// `f32` distances and the cut-off tests both round).
pub const REBUILD_MARGIN: f64 = 0.99;
/// Particles per parallel task of the build.
const BUILD_CHUNK: usize = 2048;

/// The skin (length) for a largest cut-off `max_cutoff` (length).
pub fn skin_of(max_cutoff: f64) -> f64 {
    max_cutoff * SKIN_FRACTION
}

/// The grid the list is built on: the world's box, cells of `max_cutoff + skin`.
pub fn list_grid(world: &World) -> GridParams {
    let (lo, hi) = match world.walls.as_ref() {
        Some(w) => (w.min, w.max),
        None => crate::world::bounding_box(&world.positions),
    };
    let rc = world.rules.max_cutoff;
    GridParams::new(rc + skin_of(rc), world.particle_count(), lo, hi)
}

/// Candidate neighbours in compressed rows: particle `i`'s are
/// `neighbours[offsets[i]..offsets[i + 1]]`. The particles are numbered in the list
/// grid's sorted order (the caller keeps its state in that order while the list lives),
/// so row `i` is read right after row `i - 1` and its candidates lie near `i` in memory.
#[derive(Debug, Clone, Default)]
pub struct NeighbourList {
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    /// Whether only `j > i` is listed (each unordered pair once).
    half: bool,
}

impl NeighbourList {
    /// Builds the list of the particles at `positions` (length, `f32`), already sorted
    /// by `grid` (its cells at least `radius`; `starts` the sort's bucket
    /// starts, [`grid::CountingSort::starts`]): for each particle `i`, every `j` (with
    /// `half`, only `j > i`: each unordered pair once) lying strictly within `radius`
    /// (length) of it for which `keep(i, j)` (a rule in force). Rows are built in
    /// parallel chunks, a wave of chunks at a time appended to the list; the distance tests run 16 at a time with
    /// AVX-512 where the machine has it (the same `f32` operations, so the same list).
    #[allow(clippy::too_many_arguments)] // the grid, its sort and the particles: one value each
    pub fn build(
        &mut self,
        grid: &GridParams,
        starts: &[u32],
        positions: &[[f32; 3]],
        radius: f64,
        half: bool,
        keep: impl Fn(usize, usize) -> bool + Sync,
    ) {
        let n = positions.len();
        #[cfg(target_arch = "x86_64")]
        let wide = std::arch::is_x86_feature_detected!("avx512f");
        let r2 = (radius * radius) as f32;
        let chunks = n.div_ceil(BUILD_CHUNK);
        let scan = |c: usize| {
            let (lo, hi) = (c * BUILD_CHUNK, ((c + 1) * BUILD_CHUNK).min(n));
            let mut cache = NeighbourRanges::empty();
            let mut list = Vec::with_capacity((hi - lo) * 32);
            let mut counts = Vec::with_capacity(hi - lo);
            for i in lo..hi {
                let p = positions[i];
                let before = list.len();
                // Branch-free: every candidate is written, the count advances on a hit.
                let mut visit = |s: usize, e: usize| {
                    let at = list.len();
                    list.resize(at + (e - s) + 16, 0);
                    let out = &mut list[at..];
                    #[cfg(target_arch = "x86_64")]
                    if wide {
                        // SAFETY: AVX-512F detected; s..e within positions; out has
                        // e - s + 16 places.
                        let m = unsafe { wide_scan(positions, p, s, e, i, r2, out) };
                        list.truncate(at + m);
                        return;
                    }
                    let mut m = 0;
                    for (j, q) in positions.iter().enumerate().take(e).skip(s) {
                        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                        out[m] = j as u32;
                        m += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 && j != i) as usize;
                    }
                    list.truncate(at + m);
                };
                let cell = grid.cell_of(p);
                if half {
                    grid::for_each_candidate_range::<true>(
                        grid, starts, &mut cache, i, cell, &mut visit,
                    );
                } else {
                    grid::for_each_candidate_range::<false>(
                        grid, starts, &mut cache, i, cell, &mut visit,
                    );
                }
                // The rule test on the hits only (a few of the candidates).
                let mut m = before;
                for k in before..list.len() {
                    let j = list[k];
                    list[m] = j;
                    m += keep(i, j as usize) as usize;
                }
                list.truncate(m);
                counts.push((list.len() - before) as u32);
            }
            (list, counts)
        };
        self.half = half;
        self.offsets.clear();
        self.offsets.reserve_exact(n + 1);
        // The last build's capacity is reused; the chunks are scanned a wave at a time
        // and appended, so a build holds one wave's rows beside the list, never a
        // second copy of it (the list's memory, `crate::backend::memory`).
        self.neighbours.clear();
        let mut at = 0u32;
        self.offsets.push(0);
        let wave = 4 * rayon::current_num_threads().max(1);
        for first in (0..chunks).step_by(wave) {
            let parts: Vec<(Vec<u32>, Vec<u32>)> = (first..(first + wave).min(chunks))
                .into_par_iter()
                .map(scan)
                .collect();
            for (list, counts) in &parts {
                for &c in counts {
                    at += c;
                    self.offsets.push(at);
                }
                self.neighbours.extend_from_slice(list);
            }
        }
    }

    /// The candidates of particle `i`.
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.neighbours[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Row starts: row `i` is `neighbours()[offsets()[i]..offsets()[i + 1]]`.
    pub fn offsets(&self) -> &[u32] {
        &self.offsets
    }

    /// Every row's candidates, concatenated.
    pub fn neighbours(&self) -> &[u32] {
        &self.neighbours
    }

    /// Whether each unordered pair is listed once (`j > i`).
    pub fn is_half(&self) -> bool {
        self.half
    }

    /// Listed candidates in all.
    pub fn len(&self) -> usize {
        self.neighbours.len()
    }

    /// Whether nothing is listed.
    pub fn is_empty(&self) -> bool {
        self.neighbours.is_empty()
    }

    /// Bytes held (capacity of both arrays).
    pub fn heap_bytes(&self) -> usize {
        (self.offsets.capacity() + self.neighbours.capacity()) * 4
    }
}

/// The build's distance tests over sorted places `s..e` against `p` (the particle at
/// place `i`, skipped), 16 at a time: the places within `r2` (length²) are written to
/// `out` in order (compress-store); returns how many. Each lane computes
/// `(dx² + dy²) + dz² < r2` as the scalar loop does.
///
/// # Safety
/// The machine has AVX-512F; `s <= e <= positions.len()`; `out.len() >= e - s + 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn wide_scan(
    positions: &[[f32; 3]],
    p: [f32; 3],
    s: usize,
    e: usize,
    i: usize,
    r2: f32,
    out: &mut [u32],
) -> usize {
    use std::arch::x86_64::*;
    debug_assert!(s <= e && e <= positions.len() && out.len() >= e - s + 16);
    let base = positions.as_ptr() as *const f32;
    let (px, py, pz) = (
        _mm512_set1_ps(p[0]),
        _mm512_set1_ps(p[1]),
        _mm512_set1_ps(p[2]),
    );
    let rr = _mm512_set1_ps(r2);
    let lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let me = _mm512_set1_epi32(i as i32);
    let mut m = 0usize;
    let mut j0 = s;
    while j0 < e {
        let len = (e - j0).min(16);
        let live: __mmask16 = ((1u32 << len) - 1) as u16;
        let j = _mm512_add_epi32(_mm512_set1_epi32(j0 as i32), lane);
        let j3 = _mm512_add_epi32(j, _mm512_slli_epi32::<1>(j));
        let zero = _mm512_setzero_ps();
        // SAFETY: the live lanes are places below e <= positions.len().
        let (x, y, z) = unsafe {
            (
                _mm512_mask_i32gather_ps::<4>(zero, live, j3, base),
                _mm512_mask_i32gather_ps::<4>(zero, live, j3, base.add(1)),
                _mm512_mask_i32gather_ps::<4>(zero, live, j3, base.add(2)),
            )
        };
        let (dx, dy, dz) = (
            _mm512_sub_ps(x, px),
            _mm512_sub_ps(y, py),
            _mm512_sub_ps(z, pz),
        );
        let d2 = _mm512_add_ps(
            _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
            _mm512_mul_ps(dz, dz),
        );
        let hit = live & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(d2, rr) & _mm512_cmpneq_epi32_mask(j, me);
        // SAFETY: at most 16 stores from out[m], and m + 16 <= (j0 - s) + 16 <= out.len().
        unsafe {
            _mm512_mask_compressstoreu_epi32(out.as_mut_ptr().add(m) as *mut i32, hit, j);
        }
        m += hit.count_ones() as usize;
        j0 += 16;
    }
    m
}

/// The largest squared displacement (length²) between `now` and `then` (same order);
/// NaN positions give infinity (a diverged state always rebuilds).
pub fn max_displacement2<T: crate::model::real::Real>(now: &[[T; 3]], then: &[[T; 3]]) -> f64 {
    now.par_iter()
        .zip(then.par_iter())
        .with_min_len(8192)
        .map(|(a, b)| displacement2(a, b))
        .reduce(|| 0.0, f64::max)
}

/// The squared displacement (length²) from `then` to `now`, infinity where it is NaN:
/// one particle's term of [`max_displacement2`].
#[inline(always)]
pub fn displacement2<T: crate::model::real::Real>(now: &[T; 3], then: &[T; 3]) -> f64 {
    let d = [
        (now[0] - then[0]).f64(),
        (now[1] - then[1]).f64(),
        (now[2] - then[2]).f64(),
    ];
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    if r2.is_nan() { f64::INFINITY } else { r2 }
}

/// Candidates per particle of a list built on `world` (a sample of up to 4096
/// particles of its initial state, counted exactly), for the memory estimate.
pub fn estimated_candidates(world: &World, half: bool) -> f64 {
    let n = world.particle_count();
    if n == 0 || world.rules.functions.is_empty() {
        return 0.0;
    }
    let g = list_grid(world);
    let mut sort = grid::CountingSort::default();
    let pos = &world.positions;
    let f = |i: usize| [pos[i][0] as f32, pos[i][1] as f32, pos[i][2] as f32];
    sort.sort(&g, n, f);
    let order = sort.order();
    let sorted = |s: usize| f(order[s] as usize);
    let rc = world.rules.max_cutoff;
    let r2 = ((rc + skin_of(rc)) * (rc + skin_of(rc))) as f32;
    let step = n.div_ceil(4096).max(1);
    let mut total = 0usize;
    let mut samples = 0usize;
    for i in (0..n).step_by(step) {
        let p = sorted(i);
        let mut cache = NeighbourRanges::empty();
        grid::for_each_candidate_range::<false>(
            &g,
            sort.starts(),
            &mut cache,
            i,
            g.cell_of(p),
            |s, e| {
                for j in s..e {
                    let q = sorted(j);
                    let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                    if j != i && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 {
                        total += 1;
                    }
                }
            },
        );
        samples += 1;
    }
    let full = total as f64 / samples as f64;
    if half { full / 2.0 } else { full }
}
