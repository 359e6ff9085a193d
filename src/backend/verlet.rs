//! The Verlet neighbour list's rules, shared by both backends (the skin, the rebuild
//! margin, the list grid and the candidate estimate the GPU's list is sized by), and the
//! CPU solver's list itself: candidate pairs within the cut-off plus a
//! skin, built from the counting sort ([`crate::model::grid::CountingSort`] and
//! [`crate::model::grid::for_each_candidate_range`], the one neighbour iterator) and
//! reused across substeps while no particle has moved more than half the skin.
//!
//! Where the CPU's cluster pass applies ([`crate::backend::cpu::clusters_apply`]) the
//! list is built as clusters of sorted neighbours and their partners instead
//! ([`crate::backend::cpu::cluster::ClusterList`]), on the same grid, with the same
//! skin and rebuild test. Fast dynamic bodies' particles (the CPU solver's movers) are
//! left out of either list and out of its rebuild test; the solver searches their
//! pairs every substep.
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
use crate::simd::{Kernel, Lanes, Level};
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
    /// parallel chunks, a wave of chunks at a time appended to the list; the distance
    /// tests run `LANES` at a time at `level` ([`crate::simd`]; the same `f32`
    /// operations at every level, so the same list).
    #[allow(clippy::too_many_arguments)] // the grid, its sort and the particles: one value each
    pub fn build(
        &mut self,
        grid: &GridParams,
        starts: &[u32],
        positions: &[[f32; 3]],
        radius: f64,
        half: bool,
        keep: impl Fn(usize, usize) -> bool + Sync,
        level: Level,
    ) {
        let n = positions.len();
        let chunks = n.div_ceil(BUILD_CHUNK);
        let scan = |c: usize| {
            let chunk = ScanChunk {
                grid,
                starts,
                positions,
                r2: (radius * radius) as f32,
                half,
                keep: &keep,
                lo: c * BUILD_CHUNK,
                hi: ((c + 1) * BUILD_CHUNK).min(n),
            };
            crate::simd::dispatch(level, chunk).unwrap_or_else(|| {
                chunk.rows(|p, s, e, i, out| {
                    let mut m = 0;
                    for (j, q) in positions.iter().enumerate().take(e).skip(s) {
                        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                        out[m] = j as u32;
                        m +=
                            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < chunk.r2 && j != i) as usize;
                    }
                    m
                })
            })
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

/// One parallel chunk of [`NeighbourList::build`]: the rows of particles `lo..hi`
/// (their candidates, concatenated, and each row's count).
struct ScanChunk<'a, K> {
    grid: &'a GridParams,
    starts: &'a [u32],
    positions: &'a [[f32; 3]],
    /// The list's radius squared (length²).
    r2: f32,
    half: bool,
    keep: &'a K,
    lo: usize,
    hi: usize,
}

impl<K> Clone for ScanChunk<'_, K> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<K> Copy for ScanChunk<'_, K> {}

impl<K: Fn(usize, usize) -> bool> ScanChunk<'_, K> {
    /// The rows, `range(p, s, e, i, out)` writing the places of `s..e` strictly within
    /// the radius of `p` (the particle at place `i`, skipped) to `out` in order and
    /// returning how many (`out` holds `e - s + 16` places).
    ///
    /// The candidate ranges are collected first and `range` runs outside the grid's
    /// iterator, so that a vector kernel's `range` is inlined into it (a closure the
    /// iterator calls would be compiled without the level's target features).
    #[inline(always)]
    fn rows(
        &self,
        mut range: impl FnMut([f32; 3], usize, usize, usize, &mut [u32]) -> usize,
    ) -> (Vec<u32>, Vec<u32>) {
        let (lo, hi) = (self.lo, self.hi);
        let mut cache = NeighbourRanges::empty();
        let mut list = Vec::with_capacity((hi - lo) * 32);
        let mut counts = Vec::with_capacity(hi - lo);
        let mut ranges: Vec<(usize, usize)> = Vec::with_capacity(32);
        for i in lo..hi {
            let p = self.positions[i];
            let before = list.len();
            ranges.clear();
            let mut visit = |s: usize, e: usize| ranges.push((s, e));
            let cell = self.grid.cell_of(p);
            if self.half {
                grid::for_each_candidate_range::<true>(
                    self.grid,
                    self.starts,
                    &mut cache,
                    i,
                    cell,
                    &mut visit,
                );
            } else {
                grid::for_each_candidate_range::<false>(
                    self.grid,
                    self.starts,
                    &mut cache,
                    i,
                    cell,
                    &mut visit,
                );
            }
            // Branch-free: every candidate is written, the count advances on a hit.
            for &(s, e) in &ranges {
                let at = list.len();
                list.resize(at + (e - s) + 16, 0);
                let m = range(p, s, e, i, &mut list[at..]);
                list.truncate(at + m);
            }
            // The rule test on the hits only (a few of the candidates).
            let mut m = before;
            for k in before..list.len() {
                let j = list[k];
                list[m] = j;
                m += (self.keep)(i, j as usize) as usize;
            }
            list.truncate(m);
            counts.push((list.len() - before) as u32);
        }
        (list, counts)
    }
}

impl<K: Fn(usize, usize) -> bool> Kernel for ScanChunk<'_, K> {
    type Output = (Vec<u32>, Vec<u32>);

    /// The distance tests `LANES` places at a time: each lane computes
    /// `(dx² + dy²) + dz² < r2` as the scalar loop does.
    #[inline(always)]
    fn run<S: Lanes>(self, s: S) -> Self::Output {
        let w = S::LEVEL.lanes();
        let positions = self.positions;
        let base = positions.as_ptr() as *const f32;
        let rr = s.splat_f32s(self.r2);
        let (iota, three) = (s.iota(), s.splat_u32s(3));
        self.rows(
            #[inline(always)]
            |p, a, e, i, out| {
                assert!(a <= e && e <= positions.len() && out.len() >= e - a + 16);
                let own = p.map(|x| s.splat_f32s(x));
                let mut m = 0usize;
                let mut j0 = a;
                while j0 < e {
                    let len = (e - j0).min(w);
                    let live = (1u64 << len) - 1;
                    let j = s.add_u32s(s.splat_u32s(j0 as u32), iota);
                    let j3 = s.mul_u32s(j, three);
                    let mask = s.mask_of(live);
                    // SAFETY: the live lanes are places below e <= positions.len().
                    let d = unsafe {
                        [
                            s.sub_f32s(s.gather(base, j3, mask), own[0]),
                            s.sub_f32s(s.gather(base.add(1), j3, mask), own[1]),
                            s.sub_f32s(s.gather(base.add(2), j3, mask), own[2]),
                        ]
                    };
                    let d2 = s.add_f32s(
                        s.add_f32s(s.mul_f32s(d[0], d[0]), s.mul_f32s(d[1], d[1])),
                        s.mul_f32s(d[2], d[2]),
                    );
                    let mut hit = live & s.bits(s.less_than_f32s(d2, rr));
                    if (j0..j0 + len).contains(&i) {
                        hit &= !(1u64 << (i - j0));
                    }
                    while hit != 0 {
                        out[m] = (j0 + hit.trailing_zeros() as usize) as u32;
                        m += 1;
                        hit &= hit - 1;
                    }
                    j0 += w;
                }
                m
            },
        )
    }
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
