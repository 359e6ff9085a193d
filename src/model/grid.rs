//! Neighbour search: a counting sort over a hashed grid, the same algorithm on the CPU
//! and on the GPU so the CPU can check the GPU pass by pass.
//!
//! Entry points: [`GridParams`] (cell size and bucket count for a scene),
//! [`GridParams::cell_of`] and [`GridParams::bucket_of_cell`] (the key of a position),
//! and the four CPU passes the GPU kernels must agree with: [`compute_keys`],
//! [`count_buckets`], [`exclusive_prefix_sum`] and [`scatter_order`]. [`CountingSort`]
//! runs them (every CPU user of the grid sorts through it), and
//! [`for_each_candidate_range`] is the one neighbour iterator (the CPU solver's force
//! loop, the rigid bodies' contacts and the energy measure walk it;
//! [`for_each_neighbour`] adds the distance test).
//!
//! Space is cut into cubic cells of side `cell_size >=` the largest interaction
//! distance, so every neighbour of a particle lies in its cell or one of the 26 around
//! it. A cell `(cx, cy, cz)` hashes into one of `bucket_count` (a power of two) buckets,
//! sized to the container (or the initial cloud) within a budget of about two buckets
//! per particle, so memory follows the particle count, not the space. Two cells may
//! share a bucket; each distinct bucket of the 27 is visited once ([`NeighbourRanges`]),
//! so a collision costs time, never a double count.

use bytemuck::{Pod, Zeroable};

/// Largest cell coordinate magnitude; positions beyond are clamped into the last cell.
pub const MAX_CELL_COORD: f32 = 1_048_576.0;
/// Relative margin of the cell size over the largest cut-off.
pub const CELL_MARGIN: f64 = 1e-4;
/// Smallest bucket count (4 × 4 × 4).
pub const MIN_BUCKETS: u32 = 64;

/// Grid parameters, mirrored in WGSL as `GridParams` (32 bytes, no implicit padding).
///
/// The hash is periodic: cell `(cx, cy, cz)` goes to bucket
/// `(cx & mask_x) | (cy & mask_y) << shift_y | (cz & mask_z) << shift_z`, a grid of
/// `(mask_x + 1) × (mask_y + 1) × (mask_z + 1)` buckets (powers of two) tiled over space.
/// Chosen to cover the container (or the initial cloud), it gives every cell there a
/// bucket of its own, and x-neighbouring cells neighbouring buckets: a 27-cell
/// neighbourhood is 9 contiguous runs of sorted particles, and spatial neighbours sit
/// together in memory. Beyond the period, cells share buckets (handled, see
/// [`NeighbourRanges`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct GridParams {
    /// Cell side (length), as `f32` bits: see [`GridParams::cell_size`].
    pub cell_size_bits: u32,
    /// `1 / cell_size` (1/length), as `f32` bits.
    pub inv_cell_bits: u32,
    /// Number of buckets, a power of two: `(mask_x + 1)(mask_y + 1)(mask_z + 1)`.
    pub bucket_count: u32,
    pub mask_x: u32,
    pub mask_y: u32,
    pub mask_z: u32,
    /// log2(mask_x + 1).
    pub shift_y: u32,
    /// log2((mask_x + 1)(mask_y + 1)).
    pub shift_z: u32,
}

impl GridParams {
    /// A grid for `n` particles whose largest interaction distance is `max_cutoff`
    /// (length), covering the box `[lo, hi]` (length) without collisions where the
    /// bucket budget allows: cells of side `max_cutoff (1 + CELL_MARGIN)`, each axis
    /// the next power of two of the cells it spans (at least 4), halving the longest
    /// axis while the total exceeds `max(MIN_BUCKETS, 2 · next_pow2(n))`.
    pub fn new(max_cutoff: f64, n: usize, lo: [f64; 3], hi: [f64; 3]) -> Self {
        // A hair wider than the cut-off, so that rounding in the cell computation can
        // never push a neighbour within the cut-off two cells away.
        let cell = if max_cutoff > 0.0 && max_cutoff.is_finite() {
            max_cutoff * (1.0 + CELL_MARGIN)
        } else {
            1.0
        };
        let mut log = [0u32; 3];
        for k in 0..3 {
            let span = ((hi[k] - lo[k]) / cell).ceil();
            let cells = if span.is_finite() && span > 0.0 {
                span.min(1.0e9) as u64 + 3
            } else {
                4
            };
            log[k] = cells.next_power_of_two().max(4).trailing_zeros().min(20);
        }
        Self::with_axes(cell as f32, (1.0 / cell) as f32, fit_budget(log, n))
    }

