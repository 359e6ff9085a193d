//! Fields: outside forces after Maya's set (issue 26; the thesis's 6.2, "external forces
//! such as air, wind, turbulences have not been considered"): uniform, air (wind),
//! drag, radial, newton (1/r²), vortex and turbulence, each with a magnitude, a falloff
//! within a max distance, a volume shape and the entities it acts on (the scene's
//! `<Field>`, [`FieldDesc`]).
//!
//! Entry points: [`Fields::of`] (the scene's fields, resolved against its entities),
//! [`field_force`] (the force of one field on one particle, in `f64`: the formula),
//! [`Fields::apply`] (the CPU pass: adds every field's force to a backend's force
//! array, before the integration), [`curl_noise`] and [`gradient_noise`] (the
//! turbulence's noise: one function, written so that a WGSL twin gives the same values
//! to `f32` rounding).
//!
//! Units: positions length, velocities length/time, mass mass, time seconds; the
//! force is mass·length/time². Uniform, Radial, Vortex and Turbulence give a force of
//! `Magnitude` (so `Δv = Magnitude t / m`); Air and Drag a mass-weighted rate
//! (`Magnitude` in 1/time: a drag's velocity decays as `exp(-Magnitude t)`); Newton
//! `Magnitude · m / r²`. Each is scaled by `(1 - d / MaxDistance)^Falloff` at distance
//! `d` from the field's `Position` (0 beyond `MaxDistance`) and is 0 outside its
//! volume.
//!
//! Turbulence is curl noise (Bridson, Hourihan and Nordenstam 2007): the curl of a
//! vector potential `ψ = (N₀, N₁, N₂)` of three independent gradient noises, so it is
//! divergence-free by construction (to rounding: the derivatives are analytic).

use crate::model::real::Real;
use crate::scene::desc::{FieldDesc, FieldType, FieldVolume};
use rayon::prelude::*;

/// One scene field and the entities it acts on.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedField {
    pub desc: FieldDesc,
    /// By entity index: whether the field acts on its particles.
    pub affects: Vec<bool>,
}

/// The scene's fields, resolved.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fields {
    pub fields: Vec<ResolvedField>,
}

impl Fields {
    /// The fields of `descs`, resolved against entity `names` (fluids then objects, the
    /// world's order): a field without `Affects` acts on every entity.
    pub fn of(descs: &[FieldDesc], names: &[&str]) -> Fields {
        let fields = descs
            .iter()
            .map(|d| ResolvedField {
                affects: names
                    .iter()
                    .map(|n| d.affects.as_ref().is_none_or(|a| a.iter().any(|x| x == n)))
                    .collect(),
                desc: d.clone(),
            })
            .collect();
        Fields { fields }
    }

