//! Triangle meshes: the geometry of an `<Object>` before it is filled with particles.
//!
//! Entry points:
//! - [`load_obj`]: read a Wavefront OBJ file (every model of the file merged into one
//!   mesh, polygons triangulated, exactly coincident positions welded);
//! - the primitives [`Mesh::sphere`], [`Mesh::box_`], [`Mesh::cylinder`], [`Mesh::cone`]
//!   and [`Mesh::torus`], each with its centre of mass at the origin and, where it has
//!   one, its axis along y;
//! - [`Mesh::check_closed`]: the topology checks the ray-parity voxelization relies on
//!   (open edges are an error, inconsistent winding and non-manifold edges warnings);
//! - [`Mesh::volume`]: the signed volume by the divergence theorem;
//! - [`write_obj`] and [`write_ply_points`]: ASCII writers (a mesh, a point cloud).
//!
//! Units: coordinates are in the scene's length unit; volumes in length³. Triangles are
//! wound counter-clockwise seen from outside (outward normals), so a closed,
//! consistently wound mesh has a positive [`Mesh::volume`].

use std::collections::HashMap;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A triangle mesh: positions (length) and triangles indexing them, wound
/// counter-clockwise seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (length).
    pub vertices: Vec<[f64; 3]>,
    /// Triangles, three indices into `vertices` each.
    pub triangles: Vec<[u32; 3]>,
}

/// Errors reading or checking a mesh. Each names the file (where there is one), the bad
/// value and the rule it breaks.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("mesh `{path}`: cannot read the OBJ file: {source}")]
    Obj {
        path: PathBuf,
        #[source]
        source: tobj::LoadError,
    },
    #[error(
        "mesh `{path}`: {size} bytes, larger than the {limit}-byte limit of a mesh file (softsub::geometry::mesh::MAX_MESH_FILE_BYTES)"
    )]
    TooLarge {
        path: PathBuf,
        size: u64,
        limit: u64,
    },
    #[error("mesh `{path}`: not a regular file ({what})")]
    NotAFile { path: PathBuf, what: &'static str },
    #[error("mesh `{path}`: {source}")]
    Invalid {
        path: PathBuf,
        #[source]
        source: Box<MeshError>,
    },
    #[error("mesh `{path}`: cannot open the file: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error(
        "mesh `{path}`: no triangles (a mesh to fill needs at least 4 faces of a closed surface)"
    )]
    Empty { path: PathBuf },
    #[error(
        "mesh: triangle {triangle} uses vertex {index}, but there are only {vertices} vertices (indices must be < the vertex count)"
    )]
    IndexOutOfRange {
        triangle: usize,
        index: u32,
        vertices: usize,
    },
    #[error(
        "mesh: vertex {index} is {value:?}, not finite (every coordinate must be a finite number)"
    )]
    NonFinite { index: usize, value: [f64; 3] },
    #[error(
        "mesh `{path}`, line {line}: vertex coordinate `{value}` is {} (every coordinate must be a finite number of magnitude at most {max:e}, the largest f32)",
        if *finite { "out of range" } else { "not finite" },
        max = f32::MAX
    )]
    VertexRange {
        path: PathBuf,
        /// From 1.
        line: u32,
        value: Box<str>,
        /// A finite number, but beyond `f32`.
        finite: bool,
    },
    #[error(
        "mesh is not closed: {open_edges} of its {edges} edges are open (used by an odd number of triangles; a closed surface uses each edge twice), so inside and outside are undefined and a ray-parity fill would be wrong"
    )]
    Open { open_edges: usize, edges: usize },
}

/// Problems that do not stop a ray-parity fill (parity does not depend on winding).
#[derive(Debug, Clone, PartialEq)]
pub enum MeshWarning {
    /// Edges used twice in the same direction: neighbouring triangles disagree about
    /// which side is outside. The fill is still right; [`Mesh::volume`] is not.
    InconsistentWinding { edges: usize, total: usize },
    /// Edges used by 4, 6, ... triangles (touching surfaces). Parity still works.
    NonManifold { edges: usize, total: usize },
    /// The signed volume is negative: the whole mesh is wound inside out. Proceed with
    /// its absolute value.
    InvertedWinding { volume: f64 },
    /// Triangles with a repeated vertex index or zero area (they are ignored).
    Degenerate { triangles: usize },
}

