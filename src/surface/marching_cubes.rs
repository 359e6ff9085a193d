//! Marching cubes over a sparse grid: only the tiles near particles are evaluated, and of
//! those only the blocks the surface crosses are marched.
//!
//! Entry points: [`Grid::new`] (cell, block, superblock and tile sizes),
//! [`Grid::estimate_bytes`] (memory a surface would take, checked before anything is
//! allocated), [`candidate_tiles`] (the tiles to evaluate), [`extract`] (the
//! mesh of `{h = 0}` for `h(x) = min(f(x) - Threshold, d(x) / Radius)`, `f` the weighted
//! soft-object field and `d` the signed distance inside the container, if any),
//! [`extract_in`] (the same in a [`Mode`]: the narrow band or the reference).
//!
//! # Structure
//! Space is cut into cubic cells of edge `CellSize`, grouped `B³` into blocks (about half
//! the radius), blocks `Bs³` into superblocks (edge at least the field's radius) and
//! superblocks `K³` into tiles of about 16 cells a side. Particles are binned by
//! superblock, so every particle that reaches a tile lies in its superblocks or their
//! neighbours. Tiles around occupied superblocks are processed in parallel (rayon), each
//! with one thread's recycled arrays.
//!
//! # The narrow band ([`Mode::Band`], what [`extract`] does)
//! The field is first summed at the blocks' corners only (a coarse lattice, a 27th of
//! the nodes; each corner once, by the tile that holds it, before the tiles are
//! marched: `Corners`); a block all of whose 8 corners lie well inside (`DEEP_MARGIN`)
//! is *deep*, and a tile all of whose blocks and their neighbours are deep is skipped
//! before its particles are gathered.
//! A node whose 3 × 3 × 3 neighbourhood lies in deep blocks gets a fixed inside value;
//! every other node gets its exact value, every particle that reaches it adding its
//! field in ascending particle index (a scatter in rows of 8 `f32` lanes, run inside the
//! SIMD layer's target features, [`crate::simd::dispatch`]). Both depend on the node's
//! global position only, so two tiles sharing a node agree on its value to the bit and
//! the mesh stays closed; where the deep blocks are inside at every node it is the
//! exact field's mesh (but for the `f32` sums and two root steps, see `place_vertex`).
//! Then each block whose nodes do not all have one sign is marched, its vertices placed
//! on the `f64` field over the particles within the radius of their edge only (found
//! among the block's, which come from the tile's particles binned by block,
//! `BlockBins`, a counting sort per tile).
//! [`Mode::Reference`] (tests and benches: `surface::surface_points_reference`) computes
//! every node exactly in `f64` with four root steps: the node sums and the vertex
//! placement of the earlier mesher that gathered every block's nodes separately, to the
//! bit; its meshes are those.
//!
//! # Cases and vertices
//! Each cell is marched as a cube (no tetrahedra): its 8 corner signs pick one of 256
//! cases, whose polygons come from a table *built* at start-up (`loop_table`) from one
//! face rule: on every face each inside corner is cut off on its own, so a face with two
//! inside corners diagonally opposite (the ambiguous case) is split the same way from
//! both cubes that share it. The loops of crossings are therefore matched across every
//! shared face and the mesh is closed and manifold by construction; each loop is fanned
//! into triangles from the vertex that gives the best smallest angle (`fan`).
//! Vertices sit on the cells' axis edges only and are shared by key (edge's lower node,
//! axis), so a vertex on a block or tile face is one vertex. Each vertex is placed
//! on the exact level set along its edge by a few regula falsi (Illinois) steps
//! bracketed by the edge's two node values (`place_vertex`), then kept 1e-3 of the
//! edge from its ends; its normal is the field's gradient there (the wall's normal where
//! the wall clips). Node values are summed over particles in index order wherever
//! computed, so two tiles sharing a node agree on its sign to the bit, and a vertex on a
//! tile's face is placed the same from both.

use rayon::prelude::*;

use super::field::{Bins, bin_of, kernel, kernel_du};

/// A triangle mesh: positions (length), unit vertex normals (outward), triangles with
/// counter-clockwise winding seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<[f64; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// The grid's sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Cell edge (length).
    pub cell: f64,
    /// Cells per block edge (the unit whose particles a vertex is placed with).
    pub block_cells: i64,
    /// Blocks per superblock edge (the unit particles are binned by).
    pub superblock_blocks: i64,
    /// Superblocks per tile edge (the unit of work: one dense array of node values).
    pub tile_superblocks: i64,
}

/// Bytes the mesh and the work of one surface cell take, about: two to four triangles of
/// 12 bytes, a vertex and a half of 48 bytes (position, normal, key), merging copies.
const BYTES_PER_SURFACE_CELL: f64 = 200.0;

/// Cells a tile's edge is made of, about (a whole number of superblocks, at least one):
/// large enough that a particle's kernel is scattered in long rows, small enough that a
/// tile's node values stay in the cache.
const TILE_CELLS: f64 = 16.0;

/// Bytes a tile's work arrays take per node: its value (8) and the vertex ids of its
/// three edges (12).
const BYTES_PER_TILE_NODE: f64 = 20.0;

impl Grid {
    /// Blocks of about half the field's radius, superblocks of at least the radius, tiles
    /// of about 16 cells (`TILE_CELLS`).
    pub fn new(cell: f64, radius: f64) -> Grid {
        let b = ((0.5 * radius / cell).round()).clamp(1.0, 1e12) as i64;
        let block = b as f64 * cell;
        // Edge >= radius: a particle two superblocks away is at least `radius` away.
        let mut bs = ((radius / block).ceil()).clamp(1.0, 1e12) as i64;
        if (b * bs) as f64 * cell < radius {
            bs += 1;
        }
        let k = (TILE_CELLS / (b * bs) as f64).round().max(1.0) as i64;
        Grid {
            cell,
            block_cells: b,
            superblock_blocks: bs,
            tile_superblocks: k,
        }
    }

    /// Superblock edge (length): >= the radius.
    pub fn superblock_edge(&self) -> f64 {
        (self.block_cells * self.superblock_blocks) as f64 * self.cell
    }

    /// Cells per tile edge.
    pub fn tile_cells(&self) -> i64 {
        self.block_cells * self.superblock_blocks * self.tile_superblocks
    }

    /// Bytes one thread's tile arrays take.
    pub fn tile_bytes(&self) -> f64 {
        (self.tile_cells() as f64 + 1.0).powi(3) * BYTES_PER_TILE_NODE
    }

    /// Bytes a surface over `tiles` candidate tiles takes at most, about: each tile
    /// crossed by the surface holds about twice its face's worth of surface cells, and
    /// each thread holds one tile's arrays.
    pub fn estimate_bytes(&self, tiles: usize) -> f64 {
        let n = self.tile_cells() as f64;
        tiles as f64 * 2.0 * n * n * BYTES_PER_SURFACE_CELL
            + self.tile_bytes() * rayon::current_num_threads() as f64
    }
}

/// What [`extract`] needs besides the grid.
#[derive(Debug, Clone, Copy)]
pub struct FieldInput<'a> {
    /// Particle positions (length).
    pub points: &'a [[f64; 3]],
    /// Each particle's weight `a_i` (the volume control), same length.
    pub weights: &'a [f64],
    /// Field radius (length).
    pub radius: f64,
    /// Level of the surface.
    pub threshold: f64,
    /// The container `(min, max)` (length) that clips the surface, if any.
    pub walls: Option<([f64; 3], [f64; 3])>,
}

