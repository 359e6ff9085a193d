//! Cluster pairs: the CPU's pair-once force pass in `f32` with the vector kernels
//! ([`crate::simd`]) over groups of up to four consecutive sorted particles of one
//! list-grid bucket (GROMACS's "4×4" scheme). A cluster pair's 16 pairs (lane
//! `4 a + b`: particles `a` and `b`) take one vector with AVX-512, two with AVX2, four
//! with NEON. Each substep packs the state into a 64-byte [`Block`] a cluster,
//! `[x0..x3, y0..y3, z0..z3]`, so a j-cluster's coordinates come in three broadcast
//! loads (no gathers: only the table samples are gathered), and its `-f` goes back in
//! one read-modify-write of its block; the forces are unpacked into the solver's order
//! at the end. Each lane's force is `vector::VPair::force`, bit for bit the scalar pass's;
//! coincident pairs (distance 0) take a scalar pass of their own.
//!
//! The price: about a fifth of a cluster pair's 16 lanes are within the cut-off (the
//! lattice of `benches/lattice-100k.scene`: 12.8 listed cluster pairs a cluster against
//! the particle list's 13 candidates a particle), so the pass evaluates about four
//! times the pairs of the row pass, each far cheaper (README, "Performance").
//!
//! Entry points: [`ClusterList::build`] (the clusters and, for each, the clusters it
//! shares a pair within the cut-off plus the skin with), `ClusterList::forces` (the
//! pass: packs the state, runs the i-clusters in parallel parts, sums the parts),
//! [`estimated_per_particle`] (for the memory estimate).
//!
//! Why the forces stay exactly those of the cut-off: a cluster pair is listed when any
//! of its particle pairs lies within the list's radius at the build (each unordered
//! cluster pair once, `J ≥ I`; within one cluster only `j > i`), which holds every pair
//! the particle list ([`crate::backend::verlet`]) would hold; each substep tests every
//! lane against the cut-off.

use super::vector::{VPair, add3, any, norm_dot, sub3};
use crate::backend::verlet;
use crate::model::forces::PairRule;
use crate::model::grid::{self, CountingSort, GridParams, NeighbourRanges};
use crate::simd::{Kernel, Lanes, Level};
use crate::world::World;
use rayon::prelude::*;

/// Particles a cluster holds at most (a 16-lane vector holds 4 × 4 pairs).
pub const CLUSTER: usize = 4;
/// i-clusters per parallel task of the build.
const BUILD_CHUNK: usize = 1024;

/// Clusters and their partners in compressed rows: cluster `k` holds the sorted places
/// `starts[k]..starts[k + 1]` (one to [`CLUSTER`] of one bucket's particles, in sorted
/// order); its partners (`J ≥ k`, ascending) are `partners[offsets[k]..offsets[k + 1]]`.
#[derive(Debug, Clone, Default)]
pub struct ClusterList {
    starts: Vec<u32>,
    offsets: Vec<u32>,
    partners: Vec<u32>,
    /// The state packed for the pass ([`ClusterList::pack`]), a block a cluster.
    packed_pos: Vec<Block>,
    packed_vel: Vec<Block>,
    /// The packed forces, one array a part of the pass (a thread's share).
    parts: Vec<Vec<Block>>,
}

/// What [`ClusterList::candidates`] searches: the sorted positions (length), their
/// grid and its bucket starts, and the cluster of each place.
struct Near<'a> {
    grid: &'a GridParams,
    bucket_starts: &'a [u32],
    positions: &'a [[f32; 3]],
    cluster_at: &'a [u32],
}

/// Clusters and listed cluster pairs a particle of a cluster list built on `world`
/// (its initial state; the partners of a sample of up to 4096 clusters counted
/// exactly), for the memory estimate.
pub fn estimated_per_particle(world: &World) -> (f64, f64) {
    let n = world.particle_count();
    if n == 0 || world.rules.functions.is_empty() {
        return (0.0, 0.0);
    }
    let g = verlet::list_grid(world);
    let mut sort = CountingSort::default();
    let f = |i: usize| world.positions[i].map(|x| x as f32);
    sort.sort(&g, n, f);
    let positions: Vec<[f32; 3]> = sort.order().iter().map(|&o| f(o as usize)).collect();
    let mut list = ClusterList::default();
    let cluster_at = list.form(sort.starts(), n);
    let mut packed = Vec::new();
    pack(&list.starts, &positions, &mut packed);
    let rc = world.rules.max_cutoff;
    let r2 = ((rc + verlet::skin_of(rc)).powi(2)) as f32;
    let near = Near {
        grid: &g,
        bucket_starts: sort.starts(),
        positions: &positions,
        cluster_at: &cluster_at,
    };
    let c = list.clusters();
    let (mut cache, mut candidates, mut partners) =
        (NeighbourRanges::empty(), Vec::new(), Vec::new());
    let mut samples = 0usize;
    for i in (0..c).step_by(c.div_ceil(4096).max(1)) {
        list.candidates(&near, i, &mut cache, &mut candidates);
        near_clusters(&packed, &list.starts, i, &candidates, r2, &mut partners);
        samples += 1;
    }
    let per_cluster = partners.len() as f64 / samples.max(1) as f64;
    (c as f64 / n as f64, per_cluster * c as f64 / n as f64)
}

