//! Marching cubes over a sparse grid: only the tiles near particles are evaluated, and of
//! those only the blocks the surface crosses are marched.
//!
//! Entry points: [`Grid::new`] (cell, block, superblock and tile sizes),
//! [`Grid::estimate_bytes`] (memory a surface would take, checked before anything is
//! allocated), [`candidate_tiles`] (the tiles to evaluate), [`extract`] (the
//! mesh of `{h = 0}` for `h(x) = min(f(x) - Threshold, d(x) / Radius)`, `f` the weighted
//! soft-object field and `d` the signed distance inside the container, if any).
//!
//! # Structure
//! Space is cut into cubic cells of edge `CellSize`, grouped `B³` into blocks (about half
//! the radius), blocks `Bs³` into superblocks (edge at least the field's radius) and
//! superblocks `K³` into tiles of about 16 cells a side. Particles are binned by
//! superblock, so every particle that reaches a tile lies in its superblocks or their
//! neighbours. Tiles around occupied superblocks are processed in parallel (rayon), each
//! with one thread's recycled arrays: every particle that reaches the tile adds its field
//! to the tile's `(T+1)³` node values, in ascending particle index (a scatter in rows,
//! run inside the SIMD layer's target features, [`crate::simd::dispatch`]); then each
//! block whose nodes do not all have one sign is marched, its vertices placed over the
//! particles within the radius of their edge only. The node sums and the vertex
//! placement are the ones of the earlier mesher that gathered every block's nodes
//! separately, to the bit: its meshes are these.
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

/// Regula falsi steps placing a vertex on its edge.
const ROOT_STEPS: usize = 4;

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
    /// Vertex id of each (node, axis) of the tile (`u32::MAX`: none yet).
    edge_vertex: Vec<u32>,
    /// The `edge_vertex` slots set in this tile, to clear them after.
    touched: Vec<u32>,
    /// Squared offsets of a particle to the nodes along each axis.
    d2: [Vec<f64>; 3],
    /// Particles (local) within the radius of the block being marched.
    block_cand: Vec<u32>,
    /// Particles (local) within the radius of the edge being placed.
    edge_cand: Vec<u32>,
}

/// Lanes of a row of node values summed at once: rows of a particle's reach are cut in
/// runs of this many nodes (the extra ones, beyond the reach, add +0).
const ROW_LANES: usize = 8;

/// One tile's scatter of every particle's field onto its nodes.
struct Scatter<'a> {
    pts: &'a [[f64; 3]],
    wts: &'a [f64],
    values: &'a mut [f64],
    d2: &'a mut [Vec<f64>; 3],
    n0: [i64; 3],
    nt: i64,
    r: f64,
    c: f64,
    inv_r2: f64,
}

impl crate::simd::Kernel for Scatter<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: crate::simd::Lanes>(self, _simd: S) {
        // Plain code inside the level's target features: the compiler vectorises the
        // fixed-width runs (IEEE operations in the same order; nothing is fused).
        self.scatter();
    }
}

