//! The scalar integration of one particle (layer 1 of `src/backend/cpu.rs`'s table):
//! explicit or semi-implicit Euler, then the walls; the reference the vector
//! integration (`vector.rs`'s `IntegrateChunk`) agrees with.
//!
//! Entry points: [`integrate_particle`] (one particle, the CPU twin of
//! `shaders/integrate.wgsl`), [`add_fields`] (the fields' terms the integration folds
//! into a particle's force before it), [`WallsT`] and [`apply_walls`] (the container). The
//! integration phase of the solver's substep, `CpuSolver::integrate`, is
//! `solver/integrate.rs`.

use super::types::V3;
use crate::model::real::Real;
use crate::model::walls::Walls;
use crate::world::Integrator;

/// Integrates one particle over `dt` (time) from its force `f` and inverse mass, then
/// applies the walls. The CPU twin of `shaders/integrate.wgsl`.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the per-particle kernel: every input is one value
pub fn integrate_particle<T: Real>(
    x: &mut V3<T>,
    v: &mut V3<T>,
    f: V3<T>,
    inv_mass: T,
    gravity: V3<T>,
    dt: T,
    integrator: Integrator,
    walls: Option<&WallsT<T>>,
) {
    let a = [
        f[0] * inv_mass + gravity[0],
        f[1] * inv_mass + gravity[1],
        f[2] * inv_mass + gravity[2],
    ];
    match integrator {
        Integrator::Explicit => {
            for k in 0..3 {
                x[k] = x[k] + v[k] * dt;
                v[k] = v[k] + a[k] * dt;
            }
        }
        Integrator::SemiImplicit => {
            for k in 0..3 {
                v[k] = v[k] + a[k] * dt;
                x[k] = x[k] + v[k] * dt;
            }
        }
    }
    if let Some(w) = walls {
        apply_walls(x, v, w);
    }
}

/// An entity's affine fields' sum `(a, b)`: the force `a + b · v` (force, and force per
/// velocity) on a particle of velocity `v` ([`crate::model::fields::Affine`]).
pub type AffineTerm<T> = ([T; 3], T);

/// The fields' terms the integration folds into the force `f` (force) of a particle
/// of velocity `v` (length/time) before integrating it, in the order the separate
/// passes added them (so bit for bit theirs): the affine fields' `a + b · v`
/// ([`crate::model::fields::Affine`], `affine` its entity's `(a, b)` where it is
/// folded), then each held field's force at place `at` (`held`, in scene order,
/// [`crate::model::fields::Held::forces`]).
#[inline(always)]
pub fn add_fields<T: Real>(
    f: &mut V3<T>,
    v: &V3<T>,
    affine: Option<AffineTerm<T>>,
    held: &[&[V3<T>]],
    at: usize,
) {
    if let Some((a, b)) = affine {
        for c in 0..3 {
            f[c] = f[c] + (a[c] + b * v[c]);
        }
    }
    for h in held {
        let h = h[at];
        for c in 0..3 {
            f[c] = f[c] + h[c];
        }
    }
}

/// The container in the solver's precision.
#[derive(Debug, Clone, Copy)]
pub struct WallsT<T> {
    pub min: V3<T>,
    pub max: V3<T>,
    pub normal_attenuation: T,
    pub tangent_attenuation: T,
}

impl<T: Real> WallsT<T> {
    pub fn new(w: &Walls) -> Self {
        let c = |a: [f64; 3]| [T::of(a[0]), T::of(a[1]), T::of(a[2])];
        WallsT {
            min: c(w.min),
            max: c(w.max),
            normal_attenuation: T::of(w.normal_attenuation),
            tangent_attenuation: T::of(w.tangent_attenuation),
        }
    }
}

/// Pushes a particle that left the box back onto the wall it crossed; if it was moving
/// outwards its normal velocity is reversed and scaled by `NormalAttenuation`, its
/// tangential velocity scaled by `TangentAttenuation`.
#[inline(always)]
pub fn apply_walls<T: Real>(x: &mut V3<T>, v: &mut V3<T>, w: &WallsT<T>) {
    for k in 0..3 {
        let outward = if x[k] < w.min[k] {
            x[k] = w.min[k];
            v[k] < T::zero()
        } else if x[k] > w.max[k] {
            x[k] = w.max[k];
            v[k] > T::zero()
        } else {
            false
        };
        if outward {
            v[k] = -v[k] * w.normal_attenuation;
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            v[a] = v[a] * w.tangent_attenuation;
            v[b] = v[b] * w.tangent_attenuation;
        }
    }
}