/// The particles of cluster `k` of `starts` (the list's cluster starts).
fn len_of(starts: &[u32], k: usize) -> usize {
    (starts[k + 1] - starts[k]) as usize
}

/// Clusters per parallel task of packing and unpacking.
const PACK_CHUNK: usize = 4096;

/// One cluster's values component by component, `[x0..x3, y0..y3, z0..z3, 0 × 4]` (a
/// cache line, aligned): the packed state and the packed forces of the pass.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(64))]
pub struct Block(pub [f32; 16]);

impl Block {
    /// Particle `a`'s `[x, y, z]`.
    fn record(&self, a: usize) -> [f32; 3] {
        [self.0[a], self.0[4 + a], self.0[8 + a]]
    }

    /// Component `c`'s four values.
    #[inline(always)]
    fn row(&self, c: usize) -> &[f32; 4] {
        &bytemuck::cast_ref::<[f32; 16], [[f32; 4]; 4]>(&self.0)[c]
    }

    /// The four components' rows (the last is padding).
    #[inline(always)]
    fn rows_mut(&mut self) -> &mut [[f32; 4]; 4] {
        bytemuck::cast_mut(&mut self.0)
    }
}

impl ClusterList {
    /// How many clusters there are.
    pub fn clusters(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// Bytes held (capacities): [`Self::list_bytes`] + [`Self::scratch_bytes`].
    pub fn heap_bytes(&self) -> usize {
        self.list_bytes() + self.scratch_bytes()
    }

    /// Bytes the list itself holds (capacities): the clusters' starts, the partner
    /// rows' offsets and the partners.
    pub fn list_bytes(&self) -> usize {
        4 * (self.starts.capacity() + self.offsets.capacity() + self.partners.capacity())
    }

    /// Bytes the pass's scratch holds (capacities): the packed positions and
    /// velocities and each part's packed forces, a [`Block`] a cluster each.
    pub fn scratch_bytes(&self) -> usize {
        64 * (self.packed_pos.capacity() + self.packed_vel.capacity())
            + 64 * self.parts.iter().map(Vec::capacity).sum::<usize>()
    }

    /// Frees the pass's scratch (the packed state and forces; the next pass allocates
    /// them again), keeping the list.
    pub fn free_scratch(&mut self) {
        self.packed_pos = Vec::new();
        self.packed_vel = Vec::new();
        self.parts = Vec::new();
    }

    /// Frees the pass's packed forces only (a thread's each), keeping the packed state
    /// for the next pass to overwrite in place.
    pub fn free_forces(&mut self) {
        self.parts = Vec::new();
    }

    /// Empties the list, keeping nothing.
    pub fn clear(&mut self) {
        *self = ClusterList::default();
    }

    /// Builds the clusters of the particles at `positions` (length), sorted by `grid`
    /// (`bucket_starts`: the sort's, [`grid::CountingSort::starts`]; cells at least
    /// `radius`), and lists, for each, every cluster `J ≥ I` holding a particle strictly
    /// within `radius` (length) of one of its own (within one cluster, `j > i`).
    /// The distance tests run at `level` (the same `f32` operations at every level, so
    /// the same list).
    pub fn build(
        &mut self,
        grid: &GridParams,
        bucket_starts: &[u32],
        positions: &[[f32; 3]],
        radius: f64,
        level: Level,
    ) {
        let cluster_at = self.form(bucket_starts, positions.len());
        let count = self.clusters();
        let r2 = (radius * radius) as f32;
        // The positions packed (the pass packs them again each substep).
        let mut own = std::mem::take(&mut self.packed_pos);
        pack(&self.starts, positions, &mut own);
        let (packed, this, cluster_at) = (&own[..], &*self, &cluster_at);
        let rows: Vec<(Vec<u32>, Vec<u32>)> = (0..count.div_ceil(BUILD_CHUNK))
            .into_par_iter()
            .map(|c| {
                let (lo, hi) = (c * BUILD_CHUNK, ((c + 1) * BUILD_CHUNK).min(count));
                let near = Near {
                    grid,
                    bucket_starts,
                    positions,
                    cluster_at,
                };
                let rows = BuildRows {
                    list: this,
                    near: &near,
                    packed,
                    lo,
                    hi,
                    r2,
                };
                crate::simd::dispatch(level, rows).unwrap_or_else(|| {
                    rows.each(|i, candidates, partners| {
                        near_clusters(packed, &this.starts, i, candidates, r2, partners)
                    })
                })
            })
            .collect();
        self.packed_pos = own;
        self.offsets.clear();
        self.offsets.reserve(count + 1);
        self.offsets.push(0);
        self.partners.clear();
        self.partners
            .reserve(rows.iter().map(|(_, p)| p.len()).sum::<usize>());
        for (lens, partners) in rows {
            for l in lens {
                let last = self.offsets[self.offsets.len() - 1];
                self.offsets.push(last + l);
            }
            self.partners.extend_from_slice(&partners);
        }
    }

    /// Forms the clusters of `n` sorted places from the sort's bucket starts (each
    /// bucket's places in runs of [`CLUSTER`]) into `starts`, and returns the cluster
    /// holding each place (and, at `n`, the count): the grid's place ranges begin and
    /// end at bucket starts, so they map onto cluster ranges.
    fn form(&mut self, bucket_starts: &[u32], n: usize) -> Vec<u32> {
        self.starts.clear();
        let mut cluster_at = vec![0u32; n + 1];
        for b in bucket_starts.windows(2) {
            let (s, e) = (b[0] as usize, (b[1] as usize).min(n));
            for (k, at) in cluster_at.iter_mut().enumerate().take(e).skip(s) {
                if (k - s) % CLUSTER == 0 {
                    self.starts.push(k as u32);
                }
                *at = (self.starts.len() - 1) as u32;
            }
        }
        let count = self.starts.len();
        self.starts.push(n as u32);
        cluster_at[n] = count as u32;
        cluster_at
    }

    /// Into `out` (ascending, each once): the clusters `J ≥ i` of the 27 cells around
    /// each cell cluster `i`'s particles are in (one, unless its bucket holds particles
    /// of two cells through the periodic hash).
    fn candidates(
        &self,
        near: &Near<'_>,
        i: usize,
        cache: &mut NeighbourRanges,
        out: &mut Vec<u32>,
    ) {
        let (s, e) = (self.starts[i] as usize, self.starts[i + 1] as usize);
        out.clear();
        let mut last = None;
        for p in s..e {
            let cell = near.grid.cell_of(near.positions[p]);
            if last == Some(cell) {
                continue;
            }
            last = Some(cell);
            grid::for_each_candidate_range::<false>(
                near.grid,
                near.bucket_starts,
                cache,
                p,
                cell,
                |a, b| {
                    let (ka, kb) = (near.cluster_at[a], near.cluster_at[b]);
                    out.extend((ka.max(i as u32))..kb);
                },
            );
        }
        out.sort_unstable();
        out.dedup();
    }

    /// The particles of cluster `k`.
    fn cluster_len(&self, k: usize) -> usize {
        len_of(&self.starts, k)
    }
}

/// Packs `src` (one record a sorted place) into `out`, a [`Block`] a cluster of
/// `starts` (padding lanes 0).
fn pack(starts: &[u32], src: &[[f32; 3]], out: &mut Vec<Block>) {
    let c = starts.len().saturating_sub(1);
    assert!(starts.last().is_none_or(|&e| e as usize == src.len()));
    out.resize(c, Block::default());
    out.par_chunks_mut(PACK_CHUNK)
        .enumerate()
        .for_each(|(k, blocks)| {
            let lo = k * PACK_CHUNK;
            for (l, b) in blocks.iter_mut().enumerate() {
                let (s, e) = (starts[lo + l] as usize, starts[lo + l + 1] as usize);
                let mut v = [0f32; 16];
                for (a, p) in src[s..e].iter().enumerate() {
                    (v[a], v[4 + a], v[8 + a]) = (p[0], p[1], p[2]);
                }
                b.0 = v;
            }
        });
}

/// Lanes `l = 4 a + b` with `b > a`: the pairs within one cluster, each once.
const WITHIN: u16 = 0b0000_1000_1100_1110;

/// The lanes `4 a + b` of an i-cluster of `ni` particles against a j-cluster of `nj`
/// (`a < ni`, `b < nj`); within one cluster (`same`) only `b > a`.
#[inline(always)]
fn pair_lanes(ni: usize, nj: usize, same: bool) -> u16 {
    let m = ((1u32 << (4 * ni)) - 1) as u16 & (((1u32 << nj) - 1) * 0x1111) as u16;
    if same { m & WITHIN } else { m }
}

/// Vectors of `LANES` lanes a cluster pair's 16 lanes take (1, 2 or 4).
#[inline(always)]
fn vectors<S: Lanes>() -> usize {
    let w = S::LEVEL.lanes();
    assert!((4..=16).contains(&w) && 16 % w == 0, "{w} lanes");
    16 / w
}

/// The masks of [`pair_lanes`] for every cluster length and `same`, split into the
/// pair's vectors: `[ni - 1][nj - 1][same][vector]`.
type LaneMasks<M> = [[[[M; 4]; 2]; 4]; 4];

#[inline(always)]
fn lane_masks<S: Lanes>(s: S) -> LaneMasks<S::m32s> {
    let w = S::LEVEL.lanes();
    let mut out = [[[[s.mask_of(0); 4]; 2]; 4]; 4];
    for (ni, by_j) in out.iter_mut().enumerate() {
        for (nj, by_same) in by_j.iter_mut().enumerate() {
            for (same, by_v) in by_same.iter_mut().enumerate() {
                let bits = pair_lanes(ni + 1, nj + 1, same == 1) as u64;
                for (v, m) in by_v.iter_mut().enumerate().take(vectors::<S>()) {
                    *m = s.mask_of((bits >> (v * w)) & ((1u64 << w) - 1));
                }
            }
        }
    }
    out
}

/// The i side of a cluster pair from a packed block, vector by vector: lane `l` of
/// vector `v` holds particle `(LANES v + l) / 4`'s `[x, y, z]`.
#[inline(always)]
fn i_rows<S: Lanes>(s: S, block: &Block) -> [[S::f32s; 3]; 4] {
    let w = S::LEVEL.lanes();
    let mut rows = [[0f32; 16]; 3];
    for (c, row) in rows.iter_mut().enumerate() {
        for (g, x) in row.iter_mut().enumerate() {
            *x = block.0[4 * c + g / 4];
        }
    }
    let zero = s.splat_f32s(0.0);
    let mut out = [[zero; 3]; 4];
    for (v, o) in out.iter_mut().enumerate().take(vectors::<S>()) {
        // SAFETY: LANES (v + 1) <= 16 floats of each row.
        *o = unsafe {
            [
                s.load(rows[0].as_ptr().add(v * w)),
                s.load(rows[1].as_ptr().add(v * w)),
                s.load(rows[2].as_ptr().add(v * w)),
            ]
        };
    }
    out
}

/// The j side of a cluster pair from a packed block: lane `l` holds particle `l % 4`'s
/// `[x, y, z]`.
#[inline(always)]
fn j_rows<S: Lanes>(s: S, block: &Block) -> [S::f32s; 3] {
    [
        s.tile4(block.row(0)),
        s.tile4(block.row(1)),
        s.tile4(block.row(2)),
    ]
}

/// Pushes onto `partners` each cluster of `candidates` holding a particle strictly
/// within `r2` (length²) of one of cluster `i`'s (within `i` itself, `j > i`), from the
/// packed positions: the scalar test.
fn near_clusters(
    packed: &[Block],
    starts: &[u32],
    i: usize,
    candidates: &[u32],
    r2: f32,
    partners: &mut Vec<u32>,
) {
    let len = |k: usize| len_of(starts, k);
    let at = |k: usize, a: usize| packed[k].record(a);
    for &j in candidates {
        let j = j as usize;
        let near = (0..len(i)).any(|a| {
            let p = at(i, a);
            let from = if j == i { a + 1 } else { 0 };
            (from..len(j)).any(|b| {
                let q = at(j, b);
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2
            })
        });
        if near {
            partners.push(j as u32);
        }
    }
}

/// The build's rows of i-clusters `lo..hi`: each one's partners' count and the
/// partners, in order.
#[derive(Clone, Copy)]
struct BuildRows<'a> {
    list: &'a ClusterList,
    near: &'a Near<'a>,
    packed: &'a [Block],
    lo: usize,
    hi: usize,
    r2: f32,
}

