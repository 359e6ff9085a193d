//! Ray-parity voxelization: fills a closed mesh with particles on a regular grid (thesis
//! §2.2.3, "Convert to particle").
//!
//! Entry points:
//! - [`voxelize`]: a mesh and a spacing (the particle diameter, length) to the voxel
//!   centres inside it, on a grid fitted to the mesh's bounding box;
//! - [`voxelize_in`]: the same on a grid the caller chooses ([`VoxelGrid`]);
//! - [`voxelize_file`]: the command line's entry point (`softsub voxelize MESH
//!   --spacing S [--out FILE.ply]`): load an OBJ, fill it, optionally write the points as
//!   an ASCII PLY (atomically for a regular file: a temporary name, then a rename;
//!   through a device or FIFO; [`crate::host::files::write_user_file`]).
//!
//! # Algorithm
//! For every column of voxel centres along an axis, a ray is cast from `-∞` to `+∞`
//! along that axis; the crossings with the mesh's triangles are collected and sorted,
//! and a voxel centre with an odd number of crossings before it is inside. This is done
//! along x, along y and along z, and a centre is inside when at least two of the three
//! parities say so; the centres where the three disagree are counted in
//! [`Voxelization::ambiguous`] (a quality metric: 0 for a clean closed mesh).
//!
//! Robustness where a ray grazes a vertex or an edge, or a centre lies exactly on a face:
//! every predicate is evaluated for the centre moved by an infinitesimal
//! `δ = (δx, δy, δz)` with `δx ≫ δy ≫ δz > 0` (symbolic perturbation). A ray through a
//! shared edge or vertex is thus counted in exactly one of the triangles around it
//! (each edge's side test is computed from its endpoints in a canonical order, so two
//! triangles sharing an edge get bitwise opposite answers), and a centre exactly on a
//! face counts as inside on one side only. The same perturbed point is used by all three
//! axes, so for a closed mesh they agree. Consequence: a centre exactly on the boundary
//! of an axis-aligned box `[a, b]` is inside on the low face and outside on the high
//! face (`[a, b)` in each axis).
//!
//! The mesh must be closed ([`Mesh::check_closed`]): a hole makes inside/outside
//! undefined and is an error; inconsistent or inverted winding only warns (parity does
//! not depend on winding).
//!
//! Output order: x fastest, then y, then z. Units: lengths in the scene's length unit.

use crate::geometry::mesh::{self, Mesh, MeshError};
use std::path::{Path, PathBuf};

/// Grids with more voxels than this are refused before anything is allocated.
pub const MAX_VOXELS: u64 = 50_000_000;

/// A regular grid of voxel centres: centre `(i, j, k)` is
/// `origin + (i, j, k) * spacing`, for `i < counts[0]`, `j < counts[1]`, `k < counts[2]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelGrid {
    /// Centre of voxel `(0, 0, 0)` (length).
    pub origin: [f64; 3],
    /// Voxel edge = distance between neighbouring centres (length), > 0.
    pub spacing: f64,
    /// Voxels along x, y, z.
    pub counts: [usize; 3],
}

impl VoxelGrid {
    /// The grid [`voxelize`] uses: `ceil(extent / spacing)` voxels (at least 1) per
    /// axis, centred on the bounding box's centre, so it covers the box.
    pub fn around(lo: [f64; 3], hi: [f64; 3], spacing: f64) -> VoxelGrid {
        let mut counts = [1usize; 3];
        let mut origin = [0.0; 3];
        for k in 0..3 {
            let extent = hi[k] - lo[k];
            // Tolerance so an extent that is a whole number of spacings is not rounded up.
            let n = (extent / spacing - 1e-9).ceil().max(1.0);
            counts[k] = if n.is_finite() && n < usize::MAX as f64 {
                n as usize
            } else {
                usize::MAX
            };
            let centre = 0.5 * (lo[k] + hi[k]);
            origin[k] = centre - 0.5 * (n - 1.0) * spacing;
        }
        VoxelGrid {
            origin,
            spacing,
            counts,
        }
    }

    /// Number of voxels, as a float (it may overflow an integer for absurd spacings).
    pub fn voxel_estimate(&self) -> f64 {
        self.counts.iter().map(|&n| n as f64).product()
    }

    /// Coordinate of centre `i` along `axis` (length).
    #[inline]
    pub fn centre(&self, axis: usize, i: usize) -> f64 {
        self.origin[axis] + i as f64 * self.spacing
    }