/// Candidate tiles: the tiles of occupied superblocks and their 26 neighbours, sorted
/// (z, y, x). A tile's edge is at least a superblock's, so at least the radius: every
/// node a particle reaches lies in its own tile or a neighbour.
pub fn candidate_tiles(grid: &Grid, bins: &Bins) -> Vec<[i64; 3]> {
    let k = grid.tile_superblocks;
    let mut occupied: Vec<[i64; 3]> = (bins.occupied.iter())
        .map(|c| [c[0].div_euclid(k), c[1].div_euclid(k), c[2].div_euclid(k)])
        .collect();
    occupied.par_sort_unstable_by_key(|c| (c[2], c[1], c[0]));
    occupied.dedup();
    let mut out: Vec<[i64; 3]> = Vec::with_capacity(occupied.len() * 4);
    for c in &occupied {
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    out.push([c[0] + dx, c[1] + dy, c[2] + dz]);
                }
            }
        }
    }
    out.par_sort_unstable_by_key(|c| (c[2], c[1], c[0]));
    out.dedup();
    out
}

/// One tile's share of the mesh, with keyed vertices.
#[derive(Default)]
struct Piece {
    keys: Vec<u128>,
    positions: Vec<[f64; 3]>,
    normals: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
}

/// An edge of the grid: its lower node and its direction bits (x = 1, y = 2, z = 4).
#[inline]
fn edge_key(n: [i64; 3], dir: u8) -> u128 {
    let b = |v: i64| (v + (1i64 << 31)) as u32 as u128;
    (b(n[0]) << 67) | (b(n[1]) << 35) | (b(n[2]) << 3) | dir as u128
}

/// Keeps interpolated vertices this far (× the edge) from the edge's ends, so that no
/// triangle collapses onto a node.
const EDGE_MARGIN: f64 = 1e-3;

/// Regula falsi steps placing a vertex on its edge ([`Mode::Reference`]).
const ROOT_STEPS: usize = 4;

/// The same in [`Mode::Band`]: two Illinois steps from the nodes' bracket (the surface's
/// distance to the reference's, well within the quality bar, is checked in
/// `tests/integration/surface.rs`).
const BAND_ROOT_STEPS: usize = 2;

/// Relative slack (on the squared radius) of the particle lists a vertex is placed with:
/// a list may hold particles slightly beyond the radius (they add nothing), never miss
/// one within it.
const REACH_SLACK: f64 = 1e-6;

#[inline]
fn dist2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Squared distance (length²) from `p` to the box `lo`–`hi`.
#[inline]
fn near_box(p: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let d = (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// The context of one tile: its particles (ascending index) and the field settings.
struct Local<'a> {
    input: &'a FieldInput<'a>,
    pts: &'a [[f64; 3]],
    wts: &'a [f64],
    inv_r2: f64,
    wall_scale: f64,
    /// Regula falsi steps of [`place_vertex`].
    root_steps: usize,
}

impl Local<'_> {
    /// Signed distance inside the container (length) and the inward unit normal of the
    /// nearest wall; +inf without walls.
    #[inline]
    fn wall(&self, x: &[f64; 3]) -> (f64, [f64; 3]) {
        let mut best = (f64::INFINITY, [0.0; 3]);
        if let Some((lo, hi)) = self.input.walls {
            for k in 0..3 {
                let a = x[k] - lo[k];
                if a < best.0 {
                    let mut n = [0.0; 3];
                    n[k] = 1.0;
                    best = (a, n);
                }
                let b = hi[k] - x[k];
                if b < best.0 {
                    let mut n = [0.0; 3];
                    n[k] = -1.0;
                    best = (b, n);
                }
            }
        }
        best
    }

    /// `h` at `x` (the gradient left zero), over the particles `cand`.
    fn value(&self, x: &[f64; 3], cand: &[u32]) -> (f64, [f64; 3]) {
        let mut f = 0.0;
        for &i in cand {
            let u = dist2(x, &self.pts[i as usize]) * self.inv_r2;
            if u < 1.0 {
                f += self.wts[i as usize] * kernel(u);
            }
        }
        let w = self.wall(x).0 * self.wall_scale;
        ((f - self.input.threshold).min(w), [0.0; 3])
    }

    /// `h` and its gradient at `x`, over the particles `cand` (indices into `pts`).
    fn value_grad(&self, x: &[f64; 3], cand: &[u32]) -> (f64, [f64; 3]) {
        let mut f = 0.0;
        let mut g = [0.0; 3];
        let scale = 2.0 * self.inv_r2;
        for &i in cand {
            let p = &self.pts[i as usize];
            let u = dist2(x, p) * self.inv_r2;
            if u < 1.0 {
                let a = self.wts[i as usize];
                f += a * kernel(u);
                let d = a * kernel_du(u) * scale;
                g[0] += d * (x[0] - p[0]);
                g[1] += d * (x[1] - p[1]);
                g[2] += d * (x[2] - p[2]);
            }
        }
        let field = f - self.input.threshold;
        let (d, n) = self.wall(x);
        let w = d * self.wall_scale;
        if w < field {
            (
                w,
                [
                    n[0] * self.wall_scale,
                    n[1] * self.wall_scale,
                    n[2] * self.wall_scale,
                ],
            )
        } else {
            (field, g)
        }
    }
}

/// One thread's work arrays, recycled from tile to tile.
#[derive(Default)]
struct Scratch {
    idx: Vec<u32>,
    pts: Vec<[f64; 3]>,
    wts: Vec<f64>,
    /// The tile's node values, `(T+1)³`, x fastest.
    values: Vec<f64>,
    /// The same summed in `f32` (the band's scatter).
    values32: Vec<f32>,
    /// Vertex id of each (node, axis) of the tile (`u32::MAX`: none yet).
    edge_vertex: Vec<u32>,
    /// The `edge_vertex` slots set in this tile, to clear them after.
    touched: Vec<u32>,
    /// Squared offsets of a particle to the nodes along each axis.
    d2: [Vec<f64>; 3],
    /// The same in `f32`.
    d2_32: [Vec<f32>; 3],
    /// Particles (local) within the radius of the block being marched.
    block_cand: Vec<u32>,
    /// Particles (local) within the radius of the edge being placed.
    edge_cand: Vec<u32>,
    /// The tile's particles (local indices) binned by block ([`BlockBins`]).
    block_bins: BlockBins,
    /// The field at the coarse corners (block corners) around the tile.
    coarse: Vec<f64>,
    /// Bit x of entry `z * nob + y`: owner block (x, y, z) around the tile is in the
    /// band, not deep inside ([`band`]).
    open: Vec<u64>,
    /// Whether each node of the tile is needed (its value computed).
    needed: Vec<bool>,
    /// Each node row's `(first, last)` needed node along x (`first > last`: none).
    rows: Vec<(usize, usize)>,
}

/// One tile's particles binned by block (a counting sort, ascending within a block), so
/// that a block's particles are gathered from the blocks around it rather than found
/// among all the tile's.
#[derive(Default)]
struct BlockBins {
    /// Cells per block edge.
    block: usize,
    /// Blocks a particle that reaches a block may lie away from it, along an axis:
    /// `ceil(Radius / block edge)`.
    reach: usize,
    /// Bins per edge: the tile's blocks and `reach` more on each side.
    n: usize,
    /// Per bin (x fastest), where its particles start in `items`; one more at the end.
    start: Vec<u32>,
    /// Local particle indices, bin by bin.
    items: Vec<u32>,
    /// Each particle's bin.
    bin: Vec<u32>,
}