impl BuildRows<'_> {
    /// The rows, `test(i, candidates, partners)` pushing cluster `i`'s partners among
    /// its candidates.
    #[inline(always)]
    fn each(&self, mut test: impl FnMut(usize, &[u32], &mut Vec<u32>)) -> (Vec<u32>, Vec<u32>) {
        let (lo, hi) = (self.lo, self.hi);
        let mut cache = NeighbourRanges::empty();
        let mut candidates = Vec::with_capacity(128);
        let mut lens = Vec::with_capacity(hi - lo);
        let mut partners = Vec::with_capacity((hi - lo) * 16);
        for i in lo..hi {
            self.list
                .candidates(self.near, i, &mut cache, &mut candidates);
            let before = partners.len();
            test(i, &candidates, &mut partners);
            lens.push((partners.len() - before) as u32);
        }
        (lens, partners)
    }
}

impl Kernel for BuildRows<'_> {
    type Output = (Vec<u32>, Vec<u32>);

    /// [`near_clusters`] with vectors: a cluster pair's 16 distances in one to four
    /// vectors, the same `f32` operations lane by lane.
    #[inline(always)]
    fn run<S: Lanes>(self, s: S) -> Self::Output {
        let masks = lane_masks(s);
        let (packed, starts) = (self.packed, &self.list.starts[..]);
        let bound = s.splat_f32s(self.r2);
        self.each(
            #[inline(always)]
            |i, candidates, partners| {
                let p = i_rows(s, &packed[i]);
                let ni = len_of(starts, i);
                for &j in candidates {
                    let j = j as usize;
                    let m = &masks[ni - 1][len_of(starts, j) - 1][(j == i) as usize];
                    let q = j_rows(s, &packed[j]);
                    let near = (0..vectors::<S>()).any(
                        #[inline(always)]
                        |v| {
                            let d = sub3(s, q, p[v]);
                            any(
                                s,
                                s.and_m32s(m[v], s.less_than_f32s(norm_dot(s, d, d), bound)),
                            )
                        },
                    );
                    if near {
                        partners.push(j as u32);
                    }
                }
            },
        )
    }
}