    /// Linear index of voxel `(i, j, k)`: x fastest, then y, then z.
    #[inline]
    pub fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.counts[0] * (c[1] + self.counts[1] * c[2])
    }
}

/// The particles filling a mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Voxelization {
    /// Voxel centres inside the mesh (length), x fastest, then y, then z.
    pub points: Vec<[f64; 3]>,
    /// Human-readable warnings (mesh winding, disagreeing parities, empty fill).
    pub warnings: Vec<String>,
    /// Voxel centres where the x, y and z ray parities do not all agree (decided by
    /// majority). 0 for a clean closed mesh.
    pub ambiguous: usize,
    /// The grid the points lie on.
    pub grid: VoxelGrid,
}

impl Voxelization {
    /// Volume the particles fill (length³): `points × spacing³`.
    pub fn filled_volume(&self) -> f64 {
        self.points.len() as f64 * self.grid.spacing.powi(3)
    }
}

/// Errors of the voxelizer: each names the bad value and the rule.
#[derive(Debug, thiserror::Error)]
pub enum VoxelError {
    #[error("voxel spacing {spacing} is not valid (it must be a finite length > 0)")]
    Spacing { spacing: f64 },
    #[error(
        "voxelizing at spacing {spacing} needs a {nx} × {ny} × {nz} grid, about {estimate:.3e} voxels, more than the {limit} allowed (use a larger spacing)"
    )]
    TooManyVoxels {
        spacing: f64,
        nx: usize,
        ny: usize,
        nz: usize,
        estimate: f64,
        limit: u64,
    },
    #[error("the mesh has no triangles, so there is nothing to fill")]
    EmptyMesh,
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("mesh `{path}`: {source}")]
    InFile {
        path: PathBuf,
        #[source]
        source: Box<VoxelError>,
    },
    #[error("cannot write the point cloud `{path}`: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Fills `mesh` with particles on a grid of `spacing` (length) fitted to its bounding
/// box ([`VoxelGrid::around`]). See the module documentation for the algorithm.
pub fn voxelize(mesh: &Mesh, spacing: f64) -> Result<Voxelization, VoxelError> {
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(VoxelError::Spacing { spacing });
    }
    mesh.validate()?;
    let (lo, hi) = mesh.bounds().ok_or(VoxelError::EmptyMesh)?;
    voxelize_in(mesh, &VoxelGrid::around(lo, hi, spacing))
}

/// Fills `mesh` on the given grid: the grid's centres inside the mesh.
pub fn voxelize_in(mesh: &Mesh, grid: &VoxelGrid) -> Result<Voxelization, VoxelError> {
    let spacing = grid.spacing;
    if !(spacing.is_finite() && spacing > 0.0 && grid.origin.iter().all(|c| c.is_finite())) {
        return Err(VoxelError::Spacing { spacing });
    }
    let estimate = grid.voxel_estimate();
    if estimate > MAX_VOXELS as f64 {
        return Err(VoxelError::TooManyVoxels {
            spacing,
            nx: grid.counts[0],
            ny: grid.counts[1],
            nz: grid.counts[2],
            estimate,
            limit: MAX_VOXELS,
        });
    }
    if mesh.triangles.is_empty() {
        return Err(VoxelError::EmptyMesh);
    }
    let mesh_warnings = mesh.check_closed()?;
    let mut warnings: Vec<String> = mesh_warnings.iter().map(|w| w.to_string()).collect();

    let total = grid.counts.iter().product::<usize>();
    let mut votes = vec![0u8; total];
    for axis in 0..3 {
        cast_axis(mesh, grid, axis, &mut votes);
    }
    let mut points = Vec::new();
    let mut ambiguous = 0;
    for k in 0..grid.counts[2] {
        for j in 0..grid.counts[1] {
            for i in 0..grid.counts[0] {
                let v = votes[grid.index([i, j, k])];
                if v == 1 || v == 2 {
                    ambiguous += 1;
                }
                if v >= 2 {
                    points.push([grid.centre(0, i), grid.centre(1, j), grid.centre(2, k)]);
                }
            }
        }
    }
    if ambiguous > 0 {
        warnings.push(format!(
            "{ambiguous} voxel centres where the x, y and z ray parities disagree (decided by majority); the mesh may have self-intersections or nearly touching surfaces"
        ));
    }
    if points.is_empty() {
        warnings.push(format!(
            "no voxel centre of the {} × {} × {} grid is inside the mesh: spacing {spacing} is too coarse for it",
            grid.counts[0], grid.counts[1], grid.counts[2]
        ));
    }
    Ok(Voxelization {
        points,
        warnings,
        ambiguous,
        grid: *grid,
    })
}

