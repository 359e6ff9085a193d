//! Cluster pairs: the CPU's pair-once force pass in `f32` with AVX-512 over groups of
//! up to four consecutive sorted particles of one list-grid bucket (GROMACS's "4×4"
//! scheme). One 16-lane vector holds every pair of an i-cluster and a j-cluster (lane
//! `4 a + b`: particles `a` and `b`). Each substep packs the state into a 64-byte
//! [`Block`] a cluster, `[x0..x3, y0..y3, z0..z3]`, so a j-cluster's coordinates come
//! in three broadcast loads (no gathers: only the table samples are gathered), and its
//! `-f` goes back in one read-modify-write of its block; the forces are unpacked into
//! the solver's order at the end. Each lane's force is `simd::Pair::force`, bit for bit the
//! scalar pass's; coincident pairs (distance 0) take a scalar pass of their own.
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

use crate::backend::verlet;
use crate::model::grid::{self, CountingSort, GridParams, NeighbourRanges};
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
    pub fn build(
        &mut self,
        grid: &GridParams,
        bucket_starts: &[u32],
        positions: &[[f32; 3]],
        radius: f64,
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
                let mut cache = NeighbourRanges::empty();
                let mut candidates = Vec::with_capacity(128);
                let mut lens = Vec::with_capacity(hi - lo);
                let mut partners = Vec::with_capacity((hi - lo) * 16);
                let near = Near {
                    grid,
                    bucket_starts,
                    positions,
                    cluster_at,
                };
                for i in lo..hi {
                    this.candidates(&near, i, &mut cache, &mut candidates);
                    let before = partners.len();
                    near_clusters(packed, &this.starts, i, &candidates, r2, &mut partners);
                    lens.push((partners.len() - before) as u32);
                }
                (lens, partners)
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
/// `starts` (padding lanes 0); with AVX-512 where the machine has it.
fn pack(starts: &[u32], src: &[[f32; 3]], out: &mut Vec<Block>) {
    let c = starts.len().saturating_sub(1);
    assert!(starts.last().is_none_or(|&e| e as usize == src.len()));
    out.resize(c, Block::default());
    #[cfg(target_arch = "x86_64")]
    let wide = std::arch::is_x86_feature_detected!("avx512f");
    out.par_chunks_mut(PACK_CHUNK)
        .enumerate()
        .for_each(|(k, blocks)| {
            let lo = k * PACK_CHUNK;
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: AVX-512F detected; the clusters lie inside `src` (asserted).
                unsafe { wide::pack_chunk(starts, src, lo, blocks) };
                return;
            }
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

/// Pushes onto `partners` each cluster of `candidates` holding a particle strictly
/// within `r2` (length²) of one of cluster `i`'s (within `i` itself, `j > i`), from the
/// packed positions; 16 pairs at a time with AVX-512 where the machine has it.
fn near_clusters(
    packed: &[Block],
    starts: &[u32],
    i: usize,
    candidates: &[u32],
    r2: f32,
    partners: &mut Vec<u32>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F detected; candidates are clusters of `packed`.
        unsafe { wide::near_clusters_wide(packed, starts, i, candidates, r2, partners) };
        return;
    }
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

/// The AVX-512 half of the pass (x86-64): the pass itself, packing and unpacking, the
/// build's 16-pair distance test.
#[cfg(target_arch = "x86_64")]
mod wide {
    use super::super::simd::{Pair, norm2};
    use super::{Block, ClusterList, PACK_CHUNK, len_of, pack};
    use rayon::prelude::*;
    use std::arch::x86_64::*;

    impl ClusterList {
        /// The forces on every place into `acc` (sorted order, mass·length/time²): packs
        /// the state ([`Self::pack`]), runs `parts` shares of the i-clusters in parallel,
        /// each into its own packed forces ([`Self::run`]), and sums those in part order
        /// ([`Self::unpack_sum`]).
        ///
        /// # Safety
        /// The machine has AVX-512F.
        #[allow(clippy::too_many_arguments)] // the state, the rule, the split: one value each
        pub(in crate::backend::cpu) unsafe fn forces<const VISC: bool, const DAMP: bool>(
            &mut self,
            pos: &[[f32; 3]],
            vel: &[[f32; 3]],
            id: &[u32],
            pair: &Pair<'_>,
            parts: usize,
            acc: &mut [[f32; 3]],
        ) {
            self.pack(pos, vel);
            let mut out = std::mem::take(&mut self.parts);
            out.resize_with(parts.max(1), Vec::new);
            let c = self.clusters();
            let k = out.len();
            out.par_iter_mut().enumerate().for_each(|(t, out)| {
                // SAFETY: the caller's.
                unsafe { self.run::<VISC, DAMP>(id, pair, t * c / k, (t + 1) * c / k, out) }
            });
            // SAFETY: the caller's.
            unsafe { self.unpack_sum(&out, acc) };
            self.parts = out;
        }

        /// Packs the state (sorted order) into [`Block`]s, one a cluster, for
        /// [`Self::run`] ([`pack`]).
        fn pack(&mut self, pos: &[[f32; 3]], vel: &[[f32; 3]]) {
            pack(&self.starts, pos, &mut self.packed_pos);
            pack(&self.starts, vel, &mut self.packed_vel);
        }

        /// The packed forces of every part summed (in part order) and unpacked into `acc`
        /// (sorted order, one per place).
        ///
        /// # Safety
        /// The machine has AVX-512F.
        #[target_feature(enable = "avx512f")]
        unsafe fn unpack_sum(&self, parts: &[Vec<Block>], acc: &mut [[f32; 3]]) {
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
                // SAFETY: AVX-512F (the caller's); each cluster's 3 n floats of `piece`.
                unsafe { unpack_chunk(starts, parts, lo, hi, piece) }
            });
        }

        /// Pair-once over the i-clusters `lo..hi` of the packed state ([`Self::pack`]):
        /// `+f` of each pair into `out[I]`, `-f` into `out[J]` (`out`: a [`Block`] a
        /// cluster, zeroed here first; mass·length/time²). `id`: the particle ids (sorted
        /// order), for coincident pairs.
        ///
        /// # Safety
        /// The machine has AVX-512F.
        #[target_feature(enable = "avx512f")]
        unsafe fn run<const VISC: bool, const DAMP: bool>(
            &self,
            id: &[u32],
            pair: &Pair<'_>,
            lo: usize,
            hi: usize,
            out: &mut Vec<Block>,
        ) {
            let c = self.clusters();
            // What keeps every load and store below in bounds: one block a cluster, partners
            // are clusters (built so), the clusters cover the id array.
            assert!(
                self.packed_pos.len() == c
                    && self.packed_vel.len() == c
                    && self.offsets.len() == c + 1
                    && self.starts.last().map(|&e| e as usize) == Some(id.len())
                    && hi <= c
                    && lo <= hi
            );
            out.clear();
            out.resize(c, Block::default());
            let pos = self.packed_pos.as_ptr() as *const f32;
            let vel = self.packed_vel.as_ptr() as *const f32;
            let dst = out.as_mut_ptr() as *mut f32;
            let zero = _mm512_setzero_ps();
            // The i side's sums (each 128-bit group's lanes alike) into [x0..x3, y0..y3, z0..z3].
            let i_xy = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 0, 0, 0, 0, 0, 0, 0, 0);
            let i_z = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 16, 20, 24, 28, 0, 0, 0, 0);
            const RECORD: __mmask16 = 0x0FFF;
            let mut coincident = false;
            for ci in lo..hi {
                let ni = self.cluster_len(ci);
                // SAFETY: block ci < c of the packed state.
                let (p, v) = unsafe { (i_rows(pos.add(16 * ci)), i_rows(vel.add(16 * ci))) };
                let mut acc = [zero; 3];
                let (s, e) = (self.offsets[ci] as usize, self.offsets[ci + 1] as usize);
                for &cj in &self.partners[s..e] {
                    let cj = cj as usize;
                    let nj = self.cluster_len(cj);
                    let m = pair_lanes(ni, nj, cj == ci);
                    let (q, w) = (pos.wrapping_add(16 * cj), vel.wrapping_add(16 * cj));
                    // SAFETY: block cj < c of the packed state.
                    let d = unsafe { j_rows(q, p) };
                    let r2 = norm2(d);
                    let mk = pair.in_range(m, r2);
                    if mk == 0 {
                        continue;
                    }
                    let dv = if VISC || DAMP {
                        // SAFETY: as the positions.
                        unsafe { j_rows(w, v) }
                    } else {
                        [zero; 3]
                    };
                    let (r, n) = pair.direction(d, r2);
                    // Coincident pairs (rare) are left to `coincident_pairs`.
                    let same = pair.coincident(mk, r2);
                    coincident |= same != 0;
                    // SAFETY: AVX-512F (this function's).
                    let [x, y, z] = unsafe { pair.force::<VISC, DAMP>(mk & !same, r, n, dv) };
                    acc = [
                        _mm512_add_ps(acc[0], x),
                        _mm512_add_ps(acc[1], y),
                        _mm512_add_ps(acc[2], z),
                    ];
                    // -f into the j-cluster: each component summed over a (the four 128-bit
                    // groups, (g0 + g2) + (g1 + g3)) into [Σx, Σy, Σz, _].
                    let xy = _mm512_add_ps(
                        _mm512_shuffle_f32x4::<0x44>(x, y),
                        _mm512_shuffle_f32x4::<0xEE>(x, y),
                    );
                    let zz = _mm512_add_ps(z, _mm512_shuffle_f32x4::<0x4E>(z, z));
                    let f = _mm512_add_ps(
                        _mm512_shuffle_f32x4::<0x08>(xy, zz),
                        _mm512_shuffle_f32x4::<0x5D>(xy, zz),
                    );
                    // SAFETY: block cj < c of `out` (64-byte aligned).
                    unsafe {
                        let at = dst.add(16 * cj);
                        _mm512_mask_store_ps(at, RECORD, _mm512_sub_ps(_mm512_load_ps(at), f));
                    }
                }
                // +f into the i-cluster: the sums over b (within each 128-bit group).
                let [x, y, z] = acc.map(|x| {
                    let x = _mm512_add_ps(x, _mm512_permute_ps::<0xB1>(x));
                    _mm512_add_ps(x, _mm512_permute_ps::<0x4E>(x))
                });
                let f = _mm512_permutex2var_ps(_mm512_permutex2var_ps(x, i_xy, y), i_z, z);
                // SAFETY: block ci < c of `out`.
                unsafe {
                    let at = dst.add(16 * ci);
                    _mm512_mask_store_ps(at, RECORD, _mm512_add_ps(_mm512_load_ps(at), f));
                }
            }
            if coincident {
                self.coincident_pairs::<VISC, DAMP>(id, pair, lo, hi, out);
            }
        }

        /// The pairs of `run`'s range lying on top of each other (within the cut-off at
        /// distance 0), which it leaves out: their force along the direction their ids
        /// give ([`super::pair_force`]), `+f` into `out[I]`, `-f` into `out[J]`.
        #[cold]
        #[inline(never)]
        fn coincident_pairs<const VISC: bool, const DAMP: bool>(
            &self,
            id: &[u32],
            pair: &Pair<'_>,
            lo: usize,
            hi: usize,
            out: &mut [Block],
        ) {
            let rule = &pair.rule;
            let tables = pair.tables();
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
                            let (p, q) =
                                (self.packed_pos[ci].record(a), self.packed_pos[cj].record(b));
                            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                            // Distance 0 (not NaN), within a positive cut-off.
                            if r2 != 0.0 || rule.cutoff2 <= 0.0 {
                                continue;
                            }
                            let (v, w) =
                                (self.packed_vel[ci].record(a), self.packed_vel[cj].record(b));
                            let dv = [w[0] - v[0], w[1] - v[1], w[2] - v[2]];
                            let f = super::super::pair_force::<f32, VISC, DAMP>(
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

    /// `[x0..x3, y0..y3, z0..z3, 0 × 4]` from a cluster's 12 floats `[x0, y0, z0, x1, ..]`.
    const PACK: [i32; 16] = [0, 3, 6, 9, 1, 4, 7, 10, 2, 5, 8, 11, 0, 0, 0, 0];

    /// The inverse of [`PACK`] (its last four lanes unused).
    const UNPACK: [i32; 16] = [0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11, 0, 0, 0, 0];

    /// The mask of a cluster of `k` particles' `3 k` floats.
    fn records(k: usize) -> __mmask16 {
        ((1u32 << (3 * k)) - 1) as u16
    }

    /// [`pack`] of clusters `lo..` into `blocks`: one masked load and one permutation a
    /// cluster.
    ///
    /// # Safety
    /// The machine has AVX-512F; every cluster's places lie inside `src`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn pack_chunk(
        starts: &[u32],
        src: &[[f32; 3]],
        lo: usize,
        blocks: &mut [Block],
    ) {
        // SAFETY: 16-lane loads from 16 ints.
        let idx = unsafe { _mm512_loadu_si512(PACK.as_ptr() as *const _) };
        let base = src.as_ptr() as *const f32;
        for (l, b) in blocks.iter_mut().enumerate() {
            let (s, n) = (starts[lo + l] as usize, len_of(starts, lo + l));
            // SAFETY: the cluster's 3 n floats, lanes beyond masked off; an aligned block.
            unsafe {
                let v = _mm512_maskz_loadu_ps(records(n), base.add(3 * s));
                _mm512_store_ps(
                    b.0.as_mut_ptr(),
                    _mm512_maskz_permutexvar_ps(0x0FFF, idx, v),
                );
            }
        }
    }

    /// The packed forces of clusters `lo..hi`, summed over `parts` in order, unpacked into
    /// `piece` (the places of those clusters).
    ///
    /// # Safety
    /// The machine has AVX-512F; `piece` holds exactly the places of clusters `lo..hi`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn unpack_chunk(
        starts: &[u32],
        parts: &[Vec<Block>],
        lo: usize,
        hi: usize,
        piece: &mut [[f32; 3]],
    ) {
        // SAFETY: 16-lane loads from 16 ints.
        let idx = unsafe { _mm512_loadu_si512(UNPACK.as_ptr() as *const _) };
        let base = starts[lo] as usize;
        let dst = piece.as_mut_ptr() as *mut f32;
        for ci in lo..hi {
            // SAFETY: block ci of each part (one a cluster, asserted by the caller); the
            // cluster's 3 n floats of `piece`, masked.
            unsafe {
                let mut f = _mm512_load_ps(parts[0][ci].0.as_ptr());
                for p in &parts[1..] {
                    f = _mm512_add_ps(f, _mm512_load_ps(p[ci].0.as_ptr()));
                }
                let (s, n) = (starts[ci] as usize, len_of(starts, ci));
                let at = dst.add(3 * (s - base));
                _mm512_mask_storeu_ps(at, records(n), _mm512_permutexvar_ps(idx, f));
            }
        }
    }

    /// [`near_clusters`] with AVX-512: a cluster pair's 16 distances in one vector.
    ///
    /// # Safety
    /// The machine has AVX-512F; `i` and every candidate index `packed`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn near_clusters_wide(
        packed: &[Block],
        starts: &[u32],
        i: usize,
        candidates: &[u32],
        r2: f32,
        partners: &mut Vec<u32>,
    ) {
        let bound = _mm512_set1_ps(r2);
        // SAFETY: the caller's: blocks i and j of `packed`.
        let p = unsafe { i_rows(packed[i].0.as_ptr()) };
        for &j in candidates {
            let j = j as usize;
            let m = pair_lanes(len_of(starts, i), len_of(starts, j), j == i);
            // SAFETY: as above.
            let d = unsafe { j_rows(packed[j].0.as_ptr(), p) };
            let near = m & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(norm2(d), bound);
            if near != 0 {
                partners.push(j as u32);
            }
        }
    }

    /// Lanes `l = 4 a + b` with `b > a`: the pairs within one cluster, each once.
    const WITHIN: __mmask16 = 0b0000_1000_1100_1110;

    /// The lanes `4 a + b` of an i-cluster of `ni` particles against a j-cluster of
    /// `nj` (`a < ni`, `b < nj`); within one cluster (`same`) only `b > a`.
    #[inline]
    fn pair_lanes(ni: usize, nj: usize, same: bool) -> __mmask16 {
        let m = ((1u32 << (4 * ni)) - 1) as u16 & (((1u32 << nj) - 1) * 0x1111) as u16;
        if same { m & WITHIN } else { m }
    }

    /// The i side of a cluster pair from a packed block: lane `4 a + b` holds particle
    /// `a`'s `[x, y, z]`.
    ///
    /// # Safety
    /// The machine has AVX-512F; `block` points at a [`Block`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn i_rows(block: *const f32) -> [__m512; 3] {
        let of = |c: i32| {
            _mm512_setr_epi32(
                c,
                c,
                c,
                c,
                c + 1,
                c + 1,
                c + 1,
                c + 1,
                c + 2,
                c + 2,
                c + 2,
                c + 2,
                c + 3,
                c + 3,
                c + 3,
                c + 3,
            )
        };
        // SAFETY: the caller's.
        let v = unsafe { _mm512_load_ps(block) };
        [
            _mm512_permutexvar_ps(of(0), v),
            _mm512_permutexvar_ps(of(4), v),
            _mm512_permutexvar_ps(of(8), v),
        ]
    }

    /// The j side of a cluster pair from a packed block, minus `own` (the i side): lane
    /// `4 a + b` holds particle `b`'s component minus `own`'s lane.
    ///
    /// # Safety
    /// The machine has AVX-512F; `block` points at a [`Block`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn j_rows(block: *const f32, own: [__m512; 3]) -> [__m512; 3] {
        // SAFETY: the caller's; each 4-float row 16-byte aligned.
        unsafe {
            [
                _mm512_sub_ps(_mm512_broadcast_f32x4(_mm_load_ps(block)), own[0]),
                _mm512_sub_ps(_mm512_broadcast_f32x4(_mm_load_ps(block.add(4))), own[1]),
                _mm512_sub_ps(_mm512_broadcast_f32x4(_mm_load_ps(block.add(8))), own[2]),
            ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::forces::{PairRule, TableRef};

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
        let radius = 1.3;
        for pattern in 0..3 {
            for n in SIZES {
                let (p, starts, g) = sorted(&points(pattern, n, n as u64 + 7), radius);
                let mut list = ClusterList::default();
                list.build(&g, &starts, &p, radius);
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
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn forces_are_the_pair_sums() {
        use super::super::simd::Pair;
        if !super::super::simd::testable("forces_are_the_pair_sums") {
            return;
        }
        let cutoff = 1.1f32;
        let len = 64u32;
        let tables: Vec<f32> = (0..len)
            .map(|k| {
                let r = k as f32 * cutoff / (len - 1) as f32;
                (1.0 - r).powi(3) * 5.0 - 0.5
            })
            .collect();
        let rule = PairRule {
            function: 0,
            viscosity: 0.3,
            damping: 0.7,
            cutoff2: cutoff * cutoff,
            table: TableRef {
                offset: 0,
                len,
                inv_dr: (len - 1) as f32 / cutoff,
                cutoff,
            },
        };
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
                        let f = super::super::pair_force::<f32, true, true>(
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
                let mut list = ClusterList::default();
                list.build(&g, &starts, &p, radius);
                // SAFETY: AVX-512F detected above.
                let pair = unsafe { Pair::new(&rule, rule.cutoff2, &tables) };
                for parts in [1, 3] {
                    let mut got = vec![[f32::NAN; 3]; n];
                    // SAFETY: AVX-512F detected above.
                    unsafe { list.forces::<true, true>(&p, &v, &id, &pair, parts, &mut got) };
                    for a in 0..n {
                        for c in 0..3 {
                            let (x, y) = (got[a][c], want[a][c]);
                            assert!(
                                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                                "{pattern}/{n}/{parts} parts: place {a} at {:?}: {:?} against {:?}",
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