/// What the cluster pass evaluates: the one rule of a one-entity scene (a sampled
/// table in `tables`), the largest cut-off squared (length²), the SIMD level.
pub struct Pass<'a> {
    pub rule: &'a PairRule,
    pub max_cutoff2: f32,
    pub tables: &'a [f32],
    pub level: Level,
}

/// Pair-once over the i-clusters `lo..hi` of the packed state: `+f` of each pair into
/// `out[I]`, `-f` into `out[J]` (`out`: a [`Block`] a cluster, zeroed; mass·length/
/// time²). Returns whether it met coincident pairs, which it leaves out (for
/// [`ClusterList::coincident_pairs`]).
struct RunPart<'a, const VISC: bool, const DAMP: bool> {
    list: &'a ClusterList,
    pass: &'a Pass<'a>,
    lo: usize,
    hi: usize,
    out: &'a mut [Block],
}

impl<const VISC: bool, const DAMP: bool> Kernel for RunPart<'_, VISC, DAMP> {
    type Output = bool;

    #[inline(always)]
    fn run<S: Lanes>(self, s: S) -> bool {
        let (list, out) = (self.list, self.out);
        let c = list.clusters();
        // One block a cluster of each array; partners are clusters (built so).
        assert!(
            list.packed_pos.len() == c
                && list.packed_vel.len() == c
                && out.len() == c
                && list.offsets.len() == c + 1
                && self.hi <= c
        );
        let pair = VPair::new(s, self.pass.rule, self.pass.max_cutoff2, self.pass.tables);
        let masks = lane_masks(s);
        let nv = vectors::<S>();
        let zero = s.splat_f32s(0.0);
        let mut coincident = false;
        for ci in self.lo..self.hi {
            let ni = list.cluster_len(ci);
            let p = i_rows(s, &list.packed_pos[ci]);
            let vi = if VISC || DAMP {
                i_rows(s, &list.packed_vel[ci])
            } else {
                [[zero; 3]; 4]
            };
            let mut acc = [[zero; 3]; 4];
            let (a, e) = (list.offsets[ci] as usize, list.offsets[ci + 1] as usize);
            for &cj in &list.partners[a..e] {
                let cj = cj as usize;
                let m = &masks[ni - 1][list.cluster_len(cj) - 1][(cj == ci) as usize];
                let q = j_rows(s, &list.packed_pos[cj]);
                let w = if VISC || DAMP {
                    j_rows(s, &list.packed_vel[cj])
                } else {
                    [zero; 3]
                };
                let mut fj = [zero; 3];
                let mut touched = false;
                for v in 0..nv {
                    let d = sub3(s, q, p[v]);
                    let r2 = norm_dot(s, d, d);
                    let mut mk = pair.in_range(m[v], r2);
                    if !any(s, mk) {
                        continue;
                    }
                    let dv = if VISC || DAMP {
                        sub3(s, w, vi[v])
                    } else {
                        [zero; 3]
                    };
                    let (r, n) = pair.direction(d, r2);
                    // Coincident pairs (rare) are left to `coincident_pairs`.
                    let same = pair.coincident(mk, r2);
                    if any(s, same) {
                        coincident = true;
                        mk = s.and_m32s(mk, s.not_m32s(same));
                    }
                    let f = pair.force::<VISC, DAMP>(mk, r, n, dv);
                    acc[v] = add3(s, acc[v], f);
                    fj = add3(s, fj, f);
                    touched = true;
                }
                if touched {
                    // -f into the j-cluster: each component summed over a.
                    let rows = out[cj].rows_mut();
                    for (row, f) in rows.iter_mut().zip(fj) {
                        s.add_groups4(row, s.neg_f32s(f));
                    }
                }
            }
            // +f into the i-cluster: the sums over b of each particle a.
            let mut sums = [[0f32; 16]; 3];
            for (v, acc) in acc.iter().enumerate().take(nv) {
                for (c, sum) in sums.iter_mut().enumerate() {
                    // SAFETY: LANES (v + 1) <= 16 floats.
                    unsafe { s.store(sum.as_mut_ptr().add(v * S::LEVEL.lanes()), acc[c]) };
                }
            }
            let block = &mut out[ci].0;
            for a in 0..ni {
                for (c, g) in sums.iter().enumerate() {
                    let g = &g[4 * a..4 * a + 4];
                    block[4 * c + a] += (g[0] + g[1]) + (g[2] + g[3]);
                }
            }
        }
        coincident
    }
}

