//! Surfaces: the thesis's blobby isosurface around each fluid's particles, with volume
//! control, as closed triangle meshes (spec, "`Surface`" and "Other outputs").
//!
//! Entry points: [`SurfaceSettings::of`] (a fluid's `<Surface>` with the spec's defaults
//! resolved and the volume control calibrated), [`SurfaceJob::of_scene`] (every fluid of a
//! scene, with its container), [`surface_fluid`] / [`surface_points`] (one fluid's mesh),
//! [`check_memory`] (refuses a cell size the machine cannot hold, before allocating).
//! Frames are surfaced and written by `output::surface`, the command is `cli::surface`.
//!
//! Modules: [`field`] (the soft-object field), [`volume_control`], [`marching_cubes`]
//! (sparse, parallel extraction), [`obj`] (the encoder).
//!
//! # Walls
//! Where a fluid touches its container's walls the surface is clipped by the wall planes
//! and closed there (the level set of `min(field - Threshold, distance inside the
//! container / Radius)`), so every mesh is closed, the container's face included.
//! Objects (posts, balls) do not clip: the surface may pass through them.

pub mod field;
pub mod marching_cubes;
pub mod obj;
pub mod volume_control;

use rayon::prelude::*;

use crate::scene::{FluidDesc, SceneDesc};
use field::Bins;
use marching_cubes::{FieldInput, Grid, TriMesh};

/// The spec's default `Threshold`.
pub const DEFAULT_THRESHOLD: f64 = 0.75;
/// The spec's default `Radius`, × `ParticleSize`.
pub const DEFAULT_RADIUS_FACTOR: f64 = 1.5;
/// The spec's default `CellSize`, × `ParticleSize`.
pub const DEFAULT_CELL_FACTOR: f64 = 0.25;

/// One fluid's surface settings, every default resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceSettings {
    /// The fluid's `Name`.
    pub name: String,
    /// Field radius (length).
    pub radius: f64,
    /// Level of the surface, in `(0, 1)`.
    pub threshold: f64,
    /// Marching-cubes cell edge (length).
    pub cell_size: f64,
    /// Whether the volume control is on.
    pub volume_control: bool,
    /// `s` (length): the lattice spacing the substance started at, so its volume is
    /// `N × s³`. The generators' `Spacing` when all the fluid's particles come from
    /// generators of one spacing, else the median nearest-neighbour distance of the
    /// scene's initial positions, else (a lone particle) `ParticleSize`.
    pub spacing: f64,
    /// The volume control's exponent `γ` ([`volume_control`]), calibrated for `radius`,
    /// `threshold` and `spacing`.
    pub exponent: f64,
}

impl SurfaceSettings {
    /// The settings of `fluid`: its `<Surface>` attributes, or the spec's defaults.
    pub fn of(fluid: &FluidDesc) -> SurfaceSettings {
        SurfaceSettings::of_points(fluid, &fluid.positions)
    }

    /// [`SurfaceSettings::of`] with the fluid's initial particles at `points` (length):
    /// a world keeps the only copy of them ([`crate::world::World::positions`]).
    pub fn of_points(fluid: &FluidDesc, points: &[[f64; 3]]) -> SurfaceSettings {
        let d = fluid.particle_size;
        let sd = &fluid.surface;
        let radius = sd.radius.unwrap_or(DEFAULT_RADIUS_FACTOR * d);
        let threshold = sd.threshold.unwrap_or(DEFAULT_THRESHOLD);
        let spacing = sd
            .lattice_spacing
            .or_else(|| median_nearest_distance(points, 2.0 * d.max(radius)))
            .unwrap_or(d);
        SurfaceSettings {
            name: fluid.name.clone(),
            radius,
            threshold,
            cell_size: sd.cell_size.unwrap_or(DEFAULT_CELL_FACTOR * d),
            volume_control: sd.volume_control.unwrap_or(true),
            spacing,
            exponent: volume_control::calibrate_exponent(radius, threshold, spacing),
        }
    }

    /// `N × s³` (length³): the volume of `particles` particles of the substance.
    pub fn target_volume(&self, particles: usize) -> f64 {
        particles as f64 * self.spacing.powi(3)
    }
}