    /// The same cells with at most `max(MIN_BUCKETS, 2 · next_pow2(n))` buckets (each
    /// axis keeps at least 4, so the 27 neighbours of a cell stay distinct buckets): the
    /// periodic hash stays exact, far cells merely share buckets. For sorting a subset
    /// of `n` particles (the rigid bodies' contact grid) in the world's cells.
    pub fn with_budget_for(&self, n: usize) -> Self {
        let log = [
            self.shift_y,
            self.shift_z - self.shift_y,
            self.bucket_count.trailing_zeros() - self.shift_z,
        ];
        Self::with_axes(self.cell_size(), self.inv_cell(), fit_budget(log, n))
    }

    fn with_axes(cell: f32, inv_cell: f32, log: [u32; 3]) -> Self {
        GridParams {
            cell_size_bits: cell.to_bits(),
            inv_cell_bits: inv_cell.to_bits(),
            bucket_count: 1 << (log[0] + log[1] + log[2]),
            mask_x: (1 << log[0]) - 1,
            mask_y: (1 << log[1]) - 1,
            mask_z: (1 << log[2]) - 1,
            shift_y: log[0],
            shift_z: log[0] + log[1],
        }
    }

    /// Cell side (length).
    #[inline(always)]
    pub fn cell_size(&self) -> f32 {
        f32::from_bits(self.cell_size_bits)
    }

    /// `1 / cell_size` (1/length).
    #[inline(always)]
    pub fn inv_cell(&self) -> f32 {
        f32::from_bits(self.inv_cell_bits)
    }

    /// The cell holding position `p`: `floor(p / cell_size)` per axis, clamped to
    /// `±MAX_CELL_COORD` (NaN lands in cell 0).
    #[inline(always)]
    pub fn cell_of(&self, p: [f32; 3]) -> [i32; 3] {
        let inv = self.inv_cell();
        let c = |x: f32| -> i32 {
            let v = (x * inv).floor();
            if v.is_nan() {
                0
            } else {
                v.clamp(-MAX_CELL_COORD, MAX_CELL_COORD) as i32
            }
        };
        [c(p[0]), c(p[1]), c(p[2])]
    }

    /// The bucket of a cell (the periodic hash above).
    #[inline(always)]
    pub fn bucket_of_cell(&self, c: [i32; 3]) -> u32 {
        (c[0] as u32 & self.mask_x)
            | ((c[1] as u32 & self.mask_y) << self.shift_y)
            | ((c[2] as u32 & self.mask_z) << self.shift_z)
    }

    /// The bucket of a position.
    #[inline(always)]
    pub fn key_of(&self, p: [f32; 3]) -> u32 {
        self.bucket_of_cell(self.cell_of(p))
    }
}

/// Halves the longest axis (log2 of its bucket count) while the total exceeds the
/// budget `max(MIN_BUCKETS, 2 · next_pow2(n))` (capped at 2^26), keeping every axis at
/// least 4 buckets.
fn fit_budget(mut log: [u32; 3], n: usize) -> [u32; 3] {
    let budget = ((n.max(1) as u64).next_power_of_two() * 2).clamp(MIN_BUCKETS as u64, 1 << 26);
    while (1u64 << (log[0] + log[1] + log[2])) > budget {
        let k = (0..3).max_by_key(|&k| log[k]).unwrap_or(0);
        if log[k] <= 2 {
            break;
        }
        log[k] -= 1;
    }
    log
}

/// Pass 1: the bucket of each particle. The CPU twin of `shaders/hash.wgsl`.
pub fn compute_keys(grid: &GridParams, positions: &[[f32; 3]], keys: &mut Vec<u32>) {
    compute_keys_with(grid, positions.len(), |i| positions[i], keys);
}

/// Pass 1 over `n` particles whose `f32` position `position(i)` gives (any storage or
/// precision): `keys[i]` is the bucket of particle `i`.
pub fn compute_keys_with(
    grid: &GridParams,
    n: usize,
    position: impl Fn(usize) -> [f32; 3] + Sync,
    keys: &mut Vec<u32>,
) {
    use rayon::prelude::*;
    keys.resize(n, 0);
    keys.par_iter_mut()
        .enumerate()
        .with_min_len(4096)
        .for_each(|(i, k)| *k = grid.key_of(position(i)));
}

