//! The integration phase of the substep ([`CpuSolver::integrate`]): the scalar pass
//! ([`add_fields`] then [`integrate_particle`] per fluid particle) or, in `f32` at a
//! vector level, the vector one (`vector.rs`'s `IntegrateChunk`, bit for bit the
//! scalar pass). The fields `solver/pour.rs`'s `apply_fields` leaves to it (the
//! affine sum where no other field is evaluated every substep, and the held forces)
//! are folded into each particle's force here, on the way, in the order the separate
//! passes added them; the forces are written back with them.

use super::CpuSolver;
use crate::backend::cpu::motion::{AffineTerm, WallsT, add_fields, integrate_particle};
use crate::backend::cpu::pair::f32x3;
use crate::backend::cpu::types::{V3, VECTOR_CHUNK};
use crate::backend::cpu::vector;
use crate::backend::verlet;
use crate::model::real::Real;
use crate::simd::Level;
use rayon::prelude::*;

impl<T: Real> CpuSolver<T> {
    /// Pass 6: integrate every fluid particle and apply the walls (object particles
    /// move with their bodies). Through a valid Verlet list it also measures, on the
    /// way, the largest displacement since the list's build for the next substep's
    /// rebuild test (one pass over the state instead of two), over the places the
    /// list holds (births since its build, after them, are not in the test).
    pub fn integrate(&mut self) {
        let measure = self.listed
            && self.list_valid
            && !self.bodies.active()
            && self.pos2.len() == self.listed_len
            && self.listed_len <= self.ent.len();
        let fold = std::mem::take(&mut self.fold_now);
        if let Some(moved2) = self.simd_integrate(measure, fold) {
            self.moved2 = moved2;
            return;
        }
        let affine = self.fold_affine.as_deref().filter(|_| fold);
        let held = if fold { self.held.forces() } else { Vec::new() };
        let folds = affine.is_some() || !held.is_empty();
        let fluids = self.fluid_count;
        let dt = T::of(self.world.dt);
        let g = self.gravity;
        let integ = self.options.integrator;
        let walls = self.walls;
        let inv_mass = &self.inv_mass;
        let ent = &self.ent;
        let step = |i: usize, x: &mut V3<T>, v: &mut V3<T>, f: &mut V3<T>| {
            let e = ent[i];
            if folds {
                let term = affine.and_then(|a| a.get(e as usize).copied().flatten());
                add_fields(f, v, term, &held, i);
            }
            if e < fluids {
                integrate_particle(x, v, *f, inv_mass[e as usize], g, dt, integ, walls.as_ref());
            }
        };
        let states = self
            .pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .zip(self.force.par_iter_mut())
            .enumerate()
            .with_min_len(4096);
        let at_build = &self.pos2;
        self.moved2 = if measure {
            Some(
                states
                    .map(|(i, ((x, v), f))| {
                        step(i, x, v, f);
                        at_build.get(i).map_or(0.0, |b| verlet::displacement2(x, b))
                    })
                    .reduce(|| 0.0, f64::max),
            )
        } else {
            states.for_each(|(i, ((x, v), f))| step(i, x, v, f));
            None
        };
    }

    /// [`Self::integrate`] through [`vector::IntegrateChunk`] where it applies (`f32`,
    /// a vector level): the integration's measure (see
    /// [`Self::measured_displacement2`]) when it ran, `None` where it did not.
    fn simd_integrate(&mut self, measure: bool, fold: bool) -> Option<Option<f64>> {
        use std::any::Any;
        if self.level == Level::Scalar {
            return None;
        }
        fn any<X: 'static>(v: &X) -> Option<&Vec<[f32; 3]>> {
            (v as &dyn Any).downcast_ref::<Vec<[f32; 3]>>()
        }
        let at_build = any(&self.pos2)?;
        let inv_mass = (&self.inv_mass as &dyn Any).downcast_ref::<Vec<f32>>()?;
        let walls = (&self.walls as &dyn Any).downcast_ref::<Option<WallsT<f32>>>()?;
        let held: &crate::model::fields::Held<f32> = (&self.held as &dyn Any).downcast_ref()?;
        let affine = (&self.fold_affine as &dyn Any)
            .downcast_ref::<Option<Vec<Option<AffineTerm<f32>>>>>()?
            .as_deref();
        let held_forces = if fold { held.forces() } else { Vec::new() };
        let it = vector::Integration {
            ent: &self.ent,
            inv_mass,
            fluids: self.fluid_count,
            gravity: f32x3(self.gravity),
            dt: self.world.dt as f32,
            integrator: self.options.integrator,
            walls: walls.as_ref(),
            at_build: measure.then_some(&at_build[..]),
            affine: affine.filter(|_| fold),
            held: &held_forces,
        };
        let pos = (&mut self.pos as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let vel = (&mut self.vel as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let force = (&mut self.force as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>()?;
        let level = self.level;
        // The places the list holds (measured), then the births since its build.
        let held = if measure { at_build.len() } else { pos.len() };
        let (pos, born_pos) = pos.split_at_mut(held);
        let (vel, born_vel) = vel.split_at_mut(held);
        let (force, born_force) = force.split_at_mut(held);
        type Records<'a> = &'a mut [[f32; 3]];
        let run =
            |it: &vector::Integration, lo: usize, pos: Records, vel: Records, force: Records| {
                pos.par_chunks_mut(VECTOR_CHUNK)
                    .zip(vel.par_chunks_mut(VECTOR_CHUNK))
                    .zip(force.par_chunks_mut(VECTOR_CHUNK))
                    .enumerate()
                    .map(|(c, ((pos, vel), force))| {
                        let chunk = vector::IntegrateChunk {
                            it,
                            lo: lo + c * VECTOR_CHUNK,
                            pos,
                            vel,
                            force,
                        };
                        crate::simd::dispatch(level, chunk)
                            .expect("set_level keeps a level this machine runs")
                    })
                    .reduce(|| 0.0, f64::max)
            };
        let moved2 = run(&it, 0, pos, vel, force);
        if !born_pos.is_empty() {
            let born = vector::Integration {
                at_build: None,
                ..it
            };
            run(&born, held, born_pos, born_vel, born_force);
        }
        Some(measure.then_some(moved2))
    }
}
