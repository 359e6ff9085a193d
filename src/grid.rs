//! Neighbour search: a counting sort over a hashed grid, the same algorithm on the CPU
//! and on the GPU so the CPU can check the GPU pass by pass.
//!
//! Entry points: [`GridParams`] (cell size and bucket count for a scene),
//! [`GridParams::cell_of`] and [`GridParams::bucket_of_cell`] (the key of a position),
//! and the four CPU passes the GPU kernels must agree with: [`compute_keys`],
//! [`count_buckets`], [`exclusive_prefix_sum`] and [`scatter_order`]. [`CellGrid`] bundles
//! them and [`CellGrid::for_each_neighbour`] visits a particle's neighbours.
//!
//! Space is cut into cubic cells of side `cell_size >=` the largest interaction
//! distance, so every neighbour of a particle lies in its cell or one of the 26 around
//! it. A cell `(cx, cy, cz)` hashes into one of `bucket_count` (a power of two) buckets,
//! so only occupied space costs memory (the thesis's hashed voxels, after Steele et al.).
//! Two cells may share a bucket; a neighbour is accepted only from the cell it really
//! lies in, so a collision costs time, never a double count.

use bytemuck::{Pod, Zeroable};

/// Largest cell coordinate magnitude; positions beyond are clamped into the last cell.
pub const MAX_CELL_COORD: f32 = 1_048_576.0;
/// Relative margin of the cell size over the largest cut-off.
pub const CELL_MARGIN: f64 = 1e-4;
/// Smallest bucket count.
pub const MIN_BUCKETS: u32 = 64;

/// Grid parameters, mirrored in WGSL as `GridParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GridParams {
    /// Cell side (length).
    pub cell_size: f32,
    /// `1 / cell_size` (1/length).
    pub inv_cell: f32,
    /// Number of hash buckets, a power of two.
    pub bucket_count: u32,
    /// `bucket_count - 1`.
    pub bucket_mask: u32,
}

impl GridParams {
    /// A grid for `n` particles whose largest interaction distance is `max_cutoff`
    /// (length): cells of side `max_cutoff (1 + CELL_MARGIN)` and the next power of two `>= n` buckets
    /// (at least [`MIN_BUCKETS`]), about one occupied cell per bucket.
    pub fn new(max_cutoff: f64, n: usize) -> Self {
        // A hair wider than the cut-off, so that rounding in the cell computation can
        // never push a neighbour within the cut-off two cells away.
        let cell = if max_cutoff > 0.0 && max_cutoff.is_finite() {
            max_cutoff * (1.0 + CELL_MARGIN)
        } else {
            1.0
        };
        let buckets = (n.max(1) as u32).next_power_of_two().max(MIN_BUCKETS);
        GridParams {
            cell_size: cell as f32,
            inv_cell: (1.0 / cell) as f32,
            bucket_count: buckets,
            bucket_mask: buckets - 1,
        }
    }

    /// The cell holding position `p`: `floor(p / cell_size)` per axis, clamped to
    /// `±MAX_CELL_COORD` (NaN lands in cell 0).
    #[inline(always)]
    pub fn cell_of(&self, p: [f32; 3]) -> [i32; 3] {
        let c = |x: f32| -> i32 {
            let v = (x * self.inv_cell).floor();
            if v.is_nan() {
                0
            } else {
                v.clamp(-MAX_CELL_COORD, MAX_CELL_COORD) as i32
            }
        };
        [c(p[0]), c(p[1]), c(p[2])]
    }

    /// The bucket of a cell (Teschner et al. 2003 spatial hash, wrapping `u32`).
    #[inline(always)]
    pub fn bucket_of_cell(&self, c: [i32; 3]) -> u32 {
        ((c[0] as u32).wrapping_mul(73_856_093)
            ^ (c[1] as u32).wrapping_mul(19_349_663)
            ^ (c[2] as u32).wrapping_mul(83_492_791))
            & self.bucket_mask
    }

    /// The bucket of a position.
    #[inline(always)]
    pub fn key_of(&self, p: [f32; 3]) -> u32 {
        self.bucket_of_cell(self.cell_of(p))
    }
}

/// Pass 1: the bucket of each particle.
pub fn compute_keys(grid: &GridParams, positions: &[[f32; 3]], keys: &mut Vec<u32>) {
    use rayon::prelude::*;
    keys.resize(positions.len(), 0);
    keys.par_iter_mut()
        .zip(positions.par_iter())
        .with_min_len(4096)
        .for_each(|(k, p)| *k = grid.key_of(*p));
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

/// A built grid over particles already in sorted order: `starts[b]..starts[b+1]` are the
/// sorted indices of bucket `b`.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    /// `bucket_count + 1` entries; the last is the particle count.
    pub starts: Vec<u32>,
}

impl CellGrid {
    /// Visits every sorted particle `j != i` within `cutoff2` (length²) of sorted
    /// particle `i`, each exactly once, calling `f(j, r2)`. `positions` are the sorted
    /// positions. The reference the solvers' inner loops follow (distance test first,
    /// then the cell test that guards against hash collisions).
    pub fn for_each_neighbour(
        &self,
        grid: &GridParams,
        positions: &[[f32; 3]],
        i: usize,
        cutoff2: f32,
        mut f: impl FnMut(usize, f32),
    ) {
        let p = positions[i];
        let c = grid.cell_of(p);
        for off in NEIGHBOUR_OFFSETS.iter() {
            let nc = [
                c[0].wrapping_add(off[0]),
                c[1].wrapping_add(off[1]),
                c[2].wrapping_add(off[2]),
            ];
            let b = grid.bucket_of_cell(nc) as usize;
            let (s, e) = (self.starts[b] as usize, self.starts[b + 1] as usize);
            for (j, q) in positions.iter().enumerate().take(e).skip(s) {
                if j == i {
                    continue;
                }
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                // Accept j only from the cell it lies in: a bucket shared by two of the
                // 27 cells is visited twice, its particles counted once.
                if r2 < cutoff2 && grid.cell_of(*q) == nc {
                    f(j, r2);
                }
            }
        }
    }
}