impl BlockBins {
    /// Bins `pts` (the tile's particles, within the radius `r` (length) of the tile
    /// whose lowest node is `n0`). Bin `j` along an axis holds the particles of global
    /// block `n0 / B - reach + j`, the outermost ones also those beyond (rounding).
    fn fill(&mut self, grid: &Grid, n0: [i64; 3], r: f64, pts: &[[f64; 3]]) {
        let b = grid.block_cells;
        let bc = b as f64 * grid.cell;
        let nbt = (grid.tile_cells() / b) as usize;
        self.block = b as usize;
        self.reach = (r / bc).ceil() as usize;
        self.n = nbt + 2 * self.reach;
        let n = self.n;
        let first = n0.map(|v| v / b - self.reach as i64);
        self.start.clear();
        self.start.resize(n * n * n + 1, 0);
        self.bin.clear();
        for p in pts {
            let j =
                |k: usize| ((p[k] / bc).floor() as i64 - first[k]).clamp(0, n as i64 - 1) as usize;
            let at = (j(2) * n + j(1)) * n + j(0);
            self.bin.push(at as u32);
            self.start[at + 1] += 1;
        }
        for i in 0..n * n * n {
            self.start[i + 1] += self.start[i];
        }
        self.items.clear();
        self.items.resize(pts.len(), 0);
        // Placed in ascending index from each bin's start (then `start` is restored).
        for (i, &at) in self.bin.iter().enumerate() {
            let slot = &mut self.start[at as usize];
            self.items[*slot as usize] = i as u32;
            *slot += 1;
        }
        for i in (1..=n * n * n).rev() {
            self.start[i] = self.start[i - 1];
        }
        self.start[0] = 0;
    }
}

/// Lanes of a row of node values summed at once: rows of a particle's reach are cut in
/// runs of this many nodes (the extra ones, beyond the reach, add +0).
const ROW_LANES: usize = 8;

/// The float type node values are summed in: `f64` ([`Mode::Reference`]) or `f32` (the
/// band, twice the lanes).
trait Real:
    Copy
    + Default
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
{
    fn of(x: f64) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> f64 {
        x
    }
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> f32 {
        x as f32
    }
}

/// One tile's scatter of every particle's field onto its nodes, summed in `F`.
struct Scatter<'a, F: Real> {
    pts: &'a [[f64; 3]],
    wts: &'a [f64],
    values: &'a mut [F],
    d2: &'a mut [Vec<F>; 3],
    /// Each node row's needed range along x ([`Scratch::rows`]).
    rows: &'a [(usize, usize)],
    /// The box (tile-local node indices, inclusive) holding every needed node.
    span: [(usize, usize); 3],
    n0: [i64; 3],
    nt: i64,
    r: f64,
    c: f64,
}

impl<F: Real> crate::simd::Kernel for Scatter<'_, F> {
    type Output = ();
    #[inline(always)]
    fn run<S: crate::simd::Lanes>(self, _simd: S) {
        // Plain code inside the level's target features: the compiler vectorises the
        // fixed-width runs (IEEE operations in the same order; nothing is fused).
        self.scatter();
    }
}

/// Where [`Scatter`] reads its rows from and sums into.
struct ScatterAt {
    span: [(usize, usize); 3],
    n0: [i64; 3],
    nt: i64,
    r: f64,
    c: f64,
}

impl<'a> Scatter<'a, f64> {
    /// The `f64` scatter of the particles `s` holds onto `s.values`, for the tile whose
    /// lowest node is `n0`, `nt` cells a side, field radius `r`, cell `c` (length).
    fn of(s: &'a mut Scratch, at: &ScatterAt) -> Scatter<'a, f64> {
        Scatter {
            pts: &s.pts,
            wts: &s.wts,
            values: &mut s.values,
            d2: &mut s.d2,
            rows: &s.rows,
            span: at.span,
            n0: at.n0,
            nt: at.nt,
            r: at.r,
            c: at.c,
        }
    }
}

impl<'a> Scatter<'a, f32> {
    /// [`Scatter::of`] in `f32`, onto `s.values32`.
    fn of32(s: &'a mut Scratch, at: &ScatterAt) -> Scatter<'a, f32> {
        Scatter {
            pts: &s.pts,
            wts: &s.wts,
            values: &mut s.values32,
            d2: &mut s.d2_32,
            rows: &s.rows,
            span: at.span,
            n0: at.n0,
            nt: at.nt,
            r: at.r,
            c: at.c,
        }
    }
}

impl<F: Real> Scatter<'_, F> {
    /// Adds `a_i w(|x - x_i|² / Radius²)` of every particle, in order, to every needed
    /// node it reaches (`u < 1`); other nodes of a row's needed range may get theirs too.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn scatter(self) {
        let Scatter {
            pts,
            wts,
            values,
            d2,
            rows,
            span,
            n0,
            nt,
            r,
            c,
        } = self;
        let inv_r2 = F::of(1.0 / (r * r));
        let (one, zero) = (F::of(1.0), F::of(0.0));
        let (k1, k2, k3) = (F::of(-22.0 / 9.0), F::of(17.0 / 9.0), F::of(4.0 / 9.0));
        let tn = nt as usize + 1;
        let [dx2, dy2, dz2] = d2;
        for (p, &a) in pts.iter().zip(wts) {
            let a = F::of(a);
            let range = |k: usize| -> (usize, usize) {
                // One node of slack each side: `u < 1` below decides, as everywhere.
                let first = (((p[k] - r) / c).ceil() as i64 - 1 - n0[k]).clamp(0, nt);
                let last = (((p[k] + r) / c).floor() as i64 + 1 - n0[k]).clamp(0, nt);
                (
                    (first as usize).max(span[k].0),
                    (last as usize).min(span[k].1),
                )
            };
            let fill = |k: usize, d2: &mut [F], from: usize, to: usize| {
                for j in from..=to {
                    let d = (n0[k] + j as i64) as f64 * c - p[k];
                    d2[j] = F::of(d * d);
                }
            };
            let (x0, x1) = range(0);
            let (y0, y1) = range(1);
            let (z0, z1) = range(2);
            if x0 > x1 || y0 > y1 || z0 > z1 {
                continue;
            }
            // The whole row's offsets: a run may start before `x0` (it adds +0 there).
            fill(0, dx2, 0, tn - 1);
            fill(1, dy2, y0, y1);
            fill(2, dz2, z0, z1);
            for kz in z0..=z1 {
                for ky in y0..=y1 {
                    let (ra, rb) = rows[kz * tn + ky];
                    let (xa, xb) = (x0.max(ra), x1.min(rb));
                    if xa > xb {
                        continue;
                    }
                    let dyz = dy2[ky] + dz2[kz];
                    if dyz * inv_r2 >= one {
                        continue;
                    }
                    let row = (kz * tn + ky) * tn;
                    // The row's runs: whole runs of ROW_LANES from `xs`, inside the tile.
                    let runs = (xb - xa + 1).div_ceil(ROW_LANES);
                    if runs * ROW_LANES <= tn {
                        let xs = xa.min(tn - runs * ROW_LANES);
                        for run in 0..runs {
                            let at = xs + run * ROW_LANES;
                            let (Some(vals), Some(dx)) = (
                                values[row + at..].first_chunk_mut::<ROW_LANES>(),
                                dx2[at..].first_chunk::<ROW_LANES>(),
                            ) else {
                                continue;
                            };
                            let mut term = [zero; ROW_LANES];
                            for l in 0..ROW_LANES {
                                let u = (dx[l] + dyz) * inv_r2;
                                // `kernel(u)`, written out so that the lanes need no
                                // branch; +0 beyond the reach leaves a sum as it is.
                                let w = one + u * (k1 + u * (k2 - k3 * u));
                                term[l] = if u < one { a * w } else { zero };
                            }
                            for l in 0..ROW_LANES {
                                vals[l] = vals[l] + term[l];
                            }
                        }
                    } else {
                        let vals = &mut values[row + xa..=row + xb];
                        for (v, &dx) in vals.iter_mut().zip(&dx2[xa..=xb]) {
                            let u = (dx + dyz) * inv_r2;
                            let w = one + u * (k1 + u * (k2 - k3 * u));
                            *v = *v + if u < one { a * w } else { zero };
                        }
                    }
                }
            }
        }
    }
}

