//! Particle generators of a `<Fluid>`: `<Box>`, `<Sphere>` and `<Mesh>`.
//!
//! Entry points: [`box_lattice`], [`sphere_lattice`], [`mesh_fill`] (ray-parity
//! voxelization of an OBJ mesh, [`crate::geometry::voxelize`]), and the jitter generator
//! [`SplitMix64`].
//!
//! - `Box Min Max Spacing`: every point `Min + (i, j, k) * Spacing` (i, j, k = 0, 1, 2, ...)
//!   inside `[Min, Max]` within `1e-6 * Spacing` per axis. `Min="0 0 0" Max="9 9 9"
//!   Spacing="1"` gives 1000 particles.
//! - `Sphere Center Radius Spacing`: every point `Center + (i, j, k) * Spacing` (i, j, k
//!   any integers) at a distance `<= Radius + 1e-6 * Spacing` from `Center` (the same
//!   tolerance as the box, so that points exactly on the sphere are kept despite rounding).
//!
//! `Packing` ([`Packing`]) chooses the lattice; in both, `Spacing` is the distance between
//! nearest neighbours:
//! - `cubic` (the default, the spec's lattice): the points above, 6 nearest neighbours.
//! - `fcc` (face-centred cubic, close-packed, 12 nearest neighbours): the points
//!   `Min + (i, j, k) * h` (a box) or `Center + (i, j, k) * h` (a sphere) with
//!   `h = Spacing / √2` and `i + j + k` even, under the same bounds (tolerance `1e-6 * h`).
//!   The cubic cell is `√2 * Spacing` with four particles, so the density is `√2` times
//!   the cubic lattice's at the same Spacing; `Min` (a box) or `Center` (a sphere) is a
//!   point. Under central pair forces a cubic lattice has almost no shear stiffness and
//!   collapses under load; the close-packed one keeps its shape (scenes/README.md,
//!   "Substances that stand").
//!
//! Both emit points in x-fastest, then y, then z order (of `i, j, k`). With `Jitter > 0`, each emitted
//! particle, in that order, is moved by `(2u - 1) * Jitter * Spacing` on x, then y, then
//! z, where each `u` in `[0, 1)` is the next [`SplitMix64::next_f64`] of a generator seeded
//! with `Seed` (one generator per `<Box>`/`<Sphere>`). The offsets are therefore at most
//! `Jitter * Spacing` per axis and never change with crate versions.
//!
//! Every generator estimates its particle count before allocating and refuses more than
//! the `limit` it is given (the parser passes what remains of
//! [`MAX_SCENE_PARTICLES`]).

use std::path::{Path, PathBuf};

use super::params::format_number;

/// The most fluid particles one scene may hold (`<Particles>` text and generators
/// together). Generators refuse to go over it before allocating.
pub const MAX_SCENE_PARTICLES: usize = 50_000_000;

/// Relative tolerance (× Spacing) of the lattice bounds.
const TOLERANCE: f64 = 1e-6;

/// The lattice of a `<Box>`, `<Sphere>` or `<Mesh>` generator (`Packing="cubic|fcc"`);
/// see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Packing {
    /// Simple cubic: `(i, j, k) * Spacing`.
    #[default]
    Cubic,
    /// Face-centred cubic: `(i, j, k) * Spacing / √2` with `i + j + k` even.
    Fcc,
}