impl std::fmt::Display for MeshWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MeshWarning::InconsistentWinding { edges, total } => write!(
                f,
                "{edges} of {total} edges are used twice in the same direction (inconsistent winding): the fill is right, the signed volume is not"
            ),
            MeshWarning::NonManifold { edges, total } => write!(
                f,
                "{edges} of {total} edges are shared by more than two triangles (non-manifold)"
            ),
            MeshWarning::InvertedWinding { volume } => write!(
                f,
                "signed volume {volume} is negative: the mesh is wound inside out; using |volume|"
            ),
            MeshWarning::Degenerate { triangles } => {
                write!(
                    f,
                    "{triangles} degenerate triangles (repeated vertex or zero area)"
                )
            }
        }
    }
}

/// Edge-use counts of a mesh (see [`Mesh::edge_stats`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EdgeStats {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges used by an odd number of triangles (holes, boundaries).
    pub open: usize,
    /// Edges whose two directions are not used equally often.
    pub inconsistent: usize,
    /// Edges used by more than two triangles.
    pub non_manifold: usize,
    /// Triangles with a repeated index (skipped in the edge count) or zero area.
    pub degenerate: usize,
}

impl Mesh {
    /// Checks that every triangle's indices are in range and every coordinate finite.
    pub fn validate(&self) -> Result<(), MeshError> {
        for (index, v) in self.vertices.iter().enumerate() {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(MeshError::NonFinite { index, value: *v });
            }
        }
        let n = self.vertices.len();
        for (triangle, t) in self.triangles.iter().enumerate() {
            for &index in t {
                if index as usize >= n {
                    return Err(MeshError::IndexOutOfRange {
                        triangle,
                        index,
                        vertices: n,
                    });
                }
            }
        }
        Ok(())
    }

    /// Counts how every undirected edge is used. Assumes [`Mesh::validate`] passed.
    pub fn edge_stats(&self) -> EdgeStats {
        // (lo, hi) -> (uses lo->hi, uses hi->lo)
        let mut uses: HashMap<(u32, u32), (u32, u32)> = HashMap::new();
        let mut degenerate = 0;
        for t in &self.triangles {
            if t[0] == t[1] || t[1] == t[2] || t[2] == t[0] {
                degenerate += 1;
                continue;
            }
            if self.triangle_area2(t) == 0.0 {
                degenerate += 1;
            }
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let e = uses.entry((a.min(b), a.max(b))).or_insert((0, 0));
                if a < b {
                    e.0 += 1;
                } else {
                    e.1 += 1;
                }
            }
        }
        let mut s = EdgeStats {
            edges: uses.len(),
            degenerate,
            ..EdgeStats::default()
        };
        for &(f, b) in uses.values() {
            let n = f + b;
            if n % 2 == 1 {
                s.open += 1;
            } else if f != b {
                s.inconsistent += 1;
            }
            if n > 2 {
                s.non_manifold += 1;
            }
        }
        s
    }

    /// The checks a ray-parity fill needs: an error if the mesh is invalid or not closed
    /// (an edge used by an odd number of triangles), else the warnings (inconsistent
    /// winding: an edge used twice in the same direction; non-manifold edges;
    /// degenerate triangles; inverted winding: negative signed volume).
    pub fn check_closed(&self) -> Result<Vec<MeshWarning>, MeshError> {
        self.validate()?;
        let s = self.edge_stats();
        if s.open > 0 {
            return Err(MeshError::Open {
                open_edges: s.open,
                edges: s.edges,
            });
        }
        let mut w = Vec::new();
        if s.inconsistent > 0 {
            w.push(MeshWarning::InconsistentWinding {
                edges: s.inconsistent,
                total: s.edges,
            });
        }
        if s.non_manifold > 0 {
            w.push(MeshWarning::NonManifold {
                edges: s.non_manifold,
                total: s.edges,
            });
        }
        if s.degenerate > 0 {
            w.push(MeshWarning::Degenerate {
                triangles: s.degenerate,
            });
        }
        let volume = self.volume();
        if s.inconsistent == 0 && volume < 0.0 {
            w.push(MeshWarning::InvertedWinding { volume });
        }
        Ok(w)
    }

    /// Twice the area of a triangle (length²).
    fn triangle_area2(&self, t: &[u32; 3]) -> f64 {
        let [a, b, c] = t.map(|i| self.vertices[i as usize]);
        let n = cross(sub(b, a), sub(c, a));
        dot(n, n).sqrt()
    }

    /// Surface area (length²): the sum of the triangles' areas. Assumes
    /// [`Mesh::validate`] passed.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| 0.5 * self.triangle_area2(t))
            .sum()
    }

    /// Signed volume (length³) by the divergence theorem: `Σ a·(b×c) / 6` over the
    /// triangles. Positive for a closed mesh wound counter-clockwise seen from outside;
    /// negative if it is wound inside out; meaningless if not closed or inconsistently
    /// wound. Assumes [`Mesh::validate`] passed.
    pub fn volume(&self) -> f64 {
        // Relative to the bounding-box centre, for precision far from the origin.
        let c = self.bounds().map_or([0.0; 3], |(lo, hi)| {
            [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))
        });
        let mut v = 0.0;
        for t in &self.triangles {
            let [a, b, d] = t.map(|i| sub(self.vertices[i as usize], c));
            v += dot(a, cross(b, d));
        }
        v / 6.0
    }

    /// Axis-aligned bounding box `(min, max)` of the vertices used by triangles (length);
    /// `None` without triangles.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let mut it = self.triangles.iter().flatten();
        let first = self.vertices.get(*it.next()? as usize)?;
        let (mut lo, mut hi) = (*first, *first);
        for &i in it {
            if let Some(v) = self.vertices.get(i as usize) {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
        }
        Some((lo, hi))
    }

    /// The mesh with every vertex multiplied by `s` (uniform scale).
    pub fn scaled(&self, s: f64) -> Mesh {
        Mesh {
            vertices: self.vertices.iter().map(|v| v.map(|c| c * s)).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// The mesh with every vertex mapped by `f` (e.g. a rotation).
    pub fn map_vertices(&self, f: impl Fn([f64; 3]) -> [f64; 3]) -> Mesh {
        Mesh {
            vertices: self.vertices.iter().map(|&v| f(v)).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// The mesh with every triangle's winding reversed (inside out).
    pub fn flipped(&self) -> Mesh {
        Mesh {
            vertices: self.vertices.clone(),
            triangles: self.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect(),
        }
    }

    /// A UV sphere of `radius` (length) centred on the origin, poles on the y axis:
    /// `segments` (>= 3) around y and `segments / 2` (>= 2) bands from pole to pole.
    pub fn sphere(radius: f64, segments: u32) -> Mesh {
        let seg = segments.max(3);
        let bands = (seg / 2).max(2);
        let mut m = Mesh::default();
        m.vertices.push([0.0, radius, 0.0]); // north pole, index 0
        for i in 1..bands {
            let theta = std::f64::consts::PI * i as f64 / bands as f64;
            let (st, ct) = theta.sin_cos();
            for j in 0..seg {
                let phi = std::f64::consts::TAU * j as f64 / seg as f64;
                let (sp, cp) = phi.sin_cos();
                m.vertices
                    .push([radius * st * cp, radius * ct, -radius * st * sp]);
            }
        }
        let south = m.vertices.len() as u32;
        m.vertices.push([0.0, -radius, 0.0]);
        let ring = |i: u32, j: u32| 1 + (i - 1) * seg + (j % seg); // i in 1..bands
        for j in 0..seg {
            m.triangles.push([0, ring(1, j), ring(1, j + 1)]);
        }
        for i in 1..bands - 1 {
            for j in 0..seg {
                let (a, b) = (ring(i, j), ring(i, j + 1));
                let (c, d) = (ring(i + 1, j), ring(i + 1, j + 1));
                m.triangles.push([a, c, d]);
                m.triangles.push([a, d, b]);
            }
        }
        for j in 0..seg {
            m.triangles
                .push([south, ring(bands - 1, j + 1), ring(bands - 1, j)]);
        }
        m
    }

    /// A box of width `w` (x), height `h` (y) and depth `d` (z), length, centred on the
    /// origin: 8 vertices, 12 triangles.
    pub fn box_(w: f64, h: f64, d: f64) -> Mesh {
        let (x, y, z) = (w / 2.0, h / 2.0, d / 2.0);
        let vertices = vec![
            [-x, -y, -z],
            [x, -y, -z],
            [x, y, -z],
            [-x, y, -z],
            [-x, -y, z],
            [x, -y, z],
            [x, y, z],
            [-x, y, z],
        ];
        let quads = [
            [0, 3, 2, 1], // -z
            [4, 5, 6, 7], // +z
            [0, 1, 5, 4], // -y
            [3, 7, 6, 2], // +y
            [0, 4, 7, 3], // -x
            [1, 2, 6, 5], // +x
        ];
        let mut triangles = Vec::with_capacity(12);
        for q in quads {
            triangles.push([q[0], q[1], q[2]]);
            triangles.push([q[0], q[2], q[3]]);
        }
        Mesh {
            vertices,
            triangles,
        }
    }

    /// A cylinder of `radius` and height `h` (length), axis y, centred on the origin
    /// (`y ∈ [-h/2, h/2]`), `segments` (>= 3) around the axis, capped.
    pub fn cylinder(radius: f64, h: f64, segments: u32) -> Mesh {
        Self::frustum(radius, radius, -h / 2.0, h / 2.0, segments)
    }

    /// A cone of base `radius` and height `h` (length), axis y, apex up, **centred on its
    /// centre of mass**: the base disc is at `y = -h/4` and the apex at `y = 3h/4` (a
    /// solid cone's centre of mass is `h/4` above its base, `3h/4` below its apex), so
    /// like every other primitive its centre of mass is the origin. `segments` (>= 3).
    pub fn cone(radius: f64, h: f64, segments: u32) -> Mesh {
        Self::frustum(radius, 0.0, -h / 4.0, 3.0 * h / 4.0, segments)
    }

    /// A capped frustum along y from `y0` (radius `r0`) to `y1` (radius `r1`); a zero
    /// radius makes that end a single apex vertex.
    fn frustum(r0: f64, r1: f64, y0: f64, y1: f64, segments: u32) -> Mesh {
        let seg = segments.max(3);
        let mut m = Mesh::default();
        let ring = |m: &mut Mesh, r: f64, y: f64| -> u32 {
            let start = m.vertices.len() as u32;
            for j in 0..seg {
                let phi = std::f64::consts::TAU * j as f64 / seg as f64;
                let (sp, cp) = phi.sin_cos();
                m.vertices.push([r * cp, y, -r * sp]);
            }
            start
        };
        let b0 = m.vertices.len() as u32;
        m.vertices.push([0.0, y0, 0.0]); // bottom centre
        let r0s = ring(&mut m, r0, y0);
        if r1 > 0.0 {
            let t0 = m.vertices.len() as u32;
            m.vertices.push([0.0, y1, 0.0]); // top centre
            let r1s = ring(&mut m, r1, y1);
            for j in 0..seg {
                let (a, b) = (r0s + j, r0s + (j + 1) % seg);
                let (c, d) = (r1s + j, r1s + (j + 1) % seg);
                m.triangles.push([b0, b, a]);
                m.triangles.push([t0, c, d]);
                m.triangles.push([a, b, d]);
                m.triangles.push([a, d, c]);
            }
        } else {
            let apex = m.vertices.len() as u32;
            m.vertices.push([0.0, y1, 0.0]);
            for j in 0..seg {
                let (a, b) = (r0s + j, r0s + (j + 1) % seg);
                m.triangles.push([b0, b, a]);
                m.triangles.push([a, b, apex]);
            }
        }
        m
    }

    /// A torus around the y axis, centred on the origin: `major` (length) from the axis
    /// to the tube's centre, tube radius `minor` (< `major`), `major_segments` (>= 3)
    /// around y, `minor_segments` (>= 3) around the tube.
    pub fn torus(major: f64, minor: f64, major_segments: u32, minor_segments: u32) -> Mesh {
        let (nu, nv) = (major_segments.max(3), minor_segments.max(3));
        let mut m = Mesh::default();
        for i in 0..nu {
            let phi = std::f64::consts::TAU * i as f64 / nu as f64;
            let (sp, cp) = phi.sin_cos();
            for j in 0..nv {
                let th = std::f64::consts::TAU * j as f64 / nv as f64;
                let (st, ct) = th.sin_cos();
                let r = major + minor * ct;
                m.vertices.push([r * cp, minor * st, -r * sp]);
            }
        }
        let idx = |i: u32, j: u32| (i % nu) * nv + (j % nv);
        for i in 0..nu {
            for j in 0..nv {
                let (a, b) = (idx(i, j), idx(i + 1, j));
                let (c, d) = (idx(i, j + 1), idx(i + 1, j + 1));
                m.triangles.push([a, b, d]);
                m.triangles.push([a, d, c]);
            }
        }
        m
    }
}

/// Reads a Wavefront OBJ file: every model (`o`/`g`) merged into one mesh, polygons
/// triangulated (fan, by tobj), points and lines ignored, positions that coincide
/// exactly welded into one vertex (so triangles of different models or of split
/// vertices share edges). Materials are not read. Errors name the path.
pub fn load_obj(path: &Path) -> Result<Mesh, MeshError> {
    let meta = std::fs::metadata(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !meta.is_file() {
        let what = if meta.is_dir() {
            "a directory"
        } else {
            "a device, pipe or socket"
        };
        return Err(MeshError::NotAFile {
            path: path.to_path_buf(),
            what,
        });
    }
    if meta.len() > MAX_MESH_FILE_BYTES {
        return Err(MeshError::TooLarge {
            path: path.to_path_buf(),
            size: meta.len(),
            limit: MAX_MESH_FILE_BYTES,
        });
    }
    load_obj_unchecked(path).map_err(|e| match e {
        MeshError::IndexOutOfRange { .. }
        | MeshError::NonFinite { .. }
        | MeshError::Open { .. } => MeshError::Invalid {
            path: path.to_path_buf(),
            source: Box::new(e),
        },
        other => other,
    })
}

/// The largest OBJ file [`load_obj`] reads, in bytes (256 MiB: several million
/// triangles). Checked before reading, so `/dev/zero` or a huge file cannot exhaust
/// memory.
pub const MAX_MESH_FILE_BYTES: u64 = 256 << 20;

/// Refuses a `v` line of the OBJ text from `reader` with a coordinate that is not a
/// finite number within the range of `f32` (a mesh's vertices feed `f32` buffers and
/// grids sized by them), naming `path`, the line (from 1) and the value. Other
/// malformed lines are left to tobj.
pub fn check_vertex_lines(path: &Path, reader: impl io::BufRead) -> Result<(), MeshError> {
    let mut reader = reader;
    let mut buf = Vec::new();
    let mut line = 0u32;
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|source| MeshError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        if n == 0 {
            return Ok(());
        }
        line = line.saturating_add(1);
        let text = String::from_utf8_lossy(&buf);
        let mut words = text.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        for word in words.take(3) {
            let Ok(x) = word.parse::<f64>() else {
                continue;
            };
            if x.is_finite() && x.abs() <= f32::MAX as f64 {
                continue;
            }
            return Err(MeshError::VertexRange {
                path: path.to_path_buf(),
                line,
                value: word.into(),
                finite: x.is_finite(),
            });
        }
    }
}

fn load_obj_unchecked(path: &Path) -> Result<Mesh, MeshError> {
    let file = std::fs::File::open(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    check_vertex_lines(path, io::BufReader::new(file))?;
    // `..Default::default()` covers the fields tobj's optional features add, should
    // another crate enable them.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let (models, _materials) = tobj::load_obj(path, &options).map_err(|source| MeshError::Obj {
        path: path.to_path_buf(),
        source,
    })?;
    let mut mesh = Mesh::default();
    let mut weld: HashMap<[u64; 3], u32> = HashMap::new();
    for model in &models {
        let m = &model.mesh;
        let mut map = Vec::with_capacity(m.positions.len() / 3);
        for p in m.positions.chunks_exact(3) {
            let v = [p[0], p[1], p[2]];
            // +0.0 and -0.0 are the same point.
            let key = v.map(|c| if c == 0.0 { 0u64 } else { c.to_bits() });
            let next = mesh.vertices.len() as u32;
            let id = *weld.entry(key).or_insert_with(|| {
                mesh.vertices.push(v);
                next
            });
            map.push(id);
        }
        for (k, t) in m.indices.chunks_exact(3).enumerate() {
            let mut tri = [0u32; 3];
            for (c, &i) in t.iter().enumerate() {
                tri[c] = *map.get(i as usize).ok_or(MeshError::IndexOutOfRange {
                    triangle: mesh.triangles.len() + k,
                    index: i,
                    vertices: map.len(),
                })?;
            }
            mesh.triangles.push(tri);
        }
    }
    if mesh.triangles.is_empty() {
        return Err(MeshError::Empty {
            path: path.to_path_buf(),
        });
    }
    mesh.validate()?;
    Ok(mesh)
}

/// Writes a mesh as an ASCII Wavefront OBJ (`v` lines, then 1-based `f` lines).
pub fn write_obj(mesh: &Mesh, mut out: impl Write) -> io::Result<()> {
    writeln!(
        out,
        "# softsub mesh: {} vertices, {} triangles",
        mesh.vertices.len(),
        mesh.triangles.len()
    )?;
    for v in &mesh.vertices {
        writeln!(out, "v {} {} {}", v[0], v[1], v[2])?;
    }
    for t in &mesh.triangles {
        writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    out.flush()
}

/// Writes a point cloud as an ASCII PLY file (`vertex` elements with double `x y z`).
pub fn write_ply_points(points: &[[f64; 3]], mut out: impl Write) -> io::Result<()> {
    writeln!(out, "ply")?;
    writeln!(out, "format ascii 1.0")?;
    writeln!(out, "comment softsub voxelization")?;
    writeln!(out, "element vertex {}", points.len())?;
    writeln!(out, "property double x")?;
    writeln!(out, "property double y")?;
    writeln!(out, "property double z")?;
    writeln!(out, "end_header")?;
    for p in points {
        writeln!(out, "{} {} {}", p[0], p[1], p[2])?;
    }
    out.flush()
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_and_outward() {
        let cases = [
            ("sphere", Mesh::sphere(1.0, 32)),
            ("box", Mesh::box_(1.0, 2.0, 3.0)),
            ("cylinder", Mesh::cylinder(1.0, 2.0, 24)),
            ("cone", Mesh::cone(1.0, 2.0, 24)),
            ("torus", Mesh::torus(2.0, 0.5, 24, 12)),
        ];
        for (name, m) in cases {
            let w = m.check_closed().unwrap();
            assert!(w.is_empty(), "{name}: {w:?}");
            assert!(m.volume() > 0.0, "{name}");
        }
        assert!((Mesh::box_(1.0, 2.0, 3.0).volume() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn cone_centre_of_mass_is_origin() {
        // A solid cone's centre of mass from the divergence theorem: ∫y dV = Σ over
        // tetrahedra (origin, a, b, c) of vol * (a+b+c).y / 4.
        let m = Mesh::cone(1.0, 2.0, 256);
        let mut my = 0.0;
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| m.vertices[i as usize]);
            my += dot(a, cross(b, c)) / 6.0 * (a[1] + b[1] + c[1]) / 4.0;
        }
        assert!((my / m.volume()).abs() < 1e-9, "{}", my / m.volume());
    }
}