/// Extracts the mesh of the level set. `bins` must bin `input.points` with edge
/// [`Grid::superblock_edge`]; `tiles` from [`candidate_tiles`].
pub fn extract(grid: &Grid, input: &FieldInput, bins: &Bins, tiles: &[[i64; 3]]) -> TriMesh {
    extract_in(grid, input, bins, tiles, Mode::Band)
}

/// How [`extract_in`] computes the node values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The narrow band (`band`): only the nodes near the surface get exact values.
    Band,
    /// Every node reached by a particle gets its exact value: the mesher before the
    /// narrow band, kept as the reference the tests and benches compare with.
    Reference,
}

/// [`extract`] in `mode`.
pub fn extract_in(
    grid: &Grid,
    input: &FieldInput,
    bins: &Bins,
    tiles: &[[i64; 3]],
    mode: Mode,
) -> TriMesh {
    let corners = (mode == Mode::Band).then(|| Corners::of(grid, input, bins, tiles));
    let pieces: Vec<Piece> = tiles
        .par_iter()
        .map_init(Scratch::default, |s, tc| {
            tile(grid, input, bins, corners.as_ref(), *tc, s, mode)
        })
        .collect();
    merge(pieces)
}

/// The field (`f`, before the threshold) at the blocks' corners (the band's coarse
/// lattice), each corner computed once: the tile holding it computes it. Tile `t`
/// holds the corners of global block-corner index `t × nbt + j`, `0 <= j < nbt` along
/// each axis (`nbt` blocks per tile edge), the corner of index `J` sitting at node
/// `J × B`.
struct Corners<'a> {
    /// The candidate tiles, sorted (z, y, x).
    tiles: &'a [[i64; 3]],
    /// Per tile (same order), its `nbt³` corners, x fastest; empty: no particle
    /// reaches them (all 0).
    values: Vec<Vec<f64>>,
    /// Blocks per tile edge.
    nbt: i64,
}