impl<'a> Scatter<'a> {
    /// The scatter of the particles `s` holds onto its values, for the tile whose lowest
    /// node is `n0`, `nt` cells a side, field radius `r`, cell `c` (length).
    fn of(s: &'a mut Scratch, n0: [i64; 3], nt: i64, r: f64, c: f64) -> Scatter<'a> {
        Scatter {
            pts: &s.pts,
            wts: &s.wts,
            values: &mut s.values,
            d2: &mut s.d2,
            n0,
            nt,
            r,
            c,
            inv_r2: 1.0 / (r * r),
        }
    }

    /// Adds `a_i w(|x - x_i|² / Radius²)` of every particle, in order, to every node it
    /// reaches (`u < 1`).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn scatter(self) {
        let Scatter {
            pts,
            wts,
            values,
            d2,
            n0,
            nt,
            r,
            c,
            inv_r2,
        } = self;
        let tn = nt as usize + 1;
        let [dx2, dy2, dz2] = d2;
        for (p, &a) in pts.iter().zip(wts) {
            let range = |k: usize| -> (usize, usize) {
                // One node of slack each side: `u < 1` below decides, as everywhere.
                let first = (((p[k] - r) / c).ceil() as i64 - 1 - n0[k]).clamp(0, nt);
                let last = (((p[k] + r) / c).floor() as i64 + 1 - n0[k]).clamp(0, nt);
                (first as usize, last as usize)
            };
            let fill = |k: usize, d2: &mut [f64], from: usize, to: usize| {
                for j in from..=to {
                    let d = (n0[k] + j as i64) as f64 * c - p[k];
                    d2[j] = d * d;
                }
            };
            let (x0, x1) = range(0);
            let (y0, y1) = range(1);
            let (z0, z1) = range(2);
            if x0 > x1 || y0 > y1 || z0 > z1 {
                continue;
            }
            // The row's runs: whole runs of ROW_LANES from `xs`, inside the tile.
            let runs = (x1 - x0 + 1).div_ceil(ROW_LANES);
            let vector = runs * ROW_LANES <= tn;
            let xs = if vector {
                x0.min(tn - runs * ROW_LANES)
            } else {
                x0
            };
            if vector {
                fill(0, dx2, xs, xs + runs * ROW_LANES - 1);
            } else {
                fill(0, dx2, x0, x1);
            }
            fill(1, dy2, y0, y1);
            fill(2, dz2, z0, z1);
            for kz in z0..=z1 {
                for ky in y0..=y1 {
                    let dyz = dy2[ky] + dz2[kz];
                    if dyz * inv_r2 >= 1.0 {
                        continue;
                    }
                    let row = (kz * tn + ky) * tn;
                    if vector {
                        for run in 0..runs {
                            let at = xs + run * ROW_LANES;
                            let (Some(vals), Some(dx)) = (
                                values[row + at..].first_chunk_mut::<ROW_LANES>(),
                                dx2[at..].first_chunk::<ROW_LANES>(),
                            ) else {
                                continue;
                            };
                            let mut term = [0.0f64; ROW_LANES];
                            for l in 0..ROW_LANES {
                                let u = (dx[l] + dyz) * inv_r2;
                                let w = 1.0 + u * (-22.0 / 9.0 + u * (17.0 / 9.0 - 4.0 / 9.0 * u));
                                // `kernel(u)`, written out so that the lanes need no
                                // branch; +0 beyond the reach leaves a sum as it is.
                                term[l] = if u < 1.0 { a * w } else { 0.0 };
                            }
                            for l in 0..ROW_LANES {
                                vals[l] += term[l];
                            }
                        }
                    } else {
                        let vals = &mut values[row + x0..=row + x1];
                        for (v, &dx) in vals.iter_mut().zip(&dx2[x0..=x1]) {
                            let u = (dx + dyz) * inv_r2;
                            *v += if u < 1.0 { a * kernel(u) } else { 0.0 };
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
    let pieces: Vec<Piece> = tiles
        .par_iter()
        .map_init(Scratch::default, |s, tc| tile(grid, input, bins, *tc, s))
        .collect();
    merge(pieces)
}

/// The mesh of one tile: its node values from every particle that reaches it, scattered
/// particle by particle in ascending index order (so a node shared with another tile gets
/// the same value to the bit there), then its cells marched.
#[allow(clippy::needless_range_loop)]
fn tile(grid: &Grid, input: &FieldInput, bins: &Bins, tc: [i64; 3], s: &mut Scratch) -> Piece {
    let mut piece = Piece::default();
    let r = input.radius;
    let r2 = r * r;
    let c = grid.cell;
    let k = grid.tile_superblocks;
    let nt = grid.tile_cells();
    let n0 = [tc[0] * nt, tc[1] * nt, tc[2] * nt];
    let lo = [n0[0] as f64 * c, n0[1] as f64 * c, n0[2] as f64 * c];
    let hi = [
        (n0[0] + nt) as f64 * c,
        (n0[1] + nt) as f64 * c,
        (n0[2] + nt) as f64 * c,
    ];
    let (_, wall_max) = wall_range(input.walls, &lo, &hi);
    if wall_max <= 0.0 {
        return piece; // beyond a wall: no node inside
    }
    // The particles that reach the tile, all in its superblocks and their neighbours.
    s.idx.clear();
    for sz in tc[2] * k - 1..=tc[2] * k + k {
        for sy in tc[1] * k - 1..=tc[1] * k + k {
            for sx in tc[0] * k - 1..=tc[0] * k + k {
                s.idx.extend_from_slice(bins.bin([sx, sy, sz]));
            }
        }
    }
    s.idx.sort_unstable();
    s.idx
        .retain(|&i| near_box(&input.points[i as usize], &lo, &hi) < r2);
    if s.idx.is_empty() {
        return piece;
    }
    s.pts.clear();
    s.pts
        .extend(s.idx.iter().map(|&i| input.points[i as usize]));
    s.wts.clear();
    s.wts
        .extend(s.idx.iter().map(|&i| input.weights[i as usize]));
    let inv_r2 = 1.0 / r2;
    let tn = (nt + 1) as usize;
    s.values.clear();
    s.values.resize(tn * tn * tn, 0.0);
    for d in &mut s.d2 {
        d.resize(tn, 0.0);
    }
    // Node values: every particle splatted in ascending index order, at the machine's
    // widest vectors where it has them (the same operations, so the same sums).
    let ran = match crate::simd::chosen() {
        crate::simd::Level::Scalar => false,
        level => crate::simd::dispatch(level, Scatter::of(s, n0, nt, r, c)).is_some(),
    };
    if !ran {
        Scatter::of(s, n0, nt, r, c).scatter();
    }
    let t = input.threshold;
    let wall_scale = 1.0 / r;
    let local = Local {
        input,
        pts: &s.pts,
        wts: &s.wts,
        inv_r2,
        wall_scale,
    };
    if input.walls.is_some() {
        for kz in 0..tn {
            for ky in 0..tn {
                for kx in 0..tn {
                    let v = &mut s.values[(kz * tn + ky) * tn + kx];
                    let x = [
                        (n0[0] + kx as i64) as f64 * c,
                        (n0[1] + ky as i64) as f64 * c,
                        (n0[2] + kz as i64) as f64 * c,
                    ];
                    let w = local.wall(&x).0 * wall_scale;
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
    let mut march = March {
        local: &local,
        values: &s.values,
        tn,
        n0,
        c,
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
        for (i, p) in self.local.pts.iter().enumerate() {
            if near_box(p, &lo, &hi) < r2 {
                self.block_cand.push(i as u32);
            }
        }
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
    for _ in 0..ROOT_STEPS {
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