impl ClusterList {
    /// The forces on every place into `acc` (sorted order, mass·length/time²) at the
    /// pass's SIMD level (a vector level this machine runs): packs the state
    /// ([`Self::pack`]), runs `parts` shares of the i-clusters in parallel, each into
    /// its own packed forces ([`RunPart`]), and sums those in part order
    /// ([`Self::unpack_sum`]).
    pub(in crate::backend::cpu) fn forces<const VISC: bool, const DAMP: bool>(
        &mut self,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        id: &[u32],
        pass: &Pass<'_>,
        parts: usize,
        acc: &mut [[f32; 3]],
    ) {
        self.pack(pos, vel);
        let mut out = std::mem::take(&mut self.parts);
        out.resize_with(parts.max(1), Vec::new);
        let c = self.clusters();
        let k = out.len();
        let this = &*self;
        out.par_iter_mut().enumerate().for_each(|(t, out)| {
            let (lo, hi) = (t * c / k, (t + 1) * c / k);
            out.clear();
            out.resize(c, Block::default());
            let part = RunPart::<VISC, DAMP> {
                list: this,
                pass,
                lo,
                hi,
                out,
            };
            let coincident = crate::simd::dispatch(pass.level, part)
                .expect("the cluster pass runs at a vector level this machine has");
            if coincident {
                this.coincident_pairs::<VISC, DAMP>(id, pass, lo, hi, out);
            }
        });
        self.unpack_sum(&out, acc);
        self.parts = out;
    }