impl<'a> Corners<'a> {
    /// Every candidate tile's corners, in parallel: each corner the sum of `a_i w(u)`
    /// over the particles with `u < 1` there, in ascending particle index.
    fn of(grid: &Grid, input: &FieldInput, bins: &Bins, tiles: &'a [[i64; 3]]) -> Corners<'a> {
        let b = grid.block_cells;
        let nbt = grid.tile_cells() / b;
        let values = tiles
            .par_iter()
            .map_init(
                || (Vec::new(), [Vec::new(), Vec::new(), Vec::new()]),
                |(wide, d2), tc| {
                    let base = tc.map(|t| t * nbt);
                    tile_corners(grid, input, bins, base, nbt as usize, wide, d2)
                },
            )
            .collect();
        Corners { tiles, values, nbt }
    }

    /// Fills `out` (`n³`, x fastest) with the corners of global index `base + j`,
    /// `0 <= j < n` along each axis.
    fn gather(&self, base: [i64; 3], n: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize(n * n * n, 0.0);
        let nbt = self.nbt;
        let last = base.map(|b| b + n as i64 - 1);
        let (t0, t1) = (
            base.map(|b| b.div_euclid(nbt)),
            last.map(|l| l.div_euclid(nbt)),
        );
        for tz in t0[2]..=t1[2] {
            for ty in t0[1]..=t1[1] {
                for tx in t0[0]..=t1[0] {
                    let key = (tz, ty, tx);
                    let Ok(at) = self
                        .tiles
                        .binary_search_by_key(&key, |t| (t[2], t[1], t[0]))
                    else {
                        continue;
                    };
                    let own = &self.values[at];
                    if own.is_empty() {
                        continue;
                    }
                    let t = [tx, ty, tz];
                    // The overlap, in global corner indices.
                    let lo = [0, 1, 2].map(|k| base[k].max(t[k] * nbt));
                    let hi = [0, 1, 2].map(|k| last[k].min(t[k] * nbt + nbt - 1));
                    let nb = nbt as usize;
                    for z in lo[2]..=hi[2] {
                        for y in lo[1]..=hi[1] {
                            let src =
                                (((z - t[2] * nbt) as usize * nb + (y - t[1] * nbt) as usize) * nb)
                                    + (lo[0] - t[0] * nbt) as usize;
                            let dst = (((z - base[2]) as usize * n + (y - base[1]) as usize) * n)
                                + (lo[0] - base[0]) as usize;
                            let len = (hi[0] - lo[0] + 1) as usize;
                            out[dst..dst + len].copy_from_slice(&own[src..src + len]);
                        }
                    }
                }
            }
        }
    }
}

/// Fills `out` with the particles of every superblock within the radius `r` (length,
/// with [`REACH_SLACK`]) of the box `lo`–`hi` (length), superblock by superblock.
fn near_superblocks(bins: &Bins, lo: &[f64; 3], hi: &[f64; 3], r: f64, out: &mut Vec<u32>) {
    let e = bins.edge;
    let reach = r * (1.0 + REACH_SLACK);
    let sb = |k: usize| {
        (
            ((lo[k] - reach) / e).floor() as i64,
            ((hi[k] + reach) / e).floor() as i64,
        )
    };
    let (sbx, sby, sbz) = (sb(0), sb(1), sb(2));
    out.clear();
    for sz in sbz.0..=sbz.1 {
        for sy in sby.0..=sby.1 {
            for sx in sbx.0..=sbx.1 {
                out.extend_from_slice(bins.bin([sx, sy, sz]));
            }
        }
    }
}

/// The field at the `n³` block corners of global index `base + j` (`0 <= j < n` along
/// each axis), x fastest; empty when no particle reaches them. `wide` and `d2` are
/// recycled work arrays.
fn tile_corners(
    grid: &Grid,
    input: &FieldInput,
    bins: &Bins,
    base: [i64; 3],
    n: usize,
    wide: &mut Vec<u32>,
    d2: &mut [Vec<f64>; 3],
) -> Vec<f64> {
    let b = grid.block_cells;
    let c = grid.cell;
    let r = input.radius;
    let inv_r2 = 1.0 / (r * r);
    let bc = b as f64 * c;
    // Corner j along axis k: global node (base[k] + j) b.
    let corner = |k: usize, j: usize| ((base[k] + j as i64) * b) as f64 * c;
    let box_lo = [0, 1, 2].map(|k| corner(k, 0));
    let box_hi = [0, 1, 2].map(|k| corner(k, n - 1));
    // The particles that reach those corners: in the superblocks within the radius.
    near_superblocks(bins, &box_lo, &box_hi, r, wide);
    let reach2 = r * r * (1.0 + REACH_SLACK);
    wide.retain(|&i| near_box(&input.points[i as usize], &box_lo, &box_hi) < reach2);
    if wide.is_empty() {
        return Vec::new();
    }
    wide.sort_unstable();
    let mut out = vec![0.0; n * n * n];
    for d in d2.iter_mut() {
        d.resize(n, 0.0);
    }
    for &i in wide.iter() {
        let p = &input.points[i as usize];
        let a = input.weights[i as usize];
        let mut rg = [(0usize, 0usize); 3];
        let mut empty = false;
        for k in 0..3 {
            // The corners within the radius along the axis, `u < 1` deciding (a corner
            // rounded out has `u` about 1, where the field is 0 with zero slope): the
            // range depends on the particle and the corner only, as the sums must.
            let first = (((p[k] - r) / bc).ceil() as i64 - base[k]).clamp(0, n as i64 - 1);
            let last = (((p[k] + r) / bc).floor() as i64 - base[k]).clamp(0, n as i64 - 1);
            empty |= first > last;
            rg[k] = (first as usize, last as usize);
            for (j, d2j) in d2[k].iter_mut().enumerate().take(rg[k].1 + 1).skip(rg[k].0) {
                let d = corner(k, j) - p[k];
                *d2j = d * d;
            }
        }
        if empty {
            continue;
        }
        for z in rg[2].0..=rg[2].1 {
            for y in rg[1].0..=rg[1].1 {
                let dyz = d2[1][y] + d2[2][z];
                if dyz * inv_r2 >= 1.0 {
                    continue;
                }
                let row = (z * n + y) * n;
                for x in rg[0].0..=rg[0].1 {
                    let u = (d2[0][x] + dyz) * inv_r2;
                    if u < 1.0 {
                        out[row + x] += a * kernel(u);
                    }
                }
            }
        }
    }
    out
}

/// The mesh of one tile: its node values from every particle that reaches it, scattered
/// particle by particle in ascending index order (so a node shared with another tile gets
/// the same value to the bit there), then its cells marched.
fn tile(
    grid: &Grid,
    input: &FieldInput,
    bins: &Bins,
    corners: Option<&Corners>,
    tc: [i64; 3],
    s: &mut Scratch,
    mode: Mode,
) -> Piece {
    let piece = Piece::default();
    let r = input.radius;
    let r2 = r * r;
    let c = grid.cell;
    let nt = grid.tile_cells();
    let n0 = [tc[0] * nt, tc[1] * nt, tc[2] * nt];
    let lo = [n0[0] as f64 * c, n0[1] as f64 * c, n0[2] as f64 * c];
    let hi = [
        (n0[0] + nt) as f64 * c,
        (n0[1] + nt) as f64 * c,
        (n0[2] + nt) as f64 * c,
    ];
    let (wall_min, wall_max) = wall_range(input.walls, &lo, &hi);
    if wall_max <= 0.0 {
        return piece; // beyond a wall: no node inside
    }
    let b = grid.block_cells;
    // The owner blocks the needed nodes are read from.
    let ob = [(-1i64).div_euclid(b), (nt + 1).div_euclid(b)];
    let tn = (nt + 1) as usize;
    let span = match (mode, corners) {
        (Mode::Band, Some(corners)) => band(grid, input, corners, n0, ob, s),
        _ => {
            s.needed.clear();
            s.needed.resize(tn * tn * tn, true);
            s.rows.clear();
            s.rows.resize(tn * tn, (0, tn - 1));
            Some([(0, tn - 1); 3])
        }
    };
    if span.is_none() && wall_min > 0.0 {
        return piece; // every node deep inside, no wall: nothing to march
    }
    // The particles that reach the tile's nodes (ascending): in the superblocks within
    // the radius.
    near_superblocks(bins, &lo, &hi, r, &mut s.idx);
    s.idx
        .retain(|&i| near_box(&input.points[i as usize], &lo, &hi) < r2);
    if s.idx.is_empty() {
        return piece;
    }
    s.idx.sort_unstable();
    s.pts.clear();
    s.pts
        .extend(s.idx.iter().map(|&i| input.points[i as usize]));
    s.wts.clear();
    s.wts
        .extend(s.idx.iter().map(|&i| input.weights[i as usize]));
    let Some(span) = span else {
        // Deep inside, but a wall clips: the fake values below, then the wall.
        s.values.clear();
        s.values.resize(tn * tn * tn, 0.0);
        return finish(grid, input, n0, tn, s, piece, mode);
    };
    let at = ScatterAt { span, n0, nt, r, c };
    // Node values: every particle splatted in ascending index order, at the machine's
    // widest vectors where it has them (the same operations, so the same sums).
    let level = crate::simd::chosen();
    s.values.clear();
    s.values.resize(tn * tn * tn, 0.0);
    if mode == Mode::Reference {
        for d in &mut s.d2 {
            d.resize(tn, 0.0);
        }
        if level == crate::simd::Level::Scalar
            || crate::simd::dispatch(level, Scatter::of(s, &at)).is_none()
        {
            Scatter::of(s, &at).scatter();
        }
    } else {
        for d in &mut s.d2_32 {
            d.resize(tn, 0.0);
        }
        s.values32.clear();
        s.values32.resize(tn * tn * tn, 0.0);
        if level == crate::simd::Level::Scalar
            || crate::simd::dispatch(level, Scatter::of32(s, &at)).is_none()
        {
            Scatter::of32(s, &at).scatter();
        }
        for (v, &w) in s.values.iter_mut().zip(&s.values32) {
            *v = w as f64;
        }
    }
    finish(grid, input, n0, tn, s, piece, mode)
}

/// `h` above which (at all 8 corners) an owner block counts as deep inside, × Threshold.
/// Inside a jittered lattice under volume control the field lies at 1.4–2 × Threshold,
/// and within a block it falls at most about 0.24 × Threshold below its corners' least
/// (measured on jittered blocks with one, two and eight particles taken out: the block of
/// a cavity is never deep at 0.1 or more).
const DEEP_MARGIN: f64 = 0.3;

/// The narrow band of one tile. The field at the corners of the blocks (the coarse
/// corners, [`Corners`], each summed once for every tile); an *owner block* is deep when `f > (1 + DEEP_MARGIN)
/// × Threshold` at all 8 of its corners, else open. Each node is owned by the block
/// holding it (lower faces included); a node is *needed* when an owner of a node of the
/// 3 × 3 × 3 around it is open. Needed nodes get their exact values, the others are set
/// inside ([`FAKE_INSIDE`]). Both depend on the node's global position only, so every
/// tile sharing a node gives it one value and the mesh stays closed; where every deep
/// block is inside at all its nodes, the mesh is the exact field's (an edge with a fake
/// end has both ends in deep blocks, so no vertex). Fills `s.needed` and `s.rows`;
/// `None` when no node is needed, else the box of the needed nodes.
fn band(
    grid: &Grid,
    input: &FieldInput,
    corners: &Corners,
    n0: [i64; 3],
    ob: [i64; 2],
    s: &mut Scratch,
) -> Option<[(usize, usize); 3]> {
    let b = grid.block_cells;
    let nt = grid.tile_cells();
    let tn = (nt + 1) as usize;
    let nob = (ob[1] - ob[0] + 1) as usize;
    let ncn = nob + 1;
    corners.gather(n0.map(|n| n / b + ob[0]), ncn, &mut s.coarse);
    let coarse = &s.coarse;
    let level = input.threshold * (1.0 + DEEP_MARGIN);
    // Bit `x` of `open[z * nob + y]`: owner block (x, y, z) is not deep (in the band).
    s.open.clear();
    s.open.resize(nob * nob, 0);
    let (mut any_deep, mut any_open) = (false, false);
    for z in 0..nob {
        for y in 0..nob {
            let mut bits = 0u64;
            for x in 0..nob {
                let mut deep = true;
                for dz in 0..2 {
                    for dy in 0..2 {
                        let row = ((z + dz) * ncn + y + dy) * ncn + x;
                        deep &= coarse[row] > level && coarse[row + 1] > level;
                    }
                }
                any_deep |= deep;
                any_open |= !deep;
                bits |= u64::from(!deep) << x;
            }
            s.open[z * nob + y] = bits;
        }
    }
    s.needed.clear();
    s.rows.clear();
    if !any_deep || nob > 62 {
        s.needed.resize(tn * tn * tn, true);
        s.rows.resize(tn * tn, (0, tn - 1));
        return Some([(0, tn - 1); 3]);
    }
    s.needed.resize(tn * tn * tn, false);
    s.rows.resize(tn * tn, (1, 0));
    if !any_open {
        return None;
    }
    // The owner blocks (indices into `open`) of tile-local nodes j - 1 and j + 1: a node
    // is needed where any owner of the 3 × 3 × 3 nodes around it is open (the 6 axis
    // neighbours' owners among them; a superset is as consistent, being global too).
    let owners = |j: usize| {
        let o = |j: i64| (j.div_euclid(b) - ob[0]) as usize;
        (o(j as i64 - 1), o(j as i64 + 1))
    };
    let mut span = [(usize::MAX, 0usize); 3];
    for z in 0..tn {
        let (z0, z1) = owners(z);
        for y in 0..tn {
            let (y0, y1) = owners(y);
            let mut bits = 0u64;
            for oz in z0..=z1 {
                for oy in y0..=y1 {
                    bits |= s.open[oz * nob + oy];
                }
            }
            if bits == 0 {
                continue;
            }
            let (mut first, mut last) = (usize::MAX, 0);
            let row = (z * tn + y) * tn;
            for x in 0..tn {
                let (x0, x1) = owners(x);
                let mask = ((2u64 << x1) - 1) & !((1u64 << x0) - 1);
                if bits & mask != 0 {
                    s.needed[row + x] = true;
                    first = first.min(x);
                    last = x;
                }
            }
            if first != usize::MAX {
                s.rows[z * tn + y] = (first, last);
                span[0] = (span[0].0.min(first), span[0].1.max(last));
                span[1] = (span[1].0.min(y), span[1].1.max(y));
                span[2] = (span[2].0.min(z), span[2].1.max(z));
            }
        }
    }
    if span[0].0 == usize::MAX {
        return None;
    }
    Some(span)
}

/// The value (`f`, before the threshold) of a node outside the band: inside.
const FAKE_INSIDE: f64 = 1.0;

/// The rest of [`tile`] once `s.values` holds the needed nodes' field: the band's fake
/// values, the threshold and the walls, then the marching of every block.
#[allow(clippy::needless_range_loop)]
fn finish(
    grid: &Grid,
    input: &FieldInput,
    n0: [i64; 3],
    tn: usize,
    s: &mut Scratch,
    mut piece: Piece,
    mode: Mode,
) -> Piece {
    let c = grid.cell;
    let r = input.radius;
    let nt = grid.tile_cells();
    let inv_r2 = 1.0 / (r * r);
    for (v, &needed) in s.values.iter_mut().zip(&s.needed) {
        if !needed {
            *v = input.threshold + FAKE_INSIDE;
        }
    }
    let t = input.threshold;
    let wall_scale = 1.0 / r;
    let local = Local {
        input,
        pts: &s.pts,
        wts: &s.wts,
        inv_r2,
        wall_scale,
        root_steps: match mode {
            Mode::Band => BAND_ROOT_STEPS,
            Mode::Reference => ROOT_STEPS,
        },
    };
    if let Some((wlo, whi)) = input.walls {
        // The distance inside the container is the least of the three axes' (as
        // `Local::wall` takes it): each axis' clearance once per node row.
        let clear = |k: usize, j: usize| {
            let x = (n0[k] + j as i64) as f64 * c;
            (x - wlo[k]).min(whi[k] - x)
        };
        let wx: Vec<f64> = (0..tn).map(|j| clear(0, j)).collect();
        for kz in 0..tn {
            let wz = clear(2, kz);
            for ky in 0..tn {
                let wyz = clear(1, ky).min(wz);
                let row = (kz * tn + ky) * tn;
                for (v, &wxj) in s.values[row..row + tn].iter_mut().zip(&wx) {
                    let w = wxj.min(wyz) * wall_scale;
                    *v = (*v - t).min(w);
                }
            }
        }
    } else {
        s.values.iter_mut().for_each(|v| *v -= t);
    }
    if s.edge_vertex.len() != tn * tn * tn * 3 {
        s.edge_vertex.clear();
        s.edge_vertex.resize(tn * tn * tn * 3, u32::MAX);
    }
    s.block_bins.fill(grid, n0, r, &s.pts);
    let mut march = March {
        local: &local,
        values: &s.values,
        tn,
        n0,
        c,
        bins: &s.block_bins,
        edge_vertex: &mut s.edge_vertex,
        touched: &mut s.touched,
        block_cand: &mut s.block_cand,
        edge_cand: &mut s.edge_cand,
        piece: &mut piece,
    };
    let b = grid.block_cells as usize;
    let blocks = nt as usize / b;
    for bz in 0..blocks {
        for by in 0..blocks {
            for bx in 0..blocks {
                march.block([bx * b, by * b, bz * b], b);
            }
        }
    }
    for &slot in s.touched.iter() {
        s.edge_vertex[slot as usize] = u32::MAX;
    }
    s.touched.clear();
    piece
}

/// Minimum and maximum over the box of the signed distance inside the container
/// (+inf, +inf without walls). The distance is concave, so its minimum is at a corner;
/// its maximum is bounded by the box's largest clearance to each wall.
fn wall_range(walls: Option<([f64; 3], [f64; 3])>, lo: &[f64; 3], hi: &[f64; 3]) -> (f64, f64) {
    let Some((wlo, whi)) = walls else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let mut min = f64::INFINITY;
    let mut max = f64::INFINITY;
    for k in 0..3 {
        min = min.min(lo[k] - wlo[k]).min(whi[k] - hi[k]);
        max = max.min(hi[k] - wlo[k]).min(whi[k] - lo[k]);
    }
    (min, max)
}

/// The 12 edges of a cube: (lower corner, axis 0/1/2), corners by bits (x = 1, y = 2,
/// z = 4).
const EDGES: [(u8, u8); 12] = [
    (0, 0),
    (2, 0),
    (4, 0),
    (6, 0),
    (0, 1),
    (1, 1),
    (4, 1),
    (5, 1),
    (0, 2),
    (1, 2),
    (2, 2),
    (3, 2),
];

fn edge_id(lo: u8, axis: u8) -> u8 {
    EDGES
        .iter()
        .position(|&e| e == (lo, axis))
        .map_or(u8::MAX, |i| i as u8)
}

/// For each of the 256 sign cases of a cube (bit `c` set: corner `c` inside), the closed
/// loops of edge crossings that bound the inside on the cube's faces, each loop ordered
/// counter-clockwise seen from outside (its polygon faces outward). Built, not typed in: on each face the crossings are
/// paired so that every inside corner is cut off on its own (so an ambiguous face, two
/// inside corners diagonally opposite, is split the same way from both of its cubes),
/// each pair directed from the edge where a counter-clockwise walk round the face leaves
/// the inside to the edge where it last entered it; at every crossing one face's pair
/// ends and the other's begins, so the pairs chain into loops.
fn loop_table() -> &'static Vec<Vec<Vec<u8>>> {
    static TABLE: std::sync::OnceLock<Vec<Vec<Vec<u8>>>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        // Faces: axis k, side 0/1, corners counter-clockwise seen from outside.
        let mut faces: Vec<[u8; 4]> = Vec::new();
        for k in 0..3u8 {
            let u = (k + 1) % 3;
            let v = (k + 2) % 3;
            for side in 0..2u8 {
                let corner = |cu: u8, cv: u8| (cu << u) | (cv << v) | (side << k);
                let mut f = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                if side == 0 {
                    f.reverse();
                }
                faces.push(f);
            }
        }
        (0..256u32)
            .map(|case| {
                let inside = |c: u8| case & (1 << c) != 0;
                let mut next = [u8::MAX; 12];
                for f in &faces {
                    let crossing = |i: usize| {
                        let (a, b) = (f[i], f[(i + 1) % 4]);
                        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                        edge_id(lo, (hi ^ lo).trailing_zeros() as u8)
                    };
                    for i in 0..4 {
                        // An exit: inside at f[i], outside at f[i + 1].
                        if inside(f[i]) && !inside(f[(i + 1) % 4]) {
                            // The entry just before it, walking backwards.
                            for back in 1..4 {
                                let j = (i + 4 - back) % 4;
                                if !inside(f[j]) && inside(f[(j + 1) % 4]) {
                                    next[crossing(i) as usize] = crossing(j);
                                    break;
                                }
                            }
                        }
                    }
                }
                let mut seen = [false; 12];
                let mut loops = Vec::new();
                for start in 0..12 {
                    if next[start] == u8::MAX || seen[start] {
                        continue;
                    }
                    let mut lp = Vec::new();
                    let mut e = start;
                    while !seen[e] && next[e] != u8::MAX {
                        seen[e] = true;
                        lp.push(e as u8);
                        e = next[e] as usize;
                    }
                    // The pairs run clockwise round the inside seen from outside.
                    lp.reverse();
                    loops.push(lp);
                }
                loops
            })
            .collect()
    })
}

