//! Marching cubes over a sparse grid: only the cells near particles are visited, and of
//! those only the blocks the surface may cross are evaluated.
//!
//! Entry points: [`Grid::new`] (cell, block and superblock sizes), [`Grid::estimate_bytes`]
//! (memory a surface would take, checked before anything is allocated), [`extract`] (the
//! mesh of `{h = 0}` for `h(x) = min(f(x) - Threshold, d(x) / Radius)`, `f` the weighted
//! soft-object field and `d` the signed distance inside the container, if any).
//!
//! # Structure
//! Space is cut into cubic cells of edge `CellSize`, grouped `B³` into blocks and blocks
//! `Bs³` into superblocks whose edge is at least the field's radius. Particles are binned
//! by superblock, so every particle that reaches a superblock lies in its 27 neighbours.
//! Superblocks around occupied ones are processed in parallel (rayon). In each, a block
//! whose field is provably above the threshold everywhere (the sum of every particle's
//! field at its farthest corner) or below it everywhere (at its nearest point) is
//! skipped; the others get their `(B+1)³` node values and are marched.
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
//! axis), so a vertex on a block or superblock face is one vertex. Each vertex is placed
//! on the exact level set along its edge by a few regula falsi (Illinois) steps
//! bracketed by the edge's two node values (`place_vertex`), then kept 1e-3 of the
//! edge from its ends; its normal is the field's gradient there (the wall's normal where
//! the wall clips). Node values are summed over particles in index order wherever
//! computed, so two superblocks sharing a node agree on its sign to the bit.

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
    /// Cells per block edge.
    pub block_cells: i64,
    /// Blocks per superblock edge.
    pub superblock_blocks: i64,
}

/// Bytes the mesh and the work of one surface cell take, about: two to four triangles of
/// 12 bytes, a vertex and a half of 48 bytes (position, normal, key), merging copies.
const BYTES_PER_SURFACE_CELL: f64 = 200.0;

impl Grid {
    /// Blocks of about half the field's radius, superblocks of at least the radius.
    pub fn new(cell: f64, radius: f64) -> Grid {
        let b = ((0.5 * radius / cell).round()).clamp(1.0, 1e12) as i64;
        let block = b as f64 * cell;
        // Edge >= radius: a particle two superblocks away is at least `radius` away.
        let mut bs = ((radius / block).ceil()).clamp(1.0, 1e12) as i64;
        if (b * bs) as f64 * cell < radius {
            bs += 1;
        }
        Grid {
            cell,
            block_cells: b,
            superblock_blocks: bs,
        }
    }

    /// Superblock edge (length): >= the radius.
    pub fn superblock_edge(&self) -> f64 {
        (self.block_cells * self.superblock_blocks) as f64 * self.cell
    }

