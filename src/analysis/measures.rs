//! Whole-system measures of a snapshot: centre of mass, momentum, kinetic energy,
//! extent. Entry point: [`Measures::of`].

use crate::backend::solver::Snapshot;
use crate::world::World;

/// Measures of one snapshot. Masses from the world's entities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    /// Total mass.
    pub mass: f64,
    /// Centre of mass (length).
    pub centre_of_mass: [f64; 3],
    /// Total linear momentum (mass·length/time).
    pub momentum: [f64; 3],
    /// Total kinetic energy (mass·length²/time²).
    pub kinetic_energy: f64,
    /// Axis-aligned bounds (length): min, max. Zero for no particles.
    pub min: [f64; 3],
    pub max: [f64; 3],
    /// Largest particle speed (length/time).
    pub max_speed: f64,
}

impl Measures {
    pub fn of(world: &World, s: &Snapshot) -> Measures {
        let mut m = Measures {
            mass: 0.0,
            centre_of_mass: [0.0; 3],
            momentum: [0.0; 3],
            kinetic_energy: 0.0,
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
            max_speed: 0.0,
        };
        for (i, (p, v)) in s.positions.iter().zip(&s.velocities).enumerate() {
            let mass = world.entities[s.entity(world, i) as usize].particle_mass;
            m.mass += mass;
            let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            m.kinetic_energy += 0.5 * mass * v2;
            m.max_speed = m.max_speed.max(v2.sqrt());
            for k in 0..3 {
                m.centre_of_mass[k] += mass * p[k];
                m.momentum[k] += mass * v[k];
                m.min[k] = m.min[k].min(p[k]);
                m.max[k] = m.max[k].max(p[k]);
            }
        }
        if m.mass > 0.0 {
            for k in 0..3 {
                m.centre_of_mass[k] /= m.mass;
            }
        } else {
            m.min = [0.0; 3];
            m.max = [0.0; 3];
        }
        m
    }

    /// Largest extent over the three axes (length).
    pub fn extent(&self) -> [f64; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
}