/// What marching a tile's cells needs: its node values and the vertices made so far.
struct March<'a> {
    local: &'a Local<'a>,
    /// The tile's `h` at its `tn³` nodes, x fastest.
    values: &'a [f64],
    tn: usize,
    /// The tile's lowest node (global).
    n0: [i64; 3],
    c: f64,
    /// The tile's particles by block.
    bins: &'a BlockBins,
    edge_vertex: &'a mut [u32],
    touched: &'a mut Vec<u32>,
    block_cand: &'a mut Vec<u32>,
    edge_cand: &'a mut Vec<u32>,
    piece: &'a mut Piece,
}

impl March<'_> {
    /// Marches the `b³` cells of the block whose lowest node is `m` (tile-local); nothing
    /// when its nodes all have one sign.
    fn block(&mut self, m: [usize; 3], b: usize) {
        let tn = self.tn;
        let v = self.values;
        let (mut inside, mut outside) = (false, false);
        for kz in m[2]..=m[2] + b {
            for ky in m[1]..=m[1] + b {
                let row = (kz * tn + ky) * tn;
                for &h in &v[row + m[0]..=row + m[0] + b] {
                    if h > 0.0 {
                        inside = true;
                    } else {
                        outside = true;
                    }
                }
            }
        }
        if !(inside && outside) {
            return;
        }
        // The particles within the radius of the block, ascending.
        let c = self.c;
        let g = |k: usize, j: usize| (self.n0[k] + j as i64) as f64 * c;
        let lo = [g(0, m[0]), g(1, m[1]), g(2, m[2])];
        let hi = [g(0, m[0] + b), g(1, m[1] + b), g(2, m[2] + b)];
        let r2 = self.local.input.radius * self.local.input.radius;
        self.block_cand.clear();
        let bb = self.bins;
        let mb = m.map(|j| j / bb.block);
        for z in mb[2]..=mb[2] + 2 * bb.reach {
            for y in mb[1]..=mb[1] + 2 * bb.reach {
                let row = (z * bb.n + y) * bb.n + mb[0];
                let (from, to) = (bb.start[row], bb.start[row + 2 * bb.reach + 1]);
                for &i in &bb.items[from as usize..to as usize] {
                    if near_box(&self.local.pts[i as usize], &lo, &hi) < r2 {
                        self.block_cand.push(i);
                    }
                }
            }
        }
        // Ascending, as every particle list is summed in.
        self.block_cand.sort_unstable();
        let table = loop_table();
        for kz in m[2]..m[2] + b {
            for ky in m[1]..m[1] + b {
                for kx in m[0]..m[0] + b {
                    let mut h = [0.0f64; 8];
                    let mut case = 0usize;
                    for (corner, slot) in h.iter_mut().enumerate() {
                        let ix = kx + (corner & 1);
                        let iy = ky + ((corner >> 1) & 1);
                        let iz = kz + ((corner >> 2) & 1);
                        *slot = v[(iz * tn + iy) * tn + ix];
                        if *slot > 0.0 {
                            case |= 1 << corner;
                        }
                    }
                    if case == 0 || case == 255 {
                        continue;
                    }
                    let mut loops: [[u32; 12]; 4] = [[0; 12]; 4];
                    let mut lens = [0usize; 4];
                    for (l, lp) in table[case].iter().enumerate().take(4) {
                        for (i, &e) in lp.iter().enumerate() {
                            loops[l][i] = self.vertex([kx, ky, kz], e, &h);
                        }
                        lens[l] = lp.len();
                    }
                    for l in 0..table[case].len().min(4) {
                        fan(
                            &loops[l][..lens[l]],
                            &self.piece.positions,
                            &mut self.piece.triangles,
                        );
                    }
                }
            }
        }
    }

    /// The vertex on edge `e` of the cell with lowest node `cell` (tile-local) and node
    /// values `h`, made the first time the edge is met.
    fn vertex(&mut self, cell: [usize; 3], e: u8, h: &[f64; 8]) -> u32 {
        let (lo, axis) = EDGES[e as usize];
        let hi = lo | (1 << axis);
        let node = |corner: u8| {
            [
                cell[0] + (corner & 1) as usize,
                cell[1] + ((corner >> 1) & 1) as usize,
                cell[2] + ((corner >> 2) & 1) as usize,
            ]
        };
        let l = node(lo);
        let tn = self.tn;
        let slot = ((l[2] * tn + l[1]) * tn + l[0]) * 3 + axis as usize;
        if self.edge_vertex[slot] != u32::MAX {
            return self.edge_vertex[slot];
        }
        let c = self.c;
        let global = |l: [usize; 3]| {
            [
                self.n0[0] + l[0] as i64,
                self.n0[1] + l[1] as i64,
                self.n0[2] + l[2] as i64,
            ]
        };
        let pos = |n: [i64; 3]| [n[0] as f64 * c, n[1] as f64 * c, n[2] as f64 * c];
        let n = global(l);
        let (pa, pb) = (pos(n), pos(global(node(hi))));
        // The block's particles that reach the edge (the others add nothing there).
        let reach = self.local.input.radius * self.local.input.radius * (1.0 + REACH_SLACK);
        self.edge_cand.clear();
        for &i in self.block_cand.iter() {
            if near_box(&self.local.pts[i as usize], &pa, &pb) < reach {
                self.edge_cand.push(i);
            }
        }
        let (ha, hb) = (h[lo as usize], h[hi as usize]);
        let (inner, outer) = if ha > 0.0 { (pa, pb) } else { (pb, pa) };
        let (v, nrm) = place_vertex(self.local, self.edge_cand, &pa, &pb, ha, hb, &inner, &outer);
        let id = self.piece.positions.len() as u32;
        self.piece.keys.push(edge_key(n, 1 << axis));
        self.piece.positions.push(v);
        self.piece.normals.push(nrm);
        self.edge_vertex[slot] = id;
        self.touched.push(slot as u32);
        id
    }
}

