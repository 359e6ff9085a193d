//! Cluster pairs: the CPU's pair-once force pass in `f32` with the vector kernels
//! ([`crate::simd`]) over groups of up to four consecutive sorted particles of one
//! list-grid bucket and one entity (GROMACS's "4×4" scheme), so that a cluster pair
//! takes one rule: that of its two entities (a `VPair` a rule in force). A cluster pair's 16 pairs (lane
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
//! shares a pair within the cut-off plus the skin with, of entity pairs
//! [`EntityPairs`] lists), `ClusterList::forces` (the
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
use crate::model::forces::{NO_FUNCTION, PairRule};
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
    /// The entity of each cluster's particles (a cluster holds one entity's).
    entity: Vec<u32>,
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
    let entity: Vec<u32> = sort.permute(&world.entity_of);
    let mut list = ClusterList::default();
    let cluster_at = list.form(sort.starts(), &entity);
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

/// Which ordered entity pairs `(a, b)` the cluster list lists (`E × E`, row-major): a
/// pair of entities with a rule in force, neither of them left to another pass.
#[derive(Debug, Clone)]
pub struct EntityPairs {
    count: u32,
    listed: Vec<bool>,
    /// Whether row `a` lists any pair.
    any: Vec<bool>,
}

impl EntityPairs {
    /// The pairs `(a, b)` of `count` entities for which `listed(a, b)`.
    pub fn new(count: u32, listed: impl Fn(u32, u32) -> bool) -> Self {
        let listed: Vec<bool> = (0..count * count)
            .map(|k| listed(k / count, k % count))
            .collect();
        let any = (0..count as usize)
            .map(|a| listed[a * count as usize..(a + 1) * count as usize].contains(&true))
            .collect();
        EntityPairs { count, listed, any }
    }

    /// Every pair of `count` entities.
    pub fn all(count: u32) -> Self {
        Self::new(count, |_, _| true)
    }

    /// Whether the pair `(a, b)` is listed.
    #[inline(always)]
    pub fn listed(&self, a: u32, b: u32) -> bool {
        self.listed[(a * self.count + b) as usize]
    }

