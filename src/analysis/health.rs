//! The health checks that catch a diverging run: non-finite values, or speeds and kinetic
//! energy beyond what the scene's energy can produce.
//!
//! Entry points: [`HealthBounds::of`], [`HealthBounds::of_state`] and [`check_health`].

use crate::analysis::measures::Measures;
use crate::backend::error::SimError;
use crate::backend::solver::Snapshot;
use crate::world::World;

/// Bounds no healthy run of a scene exceeds; beyond them it has diverged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthBounds {
    /// Largest particle speed (length/time).
    pub speed: f64,
    /// Largest total kinetic energy (mass·length²/time²).
    pub kinetic_energy: f64,
}

/// Safety factor of [`HealthBounds`] over the energy the scene can release.
pub const HEALTH_SAFETY: f64 = 10.0;

impl HealthBounds {
    /// Energy only leaves this system (viscosity, damping, the walls' attenuations): the
    /// kinetic energy can never exceed the initial total energy `E0` (kinetic + pair
    /// potential + gravity) minus the lowest potential energy the particles could reach:
    /// every particle in the deepest well with all its neighbours (`N · n/2 · well`,
    /// `n` the stability rule's neighbour estimate) and, with a floor, nothing left to
    /// fall (without one, a fall of 1000 interaction distances). The bound is
    /// [`HEALTH_SAFETY`] times that energy; explicit Euler's own energy gain at stable
    /// settings stays far below it, a divergence crosses it within a frame or two. The
    /// speed bound is the speed of the lightest particle carrying all of it.
    ///
    /// Copies the world's initial state (48 bytes a particle) for the computation; a
    /// run uses [`HealthBounds::of_state`] on its frame-0 snapshot instead.
    pub fn of(world: &World) -> HealthBounds {
        HealthBounds::of_state(world, &Snapshot::initial(world))
    }

    /// [`HealthBounds::of`] from `initial`, the state at frame 0 (a solver's first
    /// snapshot), without copying it; the world's own initial arrays are not read (they
    /// may have been released, [`World::release_initial_state`]).
    pub fn of_state(world: &World, initial: &Snapshot) -> HealthBounds {
        let n = world.particle_count();
        // Emitters and fields bring energy the initial state does not hold (issue 26):
        // such a run is checked for non-finite values only.
        if n == 0 || world.scene.pours() || !world.fields.is_empty() {
            return HealthBounds {
                speed: f64::INFINITY,
                kinetic_energy: f64::INFINITY,
            };
        }
        let pot = crate::analysis::energy::Potentials::of(world);
        let well = pot.well_depth(crate::analysis::energy::rest_spacing(world));
        let e0 = crate::analysis::energy::total_energy(world, &pot, initial);
        let neighbours = crate::analysis::stability::assess(world)
            .substances
            .iter()
            .map(|s| s.neighbours)
            .fold(12.0, f64::max);
        let m = Measures::of(world, initial);
        let g = world.gravity;
        let g = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        // Gravity's potential is measured from y = 0 (the floor) in `total_energy`;
        // without walls allow a long fall below the lowest particle instead.
        let fall = match world.walls {
            Some(_) => 0.0,
            None => m.mass * g * (1000.0 * world.rules.max_cutoff.max(1.0) + m.min[1].abs()),
        };
        let release = e0 + n as f64 * (neighbours / 2.0) * well + fall;
        let energy = HEALTH_SAFETY * release.max(0.0) + n as f64 * well;
        let energy = if energy.is_finite() {
            energy
        } else {
            f64::INFINITY
        };
        let min_mass = world
            .entities
            .iter()
            .map(|e| e.particle_mass)
            .fold(f64::INFINITY, f64::min);
        HealthBounds {
            speed: (2.0 * energy / min_mass).sqrt(),
            kinetic_energy: energy,
        }
    }
}

/// Checks a snapshot for divergence: a non-finite position or velocity, a speed or a
/// total kinetic energy beyond the scene's [`HealthBounds`]. The error names the frame,
/// the substance, the likely cause and a substep count that would be stable (from
/// `crate::analysis::stability`).
pub fn check_health(world: &World, s: &Snapshot, bounds: &HealthBounds) -> Result<(), SimError> {
    let mut worst: Option<(usize, String)> = None;
    let mut kinetic = 0.0;
    let mut fastest = (0usize, 0.0f64);
    for (i, (p, v)) in s.positions.iter().zip(&s.velocities).enumerate() {
        let finite = p.iter().chain(v.iter()).all(|x| x.is_finite());
        let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if !finite {
            worst = Some((
                i,
                format!("particle {i} has a non-finite position or velocity"),
            ));
            break;
        }
        kinetic += 0.5 * world.entities[s.entity(world, i) as usize].particle_mass * v2;
        if v2 > fastest.1 {
            fastest = (i, v2);
        }
    }
    let speed = fastest.1.sqrt();
    if worst.is_none() && speed > bounds.speed {
        worst = Some((
            fastest.0,
            format!(
                "particle {} reached speed {speed:.3e}, beyond the bound {:.3e} derived from the scene",
                fastest.0, bounds.speed
            ),
        ));
    }
    if worst.is_none() && kinetic > bounds.kinetic_energy {
        worst = Some((
            fastest.0,
            format!(
                "kinetic energy {kinetic:.3e}, beyond the {:.3e} the scene can release (fastest: particle {})",
                bounds.kinetic_energy, fastest.0
            ),
        ));
    }
    match worst {
        None => Ok(()),
        Some((i, what)) => {
            let e = &world.entities[s.entity(world, i) as usize];
            let report = crate::analysis::stability::assess(world);
            Err(SimError::Diverged {
                frame: s.frame,
                substance: e.name.clone(),
                what,
                cause: crate::analysis::stability::likely_cause(world, e),
                advice: report.advice(world.substeps, world.substeps.saturating_mul(2)),
            })
        }
    }
}