/// Pass 2: particles per bucket. `counts` gets `bucket_count` entries.
pub fn count_buckets(grid: &GridParams, keys: &[u32], counts: &mut Vec<u32>) {
    counts.clear();
    counts.resize(grid.bucket_count as usize, 0);
    for &k in keys {
        counts[k as usize] += 1;
    }
}

/// Pass 3: exclusive prefix sum, in place over `values`, returning the total. After it,
/// `values[b]` is the first sorted index of bucket `b`.
pub fn exclusive_prefix_sum(values: &mut [u32]) -> u32 {
    let mut sum = 0u32;
    for v in values.iter_mut() {
        let c = *v;
        *v = sum;
        sum = sum.wrapping_add(c);
    }
    sum
}

/// Pass 4: the sorted order. `order[s]` is the unsorted index of the particle at sorted
/// place `s`; within a bucket particles keep their previous relative order (the GPU's
/// atomic scatter gives the same set per bucket in some order). `starts` is the prefix
/// sum of pass 3 (`bucket_count` entries); `cursor` is scratch.
pub fn scatter_order(keys: &[u32], starts: &[u32], cursor: &mut Vec<u32>, order: &mut Vec<u32>) {
    cursor.clear();
    cursor.extend_from_slice(starts);
    order.resize(keys.len(), 0);
    for (i, &k) in keys.iter().enumerate() {
        let slot = &mut cursor[k as usize];
        order[*slot as usize] = i as u32;
        *slot += 1;
    }
}

/// The 27 cell offsets, z slowest, x fastest.
pub const NEIGHBOUR_OFFSETS: [[i32; 3]; 27] = {
    let mut o = [[0i32; 3]; 27];
    let mut k = 0;
    let mut z = -1;
    while z <= 1 {
        let mut y = -1;
        while y <= 1 {
            let mut x = -1;
            while x <= 1 {
                o[k] = [x, y, z];
                k += 1;
                x += 1;
            }
            y += 1;
        }
        z += 1;
    }
    o
};

/// The particle ranges of the distinct buckets of a cell's 27-cell neighbourhood.
///
/// Every particle within one cell size of a point in `cell` lies in one of the 27
/// cells, hence in one of their buckets. A bucket shared by two of the 27 cells (a hash
/// collision) is listed once, so each particle is visited exactly once; particles of
/// far-away cells that share a bucket fail the caller's distance test. Empty buckets are
/// dropped.
#[derive(Debug, Clone, Copy)]
pub struct NeighbourRanges {
    /// The cell these ranges belong to.
    pub cell: [i32; 3],
    /// How many of `ranges` are in use.
    pub len: usize,
    /// `(start, end)` sorted indices.
    pub ranges: [(u32, u32); 27],
}

impl NeighbourRanges {
    /// The ranges of `cell`'s neighbourhood; `starts` has `bucket_count + 1` entries.
    /// Distinct buckets are sorted and runs of consecutive buckets merged into one
    /// range (x-neighbours are consecutive buckets).
    #[inline]
    pub fn of(grid: &GridParams, starts: &[u32], cell: [i32; 3]) -> Self {
        let mut buckets = [0u32; 27];
        for (b, off) in buckets.iter_mut().zip(NEIGHBOUR_OFFSETS.iter()) {
            let nc = [
                cell[0].wrapping_add(off[0]),
                cell[1].wrapping_add(off[1]),
                cell[2].wrapping_add(off[2]),
            ];
            *b = grid.bucket_of_cell(nc);
        }
        buckets.sort_unstable();
        let mut out = NeighbourRanges {
            cell,
            len: 0,
            ranges: [(0, 0); 27],
        };
        let mut k = 0;
        while k < 27 {
            let first = buckets[k];
            let mut last = first;
            k += 1;
            while k < 27 && (buckets[k] == last || buckets[k] == last + 1) {
                last = buckets[k];
                k += 1;
            }
            let (s, e) = (starts[first as usize], starts[last as usize + 1]);
            if s < e {
                out.ranges[out.len] = (s, e);
                out.len += 1;
            }
        }
        out
    }