    /// Whether entity `a` has any listed pair.
    #[inline(always)]
    pub fn any(&self, a: u32) -> bool {
        self.any[a as usize]
    }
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
        4 * (self.starts.capacity()
            + self.entity.capacity()
            + self.offsets.capacity()
            + self.partners.capacity())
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
    /// `radius`; `entity`: each place's entity), and lists, for each, every cluster
    /// `J ≥ I` holding a particle strictly within `radius` (length) of one of its own
    /// (within one cluster, `j > i`) whose entity pair `pairs` lists (`pairs.listed`).
    /// The distance tests run at `level` (the same `f32` operations at every level, so
    /// the same list).
    #[allow(clippy::too_many_arguments)] // the grid, its sort, the particles, the rules: one value each
    pub fn build(
        &mut self,
        grid: &GridParams,
        bucket_starts: &[u32],
        positions: &[[f32; 3]],
        entity: &[u32],
        pairs: &EntityPairs,
        radius: f64,
        level: Level,
    ) {
        assert_eq!(entity.len(), positions.len());
        let cluster_at = self.form(bucket_starts, entity);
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
                    pairs,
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

    /// Forms the clusters of the sorted places (`entity`: each one's entity) from the
    /// sort's bucket starts (each bucket's places in runs of up to [`CLUSTER`] of one
    /// entity) into `starts` and their entities into `entity`, and returns the cluster
    /// holding each place (and, at `n`, the count): the grid's place ranges begin and
    /// end at bucket starts, so they map onto cluster ranges.
    fn form(&mut self, bucket_starts: &[u32], entity: &[u32]) -> Vec<u32> {
        let n = entity.len();
        self.starts.clear();
        self.entity.clear();
        let mut cluster_at = vec![0u32; n + 1];
        for b in bucket_starts.windows(2) {
            let (s, e) = (b[0] as usize, (b[1] as usize).min(n));
            let mut first = s;
            for (k, at) in cluster_at.iter_mut().enumerate().take(e).skip(s) {
                if k == s || k - first == CLUSTER || entity[k] != entity[k - 1] {
                    first = k;
                    self.starts.push(k as u32);
                    self.entity.push(entity[k]);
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
    pairs: &'a EntityPairs,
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
            let before = partners.len();
            let ei = self.list.entity[i];
            if !self.pairs.any(ei) {
                lens.push(0);
                continue;
            }
            self.list
                .candidates(self.near, i, &mut cache, &mut candidates);
            let entity = &self.list.entity;
            candidates.retain(|&j| self.pairs.listed(ei, entity[j as usize]));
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

/// What the cluster pass evaluates: the rule of each ordered entity pair (`E × E`,
/// row-major, [`crate::model::forces::InteractionRules::rules`]; sampled tables in
/// `tables`), the largest cut-off squared (length²), the SIMD level.
pub struct Pass<'a> {
    pub rules: &'a [PairRule],
    pub entity_count: u32,
    pub max_cutoff2: f32,
    pub tables: &'a [f32],
    pub level: Level,
}

impl Pass<'_> {
    /// The rule between entities `a` and `b`.
    #[inline(always)]
    fn rule(&self, a: u32, b: u32) -> &PairRule {
        &self.rules[(a * self.entity_count + b) as usize]
    }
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
        let pass = self.pass;
        assert!(
            list.entity.len() == c
                && list.entity.iter().all(|&e| e < pass.entity_count)
                && pass.rules.len() == (pass.entity_count * pass.entity_count) as usize
        );
        // Each rule as vectors (none where it exerts no force: its pairs are not listed).
        let rules: Vec<Option<VPair<'_, S>>> = pass
            .rules
            .iter()
            .map(|r| {
                (r.function != NO_FUNCTION).then(|| VPair::new(s, r, pass.max_cutoff2, pass.tables))
            })
            .collect();
        let e = pass.entity_count as usize;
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
            let row = &rules[list.entity[ci] as usize * e..][..e];
            let (a, b) = (list.offsets[ci] as usize, list.offsets[ci + 1] as usize);
            for &cj in &list.partners[a..b] {
                let cj = cj as usize;
                let Some(pair) = &row[list.entity[cj] as usize] else {
                    continue;
                };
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
    /// their ids give ([`super::pair::pair_force`]), `+f` into `out[I]`, `-f` into `out[J]`.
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
        let tables = pass.tables;
        for ci in lo..hi {
            let (s, e) = (self.offsets[ci] as usize, self.offsets[ci + 1] as usize);
            let (si, ni) = (self.starts[ci] as usize, self.cluster_len(ci));
            for &cj in &self.partners[s..e] {
                let cj = cj as usize;
                let rule = pass.rule(self.entity[ci], self.entity[cj]);
                if rule.function == NO_FUNCTION {
                    continue;
                }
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
                        let f = super::pair::pair_force::<f32, VISC, DAMP>(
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

    /// The points sorted by the list grid of `radius`, their bucket starts, the grid,
    /// and each sorted place's entity (`entities` of them, mixed along the points).
    fn sorted(
        pts: &[[f32; 3]],
        radius: f64,
        entities: u32,
    ) -> (Vec<[f32; 3]>, Vec<u32>, GridParams, Vec<u32>) {
        let g = GridParams::new(radius, pts.len(), [0.0; 3], [6.0, 5.0, 7.0]);
        let mut sort = CountingSort::default();
        sort.sort(&g, pts.len(), |i| pts[i]);
        let p = sort.order().iter().map(|&o| pts[o as usize]).collect();
        let ent = sort
            .order()
            .iter()
            .map(|&o| (o * 7 / 3) % entities)
            .collect();
        (p, sort.starts().to_vec(), g, ent)
    }

    /// The entity pairs of a test with `entities` entities: every pair, except that
    /// with three, the last entity's with itself is not listed (as objects' pairs).
    fn test_pairs(entities: u32) -> EntityPairs {
        EntityPairs::new(entities, |a, b| !(entities == 3 && a == 2 && b == 2))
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
        for (pattern, entities) in (0..3).flat_map(|p| [(p, 1u32), (p, 3)]) {
            for n in SIZES {
                let (p, starts, g, ent) =
                    sorted(&points(pattern, n, n as u64 + 7), radius, entities);
                let pairs = test_pairs(entities);
                let mut list = ClusterList::default();
                list.build(&g, &starts, &p, &ent, &pairs, radius, Level::Scalar);
                // Every vector level lists exactly the scalar test's pairs.
                for &level in &levels {
                    let mut other = ClusterList::default();
                    other.build(&g, &starts, &p, &ent, &pairs, radius, level);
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
                    assert!(
                        ent[s..e].iter().all(|&x| x == list.entity[k]),
                        "{pattern}/{n}/{entities}: cluster {k} holds two entities"
                    );
                    let row =
                        &list.partners[list.offsets[k] as usize..list.offsets[k + 1] as usize];
                    assert!(
                        row.windows(2).all(|w| w[0] < w[1]) && row.iter().all(|&j| j as usize >= k)
                    );
                    for &j in row {
                        let j = j as usize;
                        assert!(pairs.listed(list.entity[k], list.entity[j]));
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
                        if d2(p[a], p[b]) < (radius * radius) as f32 && pairs.listed(ent[a], ent[b])
                        {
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

    /// The rules of a test with `entities` entities (one: the vector tests' rule; three:
    /// that rule with two viscosities within entities 0 and 1, another table, cut-off
    /// and damping between entities, none between entity 2 and itself) and the tables.
    fn test_rules(entities: u32) -> (Vec<PairRule>, Vec<f32>) {
        let (rule, tables) = crate::backend::cpu::vector::tests::rule_and_table();
        if entities == 1 {
            return (vec![rule], tables);
        }
        let other = PairRule {
            function: 1,
            viscosity: 0.0,
            damping: 0.4,
            cutoff2: 0.9 * 0.9,
            table: crate::model::forces::TableRef {
                offset: 0,
                ..rule.table
            },
        };
        let thin = PairRule {
            viscosity: 0.1,
            ..rule
        };
        let none = PairRule {
            function: NO_FUNCTION,
            viscosity: 0.0,
            damping: 0.0,
            cutoff2: 0.0,
            table: bytemuck::Zeroable::zeroed(),
        };
        let rules = vec![rule, other, other, other, thin, other, other, other, none];
        (rules, tables)
    }

    /// The pass's forces against every pair summed by the scalar formula with its
    /// entities' rule, in one part and in three: viscosity and damping on, coincident
    /// pairs among them; one entity, and three with rules of their own.
    #[test]
    fn forces_are_the_pair_sums() {
        let levels = crate::simd::vector_levels_for_test("forces_are_the_pair_sums");
        let radius = 1.3;
        for (pattern, entities) in (0..3).flat_map(|p| [(p, 1u32), (p, 3)]) {
            let (rules, tables) = test_rules(entities);
            let pairs = EntityPairs::new(entities, |a, b| {
                rules[(a * entities + b) as usize].function != NO_FUNCTION
            });
            for n in SIZES {
                let (p, starts, g, ent) =
                    sorted(&points(pattern, n, n as u64 + 3), radius, entities);
                let v = points(0, n, n as u64 + 11);
                let id: Vec<u32> = (0..n as u32).rev().collect();
                let mut want = vec![[0f32; 3]; n];
                for a in 0..n {
                    for b in a + 1..n {
                        let rule = &rules[(ent[a] * entities + ent[b]) as usize];
                        let d = [p[b][0] - p[a][0], p[b][1] - p[a][1], p[b][2] - p[a][2]];
                        let r2 = d2(p[a], p[b]);
                        if rule.function == NO_FUNCTION || r2 >= rule.cutoff2 {
                            continue;
                        }
                        let dv = [v[b][0] - v[a][0], v[b][1] - v[a][1], v[b][2] - v[a][2]];
                        let f = crate::backend::cpu::pair_force::<f32, true, true>(
                            d,
                            r2,
                            dv,
                            rule,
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
                    list.build(&g, &starts, &p, &ent, &pairs, radius, level);
                    let pass = Pass {
                        rules: &rules,
                        entity_count: entities,
                        max_cutoff2: rules[0].cutoff2,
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
                                "{level} {pattern}/{n}/{parts} parts/{entities} entities: place {a} at {:?}: {:?} against {:?}",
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

    /// Pairs of particles far from every other (so each particle's force is its one
    /// pair's), of every entity pair of three with their own rules (one with none), at
    /// distances from 0 (coincident) to beyond the cut-offs: each force is the scalar
    /// `pair_force` with its entities' rule bit for bit (±0 alike), at every level, on
    /// an odd count.
    #[test]
    fn isolated_pairs_are_the_scalar_force_bit_for_bit() {
        let levels =
            crate::simd::vector_levels_for_test("isolated_pairs_are_the_scalar_force_bit_for_bit");
        let entities = 3u32;
        let (rules, tables) = test_rules(entities);
        let pairs = EntityPairs::new(entities, |a, b| {
            rules[(a * entities + b) as usize].function != NO_FUNCTION
        });
        let count = 37usize;
        let dirs = points(0, count, 5);
        let vels = points(0, 2 * count, 9);
        let mut pts = Vec::with_capacity(2 * count);
        let mut ents = Vec::with_capacity(2 * count);
        for (k, dir) in dirs.iter().enumerate() {
            let c = [
                4.0 * (k % 10) as f32 + 1.5,
                4.0 * ((k / 10) % 10) as f32 + 1.5,
                4.0 * (k / 100) as f32 + 1.5,
            ];
            let u = dir.map(|x| x / 6.0 - 0.5);
            let r = if k == 5 {
                0.0
            } else {
                1.25 * (k as f32 / count as f32)
            };
            let q = match k % 4 {
                // on an axis: components of 0 in the force
                1 => [c[0] + r, c[1], c[2]],
                _ => [c[0] + r * u[0], c[1] + r * u[1], c[2] + r * u[2]],
            };
            pts.push(c);
            pts.push(q);
            ents.push(k as u32 % entities);
            ents.push((k as u32 / entities) % entities);
        }
        let radius = 1.3;
        let n = pts.len();
        let g = GridParams::new(radius, n, [0.0; 3], [40.0, 40.0, 40.0]);
        let mut sort = CountingSort::default();
        sort.sort(&g, n, |i| pts[i]);
        let order = sort.order().to_vec();
        let p: Vec<[f32; 3]> = order.iter().map(|&o| pts[o as usize]).collect();
        let v: Vec<[f32; 3]> = order
            .iter()
            .map(|&o| vels[o as usize].map(|x| x - 3.0))
            .collect();
        let ent: Vec<u32> = order.iter().map(|&o| ents[o as usize]).collect();
        let id: Vec<u32> = order.clone();
        let mut place = vec![0usize; n];
        for (k, &o) in order.iter().enumerate() {
            place[o as usize] = k;
        }
        for &level in &levels {
            let mut list = ClusterList::default();
            list.build(&g, sort.starts(), &p, &ent, &pairs, radius, level);
            let pass = Pass {
                rules: &rules,
                entity_count: entities,
                max_cutoff2: rules[0].cutoff2,
                tables: &tables,
                level,
            };
            let mut got = vec![[f32::NAN; 3]; n];
            list.forces::<true, true>(&p, &v, &id, &pass, 1, &mut got);
            for k in 0..count {
                let (a, b) = (place[2 * k], place[2 * k + 1]);
                let rule = &rules[(ent[a] * entities + ent[b]) as usize];
                let d = [p[b][0] - p[a][0], p[b][1] - p[a][1], p[b][2] - p[a][2]];
                let r2 = d2(p[a], p[b]);
                let dv = [v[b][0] - v[a][0], v[b][1] - v[a][1], v[b][2] - v[a][2]];
                let f = if rule.function == NO_FUNCTION || r2 >= rule.cutoff2 {
                    [0.0; 3]
                } else {
                    crate::backend::cpu::pair_force::<f32, true, true>(
                        d,
                        r2,
                        dv,
                        rule,
                        || (id[a], id[b]),
                        &tables,
                        &[],
                        false,
                    )
                };
                let same = |x: [f32; 3], y: [f32; 3]| {
                    (0..3).all(|c| x[c].to_bits() == y[c].to_bits() || (x[c] == 0.0 && y[c] == 0.0))
                };
                // In either sorted order (pair_force is exactly antisymmetric).
                let (fa, fb) = (f, f.map(|x| -x));
                assert!(
                    same(got[a], fa) && same(got[b], fb),
                    "{level}: pair {k} (entities {} {}, r2 {r2}): {:?} {:?} against {fa:?} {fb:?}",
                    ent[a],
                    ent[b],
                    got[a],
                    got[b]
                );
            }
        }
    }
}