/// Triangulates a loop as a fan from the vertex that makes the fan's smallest angle the
/// largest (ties: the first), appending to `out`.
fn fan(ids: &[u32], positions: &[[f64; 3]], out: &mut Vec<[u32; 3]>) {
    let k = ids.len();
    if k < 3 {
        return;
    }
    if k == 3 {
        out.push([ids[0], ids[1], ids[2]]);
        return;
    }
    let p = |i: usize| positions[ids[i % k] as usize];
    let quality = |apex: usize| -> f64 {
        let mut worst = f64::INFINITY;
        for j in 1..k - 1 {
            let (a, b, cc) = (p(apex), p(apex + j), p(apex + j + 1));
            let n = cross(&sub(&b, &a), &sub(&cc, &a));
            let area2 = dot(&n, &n).sqrt();
            let longest = dist2(&a, &b).max(dist2(&b, &cc)).max(dist2(&cc, &a));
            worst = worst.min(area2 / longest.max(1e-300));
        }
        worst
    };
    let mut best = 0;
    let mut best_q = quality(0);
    for apex in 1..k {
        let q = quality(apex);
        if q > best_q {
            best = apex;
            best_q = q;
        }
    }
    for j in 1..k - 1 {
        out.push([ids[best], ids[(best + j) % k], ids[(best + j + 1) % k]]);
    }
}