    /// The ranges in use.
    #[inline(always)]
    pub fn iter(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.ranges[..self.len]
            .iter()
            .map(|&(s, e)| (s as usize, e as usize))
    }
}

/// The counting sort every user of the grid runs (the CPU solver, the rigid bodies'
/// contact grid, the energy measure): passes 1–4 over `n` particles, keeping its
/// scratch between calls. After [`CountingSort::sort`], [`CountingSort::order`] maps
/// sorted places to the particles' previous indices and [`CountingSort::starts`] gives
/// each bucket's sorted range (`bucket_count + 1` entries, the last `n`).
#[derive(Debug, Clone, Default)]
pub struct CountingSort {
    keys: Vec<u32>,
    starts: Vec<u32>,
    cursor: Vec<u32>,
    order: Vec<u32>,
}

impl CountingSort {
    /// Sorts `n` particles by the bucket of `position(i)`.
    pub fn sort(
        &mut self,
        grid: &GridParams,
        n: usize,
        position: impl Fn(usize) -> [f32; 3] + Sync,
    ) {
        compute_keys_with(grid, n, position, &mut self.keys);
        count_buckets(grid, &self.keys, &mut self.starts);
        exclusive_prefix_sum(&mut self.starts);
        scatter_order(&self.keys, &self.starts, &mut self.cursor, &mut self.order);
        self.starts.push(n as u32);
    }

    /// `order[s]`: the previous index of the particle now at sorted place `s`.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Bucket starts: bucket `b` holds sorted places `starts[b]..starts[b + 1]`.
    pub fn starts(&self) -> &[u32] {
        &self.starts
    }

    /// Bytes held by its four arrays (capacities).
    pub fn heap_bytes(&self) -> usize {
        (self.keys.capacity()
            + self.starts.capacity()
            + self.cursor.capacity()
            + self.order.capacity())
            * 4
    }

    /// `values` in sorted order.
    pub fn permute<V: Copy>(&self, values: &[V]) -> Vec<V> {
        self.order.iter().map(|&o| values[o as usize]).collect()
    }
}

/// The one neighbour iterator: the sorted ranges that hold every candidate neighbour of
/// the particle at sorted place `i`, in cell `cell`, calling `visit(start, end)` for
/// each. With `HALF`, only places after `i` (each unordered pair once, Newton's third
/// law); without, every place, `i` itself included (callers skip `j == i`). `cache`
/// holds the last cell's [`NeighbourRanges`]: consecutive sorted particles mostly share
/// a cell, so its 27 buckets are looked up once per cell. The distance test is the
/// caller's (its inner loop is the hot one).
#[inline(always)]
pub fn for_each_candidate_range<const HALF: bool>(
    grid: &GridParams,
    starts: &[u32],
    cache: &mut NeighbourRanges,
    i: usize,
    cell: [i32; 3],
    mut visit: impl FnMut(usize, usize),
) {
    if cell != cache.cell || cache.len == usize::MAX {
        *cache = NeighbourRanges::of(grid, starts, cell);
    }
    for (s, e) in cache.iter() {
        let s = if HALF { s.max(i + 1) } else { s };
        if s < e {
            visit(s, e);
        }
    }
}

/// Every sorted particle `j != i` within `cutoff2` (length², at most the cell size
/// squared) of sorted particle `i`, each exactly once, through
/// [`for_each_candidate_range`]: calls `f(j, r2)`. `positions` and `starts` are those of
/// a [`CountingSort`] by `grid`.
pub fn for_each_neighbour(
    grid: &GridParams,
    starts: &[u32],
    positions: &[[f32; 3]],
    i: usize,
    cutoff2: f32,
    mut f: impl FnMut(usize, f32),
) {
    let p = positions[i];
    let mut cache = NeighbourRanges::empty();
    for_each_candidate_range::<false>(grid, starts, &mut cache, i, grid.cell_of(p), |s, e| {
        for (j, q) in positions.iter().enumerate().take(e).skip(s) {
            if j == i {
                continue;
            }
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if r2 < cutoff2 {
                f(j, r2);
            }
        }
    });
}

impl NeighbourRanges {
    /// A cache entry that matches no cell.
    pub fn empty() -> Self {
        NeighbourRanges {
            cell: [i32::MIN; 3],
            len: usize::MAX,
            ranges: [(0, 0); 27],
        }
    }
}
