//! Inertia tensors (mass·length²) about the centre of mass: the thesis's primitives
//! (its "Inertia tensors" appendix; every primitive's axis is y), and a particle cloud's.

use glam::{DMat3, DVec3};

/// Solid sphere of mass `m` and radius `r`: `2/5 m r²` on the diagonal.
pub fn inertia_sphere(m: f64, r: f64) -> DMat3 {
    DMat3::from_diagonal(DVec3::splat(0.4 * m * r * r))
}

/// Solid box (cuboid) of mass `m`, width `w` (x), height `h` (y), depth `d` (z), about
/// its centre: `m/12 (h²+d², w²+d², w²+h²)`.
pub fn inertia_box(m: f64, w: f64, h: f64, d: f64) -> DMat3 {
    DMat3::from_diagonal(DVec3::new(h * h + d * d, w * w + d * d, w * w + h * h) * (m / 12.0))
}

/// Solid cylinder of mass `m`, radius `r`, height `h`, axis y, about its centre:
/// `m/12 (3r² + h²)` about x and z, `m r²/2` about y.
pub fn inertia_cylinder(m: f64, r: f64, h: f64) -> DMat3 {
    let side = m / 12.0 * (3.0 * r * r + h * h);
    DMat3::from_diagonal(DVec3::new(side, 0.5 * m * r * r, side))
}

/// The thesis's solid-cone tensor (appendix), axis y, **about the apex**:
/// `3/5 m h² + 3/20 m r²` about x and z, `3/10 m r²` about y.
pub fn inertia_cone_apex(m: f64, r: f64, h: f64) -> DMat3 {
    let side = 0.6 * m * h * h + 0.15 * m * r * r;
    DMat3::from_diagonal(DVec3::new(side, 0.3 * m * r * r, side))
}

/// Solid cone of mass `m`, base radius `r`, height `h`, axis y, **about its centre of
/// mass** (on the axis, `3h/4` from the apex, `h/4` above the base, where
/// [`crate::geometry::mesh::Mesh::cone`] puts the origin): the apex tensor shifted by the
/// parallel-axis theorem, `I_com = I_apex - m (3h/4)²` about x and z, i.e.
/// `3/80 m h² + 3/20 m r²`; `3/10 m r²` about y (the axis does not move).
pub fn inertia_cone(m: f64, r: f64, h: f64) -> DMat3 {
    let d = 0.75 * h;
    inertia_cone_apex(m, r, h) - DMat3::from_diagonal(DVec3::new(m * d * d, 0.0, m * d * d))
}

/// Centroid (mean) of points; zero for none.
pub fn centroid(points: &[DVec3]) -> DVec3 {
    if points.is_empty() {
        return DVec3::ZERO;
    }
    points.iter().copied().sum::<DVec3>() / points.len() as f64
}

/// Inertia tensor of `points` carrying `m / N` each, about their centroid:
/// `I = Σ m_i (|r|² E - r rᵀ)`. Zero for no points.
pub fn inertia_of_points(m: f64, points: &[DVec3]) -> DMat3 {
    if points.is_empty() {
        return DMat3::ZERO;
    }
    let c = centroid(points);
    let mi = m / points.len() as f64;
    let mut i = DMat3::ZERO;
    for p in points {
        let r = *p - c;
        let outer = DMat3::from_cols(r * r.x, r * r.y, r * r.z);
        i += (DMat3::IDENTITY * r.length_squared() - outer) * mi;
    }
    i
}

/// Inertia of voxels of edge `spacing` (length) centred on `points`, mass `m / N` each:
/// [`inertia_of_points`] plus each cube's own `m_i spacing² / 6` about every axis (exact
/// for a box filled with whole voxels; always invertible).
pub fn inertia_of_voxels(m: f64, points: &[DVec3], spacing: f64) -> DMat3 {
    if points.is_empty() {
        return DMat3::ZERO;
    }
    inertia_of_points(m, points) + DMat3::IDENTITY * (m * spacing * spacing / 6.0)
}

/// `[r]×`: the matrix with `skew(r) * x = r × x`.
pub fn skew(r: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    )
}