#[inline]
fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The vertex on edge `a`–`b` (values `ha`, `hb` of opposite signs): the root of the exact
/// `h` along the edge by a few regula falsi steps, kept inside the edge; the normal from
/// `-∇h` there.
#[allow(clippy::too_many_arguments)]
fn place_vertex(
    local: &Local,
    cand: &[u32],
    a: &[f64; 3],
    b: &[f64; 3],
    ha: f64,
    hb: f64,
    inner: &[f64; 3],
    outer: &[f64; 3],
) -> ([f64; 3], [f32; 3]) {
    let e = sub(b, a);
    let at = |t: f64| [a[0] + t * e[0], a[1] + t * e[1], a[2] + t * e[2]];
    // Regula falsi (Illinois) on the exact h over the edge, bracket [0, 1] from the
    // node values, a few steps: the root to a small fraction of the cell.
    let (mut t0, mut h0, mut t1, mut h1) = (0.0, ha, 1.0, hb);
    let mut t = (ha / (ha - hb)).clamp(0.0, 1.0);
    let mut side = 0i8;
    for _ in 0..local.root_steps {
        let (h, _) = local.value(&at(t), cand);
        if h == 0.0 {
            break;
        }
        if (h > 0.0) == (h0 > 0.0) {
            t0 = t;
            h0 = h;
            if side == 1 {
                h1 *= 0.5;
            }
            side = 1;
        } else {
            t1 = t;
            h1 = h;
            if side == -1 {
                h0 *= 0.5;
            }
            side = -1;
        }
        t = t0 + (t1 - t0) * (h0 / (h0 - h1));
    }
    let t = t.clamp(EDGE_MARGIN, 1.0 - EDGE_MARGIN);
    let (_, g) = local.value_grad(&at(t), cand);
    let mut n = [-g[0], -g[1], -g[2]];
    let len = dot(&n, &n).sqrt();
    if len.is_nan() || len <= 1e-300 {
        n = sub(outer, inner);
    }
    let len = dot(&n, &n).sqrt();
    let n32 = [
        (n[0] / len) as f32,
        (n[1] / len) as f32,
        (n[2] / len) as f32,
    ];
    (at(t), n32)
}

/// Joins the pieces, one vertex per edge key, in order of first appearance.
fn merge(pieces: Vec<Piece>) -> TriMesh {
    let total: usize = pieces.iter().map(|p| p.keys.len()).sum();
    let mut keyed: Vec<(u128, u32)> = Vec::with_capacity(total);
    let mut offsets = Vec::with_capacity(pieces.len());
    for p in &pieces {
        offsets.push(keyed.len() as u32);
        let base = keyed.len() as u32;
        keyed.extend(
            p.keys
                .iter()
                .enumerate()
                .map(|(i, &k)| (k, base + i as u32)),
        );
    }
    keyed.par_sort_unstable();
    // Representative (first appearance) of every temporary vertex.
    let mut rep = vec![0u32; total];
    let mut start = 0;
    while start < keyed.len() {
        let mut end = start + 1;
        while end < keyed.len() && keyed[end].0 == keyed[start].0 {
            end += 1;
        }
        let first = keyed[start].1; // sorted by (key, index): the smallest index
        for item in &keyed[start..end] {
            rep[item.1 as usize] = first;
        }
        start = end;
    }
    let mut final_id = vec![u32::MAX; total];
    let mut mesh = TriMesh::default();
    let unique = (rep.iter().enumerate())
        .filter(|&(i, &r)| r == i as u32)
        .count();
    mesh.positions.reserve_exact(unique);
    mesh.normals.reserve_exact(unique);
    mesh.triangles
        .reserve_exact(pieces.iter().map(|p| p.triangles.len()).sum());
    let mut tmp = 0usize;
    for p in &pieces {
        for i in 0..p.keys.len() {
            if rep[tmp] == tmp as u32 {
                final_id[tmp] = mesh.positions.len() as u32;
                mesh.positions.push(p.positions[i]);
                mesh.normals.push(p.normals[i]);
            }
            tmp += 1;
        }
    }
    for (p, &off) in pieces.iter().zip(&offsets) {
        for t in &p.triangles {
            let m = |v: u32| final_id[rep[(off + v) as usize] as usize];
            mesh.triangles.push([m(t[0]), m(t[1]), m(t[2])]);
        }
    }
    mesh
}

/// Which superblock holds `p` for `grid`.
pub fn superblock_of(grid: &Grid, p: &[f64; 3]) -> Option<[i64; 3]> {
    bin_of(p, grid.superblock_edge())
}