impl Packing {
    /// The words of `Packing`, as the scene file spells them.
    pub const WORDS: &'static [&'static str] = super::params::PACKINGS;

    /// The packing a scene's word names (one of [`Self::WORDS`]).
    pub fn from_word(word: &str) -> Option<Packing> {
        match word {
            "cubic" => Some(Packing::Cubic),
            "fcc" => Some(Packing::Fcc),
            _ => None,
        }
    }

    /// The step `h` of the integer grid the points lie on (length), for a nearest-
    /// neighbour distance `spacing`.
    pub fn step(self, spacing: f64) -> f64 {
        match self {
            Packing::Cubic => spacing,
            Packing::Fcc => spacing * std::f64::consts::FRAC_1_SQRT_2,
        }
    }

    /// The edge (length) of the cube of one particle's share of the volume, for a
    /// nearest-neighbour distance `spacing`: `spacing` in a cubic lattice,
    /// `spacing / 2^(1/6)` in a close-packed one (√2 times as many points), the `s` of a
    /// block's volume `N × s³`.
    pub fn volume_edge(self, spacing: f64) -> f64 {
        match self {
            Packing::Cubic => spacing,
            Packing::Fcc => spacing / 2f64.powf(1.0 / 6.0),
        }
    }

    /// Whether grid point `(i, j, k)` belongs to the lattice.
    #[inline]
    fn keeps(self, i: i64, j: i64, k: i64) -> bool {
        match self {
            Packing::Cubic => true,
            Packing::Fcc => (i + j + k).rem_euclid(2) == 0,
        }
    }

    /// The fraction of grid points kept.
    fn fraction(self) -> f64 {
        match self {
            Packing::Cubic => 1.0,
            Packing::Fcc => 0.5,
        }
    }
}

/// Why a generator refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    /// The generator would produce more particles than allowed.
    #[error(
        "would generate about {} particles, more than the {limit} still allowed \
         (a scene holds at most {MAX_SCENE_PARTICLES} particles)",
        format_estimate(*.estimate)
    )]
    TooMany { estimate: f64, limit: usize },
    /// `Min > Max` on some axis.
    #[error(
        "Min must be <= Max on every axis, but on {axis} Min = {} > Max = {}",
        format_number(*.min),
        format_number(*.max)
    )]
    MinAboveMax { axis: char, min: f64, max: f64 },
    /// A number is not finite, or a size is not positive (callers other than the parser).
    #[error("{0}")]
    Invalid(String),
    /// `<Mesh>` inside a fluid: the OBJ file cannot be loaded or filled.
    #[error("cannot fill mesh `{}`: {reason}", .path.display())]
    MeshFill { path: PathBuf, reason: String },
}

fn format_estimate(x: f64) -> String {
    if x < 1e9 {
        format!("{}", x.round())
    } else {
        format!("{x:.3e}")
    }
}

/// SplitMix64 (Steele, Lea, Flood 2014; the seeding generator of xoshiro): a 64-bit
/// state advanced by the golden-ratio increment `0x9E3779B97F4A7C15`, output mixed by
/// two xor-shift-multiply rounds. Implemented here so that jittered scenes are identical
/// across crate versions. Seed 0 gives `0xE220A8397B1DCDAF` first.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`: the top 53 bits of [`Self::next_u64`] times 2⁻⁵³.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

fn check_finite3(what: &str, v: [f64; 3]) -> Result<(), GenerateError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(GenerateError::Invalid(format!(
            "{what} must be 3 finite numbers"
        )))
    }
}

/// Refuses a spacing that vanishes next to the coordinates (the points would coincide).
fn check_resolution(spacing: f64, coords: &[f64]) -> Result<(), GenerateError> {
    for &c in coords {
        if c + spacing == c || c - spacing == c {
            return Err(GenerateError::Invalid(format!(
                "Spacing {} is too small for coordinates near {}: the points would coincide",
                format_number(spacing),
                format_number(c)
            )));
        }
    }
    Ok(())
}

fn check_common(spacing: f64, jitter: f64) -> Result<(), GenerateError> {
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(GenerateError::Invalid(
            "Spacing must be a finite number > 0".into(),
        ));
    }
    if !(0.0..=0.5).contains(&jitter) {
        return Err(GenerateError::Invalid("Jitter must be in [0, 0.5]".into()));
    }
    Ok(())
}