    /// Bytes a surface over `superblocks` candidate superblocks takes at most, about:
    /// each superblock crossed by the surface holds about twice its face's worth of
    /// surface cells, and each thread holds one block's node values.
    pub fn estimate_bytes(&self, superblocks: usize) -> f64 {
        let n = (self.block_cells * self.superblock_blocks) as f64;
        let per_thread = (self.block_cells as f64 + 1.0).powi(3) * 8.0;
        superblocks as f64 * 2.0 * n * n * BYTES_PER_SURFACE_CELL
            + per_thread * rayon::current_num_threads() as f64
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

/// Candidate superblocks: the occupied ones and their 26 neighbours, sorted.
pub fn candidate_superblocks(bins: &Bins) -> Vec<[i64; 3]> {
    let mut out: Vec<[i64; 3]> = Vec::with_capacity(bins.occupied.len() * 4);
    for c in &bins.occupied {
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

/// One superblock's share of the mesh, with keyed vertices.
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

/// Slack on the block bounds (field units) against rounding.
const BOUND_MARGIN: f64 = 1e-9;

#[inline]
fn dist2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// The context of one superblock: its particles (ascending index) and the field settings.
struct Local<'a> {
    input: &'a FieldInput<'a>,
    pts: Vec<[f64; 3]>,
    wts: Vec<f64>,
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

/// Extracts the mesh of the level set. `bins` must bin `input.points` with edge
/// [`Grid::superblock_edge`].
/// `candidates` from [`candidate_superblocks`].
pub fn extract(grid: &Grid, input: &FieldInput, bins: &Bins, candidates: &[[i64; 3]]) -> TriMesh {
    let pieces: Vec<Piece> = candidates
        .par_iter()
        .map(|sc| superblock(grid, input, bins, *sc))
        .collect();
    merge(pieces)
}

#[allow(clippy::needless_range_loop)]
fn superblock(grid: &Grid, input: &FieldInput, bins: &Bins, sc: [i64; 3]) -> Piece {
    let mut piece = Piece::default();
    let mut idx = Vec::new();
    bins.gather_27(sc, &mut idx);
    idx.sort_unstable();
    let r = input.radius;
    let r2 = r * r;
    let c = grid.cell;
    let nb = grid.block_cells * grid.superblock_blocks;
    let n0 = [sc[0] * nb, sc[1] * nb, sc[2] * nb];
    let sb_lo = [n0[0] as f64 * c, n0[1] as f64 * c, n0[2] as f64 * c];
    let sb_hi = [
        (n0[0] + nb) as f64 * c,
        (n0[1] + nb) as f64 * c,
        (n0[2] + nb) as f64 * c,
    ];
    // Only particles that reach the superblock.
    let near_box = |p: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]| -> f64 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let d = (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0);
            d2 += d * d;
        }
        d2
    };
    idx.retain(|&i| near_box(&input.points[i as usize], &sb_lo, &sb_hi) < r2);
    if idx.is_empty() {
        return piece;
    }
    let local = Local {
        input,
        pts: idx.iter().map(|&i| input.points[i as usize]).collect(),
        wts: idx.iter().map(|&i| input.weights[i as usize]).collect(),
        inv_r2: 1.0 / r2,
        wall_scale: 1.0 / r,
    };
    let b = grid.block_cells;
    let bn = (b + 1) as usize;
    let mut values = vec![0.0f64; bn * bn * bn];
    let mut cand: Vec<u32> = Vec::new();
    let side = (nb + 1) as usize;
    let mut edge_vertex = vec![u32::MAX; side * side * side * 3];
    let mut dx2 = vec![0.0f64; bn];
    let mut dy2 = vec![0.0f64; bn];
    let mut dz2 = vec![0.0f64; bn];
    let t = input.threshold;
    for bz in 0..grid.superblock_blocks {
        for by in 0..grid.superblock_blocks {
            for bx in 0..grid.superblock_blocks {
                let m0 = [n0[0] + bx * b, n0[1] + by * b, n0[2] + bz * b];
                let lo = [m0[0] as f64 * c, m0[1] as f64 * c, m0[2] as f64 * c];
                let hi = [
                    (m0[0] + b) as f64 * c,
                    (m0[1] + b) as f64 * c,
                    (m0[2] + b) as f64 * c,
                ];
                // Bounds of the field over the block.
                cand.clear();
                let (mut lower, mut upper) = (0.0, 0.0);
                for (i, p) in local.pts.iter().enumerate() {
                    let dmin = near_box(p, &lo, &hi);
                    if dmin >= r2 {
                        continue;
                    }
                    cand.push(i as u32);
                    let a = local.wts[i];
                    upper += a * kernel(dmin * local.inv_r2);
                    let mut dmax = 0.0;
                    for k in 0..3 {
                        let d = (p[k] - lo[k]).abs().max((hi[k] - p[k]).abs());
                        dmax += d * d;
                    }
                    lower += a * kernel(dmax * local.inv_r2);
                }
                // Margins keep the bounds safe from the rounding of the node sums.
                if upper < t - BOUND_MARGIN {
                    continue; // below the threshold everywhere: outside
                }
                let (wall_min, wall_max) = wall_range(input.walls, &lo, &hi);
                if wall_max <= 0.0 {
                    continue; // beyond a wall
                }
                if lower > t + BOUND_MARGIN && wall_min > 0.0 {
                    continue; // inside everywhere
                }
                // Node values: every particle splatted in ascending index order.
                values.iter_mut().for_each(|v| *v = 0.0);
                for &i in &cand {
                    let p = &local.pts[i as usize];
                    let a = local.wts[i as usize];
                    let range = |k: usize, d2: &mut [f64]| -> (usize, usize) {
                        // One node of slack each side: `u < 1` below decides, as everywhere.
                        let first = (((p[k] - r) / c).ceil() as i64 - 1 - m0[k]).clamp(0, b);
                        let last = (((p[k] + r) / c).floor() as i64 + 1 - m0[k]).clamp(0, b);
                        for j in first..=last {
                            let d = (m0[k] + j) as f64 * c - p[k];
                            d2[j as usize] = d * d;
                        }
                        (first as usize, last as usize)
                    };
                    let (x0, x1) = range(0, &mut dx2);
                    let (y0, y1) = range(1, &mut dy2);
                    let (z0, z1) = range(2, &mut dz2);
                    for kz in z0..=z1 {
                        for ky in y0..=y1 {
                            let dyz = dy2[ky] + dz2[kz];
                            if dyz * local.inv_r2 >= 1.0 {
                                continue;
                            }
                            let row = (kz * bn + ky) * bn;
                            for kx in x0..=x1 {
                                let u = (dx2[kx] + dyz) * local.inv_r2;
                                if u < 1.0 {
                                    values[row + kx] += a * kernel(u);
                                }
                            }
                        }
                    }
                }
                for kz in 0..bn {
                    for ky in 0..bn {
                        for kx in 0..bn {
                            let v = &mut values[(kz * bn + ky) * bn + kx];
                            let x = [
                                (m0[0] + kx as i64) as f64 * c,
                                (m0[1] + ky as i64) as f64 * c,
                                (m0[2] + kz as i64) as f64 * c,
                            ];
                            let w = local.wall(&x).0 * local.wall_scale;
                            *v = (*v - t).min(w);
                        }
                    }
                }
                march_block(
                    &local,
                    &values,
                    bn,
                    m0,
                    n0,
                    c,
                    &cand,
                    &mut edge_vertex,
                    &mut piece,
                );
            }
        }
    }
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

/// Marches the cells of one block; `edge_vertex` maps the superblock's edges (local node,
/// axis) to vertex ids in `piece` (`u32::MAX`: none yet).
#[allow(clippy::too_many_arguments)]
fn march_block(
    local: &Local,
    values: &[f64],
    bn: usize,
    m0: [i64; 3],
    n0: [i64; 3],
    c: f64,
    cand: &[u32],
    edge_vertex: &mut [u32],
    piece: &mut Piece,
) {
    let table = loop_table();
    let b = bn - 1;
    let sn = edge_vertex.len() / 3;
    let side = (sn as f64).cbrt().round() as i64;
    for kz in 0..b {
        for ky in 0..b {
            for kx in 0..b {
                let mut h = [0.0f64; 8];
                let mut case = 0usize;
                for (corner, slot) in h.iter_mut().enumerate() {
                    let ix = kx + (corner & 1);
                    let iy = ky + ((corner >> 1) & 1);
                    let iz = kz + ((corner >> 2) & 1);
                    *slot = values[(iz * bn + iy) * bn + ix];
                    if *slot > 0.0 {
                        case |= 1 << corner;
                    }
                }
                if case == 0 || case == 255 {
                    continue;
                }
                let origin = [m0[0] + kx as i64, m0[1] + ky as i64, m0[2] + kz as i64];
                let node_of = |corner: u8| -> [i64; 3] {
                    [
                        origin[0] + (corner & 1) as i64,
                        origin[1] + ((corner >> 1) & 1) as i64,
                        origin[2] + ((corner >> 2) & 1) as i64,
                    ]
                };
                let pos = |n: [i64; 3]| [n[0] as f64 * c, n[1] as f64 * c, n[2] as f64 * c];
                let mut vertex = |e: u8| -> u32 {
                    let (lo, axis) = EDGES[e as usize];
                    let hi = lo | (1 << axis);
                    let n = node_of(lo);
                    let l = [n[0] - n0[0], n[1] - n0[1], n[2] - n0[2]];
                    let slot = (((l[2] * side + l[1]) * side + l[0]) * 3 + axis as i64) as usize;
                    if edge_vertex[slot] != u32::MAX {
                        return edge_vertex[slot];
                    }
                    let (ha, hb) = (h[lo as usize], h[hi as usize]);
                    let (pa, pb) = (pos(n), pos(node_of(hi)));
                    let (inner, outer) = if ha > 0.0 { (pa, pb) } else { (pb, pa) };
                    let (v, nrm) = place_vertex(local, cand, &pa, &pb, ha, hb, &inner, &outer);
                    let id = piece.positions.len() as u32;
                    piece.keys.push(edge_key(n, 1 << axis));
                    piece.positions.push(v);
                    piece.normals.push(nrm);
                    edge_vertex[slot] = id;
                    id
                };
                let mut loops: [[u32; 12]; 4] = [[0; 12]; 4];
                let mut lens = [0usize; 4];
                for (l, lp) in table[case].iter().enumerate().take(4) {
                    for (i, &e) in lp.iter().enumerate() {
                        loops[l][i] = vertex(e);
                    }
                    lens[l] = lp.len();
                }
                for l in 0..table[case].len().min(4) {
                    fan(&loops[l][..lens[l]], &piece.positions, &mut piece.triangles);
                }
            }
        }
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