/// One ray crossing: its column, where along the ray, and how a tie with a centre
/// exactly there is broken (`true`: the crossing counts as before the centre).
struct Hit {
    column: usize,
    t: f64,
    tie_before: bool,
}

/// Casts every column's ray along `axis` and adds 1 to `votes` of each centre with odd
/// parity.
fn cast_axis(mesh: &Mesh, grid: &VoxelGrid, axis: usize, votes: &mut [u8]) {
    // (u, v) are the two other axes in increasing order, so δu ≫ δv.
    let (u, v) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let (nu, nv, nw) = (grid.counts[u], grid.counts[v], grid.counts[axis]);
    let s = grid.spacing;
    let column_range = |lo: f64, hi: f64, a: usize, n: usize| -> Option<(usize, usize)> {
        let first = ((lo - grid.origin[a]) / s).floor() - 1.0;
        let last = ((hi - grid.origin[a]) / s).ceil() + 1.0;
        if last < 0.0 || first > (n - 1) as f64 {
            return None;
        }
        Some((first.max(0.0) as usize, (last.min((n - 1) as f64)) as usize))
    };
    let mut hits = Vec::new();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        let (ua, ub, uc) = ((a[u], a[v]), (b[u], b[v]), (c[u], c[v]));
        let Some((i0, i1)) =
            column_range(ua.0.min(ub.0).min(uc.0), ua.0.max(ub.0).max(uc.0), u, nu)
        else {
            continue;
        };
        let Some((j0, j1)) =
            column_range(ua.1.min(ub.1).min(uc.1), ua.1.max(ub.1).max(uc.1), v, nv)
        else {
            continue;
        };
        let n = mesh::cross(mesh::sub(b, a), mesh::sub(c, a));
        if n[axis] == 0.0 {
            continue; // parallel to the ray: never crossed (in the perturbed sense)
        }
        // Tie with a centre on the plane: the perturbed centre p+δ is past the plane
        // along +axis iff sign(n·δ) == sign(n[axis]); n·δ's sign is that of n's first
        // nonzero component (δx ≫ δy ≫ δz).
        let first_nonzero = if n[0] != 0.0 {
            n[0]
        } else if n[1] != 0.0 {
            n[1]
        } else {
            n[2]
        };
        let tie_before = (first_nonzero > 0.0) == (n[axis] > 0.0);
        for j in j0..=j1 {
            let pv = grid.centre(v, j);
            for i in i0..=i1 {
                let p = (grid.centre(u, i), pv);
                let s0 = edge_side(ua, ub, p);
                let s1 = edge_side(ub, uc, p);
                let s2 = edge_side(uc, ua, p);
                if s0 == 0 || s0 != s1 || s1 != s2 {
                    continue;
                }
                let tw = a[axis] - (n[u] * (p.0 - a[u]) + n[v] * (p.1 - a[v])) / n[axis];
                hits.push(Hit {
                    column: i + nu * j,
                    t: tw,
                    tie_before,
                });
            }
        }
    }
    // Sort by column, then position, then tie-before crossings first, so "counts before
    // centre w" is a prefix of each column's list.
    hits.sort_unstable_by(|x, y| {
        x.column
            .cmp(&y.column)
            .then(x.t.total_cmp(&y.t))
            .then(y.tie_before.cmp(&x.tie_before))
    });
    let mut start = 0;
    while start < hits.len() {
        let column = hits[start].column;
        let mut end = start;
        while end < hits.len() && hits[end].column == column {
            end += 1;
        }
        let col = &hits[start..end];
        let (i, j) = (column % nu, column / nu);
        let mut k = 0;
        for w in 0..nw {
            let wc = grid.centre(axis, w);
            while k < col.len() && (col[k].t < wc || (col[k].t == wc && col[k].tie_before)) {
                k += 1;
            }
            if k % 2 == 1 {
                let mut c = [0usize; 3];
                c[u] = i;
                c[v] = j;
                c[axis] = w;
                votes[grid.index(c)] += 1;
            }
        }
        start = end;
    }
}

