//! The CPU solver's Verlet neighbour list: candidate pairs within the cut-off plus a
//! skin, built from the counting sort ([`crate::model::grid::CountingSort`] and
//! [`crate::model::grid::for_each_candidate_range`], the one neighbour iterator) and
//! reused across substeps while no particle has moved more than half the skin.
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

/// Candidate neighbours in compressed rows, kept in blocks of `BUILD_CHUNK` (2048) rows (one
/// per parallel task of the build): particle `i`'s are row `r = place[i]` of block
/// `r / BUILD_CHUNK`, `blocks[b][offsets[r + b]..offsets[r + b + 1]]` (indices as the
/// caller numbers its particles; rows in the list grid's sorted order; each block's
/// offsets start at 0).
///
/// Each block is filled in place by its task and kept across builds (cleared, its
/// capacity reused), so a rebuild holds nothing beyond the list itself but the sort's
/// keys and order: no concatenated copy of the candidates exists at any time.
#[derive(Debug, Clone, Default)]
pub struct NeighbourList {
    /// Per block, its rows' offsets: `BUILD_CHUNK + 1` entries a full block.
    offsets: Vec<u32>,
    blocks: Vec<Vec<u32>>,
    /// The row of each particle (rows are in the list grid's order).
    place: Vec<u32>,
    /// Whether only `j > i` is listed (each unordered pair once).
    half: bool,
}

impl NeighbourList {
    /// Builds the list of the `n` particles whose `f32` positions `position(i)` gives,
    /// through a counting sort by `grid` (its cells at least `radius`): for each
    /// particle `i`, every `j` (with `half`, each unordered pair once) lying strictly
    /// within `radius` (length) of it for which `keep(i, j)` (a rule in force).
    pub fn build(
        &mut self,
        grid: &GridParams,
        n: usize,
        radius: f64,
        half: bool,
        position: impl Fn(usize) -> [f32; 3] + Sync,
        keep: impl Fn(usize, usize) -> bool + Sync,
    ) {
        let mut sort = grid::CountingSort::default();
        sort.sort(grid, n, &position);
        let (order, starts) = (sort.order(), sort.starts());
        let r2 = (radius * radius) as f32;
        let chunks = n.div_ceil(BUILD_CHUNK);
        self.half = half;
        self.blocks.resize_with(chunks, Vec::new);
        self.blocks.truncate(chunks);
        self.offsets.resize(n + chunks, 0);
        self.offsets.truncate(n + chunks);
        // Block c's offsets are entries `c * (BUILD_CHUNK + 1)..` (its rows plus one).
        let mut offset_parts: Vec<&mut [u32]> = Vec::with_capacity(chunks);
        let mut rest = &mut self.offsets[..];
        for c in 0..chunks {
            let rows = ((c + 1) * BUILD_CHUNK).min(n) - c * BUILD_CHUNK;
            let (head, tail) = rest.split_at_mut(rows + 1);
            offset_parts.push(head);
            rest = tail;
        }
        self.blocks
            .par_iter_mut()
            .zip(offset_parts.into_par_iter())
            .enumerate()
            .for_each(|(c, (list, offsets))| {
                let (lo, hi) = (c * BUILD_CHUNK, ((c + 1) * BUILD_CHUNK).min(n));
                let mut cache = NeighbourRanges::empty();
                list.clear();
                if list.capacity() == 0 {
                    // A first guess: the list grows from it, then keeps its size.
                    list.reserve((hi - lo) * 16);
                }
                offsets[0] = 0;
                for (row, i) in (lo..hi).enumerate() {
                    let oi = order[i] as usize;
                    let p = position(oi);
                    let mut visit = |s: usize, e: usize| {
                        for (j, &oj) in order.iter().enumerate().take(e).skip(s) {
                            if j == i {
                                continue;
                            }
                            let oj = oj as usize;
                            let q = position(oj);
                            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 && keep(oi, oj) {
                                list.push(oj as u32);
                            }
                        }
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
                    offsets[row + 1] = list.len() as u32;
                }
            });
        self.place.resize(n, 0);
        for (s, &o) in order.iter().enumerate() {
            self.place[o as usize] = s as u32;
        }
    }

    /// The candidates of sorted place `i`.
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        let r = self.place[i] as usize;
        let b = r / BUILD_CHUNK;
        let at = r + b;
        &self.blocks[b][self.offsets[at] as usize..self.offsets[at + 1] as usize]
    }

    /// Whether each unordered pair is listed once (`j > i`).
    pub fn is_half(&self) -> bool {
        self.half
    }

    /// Listed candidates in all.
    pub fn len(&self) -> usize {
        self.blocks.iter().map(Vec::len).sum()
    }

    /// Whether nothing is listed.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes held (capacity of every array).
    pub fn bytes(&self) -> usize {
        (self.offsets.capacity()
            + self.place.capacity()
            + self.blocks.iter().map(Vec::capacity).sum::<usize>())
            * 4
    }
}

/// The largest squared displacement (length²) between `now` and `then` (same order);
/// NaN positions give infinity (a diverged state always rebuilds).
pub fn max_displacement2<T: crate::model::real::Real>(now: &[[T; 3]], then: &[[T; 3]]) -> f64 {
    now.par_iter()
        .zip(then.par_iter())
        .with_min_len(8192)
        .map(|(a, b)| {
            let d = [
                (a[0] - b[0]).f64(),
                (a[1] - b[1]).f64(),
                (a[2] - b[2]).f64(),
            ];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if r2.is_nan() { f64::INFINITY } else { r2 }
        })
        .reduce(|| 0.0, f64::max)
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