/// Applies the jitter described in the module docs, in place.
fn apply_jitter(points: &mut [[f64; 3]], spacing: f64, jitter: f64, seed: u64) {
    if jitter == 0.0 {
        return;
    }
    let amount = jitter * spacing;
    let mut rng = SplitMix64::new(seed);
    for p in points {
        for c in p.iter_mut() {
            *c += (2.0 * rng.next_f64() - 1.0) * amount;
        }
    }
}

/// Number of lattice steps `n` on one axis: `min + i * s <= max + TOLERANCE * s` for
/// `i < n` (exactly as the spec defines it). `None` if astronomically many.
fn axis_count(min: f64, max: f64, s: f64) -> Option<u64> {
    let estimate = ((max - min) / s + TOLERANCE).floor() + 1.0;
    if !estimate.is_finite() || estimate > 1e15 {
        return None;
    }
    let limit = max + TOLERANCE * s;
    let mut n = estimate.max(1.0) as u64;
    // Correct the floating-point estimate against the definition (a step or two at
    // most; bounded so that a spacing below the coordinates' precision cannot loop).
    for _ in 0..4 {
        if n > 1 && min + (n - 1) as f64 * s > limit {
            n -= 1;
        }
    }
    for _ in 0..4 {
        if min + n as f64 * s <= limit {
            n += 1;
        }
    }
    Some(n)
}

/// `<Box Min Max Spacing Jitter Seed Packing>`: see the module docs. `limit`: the most
/// particles allowed.
#[allow(clippy::too_many_arguments)] // one argument per attribute of the element
pub fn box_lattice(
    min: [f64; 3],
    max: [f64; 3],
    spacing: f64,
    jitter: f64,
    seed: u64,
    packing: Packing,
    limit: usize,
) -> Result<Vec<[f64; 3]>, GenerateError> {
    check_finite3("Min", min)?;
    check_finite3("Max", max)?;
    check_common(spacing, jitter)?;
    let step = packing.step(spacing);
    check_resolution(step, &[min[0], min[1], min[2], max[0], max[1], max[2]])?;
    for (axis, (lo, hi)) in ['x', 'y', 'z'].into_iter().zip(min.into_iter().zip(max)) {
        if lo > hi {
            return Err(GenerateError::MinAboveMax {
                axis,
                min: lo,
                max: hi,
            });
        }
    }
    let mut counts = [0u64; 3];
    let mut estimate = 1.0f64;
    for a in 0..3 {
        match axis_count(min[a], max[a], step) {
            Some(n) => {
                counts[a] = n;
                estimate *= n as f64;
            }
            None => estimate = f64::INFINITY,
        }
    }
    // The kept points of an FCC grid: half of them, rounded up (the corner is kept).
    let estimate = match packing {
        Packing::Cubic => estimate,
        Packing::Fcc => (estimate * packing.fraction()).ceil(),
    };
    if estimate.is_nan() || estimate > limit as f64 {
        return Err(GenerateError::TooMany { estimate, limit });
    }
    let mut points = Vec::with_capacity(estimate as usize);
    for k in 0..counts[2] {
        let z = min[2] + k as f64 * step;
        for j in 0..counts[1] {
            let y = min[1] + j as f64 * step;
            for i in 0..counts[0] {
                if packing.keeps(i as i64, j as i64, k as i64) {
                    points.push([min[0] + i as f64 * step, y, z]);
                }
            }
        }
    }
    apply_jitter(&mut points, spacing, jitter, seed);
    Ok(points)
}