/// Sign of the 2D edge function of the directed edge `a → b` at `p + δ`
/// (`δu ≫ δv`): +1 left of the edge, -1 right, 0 only for a degenerate edge. Computed
/// from the endpoints in lexicographic order, so `edge_side(a, b, p)` is exactly
/// `-edge_side(b, a, p)`.
#[inline]
fn edge_side(a: (f64, f64), b: (f64, f64), p: (f64, f64)) -> i8 {
    let (lo, hi, flip) = if a < b { (a, b, 1) } else { (b, a, -1) };
    let du = hi.0 - lo.0;
    let dv = hi.1 - lo.1;
    let e = du * (p.1 - lo.1) - dv * (p.0 - lo.0);
    // E(p + δ) = E(p) + du δv - dv δu.
    let s = if e > 0.0 {
        1
    } else if e < 0.0 {
        -1
    } else if dv != 0.0 {
        if dv < 0.0 { 1 } else { -1 }
    } else if du > 0.0 {
        1
    } else if du < 0.0 {
        -1
    } else {
        0
    };
    s * flip
}

/// What [`voxelize_file`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelReport {
    /// The mesh file.
    pub mesh: PathBuf,
    /// Number of particles (voxel centres inside).
    pub particles: usize,
    /// |signed volume| of the mesh (length³).
    pub mesh_volume: f64,
    /// `particles × spacing³` (length³).
    pub filled_volume: f64,
    /// The fill itself (points, warnings, ambiguous count, grid).
    pub voxelization: Voxelization,
    /// The PLY written, if any.
    pub out: Option<PathBuf>,
}

/// Loads an OBJ mesh, fills it at `spacing` (length) and, with `out_ply`, writes the
/// points as an ASCII PLY by [`crate::host::files::write_user_file`]'s convention
/// (atomically for a regular file, through a device or FIFO, a symlink kept).
pub fn voxelize_file(
    mesh: &Path,
    spacing: f64,
    out_ply: Option<&Path>,
) -> Result<VoxelReport, VoxelError> {
    let m = mesh::load_obj(mesh)?;
    let vox = voxelize(&m, spacing).map_err(|e| match e {
        VoxelError::Write { .. } | VoxelError::InFile { .. } => e,
        other => VoxelError::InFile {
            path: mesh.to_path_buf(),
            source: Box::new(other),
        },
    })?;
    if let Some(out) = out_ply {
        crate::host::files::write_user_file(out, |f| mesh::write_ply_points(&vox.points, f))
            .map_err(|source| VoxelError::Write {
                path: out.to_path_buf(),
                source,
            })?;
    }
    Ok(VoxelReport {
        mesh: mesh.to_path_buf(),
        particles: vox.points.len(),
        mesh_volume: m.volume().abs(),
        filled_volume: vox.filled_volume(),
        voxelization: vox,
        out: out_ply.map(Path::to_path_buf),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_side_is_antisymmetric_and_total() {
        let pts = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)];
        for &a in &pts {
            for &b in &pts {
                if a == b {
                    continue;
                }
                for &p in &pts {
                    let s = edge_side(a, b, p);
                    assert_ne!(s, 0);
                    assert_eq!(s, -edge_side(b, a, p));
                }
            }
        }
    }

    #[test]
    fn refuses_huge_grids_before_allocating() {
        let m = Mesh::box_(1000.0, 1000.0, 1000.0);
        let e = voxelize(&m, 0.1).unwrap_err();
        assert!(matches!(e, VoxelError::TooManyVoxels { .. }), "{e}");
        assert!(e.to_string().contains("1.000e12"), "{e}");
        assert!(matches!(voxelize(&m, 0.0), Err(VoxelError::Spacing { .. })));
        assert!(matches!(
            voxelize(&m, f64::NAN),
            Err(VoxelError::Spacing { .. })
        ));
    }

    #[test]
    fn unit_cube_fills_exactly() {
        let v = voxelize(&Mesh::box_(2.0, 2.0, 2.0), 0.5).unwrap();
        assert_eq!(v.points.len(), 64);
        assert_eq!(v.ambiguous, 0);
        assert!(v.warnings.is_empty());
        // x fastest
        assert!(v.points[0][0] < v.points[1][0]);
        assert_eq!(v.points[0][1], v.points[1][1]);
    }
}