/// The median distance (length) from each point to its nearest neighbour within `reach`,
/// coincident points not counting as neighbours (50 particles at one place have no
/// spacing to measure); `None` when no point has one.
pub fn median_nearest_distance(points: &[[f64; 3]], reach: f64) -> Option<f64> {
    if points.len() < 2 || reach.is_nan() || reach <= 0.0 {
        return None;
    }
    let bins = Bins::new(points, reach).ok()?;
    let mut d: Vec<f64> = points
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let mut idx = Vec::new();
            bins.gather_27(field::bin_of(p, reach)?, &mut idx);
            idx.into_iter()
                .filter(|&j| j as usize != i)
                .map(|j| {
                    let q = &points[j as usize];
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                })
                .filter(|&r| r > 0.0 && r <= reach)
                .min_by(f64::total_cmp)
        })
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Errors of the surface stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    /// A particle is too far from the origin for the grid's packed coordinates.
    #[error(
        "fluid `{fluid}`: particle {particle} at {position:?} is too far from the origin for the surface grid (at most about a million cells of {edge} along an axis)"
    )]
    Extent {
        fluid: String,
        particle: usize,
        position: [f64; 3],
        edge: f64,
    },
    /// The surface would need more memory than the machine has.
    #[error(
        "fluid `{fluid}`: a surface with CellSize {cell_size} would need about {} of memory, more than the {} available ({limit}); use a larger cell size (CellSize, or --cell-size)",
        human_bytes(*needed), human_bytes(*available)
    )]
    Memory {
        fluid: String,
        cell_size: f64,
        needed: f64,
        available: f64,
        /// What sets `available` ([`crate::host::memory::MemoryLimit`]'s description).
        limit: String,
    },
    /// A cell size from the command line that is not a finite number > 0.
    #[error("cell size {0}: must be a finite number > 0")]
    CellSize(f64),
    /// A cell larger than the blob radius: the grid steps over whole particles.
    #[error(
        "fluid `{fluid}`: CellSize {cell_size} is larger than the blob Radius {radius}: cells that coarse step over whole particles and leave no surface (CellSize, or --cell-size, must be at most the Radius; the default is 0.25 × ParticleSize)"
    )]
    CellTooLarge {
        fluid: String,
        cell_size: f64,
        radius: f64,
    },
    /// A frame's fluids do not match the scene's.
    #[error("frame {frame}: holds {found} fluids, the scene declares {expected}")]
    FluidCount {
        frame: u32,
        found: usize,
        expected: usize,
    },
}

/// `1.5 GB`, `320.0 MB`, `4.2 TB`.
pub fn human_bytes(b: f64) -> String {
    const UNITS: [&str; 6] = ["B", "kB", "MB", "GB", "TB", "PB"];
    let mut v = b;
    let mut u = 0;
    while v >= 1000.0 && u + 1 < UNITS.len() {
        v /= 1000.0;
        u += 1;
    }
    format!("{v:.1} {}", UNITS[u])
}

/// Bytes of memory this process may still allocate (the least of `MemAvailable`,
/// `RLIMIT_AS` and the cgroup's limit, [`crate::host::memory::memory_limit`]) and what
/// sets it; 8 GB when none can be read.
pub fn available_memory() -> (f64, String) {
    match crate::host::memory::memory_limit() {
        Some(l) => (l.bytes as f64, l.to_string()),
        None => (8e9, "assumed: no memory figure could be read".into()),
    }
}

/// One fluid's surface of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidSurface {
    /// The mesh.
    pub mesh: TriMesh,
    /// Its enclosed volume (length³).
    pub volume: f64,
    /// `N × s³` (length³).
    pub target_volume: f64,
}

/// Signed volume (length³) enclosed by a closed, outward-oriented mesh. Summed in fixed
/// chunks so the figure does not depend on the thread count.
pub fn enclosed_volume(mesh: &TriMesh) -> f64 {
    let parts: Vec<f64> = mesh
        .triangles
        .par_chunks(4096)
        .map(|chunk| {
            chunk
                .iter()
                .map(|t| {
                    let a = mesh.positions[t[0] as usize];
                    let b = mesh.positions[t[1] as usize];
                    let c = mesh.positions[t[2] as usize];
                    (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                        + a[2] * (b[0] * c[1] - b[1] * c[0]))
                        / 6.0
                })
                .sum::<f64>()
        })
        .collect();
    parts.iter().sum()
}

/// Bins, grid and candidate tiles of one fluid, after the memory check.
struct Prepared {
    grid: Grid,
    bins: Bins,
    candidates: Vec<[i64; 3]>,
}

fn prepare(points: &[[f64; 3]], s: &SurfaceSettings) -> Result<Prepared, SurfaceError> {
    if !(s.cell_size.is_finite() && s.cell_size > 0.0) {
        return Err(SurfaceError::CellSize(s.cell_size));
    }
    if s.cell_size > s.radius {
        return Err(SurfaceError::CellTooLarge {
            fluid: s.name.clone(),
            cell_size: s.cell_size,
            radius: s.radius,
        });
    }
    let grid = Grid::new(s.cell_size, s.radius);
    // The cell count per tile edge alone can make one tile's arrays unaffordable.
    let tile_bytes = grid.tile_bytes();
    let (available, limit) = available_memory();
    if tile_bytes > available {
        return Err(SurfaceError::Memory {
            fluid: s.name.clone(),
            cell_size: s.cell_size,
            needed: tile_bytes,
            available,
            limit,
        });
    }
    let edge = grid.superblock_edge();
    let bins = Bins::new(points, edge).map_err(|i| SurfaceError::Extent {
        fluid: s.name.clone(),
        particle: i,
        position: points[i],
        edge,
    })?;
    let candidates = marching_cubes::candidate_tiles(&grid, &bins);
    let needed = grid.estimate_bytes(candidates.len());
    if needed > available {
        return Err(SurfaceError::Memory {
            fluid: s.name.clone(),
            cell_size: s.cell_size,
            needed,
            available,
            limit,
        });
    }
    Ok(Prepared {
        grid,
        bins,
        candidates,
    })
}