/// `<Sphere Center Radius Spacing Jitter Seed Packing>`: see the module docs. `limit`: the
/// most particles allowed.
#[allow(clippy::too_many_arguments)] // one argument per attribute of the element
pub fn sphere_lattice(
    center: [f64; 3],
    radius: f64,
    spacing: f64,
    jitter: f64,
    seed: u64,
    packing: Packing,
    limit: usize,
) -> Result<Vec<[f64; 3]>, GenerateError> {
    check_finite3("Center", center)?;
    if !(radius.is_finite() && radius > 0.0) {
        return Err(GenerateError::Invalid(
            "Radius must be a finite number > 0".into(),
        ));
    }
    check_common(spacing, jitter)?;
    let step = packing.step(spacing);
    check_resolution(step, &center)?;
    let ratio = radius / step;
    // Particles expected: the sphere's volume in grid cells, times the kept fraction.
    let estimate = 4.0 / 3.0 * std::f64::consts::PI * ratio * ratio * ratio * packing.fraction();
    if !ratio.is_finite() || estimate.is_nan() || estimate > limit as f64 {
        return Err(GenerateError::TooMany { estimate, limit });
    }
    let reach = radius + TOLERANCE * step;
    let reach2 = reach * reach;
    let m = (ratio + TOLERANCE).floor() as i64 + 1;
    let mut points = Vec::with_capacity(estimate.ceil() as usize + 16);
    for k in -m..=m {
        let dz = k as f64 * step;
        for j in -m..=m {
            let dy = j as f64 * step;
            if dy * dy + dz * dz > reach2 {
                continue;
            }
            for i in -m..=m {
                let dx = i as f64 * step;
                if packing.keeps(i, j, k) && dx * dx + dy * dy + dz * dz <= reach2 {
                    if points.len() >= limit {
                        return Err(GenerateError::TooMany { estimate, limit });
                    }
                    points.push([center[0] + dx, center[1] + dy, center[2] + dz]);
                }
            }
        }
    }
    apply_jitter(&mut points, spacing, jitter, seed);
    Ok(points)
}