    /// Packs the state (sorted order) into [`Block`]s, one a cluster ([`pack`]).
    fn pack(&mut self, pos: &[[f32; 3]], vel: &[[f32; 3]]) {
        pack(&self.starts, pos, &mut self.packed_pos);
        pack(&self.starts, vel, &mut self.packed_vel);
    }

    /// The packed forces of every part summed (in part order) and unpacked into `acc`
    /// (sorted order, one per place).
    fn unpack_sum(&self, parts: &[Vec<Block>], acc: &mut [[f32; 3]]) {
        let starts = &self.starts;
        let c = self.clusters();
        assert!(acc.len() == starts[c] as usize && parts.iter().all(|p| p.len() == c));
        // The places of each chunk of clusters, in order.
        let mut rest = acc;
        let mut pieces = Vec::with_capacity(c.div_ceil(PACK_CHUNK));
        for k in 0..c.div_ceil(PACK_CHUNK) {
            let (lo, hi) = (k * PACK_CHUNK, ((k + 1) * PACK_CHUNK).min(c));
            let len = (starts[hi] - starts[lo]) as usize;
            let (piece, tail) = std::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            pieces.push((lo, hi, piece));
        }
        pieces.into_par_iter().for_each(|(lo, hi, piece)| {
            let base = starts[lo] as usize;
            for ci in lo..hi {
                let mut f = parts[0][ci].0;
                for p in &parts[1..] {
                    for (x, y) in f.iter_mut().zip(&p[ci].0) {
                        *x += y;
                    }
                }
                let s = starts[ci] as usize - base;
                for (a, r) in piece[s..s + len_of(starts, ci)].iter_mut().enumerate() {
                    *r = [f[a], f[4 + a], f[8 + a]];
                }
            }
        });
    }