/// Refuses, before anything is allocated for it, a surface of `points` with `settings`
/// that would need more memory than available, or whose cell is larger than its blob
/// radius ([`SurfaceError::CellTooLarge`]).
pub fn check_memory(points: &[[f64; 3]], settings: &SurfaceSettings) -> Result<(), SurfaceError> {
    prepare(points, settings).map(|_| ())
}

/// The surface of one fluid's particles at `points` (length), clipped and closed by the
/// container `walls` (`(min, max)`, length) if any.
pub fn surface_points(
    points: &[[f64; 3]],
    settings: &SurfaceSettings,
    walls: Option<([f64; 3], [f64; 3])>,
) -> Result<FluidSurface, SurfaceError> {
    surface_points_in(points, settings, walls, marching_cubes::Mode::Band)
}

/// [`surface_points`] by the reference mesher ([`marching_cubes::Mode::Reference`]:
/// every node's exact value, no narrow band), for tests and benches.
pub fn surface_points_reference(
    points: &[[f64; 3]],
    settings: &SurfaceSettings,
    walls: Option<([f64; 3], [f64; 3])>,
) -> Result<FluidSurface, SurfaceError> {
    surface_points_in(points, settings, walls, marching_cubes::Mode::Reference)
}

fn surface_points_in(
    points: &[[f64; 3]],
    settings: &SurfaceSettings,
    walls: Option<([f64; 3], [f64; 3])>,
    mode: marching_cubes::Mode,
) -> Result<FluidSurface, SurfaceError> {
    let target_volume = settings.target_volume(points.len());
    if points.is_empty() {
        return Ok(FluidSurface {
            mesh: TriMesh::default(),
            volume: 0.0,
            target_volume,
        });
    }
    let p = prepare(points, settings)?;
    let weights = if settings.volume_control && settings.exponent > 0.0 {
        let dens_bins = &p.bins; // superblock edge >= radius
        let rho = volume_control::densities(points, dens_bins, settings.radius);
        volume_control::weights(&rho, settings.exponent)
    } else {
        vec![1.0; points.len()]
    };
    let input = FieldInput {
        points,
        weights: &weights,
        radius: settings.radius,
        threshold: settings.threshold,
        walls,
    };
    let mesh = marching_cubes::extract_in(&p.grid, &input, &p.bins, &p.candidates, mode);
    let volume = enclosed_volume(&mesh);
    Ok(FluidSurface {
        mesh,
        volume,
        target_volume,
    })
}

/// [`surface_points`] for `f32` positions (as recorded in frames).
pub fn surface_fluid(
    positions: &[[f32; 3]],
    settings: &SurfaceSettings,
    walls: Option<([f64; 3], [f64; 3])>,
) -> Result<FluidSurface, SurfaceError> {
    let points: Vec<[f64; 3]> = positions
        .iter()
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect();
    surface_points(&points, settings, walls)
}

/// Every fluid's settings and the container of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceJob {
    /// One per fluid, in scene order.
    pub fluids: Vec<SurfaceSettings>,
    /// The container `(min, max)` (length), if the scene has one.
    pub walls: Option<([f64; 3], [f64; 3])>,
}

impl SurfaceJob {
    /// The job of `scene`: each fluid's [`SurfaceSettings::of`], the container.
    pub fn of_scene(scene: &SceneDesc) -> SurfaceJob {
        SurfaceJob::of_scene_points(scene, |i| &scene.fluids[i].positions)
    }

    /// [`SurfaceJob::of_scene`] with fluid `i`'s initial particles at `points(i)`
    /// (a world's, once the scene's own arrays have moved into it).
    pub fn of_scene_points<'a>(
        scene: &SceneDesc,
        points: impl Fn(usize) -> &'a [[f64; 3]],
    ) -> SurfaceJob {
        SurfaceJob {
            fluids: (scene.fluids.iter().enumerate())
                .map(|(i, f)| SurfaceSettings::of_points(f, points(i)))
                .collect(),
            walls: scene.environment.as_ref().map(|e| (e.min(), e.max())),
        }
    }

    /// Every fluid's cell size replaced by `cell_size` (length).
    pub fn with_cell_size(mut self, cell_size: f64) -> SurfaceJob {
        for f in &mut self.fluids {
            f.cell_size = cell_size;
        }
        self
    }

    /// Every fluid's volume control turned on or off.
    pub fn with_volume_control(mut self, on: bool) -> SurfaceJob {
        for f in &mut self.fluids {
            f.volume_control = on;
        }
        self
    }

    /// Checks every fluid (fluid `i`'s initial particles at `points(i)`) against the
    /// memory and its cell size against its radius ([`check_memory`]).
    pub fn check_memory<'a>(
        &self,
        points: impl Fn(usize) -> &'a [[f64; 3]],
    ) -> Result<(), SurfaceError> {
        for (i, s) in self.fluids.iter().enumerate() {
            check_memory(points(i), s)?;
        }
        Ok(())
    }
}