/// `<Mesh Filename Spacing>`: fill an OBJ mesh by ray-parity voxelization
/// ([`crate::geometry::voxelize::voxelize`]): the voxel centres inside the mesh on a grid of
/// `spacing` (length) centred on its bounding box, x fastest, then y, then z. The count
/// is estimated from the mesh's volume before filling and refused above `limit`
/// ([`GenerateError::TooMany`]); the voxelizer itself refuses grids beyond
/// [`crate::geometry::voxelize::MAX_VOXELS`]. A mesh that cannot be read, is open, or is empty
/// is a [`GenerateError::MeshFill`] naming the file; the voxelizer's warnings
/// (winding, ambiguous parities) are logged. With [`Packing::Fcc`] the grid's step is
/// `spacing / √2` and the voxel centres `(i, j, k)` with `i + j + k` even are kept (the
/// voxelizer's own limit then counts the finer grid's voxels).
pub fn mesh_fill(
    path: &Path,
    spacing: f64,
    packing: Packing,
    limit: usize,
) -> Result<Vec<[f64; 3]>, GenerateError> {
    let fail = |reason: String| GenerateError::MeshFill {
        path: path.to_path_buf(),
        reason,
    };
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(GenerateError::Invalid(format!(
            "Spacing {} is not valid (it must be a finite length > 0)",
            format_number(spacing)
        )));
    }
    let mesh = crate::geometry::mesh::load_obj(path).map_err(|e| fail(e.to_string()))?;
    let step = packing.step(spacing);
    let estimate = mesh.volume().abs() / (step * step * step) * packing.fraction();
    if estimate.is_nan() || estimate > limit as f64 {
        return Err(GenerateError::TooMany { estimate, limit });
    }
    let mut vox =
        crate::geometry::voxelize::voxelize(&mesh, step).map_err(|e| fail(e.to_string()))?;
    for w in &vox.warnings {
        log::warn!("mesh `{}`: {w}", path.display());
    }
    if packing != Packing::Cubic {
        let grid = vox.grid;
        vox.points.retain(|p| {
            let index = |a: usize| ((p[a] - grid.origin[a]) / grid.spacing).round() as i64;
            packing.keeps(index(0), index(1), index(2))
        });
    }
    if vox.points.len() > limit {
        return Err(GenerateError::TooMany {
            estimate: vox.points.len() as f64,
            limit,
        });
    }
    Ok(vox.points)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BIG: usize = MAX_SCENE_PARTICLES;

    #[test]
    fn splitmix64_reference_values() {
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
        let mut r = SplitMix64::new(7);
        for _ in 0..1000 {
            let u = r.next_f64();
            assert!((0.0..1.0).contains(&u));
        }
    }

    #[test]
    fn box_thousand() {
        let pts = box_lattice([0.0; 3], [9.0; 3], 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap();
        assert_eq!(pts.len(), 1000);
        assert_eq!(pts[0], [0.0, 0.0, 0.0]);
        assert_eq!(pts[1], [1.0, 0.0, 0.0]);
        assert_eq!(pts[10], [0.0, 1.0, 0.0]);
        assert_eq!(pts[100], [0.0, 0.0, 1.0]);
        assert_eq!(pts[999], [9.0, 9.0, 9.0]);
    }

    #[test]
    fn box_tolerance_and_partial_steps() {
        // 0.3 / 0.1 is 2.9999999999999996 in floating point: 0.3 is still kept.
        assert_eq!(
            box_lattice([0.0; 3], [0.3, 0.0, 0.0], 0.1, 0.0, 0, Packing::Cubic, BIG)
                .unwrap()
                .len(),
            4
        );
        // Max not on the lattice: the last point is below it.
        assert_eq!(
            box_lattice([0.0; 3], [2.5, 0.0, 0.0], 1.0, 0.0, 0, Packing::Cubic, BIG)
                .unwrap()
                .len(),
            3
        );
        // Degenerate box: one point.
        assert_eq!(
            box_lattice([1.0; 3], [1.0; 3], 1.0, 0.0, 0, Packing::Cubic, BIG)
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn box_min_above_max() {
        let e =
            box_lattice([0.0; 3], [1.0, -1.0, 1.0], 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap_err();
        assert_eq!(
            e,
            GenerateError::MinAboveMax {
                axis: 'y',
                min: 0.0,
                max: -1.0
            }
        );
    }

    #[test]
    fn box_refuses_absurd_sizes() {
        let e = box_lattice([0.0; 3], [1e6; 3], 1e-3, 0.0, 0, Packing::Cubic, BIG).unwrap_err();
        assert!(matches!(e, GenerateError::TooMany { .. }), "{e}");
        let e =
            box_lattice([0.0; 3], [1e-290; 3], 1e-300, 0.0, 0, Packing::Cubic, BIG).unwrap_err();
        assert!(matches!(e, GenerateError::TooMany { .. }), "{e}");
        assert!(e.to_string().contains("about 1.000e30 particles"), "{e}");
        let e = box_lattice([0.0; 3], [9.0; 3], 1.0, 0.0, 0, Packing::Cubic, 999).unwrap_err();
        assert!(e.to_string().contains("1000"), "{e}");
    }

    #[test]
    fn spacing_below_precision_is_refused() {
        let e = box_lattice(
            [1e20, 0.0, 0.0],
            [1e20, 1.0, 1.0],
            1.0,
            0.0,
            0,
            Packing::Cubic,
            BIG,
        )
        .unwrap_err();
        assert!(e.to_string().contains("too small"), "{e}");
        let e =
            sphere_lattice([0.0, 1e20, 0.0], 2.0, 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap_err();
        assert!(e.to_string().contains("too small"), "{e}");
        // Large but representable coordinates are fine.
        assert_eq!(
            box_lattice([1e6; 3], [1e6 + 2.0; 3], 1.0, 0.0, 0, Packing::Cubic, BIG)
                .unwrap()
                .len(),
            27
        );
    }

    #[test]
    fn sphere_counts() {
        let one = sphere_lattice([1.0, 2.0, 3.0], 0.5, 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap();
        assert_eq!(one, vec![[1.0, 2.0, 3.0]]);
        // Radius 1, spacing 1: the centre and its 6 neighbours.
        assert_eq!(
            sphere_lattice([0.0; 3], 1.0, 1.0, 0.0, 0, Packing::Cubic, BIG)
                .unwrap()
                .len(),
            7
        );
        // Radius 0.3, spacing 0.1: 0.1 * 3 rounds above 0.3 but is kept.
        let pts = sphere_lattice([0.0; 3], 0.3, 0.1, 0.0, 0, Packing::Cubic, BIG).unwrap();
        assert!(pts.iter().any(|p| p[0] > 0.29));
        // Order: x fastest, then y, then z.
        let pts = sphere_lattice([0.0; 3], 1.0, 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap();
        assert_eq!(pts[0], [0.0, 0.0, -1.0]);
        assert_eq!(pts[1], [0.0, -1.0, 0.0]);
        assert_eq!(pts[2], [-1.0, 0.0, 0.0]);
        assert_eq!(pts[6], [0.0, 0.0, 1.0]);
        let e = sphere_lattice([0.0; 3], 1e6, 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap_err();
        assert!(matches!(e, GenerateError::TooMany { .. }));
    }

    #[test]
    fn jitter_is_bounded_and_reproducible() {
        let a = box_lattice([0.0; 3], [4.0; 3], 1.0, 0.25, 7, Packing::Cubic, BIG).unwrap();
        let b = box_lattice([0.0; 3], [4.0; 3], 1.0, 0.25, 7, Packing::Cubic, BIG).unwrap();
        let c = box_lattice([0.0; 3], [4.0; 3], 1.0, 0.25, 8, Packing::Cubic, BIG).unwrap();
        let exact = box_lattice([0.0; 3], [4.0; 3], 1.0, 0.0, 7, Packing::Cubic, BIG).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        for (p, q) in a.iter().zip(&exact) {
            for axis in 0..3 {
                assert!((p[axis] - q[axis]).abs() <= 0.25);
            }
        }
        assert_ne!(a, exact);
    }

    /// The smallest distance between two points (brute force).
    fn nearest(points: &[[f64; 3]]) -> (f64, usize) {
        let mut best = f64::INFINITY;
        for (a, p) in points.iter().enumerate() {
            for q in &points[a + 1..] {
                let d =
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                best = best.min(d);
            }
        }
        // Neighbours of an interior point at that distance.
        let c = points.len() / 2;
        let count = points
            .iter()
            .filter(|q| {
                let d = ((points[c][0] - q[0]).powi(2)
                    + (points[c][1] - q[1]).powi(2)
                    + (points[c][2] - q[2]).powi(2))
                .sqrt();
                (d - best).abs() < 1e-9
            })
            .count();
        (best, count)
    }

    #[test]
    fn fcc_box_is_close_packed_at_the_spacing() {
        // A cube of 4 FCC cells of edge √2 × Spacing: a 9 × 9 × 9 grid of step Spacing/√2.
        let s = 1.5;
        let edge = 4.0 * s * std::f64::consts::SQRT_2;
        let max = [1.0 + edge, 2.0 + edge, 3.0 + edge];
        let pts = box_lattice([1.0, 2.0, 3.0], max, s, 0.0, 0, Packing::Fcc, BIG).unwrap();
        // 9³ grid points, (9³ + 1) / 2 of them with i + j + k even.
        assert_eq!(pts.len(), 365);
        assert_eq!(pts[0], [1.0, 2.0, 3.0]);
        let (d, count) = nearest(&pts);
        assert!(
            (d - s).abs() < 1e-9,
            "nearest-neighbour distance {d}, Spacing {s}"
        );
        assert_eq!(count, 12, "an interior FCC point has 12 nearest neighbours");
        // Every point inside the box.
        assert!(
            pts.iter()
                .all(|p| (0..3).all(|a| p[a] >= [1.0, 2.0, 3.0][a] && p[a] <= max[a] + 1e-9))
        );
        // The cubic default is unchanged: 6 nearest neighbours at Spacing.
        let cubic = box_lattice([0.0; 3], [4.0; 3], 1.0, 0.0, 0, Packing::Cubic, BIG).unwrap();
        assert_eq!(nearest(&cubic), (1.0, 6));
        // Deterministic, and the estimate refuses before allocating.
        assert_eq!(
            pts,
            box_lattice([1.0, 2.0, 3.0], max, s, 0.0, 0, Packing::Fcc, BIG).unwrap()
        );
        let e = box_lattice([1.0, 2.0, 3.0], max, s, 0.0, 0, Packing::Fcc, 300).unwrap_err();
        assert!(e.to_string().contains("about 365 particles"), "{e}");
    }

    #[test]
    fn every_packing_word_is_a_packing() {
        for w in Packing::WORDS {
            assert!(Packing::from_word(w).is_some(), "{w}");
        }
        assert_eq!(Packing::from_word("cubic"), Some(Packing::Cubic));
        assert_eq!(Packing::from_word("FCC"), None);
    }

    #[test]
    fn fcc_sphere_is_centred_and_close_packed() {
        let pts = sphere_lattice([1.0, 2.0, 3.0], 3.0, 1.0, 0.0, 0, Packing::Fcc, BIG).unwrap();
        assert!(pts.contains(&[1.0, 2.0, 3.0]));
        let (d, _) = nearest(&pts);
        assert!((d - 1.0).abs() < 1e-9, "{d}");
        // Radius 1, Spacing 1: the centre and its 12 nearest neighbours.
        let small = sphere_lattice([0.0; 3], 1.0, 1.0, 0.0, 0, Packing::Fcc, BIG).unwrap();
        assert_eq!(small.len(), 13);
        // Symmetric about the centre; the count is near √2 × the sphere's volume.
        let mean: f64 = pts.iter().map(|p| p[1]).sum::<f64>() / pts.len() as f64;
        assert!((mean - 2.0).abs() < 1e-9, "{mean}");
        let expected = std::f64::consts::SQRT_2 * 4.0 / 3.0 * std::f64::consts::PI * 27.0;
        let ratio = pts.len() as f64 / expected;
        assert!(
            (0.8..1.2).contains(&ratio),
            "{} points, {expected:.0} expected",
            pts.len()
        );
    }

    #[test]
    fn mesh_fill_names_a_missing_file() {
        let e = mesh_fill(Path::new("no-such-dir/a.obj"), 1.0, Packing::Cubic, BIG).unwrap_err();
        assert!(matches!(e, GenerateError::MeshFill { .. }), "{e}");
        assert!(e.to_string().contains("no-such-dir/a.obj"), "{e}");
    }

    #[test]
    fn mesh_fill_fills_a_cube_and_respects_the_limit() {
        let dir = std::env::temp_dir().join(format!("softsub-meshfill-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cube.obj");
        let mut text = Vec::new();
        crate::geometry::mesh::write_obj(
            &crate::geometry::mesh::Mesh::box_(2.0, 2.0, 2.0),
            &mut text,
        )
        .unwrap();
        std::fs::write(&path, text).unwrap();
        let pts = mesh_fill(&path, 0.5, Packing::Cubic, BIG).unwrap();
        assert_eq!(pts.len(), 64);
        // FCC at nearest-neighbour distance 0.5: half of the grid of step 0.5/√2 inside.
        let fcc = mesh_fill(&path, 0.5, Packing::Fcc, BIG).unwrap();
        let (d, _) = nearest(&fcc);
        assert!((d - 0.5).abs() < 1e-9, "{d}");
        let ratio = fcc.len() as f64 / (8.0 * std::f64::consts::SQRT_2 / 0.125);
        assert!((0.7..1.3).contains(&ratio), "{} points", fcc.len());
        assert!(matches!(
            mesh_fill(&path, 0.5, Packing::Cubic, 10),
            Err(GenerateError::TooMany { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