    /// The pairs of a [`RunPart`]'s range lying on top of each other (within the
    /// cut-off at distance 0), which it leaves out: their force along the direction
    /// their ids give ([`super::pair_force`]), `+f` into `out[I]`, `-f` into `out[J]`.
    #[cold]
    #[inline(never)]
    fn coincident_pairs<const VISC: bool, const DAMP: bool>(
        &self,
        id: &[u32],
        pass: &Pass<'_>,
        lo: usize,
        hi: usize,
        out: &mut [Block],
    ) {
        let (rule, tables) = (pass.rule, pass.tables);
        for ci in lo..hi {
            let (s, e) = (self.offsets[ci] as usize, self.offsets[ci + 1] as usize);
            let (si, ni) = (self.starts[ci] as usize, self.cluster_len(ci));
            for &cj in &self.partners[s..e] {
                let cj = cj as usize;
                let (sj, nj) = (self.starts[cj] as usize, self.cluster_len(cj));
                for a in 0..ni {
                    for b in 0..nj {
                        if cj == ci && b <= a {
                            continue;
                        }
                        let (p, q) = (self.packed_pos[ci].record(a), self.packed_pos[cj].record(b));
                        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        // Distance 0 (not NaN), within a positive cut-off.
                        if r2 != 0.0 || rule.cutoff2 <= 0.0 {
                            continue;
                        }
                        let (v, w) = (self.packed_vel[ci].record(a), self.packed_vel[cj].record(b));
                        let dv = [w[0] - v[0], w[1] - v[1], w[2] - v[2]];
                        let f = super::pair_force::<f32, VISC, DAMP>(
                            d,
                            r2,
                            dv,
                            rule,
                            || (id[si + a], id[sj + b]),
                            tables,
                            &[],
                            false,
                        );
                        for (c, f) in f.iter().enumerate() {
                            out[ci].0[4 * c + a] += f;
                            out[cj].0[4 * c + b] -= f;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of three patterns in a 6 × 5 × 7 box: uniform, a jittered lattice
    /// (clusters of whole cells), a dense clump with exact duplicates (coincident pairs).
    fn points(pattern: usize, n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut x = seed;
        let mut u = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|k| match pattern {
                0 => [u() * 6.0, u() * 5.0, u() * 7.0],
                1 => {
                    let (a, b, c) = (k % 6, (k / 6) % 5, k / 30);
                    [
                        a as f32 + 0.1 * u(),
                        b as f32 + 0.1 * u(),
                        (c % 7) as f32 + 0.1 * u(),
                    ]
                }
                _ if k % 5 == 4 => [2.0, 2.0, 2.0],
                _ => [2.0 + u(), 2.0 + u(), 2.0 + u()],
            })
            .collect()
    }

    /// The points sorted by the list grid of `radius`, their bucket starts, the grid.
    fn sorted(pts: &[[f32; 3]], radius: f64) -> (Vec<[f32; 3]>, Vec<u32>, GridParams) {
        let g = GridParams::new(radius, pts.len(), [0.0; 3], [6.0, 5.0, 7.0]);
        let mut sort = CountingSort::default();
        sort.sort(&g, pts.len(), |i| pts[i]);
        let p = sort.order().iter().map(|&o| pts[o as usize]).collect();
        (p, sort.starts().to_vec(), g)
    }

    const SIZES: [usize; 7] = [1, 2, 3, 5, 17, 250, 1001];

    fn d2(p: [f32; 3], q: [f32; 3]) -> f32 {
        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// Every pair within the radius lies in exactly one listed cluster pair (its two
    /// clusters, lower first), every listed pair holds one, rows ascend, and the
    /// clusters cover the places in order, one to four each, never two buckets.
    #[test]
    fn every_pair_within_the_radius_is_listed_once() {
        let levels =
            crate::simd::vector_levels_for_test("every_pair_within_the_radius_is_listed_once");
        let radius = 1.3;
        for pattern in 0..3 {
            for n in SIZES {
                let (p, starts, g) = sorted(&points(pattern, n, n as u64 + 7), radius);
                let mut list = ClusterList::default();
                list.build(&g, &starts, &p, radius, Level::Scalar);
                // Every vector level lists exactly the scalar test's pairs.
                for &level in &levels {
                    let mut other = ClusterList::default();
                    other.build(&g, &starts, &p, radius, level);
                    assert_eq!(
                        (&other.starts, &other.offsets, &other.partners),
                        (&list.starts, &list.offsets, &list.partners),
                        "{pattern}/{n}: the {level} build differs from the scalar one"
                    );
                }
                let c = list.clusters();
                let of: Vec<usize> = (0..c)
                    .flat_map(|k| {
                        let len = list.cluster_len(k);
                        assert!(
                            (1..=CLUSTER).contains(&len),
                            "{pattern}/{n}: cluster {k} of {len}"
                        );
                        std::iter::repeat_n(k, len)
                    })
                    .collect();
                assert_eq!(of.len(), n, "{pattern}/{n}: the clusters cover every place");
                let bucket = |q: usize| starts.partition_point(|&s| s as usize <= q);
                for k in 0..c {
                    let (s, e) = (list.starts[k] as usize, list.starts[k + 1] as usize);
                    assert_eq!(
                        bucket(s),
                        bucket(e - 1),
                        "{pattern}/{n}: cluster {k} spans buckets"
                    );
                    let row =
                        &list.partners[list.offsets[k] as usize..list.offsets[k + 1] as usize];
                    assert!(
                        row.windows(2).all(|w| w[0] < w[1]) && row.iter().all(|&j| j as usize >= k)
                    );
                    for &j in row {
                        let j = j as usize;
                        let any = (s..e).any(|a| {
                            (list.starts[j] as usize..list.starts[j + 1] as usize).any(|b| {
                                (j > k || b > a) && d2(p[a], p[b]) < (radius * radius) as f32
                            })
                        });
                        assert!(
                            any,
                            "{pattern}/{n}: clusters {k} and {j} listed, no pair near"
                        );
                    }
                }
                for a in 0..n {
                    for b in a + 1..n {
                        if d2(p[a], p[b]) < (radius * radius) as f32 {
                            let (i, j) = (of[a], of[b]);
                            let row = &list.partners
                                [list.offsets[i] as usize..list.offsets[i + 1] as usize];
                            assert!(
                                row.contains(&(j as u32)),
                                "{pattern}/{n}: places {a} {b} (clusters {i} {j}) at {:?} {:?} not listed",
                                p[a],
                                p[b]
                            );
                        }
                    }
                }
            }
        }
    }

    /// The pass's forces against every pair summed by the scalar formula, in one part
    /// and in three: viscosity and damping on, coincident pairs among them.
    #[test]
    fn forces_are_the_pair_sums() {
        let levels = crate::simd::vector_levels_for_test("forces_are_the_pair_sums");
        let (rule, tables) = crate::backend::cpu::vector::tests::rule_and_table();
        let radius = 1.3;
        for pattern in 0..3 {
            for n in SIZES {
                let (p, starts, g) = sorted(&points(pattern, n, n as u64 + 3), radius);
                let v = points(0, n, n as u64 + 11);
                let id: Vec<u32> = (0..n as u32).rev().collect();
                let mut want = vec![[0f32; 3]; n];
                for a in 0..n {
                    for b in a + 1..n {
                        let d = [p[b][0] - p[a][0], p[b][1] - p[a][1], p[b][2] - p[a][2]];
                        let r2 = d2(p[a], p[b]);
                        if r2 >= rule.cutoff2 {
                            continue;
                        }
                        let dv = [v[b][0] - v[a][0], v[b][1] - v[a][1], v[b][2] - v[a][2]];
                        let f = crate::backend::cpu::pair_force::<f32, true, true>(
                            d,
                            r2,
                            dv,
                            &rule,
                            || (id[a], id[b]),
                            &tables,
                            &[],
                            false,
                        );
                        for c in 0..3 {
                            want[a][c] += f[c];
                            want[b][c] -= f[c];
                        }
                    }
                }
                for (&level, parts) in levels.iter().flat_map(|l| [(l, 1), (l, 3)].into_iter()) {
                    let mut list = ClusterList::default();
                    list.build(&g, &starts, &p, radius, level);
                    let pass = Pass {
                        rule: &rule,
                        max_cutoff2: rule.cutoff2,
                        tables: &tables,
                        level,
                    };
                    let mut got = vec![[f32::NAN; 3]; n];
                    list.forces::<true, true>(&p, &v, &id, &pass, parts, &mut got);
                    for a in 0..n {
                        for c in 0..3 {
                            let (x, y) = (got[a][c], want[a][c]);
                            assert!(
                                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                                "{level} {pattern}/{n}/{parts} parts: place {a} at {:?}: {:?} against {:?}",
                                p[a],
                                got[a],
                                want[a]
                            );
                        }
                    }
                }
            }
        }
    }
}