    /// Whether there is no field.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Adds every field's force at time `t` (seconds) to `force`, for each place `k`
    /// whose entity `ent[k]` a field acts on; `mass` is each entity's particle mass.
    /// Places are independent (one rayon pass over them); the sum is in field order.
    pub fn apply<T: Real>(
        &self,
        t: f64,
        pos: &[[T; 3]],
        vel: &[[T; 3]],
        ent: &[u32],
        mass: &[f64],
        force: &mut [[T; 3]],
    ) {
        if self.fields.is_empty() {
            return;
        }
        force
            .par_iter_mut()
            .with_min_len(2048)
            .enumerate()
            .for_each(|(k, f)| {
                let e = ent[k] as usize;
                let x = pos[k].map(|c| c.f64());
                let v = vel[k].map(|c| c.f64());
                let mut sum = [0.0f64; 3];
                let mut any = false;
                for field in &self.fields {
                    if !field.affects.get(e).copied().unwrap_or(false) {
                        continue;
                    }
                    let g = field_force(&field.desc, x, v, mass[e], t);
                    for c in 0..3 {
                        sum[c] += g[c];
                    }
                    any = true;
                }
                if any {
                    for c in 0..3 {
                        f[c] = f[c] + T::of(sum[c]);
                    }
                }
            });
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Whether `d = x - Position` (length) lies in the volume.
pub fn inside(volume: &FieldVolume, d: [f64; 3]) -> bool {
    match *volume {
        FieldVolume::Infinite => true,
        FieldVolume::Sphere { radius } => dot(d, d) <= radius * radius,
        FieldVolume::Box { size } => (0..3).all(|k| d[k].abs() <= size[k] / 2.0),
        FieldVolume::Cylinder { radius, height } => {
            d[0] * d[0] + d[2] * d[2] <= radius * radius && d[1].abs() <= height / 2.0
        }
    }
}

/// The force (mass·length/time²) of field `f` at time `t` (seconds) on a particle at
/// `x` (length) with velocity `v` (length/time) and mass `m` (mass). See the module
/// documentation for each type's formula.
pub fn field_force(f: &FieldDesc, x: [f64; 3], v: [f64; 3], m: f64, t: f64) -> [f64; 3] {
    let d = sub(x, f.position);
    if !inside(&f.volume, d) {
        return [0.0; 3];
    }
    let r = norm(d);
    let mut s = f.magnitude;
    if let Some(max) = f.max_distance {
        if crate::model::beyond_cutoff(r, max) && r != max {
            return [0.0; 3];
        }
        if f.falloff > 0.0 {
            s *= (1.0 - r / max).powf(f.falloff);
        }
    }
    match f.kind {
        FieldType::Uniform => scale(f.direction, s),
        FieldType::Air { speed } => scale(sub(scale(f.direction, speed), v), s * m),
        FieldType::Drag => scale(v, -s * m),
        FieldType::Radial => {
            if r > 0.0 {
                scale(d, s / r)
            } else {
                [0.0; 3]
            }
        }
        FieldType::Newton { min_distance } => {
            let rr = r.max(min_distance);
            scale(d, -s * m / (rr * rr * rr))
        }
        FieldType::Vortex => {
            let c = cross(f.direction, d);
            let n = norm(c);
            if n > 0.0 { scale(c, s / n) } else { [0.0; 3] }
        }
        FieldType::Turbulence { frequency, phase } => {
            let drift = phase * t;
            let p = [
                frequency * x[0] + drift,
                frequency * x[1] + drift,
                frequency * x[2] + drift,
            ];
            scale(curl_noise(p), s)
        }
    }
}

/// A 32-bit integer hash (Jarzynski and Olano 2020's PCG3D-style mix, one lane): the
/// same in WGSL (`u32` arithmetic wraps in both).
#[inline]
pub fn hash3(ix: i32, iy: i32, iz: i32, channel: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ (iz as u32).wrapping_mul(0xcb1a_b31f)
        ^ channel.wrapping_mul(0x1656_67b1);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// The 12 gradient directions of improved Perlin noise (the cube's edge midpoints).
const GRADIENTS: [[f64; 3]; 12] = [
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [-1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, -1.0, 1.0],
    [0.0, 1.0, -1.0],
    [0.0, -1.0, -1.0],
];

/// Gradient noise (Perlin 2002, quintic fade, hashed gradients of [`hash3`] on
/// `channel`) at `p`, and its analytic gradient: `(value, [∂/∂x, ∂/∂y, ∂/∂z])`.
pub fn gradient_noise(p: [f64; 3], channel: u32) -> (f64, [f64; 3]) {
    let i = p.map(|c| c.floor());
    let u = [p[0] - i[0], p[1] - i[1], p[2] - i[2]];
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let dfade = |t: f64| 30.0 * t * t * (t * (t - 2.0) + 1.0);
    let w = u.map(fade);
    let dw = u.map(dfade);
    let (ix, iy, iz) = (i[0] as i32, i[1] as i32, i[2] as i32);
    let mut value = 0.0;
    let mut grad = [0.0; 3];
    for corner in 0..8u32 {
        let c = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let g = GRADIENTS[(hash3(
            ix.wrapping_add(c[0] as i32),
            iy.wrapping_add(c[1] as i32),
            iz.wrapping_add(c[2] as i32),
            channel,
        ) % 12) as usize];
        let d = [u[0] - c[0] as f64, u[1] - c[1] as f64, u[2] - c[2] as f64];
        let gd = dot(g, d);
        // Trilinear weight of the corner and its derivative along each axis.
        let wk = |k: usize| if c[k] == 1 { w[k] } else { 1.0 - w[k] };
        let dwk = |k: usize| if c[k] == 1 { dw[k] } else { -dw[k] };
        let weight = wk(0) * wk(1) * wk(2);
        value += weight * gd;
        let dweight = [
            dwk(0) * wk(1) * wk(2),
            wk(0) * dwk(1) * wk(2),
            wk(0) * wk(1) * dwk(2),
        ];
        for k in 0..3 {
            grad[k] += weight * g[k] + gd * dweight[k];
        }
    }
    (value, grad)
}

/// The curl of `ψ = (N₀, N₁, N₂)` at `p`, `N_c` the [`gradient_noise`] of channel `c`:
/// a divergence-free vector field of magnitude of order 1.
pub fn curl_noise(p: [f64; 3]) -> [f64; 3] {
    let (_, g0) = gradient_noise(p, 0);
    let (_, g1) = gradient_noise(p, 1);
    let (_, g2) = gradient_noise(p, 2);
    [g2[1] - g1[2], g0[2] - g2[0], g1[0] - g0[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_gradient_matches_finite_differences() {
        let h = 1e-6;
        for (k, p) in [[0.3, 1.7, -2.2], [5.01, -0.49, 0.0], [-3.3, 2.9, 7.77]]
            .into_iter()
            .enumerate()
        {
            let (_, g) = gradient_noise(p, k as u32);
            for a in 0..3 {
                let mut hi = p;
                let mut lo = p;
                hi[a] += h;
                lo[a] -= h;
                let fd =
                    (gradient_noise(hi, k as u32).0 - gradient_noise(lo, k as u32).0) / (2.0 * h);
                assert!(
                    (fd - g[a]).abs() < 1e-6,
                    "p {p:?} axis {a}: {fd} vs {}",
                    g[a]
                );
            }
        }
    }
}
