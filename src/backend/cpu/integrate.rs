//! The scalar integration: explicit or semi-implicit Euler, then the walls; the
//! reference the vector integration ([`super::vector::IntegrateChunk`]) agrees with.
//!
//! Entry points: [`integrate_particle`] (one particle, the CPU twin of
//! `shaders/integrate.wgsl`), [`WallsT`] and [`apply_walls`] (the container), and
//! [`CpuSolver::integrate`], the integration phase of the solver's substep.

use super::pair::f32x3;
use super::{CpuSolver, V3, VECTOR_CHUNK, vector};
use crate::backend::verlet;
use crate::model::real::Real;
use crate::model::walls::Walls;
use crate::simd::Level;
use crate::world::Integrator;
use rayon::prelude::*;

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

impl<T: Real> CpuSolver<T> {
    /// Pass 6: integrate every fluid particle and apply the walls (object particles
    /// move with their bodies). Through a valid Verlet list it also measures, on the
    /// way, the largest displacement since the list's build for the next substep's
    /// rebuild test (one pass over the state instead of two).
    pub fn integrate(&mut self) {
        let measure = self.listed
            && self.list_valid
            && !self.bodies.active()
            && self.pos2.len() == self.ent.len();
        if let Some(moved2) = self.simd_integrate(measure) {
            self.moved2 = moved2;
            return;
        }
        let fluids = self.fluid_count;
        let dt = T::of(self.world.dt);
        let g = self.gravity;
        let integ = self.options.integrator;
        let walls = self.walls;
        let inv_mass = &self.inv_mass;
        let ent = &self.ent;
        let acc = &self.force;
        let step = |i: usize, x: &mut V3<T>, v: &mut V3<T>| {
            if ent[i] < fluids {
                integrate_particle(
                    x,
                    v,
                    acc[i],
                    inv_mass[ent[i] as usize],
                    g,
                    dt,
                    integ,
                    walls.as_ref(),
                );
            }
        };
        let states = self
            .pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .enumerate()
            .with_min_len(4096);
        let at_build = &self.pos2;
        self.moved2 = if measure {
            Some(
                states
                    .map(|(i, (x, v))| {
                        step(i, x, v);
                        verlet::displacement2(x, &at_build[i])
                    })
                    .reduce(|| 0.0, f64::max),
            )
        } else {
            states.for_each(|(i, (x, v))| step(i, x, v));
            None
        };
    }

    /// [`Self::integrate`] through [`vector::IntegrateChunk`] where it applies (`f32`,
    /// a vector level): the integration's measure (see
    /// [`Self::measured_displacement2`]) when it ran, `None` where it did not.
    fn simd_integrate(&mut self, measure: bool) -> Option<Option<f64>> {
        use std::any::Any;
        if self.level == Level::Scalar {
            return None;
        }
        fn any<X: 'static>(v: &X) -> Option<&Vec<[f32; 3]>> {
            (v as &dyn Any).downcast_ref::<Vec<[f32; 3]>>()
        }
        let (acc, at_build) = (any(&self.force)?, any(&self.pos2)?);
        let inv_mass = (&self.inv_mass as &dyn Any).downcast_ref::<Vec<f32>>()?;
        let walls = (&self.walls as &dyn Any).downcast_ref::<Option<WallsT<f32>>>()?;
        let it = vector::Integration {
            acc,
            ent: &self.ent,
            inv_mass,
            fluids: self.fluid_count,
            gravity: f32x3(self.gravity),
            dt: self.world.dt as f32,
            integrator: self.options.integrator,
            walls: walls.as_ref(),
            at_build: measure.then_some(&at_build[..]),
        };
        let pos = (&mut self.pos as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let vel = (&mut self.vel as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let level = self.level;
        let moved2 = pos
            .par_chunks_mut(VECTOR_CHUNK)
            .zip(vel.par_chunks_mut(VECTOR_CHUNK))
            .enumerate()
            .map(|(c, (pos, vel))| {
                let chunk = vector::IntegrateChunk {
                    it: &it,
                    lo: c * VECTOR_CHUNK,
                    pos,
                    vel,
                };
                crate::simd::dispatch(level, chunk)
                    .expect("set_level keeps a level this machine runs")
            })
            .reduce(|| 0.0, f64::max);
        Some(measure.then_some(moved2))
    }
}
